"""Generated blocks in the committed docs: `--update-docs` on `reproduce` and `fixed --compare`.

A block is a fenced code block right after a marker line `<!-- ddtrack: NAME -->`; the
command replaces its body with what it printed, so the doc shows the command's output
verbatim and nothing else in the page changes. A missing or unknown marker is an error
(a doc edited without its markers would otherwise go stale silently).
"""
from __future__ import annotations

import re
from pathlib import Path

from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.output import check_file, write_file

# The body: every line up to the first line that is only the closing fence (may be none).
_BLOCK = re.compile(r"(<!-- ddtrack: (?P<name>[\w:.-]+) -->\n```[^\n]*\n)(?P<body>.*?)(^```$)",
                    re.DOTALL | re.MULTILINE)


def update_blocks(text: str, blocks: dict[str, str], where: str = "doc") -> str:
    """`text` with the body of every marked block named in `blocks` replaced."""
    found = [m.group("name") for m in _BLOCK.finditer(text)]
    missing = sorted(set(blocks) - set(found))
    if missing:
        raise ParamError("--update-docs", where, f"has no marked block {', '.join(missing)}"
                         " (a line '<!-- ddtrack: NAME -->' before a fenced block)")
    prefixes = {n.split(":")[0] for n in blocks}
    unknown = sorted({n for n in found if n.split(":")[0] in prefixes} - set(blocks))
    if unknown:
        raise ParamError("--update-docs", where, f"has marked blocks this command does not write: {', '.join(unknown)}")

    def body(m: re.Match) -> str:
        name = m.group("name")
        if name not in blocks:
            return m.group(0)
        text = blocks[name].rstrip("\n")
        return m.group(1) + (text + "\n" if text else "") + m.group(4)

    return _BLOCK.sub(body, text)  # a function's result is inserted as it is (no escapes)


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as e:
        raise ParamError("--update-docs", str(path), f"cannot be read ({e.strerror}); run from the repository root") from None


def check_doc(path: str | Path, names) -> None:
    """Before the runs: the doc is readable, writable and has exactly the blocks `names`."""
    path = Path(path)
    update_blocks(_read(path), {n: "" for n in names}, str(path))
    check_file("--update-docs", path)


def update_doc(path: str | Path, blocks: dict[str, str]) -> Path:
    """Rewrite the marked blocks of the committed doc at `path` (atomically)."""
    path = Path(path)
    write_file(path, update_blocks(_read(path), blocks, str(path)), "--update-docs")
    return path
