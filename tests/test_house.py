"""The house: one installed name, imports pointing one way, no circle (issue 13).

Layers, lowest first: firmware -> codegen -> hil.sim / hil.can -> hil.studies -> hil.cli -> ddtrack (api).
A module may import only from its own layer or lower ones, and the module graph has no cycle
(imports inside functions count too: a lazy import is still a dependency).
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = {"api": "ddtrack", "firmware_py": "ddtrack.firmware", "codegen": "ddtrack.codegen", "hil": "ddtrack.hil"}
LAYERS = ["ddtrack.firmware", "ddtrack.codegen", "ddtrack.hil.sim", "ddtrack.hil.can", "ddtrack.hil.studies",
          "ddtrack.hil.cli", "ddtrack"]
# sim and can are side by side: the CAN run uses the plant and scenarios of sim, sim never the CAN link.
RANK = {"ddtrack.firmware": 0, "ddtrack.codegen": 1, "ddtrack.hil.sim": 2, "ddtrack.hil.can": 3,
        "ddtrack.hil.studies": 4, "ddtrack.hil.cli": 5, "ddtrack": 6}


def _modules() -> dict[str, Path]:
    mods = {}
    for folder, pkg in FOLDERS.items():
        for p in (ROOT / folder).rglob("*.py"):
            rel = p.relative_to(ROOT / folder).with_suffix("").parts
            if rel[-1] == "__init__":
                rel = rel[:-1]
            mods[".".join((pkg,) + rel)] = p
    return mods


def _imports(mod: str, path: Path, known: set[str]) -> set[str]:
    out = set()
    pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = pkg.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            for a in node.names:
                full = f"{base}.{a.name}"
                out.add(full if full in known else base)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m in known}


def _layer(mod: str) -> str:
    return max((lay for lay in LAYERS if mod == lay or mod.startswith(lay + ".")), key=len)


@pytest.fixture(scope="module")
def graph():
    mods = _modules()
    return {m: _imports(m, p, set(mods)) for m, p in mods.items()}


def test_old_top_level_names_are_gone():
    for bare in ("hil", "codegen", "firmware_py"):
        assert not (ROOT / bare / "__init__.py").read_text().startswith("from " + bare)
    text = (ROOT / "pyproject.toml").read_text()
    assert 'packages = ["firmware_py"' not in text and '"ddtrack.firmware" = "firmware_py"' in text
    for p in ROOT.glob("*/**/*.py"):
        if ".git" in p.parts:
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and not node.level and node.module:
                assert node.module.split(".")[0] not in ("hil", "codegen", "firmware_py"), (p, node.module)


def test_imports_point_one_way(graph):
    bad = [(m, d) for m, deps in graph.items() for d in deps if RANK[_layer(d)] > RANK[_layer(m)]]
    assert not bad, bad


def test_no_import_circle(graph):
    seen, stack, cycles = set(), [], []

    def visit(m):
        if m in stack:
            cycles.append(stack[stack.index(m):] + [m])
            return
        if m in seen:
            return
        seen.add(m)
        stack.append(m)
        for d in sorted(graph[m]):
            if d != m and not (m.startswith(d + ".") or d == m.rsplit(".", 1)[0]):  # a package's own __init__
                visit(d)
        stack.pop()

    for m in sorted(graph):
        visit(m)
    assert not cycles, cycles[:3]


def test_layout_table_matches_the_folders():
    readme = (ROOT / "README.md").read_text()
    for sub in ("hil/sim/", "hil/can/", "hil/studies/", "hil/cli/", "codegen/cbuild/", "api/", "firmware_py/"):
        assert f"`{sub}`" in readme, sub
        assert (ROOT / sub).is_dir()
    assert not list((ROOT / "hil").glob("*.py")) == [] and {p.name for p in (ROOT / "hil").glob("*.py")} == {"__init__.py"}


def test_layout_table_names_only_what_is_there_and_every_package_folder():
    """Each file or folder a layout row names (`design.py`, `generated/`) exists in that row's folder, and every
    folder holding modules of the package has its row."""
    import re

    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Layout", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([\w/]+/)` \|[^|]*\| (.*) \|$", section, re.M)
    assert len(rows) >= 10, rows
    for folder, what in rows:
        for name in re.findall(r"`([\w.*]+(?:\.(?:py|c|toml|dbc|md|sh)|/)|Makefile)`", what):
            if "*" in name:
                assert list((ROOT / folder).glob(name)), (folder, name)
            else:
                assert (ROOT / folder / name).exists(), f"README layout: {folder}{name} does not exist"
    listed = {f for f, _ in rows}
    for top in ("api", "firmware_py", "codegen", "hil"):
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT).as_posix() + "/"
            if rel != "hil/":  # the namespace of its four rooms: no modules of its own
                assert rel in listed, f"README layout has no row for {rel}"
