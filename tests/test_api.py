"""The Python API (issue 13): docs/api.md and README run as written, docstrings, records, install.

Every ```python block of docs/api.md and README.md runs, in order, in one namespace per page;
every `ddtrack ...` command line those pages and the other docs show is accepted by the parser.
"""
import inspect
import re
import shlex
from pathlib import Path

import pytest

import ddtrack

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "docs" / "api.md", ROOT / "README.md"]


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", path.read_text(encoding="utf-8"), re.S | re.M)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_python_block_runs(page, capsys):
    blocks = _python_blocks(page)
    assert blocks, f"{page.name} has no python example"
    ns: dict = {}
    for i, code in enumerate(blocks):
        exec(compile(code, f"{page.name}[block {i}]", "exec"), ns)
    assert "EM float" in capsys.readouterr().out or page.name != "api.md"


def _command_lines():
    for page in sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]:
        text = page.read_text(encoding="utf-8")
        for m in re.finditer(r"(?m)^(?:\s{4,}|\s*\$ |`)?(ddtrack (?:[a-z][\w-]*)(?: [^`\n|#]*)?)", text):
            for line in re.split(r"\s*(?:&&|&|;)\s*", m.group(1).strip()):
                if not line.startswith("ddtrack ") or "..." in line or "<" in line or "[" in line:
                    continue  # a usage sketch, not a command
                yield page.name, line


COMMANDS = sorted(set(_command_lines()))


def test_the_docs_show_commands():
    assert len(COMMANDS) > 10


@pytest.mark.parametrize("page, line", COMMANDS)
def test_every_documented_command_line_parses(page, line):
    from ddtrack.hil.cli.main import build_parser

    argv = shlex.split(line)[1:]
    if ">" in argv:  # a shell redirection: the file after it is not an argument
        argv = argv[:argv.index(">")]
    argv = [a for a in argv if a not in (">", "|")]
    try:
        build_parser().parse_args(argv)
    except SystemExit as exc:
        pytest.fail(f"{page}: `{line}` is refused by the parser (exit {exc.code})")


PUBLIC = [n for n in ddtrack.__all__ if not n.startswith("_") and not n.isupper()]


@pytest.mark.parametrize("name", PUBLIC)
def test_public_names_have_numpydoc_docstrings(name):
    from numpydoc.validate import validate

    obj = getattr(ddtrack, name)
    assert inspect.getdoc(obj), f"ddtrack.{name} has no docstring"
    if inspect.isclass(obj):  # its own, not one inherited or a dataclass's generated signature
        assert vars(obj).get("__doc__") and not obj.__doc__.startswith(f"{obj.__name__}("), name
    if inspect.isfunction(obj):
        errors = {code for code, _ in validate(f"ddtrack.{name}")["errors"]}
        # Required of every function: a summary, documented parameters, a Returns section, no stray sections.
        required = {"GL08", "SS01", "SS02", "SS03", "PR01", "PR02", "PR03", "RT01", "GL02", "GL03"}
        assert not errors & required, (name, sorted(errors & required))


def test_records_take_keywords_and_read_back():
    m = ddtrack.Measurement(w_r=1.5, i_l=-0.25, has_pose=True)
    assert (m.w_r, m.w_l, m.i_l, m.has_pose) == (1.5, 0.0, -0.25, True)
    assert repr(m).startswith("Measurement(w_r=1.5, w_l=0.0, i_r=0.0, i_l=-0.25")
    v = ddtrack.Voltages(v_r=2.0, v_l=-3.0, status=1)
    assert eval(repr(v), {"Voltages": ddtrack.Voltages}).v_l == -3.0
    assert repr(ddtrack.Pose(1.0, 2.0, 0.5)) == "Pose(x=1.0, y=2.0, theta=0.5)"
    with pytest.raises(TypeError):
        ddtrack.Measurement(1.0)  # keyword only: a positional speed is too easy to put in the wrong slot


def test_version_and_cli_version(capsys):
    from importlib.metadata import version

    from ddtrack.hil.cli.main import main

    assert ddtrack.__version__ == version("ddtrack")
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"ddtrack {ddtrack.__version__}"


def test_load_params_defaults_to_the_calibrated_set():
    from ddtrack.codegen import config

    assert ddtrack.load_params() == config.load().robot_set("calibrated")
    assert ddtrack.load_params(param_set="printed").robot.La == pytest.approx(0.036)
    assert ddtrack.load_params().robot.La == pytest.approx(0.0036)


def test_importing_ddtrack_is_light():
    import subprocess
    import sys

    code = "import sys, ddtrack; print(sorted(m for m in ('control', 'scipy', 'matplotlib') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_a_regular_install_is_one_package_and_works(tmp_path):
    """`pip install .` (not editable): only `ddtrack` lands in site-packages, and it runs from anywhere,
    the C build included (its sources travel as package data)."""
    import subprocess
    import sys
    import zipfile

    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w",
                    str(tmp_path / "wheel"), str(ROOT)], check=True, capture_output=True)
    (whl,) = (tmp_path / "wheel").glob("ddtrack-*.whl")
    tops = {n.split("/")[0] for n in zipfile.ZipFile(whl).namelist()}
    assert tops == {"ddtrack", whl.name.split("-")[0] + "-" + whl.name.split("-")[1] + ".dist-info"}, tops
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(whl)], check=True, capture_output=True)
    code = ("import ddtrack, ddtrack.c_export as c, ddtrack.hil.can.codec as cc; "
            "from ddtrack.codegen.cbuild import build; "
            "assert 'site-packages' in ddtrack.__file__ and c.ROOT.joinpath('src', 'ddt_lqr.c').is_file(); "
            "assert cc.DBC_PATH.is_file(); "
            "lib = build.build_host_lib(ddtrack.design().firmware, '', root=r'%s'); print(ddtrack.__version__, lib.name)"
            % (tmp_path / "cbuild"))
    out = subprocess.run([str(py), "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[0] == ddtrack.__version__
    ver = subprocess.run([str(venv / "bin" / "ddtrack"), "--version"], capture_output=True, text=True, cwd=tmp_path)
    assert ver.stdout.strip() == f"ddtrack {ddtrack.__version__}"


def test_what_a_script_prints_is_one_readable_line():
    """The design, a scenario and a run print as a summary, not tens of kB of arrays (issue 13)."""
    d = ddtrack.design()
    sc = ddtrack.scenario("circle", test=2)
    res = ddtrack.run(d, sc, "lqr")
    for obj in (d, sc, res):
        text = repr(obj)
        assert "\n" not in text and len(text) < 600, (type(obj).__name__, len(text), text[:200])
    assert f"La={d.config.robot.La:g}" in repr(d) and "2.7816" in repr(d)  # the calibrated set's LQR gain
    assert repr(sc).startswith("Scenario('circle', test=2, ts=0.01, n_steps=")
    assert f"em={res.metrics.em!r}" in repr(res) and "verdict='OK'" in repr(res)


def test_figure_of_a_run(tmp_path):
    res = ddtrack.run(ddtrack.design(), ddtrack.scenario("s", test=1), "pid")
    fig = ddtrack.figure(res, tmp_path / "f.png")
    assert len(fig.axes) == 3 and fig.axes[0].get_title().startswith("Test 1: EM ")
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
