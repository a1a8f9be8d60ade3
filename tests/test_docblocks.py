"""The committed docs' generated blocks: `reproduce --update-docs`, `fixed --compare --update-docs`."""
import re
import shutil
import zlib
from pathlib import Path

import pytest
from ddtrack.codegen.errors import ParamError
from ddtrack.hil.cli import fixed as fixed_cli
from ddtrack.hil.cli import reproduce as reproduce_cli
from ddtrack.hil.cli.main import main
from ddtrack.hil.sim import metrics
from ddtrack.hil.studies import docblocks, reproduce

ROOT = Path(__file__).resolve().parents[1]
DOC = "intro\n<!-- ddtrack: x:a -->\n```\nold a\n```\nmiddle \\1 kept\n<!-- ddtrack: x:b -->\n```text\nold b\n```\nend\n"


def _blocks(text: str) -> dict[str, str]:
    return {m.group(1): m.group(2).rstrip("\n")
            for m in re.finditer(r"<!-- ddtrack: ([\w:.-]+) -->\n```[^\n]*\n(.*?)^```$", text, re.DOTALL | re.M)}


def test_update_blocks_replaces_only_the_marked_bodies():
    new = docblocks.update_blocks(DOC, {"x:a": "new a\\n \\1 $&", "x:b": "new b\n"})
    assert _blocks(new) == {"x:a": "new a\\n \\1 $&", "x:b": "new b"}  # inserted as printed, no escapes
    assert new.replace("new a\\n \\1 $&", "old a").replace("new b", "old b") == DOC


def test_update_blocks_refuses_a_missing_or_an_unknown_block():
    with pytest.raises(ParamError, match="no marked block x:c"):
        docblocks.update_blocks(DOC, {"x:a": "", "x:b": "", "x:c": ""})
    with pytest.raises(ParamError, match="does not write: x:b"):
        docblocks.update_blocks(DOC, {"x:a": ""})
    # Another command's blocks (another prefix) are left as they are.
    other = DOC + "<!-- ddtrack: z:a -->\n```\nz\n```\n"
    assert _blocks(docblocks.update_blocks(other, {"x:a": "1", "x:b": "2"})) == {"x:a": "1", "x:b": "2", "z:a": "z"}


def test_the_committed_docs_carry_exactly_the_blocks_the_commands_write():
    assert set(_blocks((ROOT / reproduce_cli.DOCS).read_text())) == set(reproduce_cli.DOC_BLOCKS)
    assert set(_blocks((ROOT / fixed_cli.DOCS).read_text())) == {fixed_cli.DOC_BLOCK}


@pytest.mark.parametrize("extra", [["--no-studies"], ["--no-noise"], ["--arith", "fixed"], ["--beyond"],
                                   ["--params", "x.toml"]])
def test_reproduce_update_docs_refuses_a_non_default_run(extra, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs").mkdir()
    shutil.copy(ROOT / reproduce_cli.DOCS, tmp_path / reproduce_cli.DOCS)
    monkeypatch.setattr(reproduce, "run_task", lambda w: pytest.fail("ran before refusing"))
    assert main(["reproduce", "--update-docs", "--out", "o"] + extra) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot be combined with --update-docs" in err
    assert (tmp_path / reproduce_cli.DOCS).read_text() == (ROOT / reproduce_cli.DOCS).read_text()


def test_reproduce_update_docs_needs_the_doc_before_any_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(reproduce, "run_task", lambda w: pytest.fail("ran before refusing"))
    assert main(["reproduce", "--update-docs", "--out", "o"]) == 2
    assert "cannot be read" in capsys.readouterr().err


def _fake_run(work):
    _, t = work
    em = 1.0 + zlib.crc32(repr(t).encode()) % 1000 / 100  # distinct per task, deterministic
    v = metrics.Verdict(metrics.OK, 0.0, 0.01, 10.0, 169.8)
    return reproduce.Row(task=t, em=em, rem=em / 3, lem=em / 4, chatter=2.0, final_error=0.0, duration=30.0,
                         diverged=False, verdict=v)


def test_reproduce_update_docs_writes_what_it_prints(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs").mkdir()
    before = (ROOT / reproduce_cli.DOCS).read_text()
    (tmp_path / reproduce_cli.DOCS).write_text(before)
    monkeypatch.setattr(reproduce, "run_task", _fake_run)
    assert main(["reproduce", "--update-docs", "--out", "o", "--jobs", "1", "--no-figures", "-q"]) == 0
    out = capsys.readouterr().out
    after = (tmp_path / reproduce_cli.DOCS).read_text()
    blocks = _blocks(after)
    assert set(blocks) == set(reproduce_cli.DOC_BLOCKS)
    for name, body in blocks.items():
        assert body and body in out, name
    assert "\n\n".join(blocks[n] for n in reproduce_cli.DOC_BLOCKS) in out  # the whole report, in order
    assert blocks != _blocks(before)  # the fake numbers replaced the committed ones
    # Outside the blocks nothing changed.
    strip = lambda s: re.sub(r"(<!-- ddtrack: [\w:.-]+ -->\n```[^\n]*\n).*?^```$", r"\1```", s, flags=re.DOTALL | re.M)
    assert strip(after) == strip(before)


def test_fixed_update_docs_writes_the_compare_table(tmp_path, monkeypatch, capsys):
    from ddtrack.hil.studies import fixed

    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs").mkdir()
    before = (ROOT / fixed_cli.DOCS).read_text()
    (tmp_path / fixed_cli.DOCS).write_text(before)
    assert main(["fixed", "--update-docs", "--no-lut-bound"]) == 2  # --compare is needed
    assert "--update-docs needs --compare" in capsys.readouterr().err
    monkeypatch.setattr(fixed, "_em_case", lambda t: (t[2], t[3], t[4], t[5] if t[6] == "exact" else "lut", 1.25))
    assert main(["fixed", "--compare", "--update-docs", "--no-lut-bound", "--jobs", "1", "-q"]) == 0
    out = capsys.readouterr().out
    body = _blocks((tmp_path / fixed_cli.DOCS).read_text())[fixed_cli.DOC_BLOCK]
    assert body.startswith("Closed-loop EM, float vs fixed") and body in out and "1.25" in body
    assert body != _blocks(before)[fixed_cli.DOC_BLOCK]
