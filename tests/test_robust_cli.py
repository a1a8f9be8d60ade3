"""Hostile command lines and all-or-nothing writes (issue 14): each bad option is one line naming it, exit 2,
before any work; every output set is staged beside its target and moved in whole."""
from __future__ import annotations

import os
import shutil
import subprocess
import time

import pytest
from ddtrack.c_export import ROOT as C_ROOT
from ddtrack.codegen import config
from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.output import (
    MANIFEST,
    STAGE_PREFIX,
    OutputDir,
    check_dir,
    verify,
    write_file,
)
from ddtrack.hil.cli.main import main


def run_cli(capfd, argv):
    capfd.readouterr()
    t0 = time.perf_counter()
    rc = main(argv)
    out, err = capfd.readouterr()
    return rc, out, err, time.perf_counter() - t0


def one_line(rc, err, name):
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("ddtrack: error: ") and "Traceback" not in err, err
    assert name in err, err


# ---- --out checked before the work ------------------------------------------------------------------

def _bad_outs(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("keep me\n")
    return {"is a file": str(f), "under a file": str(f / "sub" / "dir")}


OUT_COMMANDS = {  # each would run for seconds to minutes before writing
    "simulate": ["simulate", "--controller", "lqr", "--trajectory", "circle", "--test", "1"],
    "reproduce": ["reproduce"],
    "sweep": ["sweep"],
    "codegen": ["codegen"],
    "hil run": ["hil", "run", "--interface", "virtual"],
}


def _no_work(monkeypatch):
    """Every command loads the parameter file before any work: it must not get that far."""
    def refuse(*a, **k):
        raise AssertionError("the work started before --out was checked")

    monkeypatch.setattr(config, "load", refuse)


@pytest.mark.parametrize("cmd", list(OUT_COMMANDS))
def test_out_refused_before_the_work(tmp_path, capfd, monkeypatch, cmd):
    _no_work(monkeypatch)
    for why, out in _bad_outs(tmp_path).items():
        rc, stdout, err, dt = run_cli(capfd, OUT_COMMANDS[cmd] + ["--out", out])
        one_line(rc, err, "--out")
        assert stdout == "", why
    assert (tmp_path / "a_file").read_text() == "keep me\n"


def test_bench_out_refused_before_measuring(tmp_path, capfd, monkeypatch):
    from ddtrack.hil.studies import bench

    monkeypatch.setattr(bench, "sim_speed", lambda *a: (_ for _ in ()).throw(AssertionError("measured")))
    rc, stdout, err, dt = run_cli(capfd, ["bench", "--out", str(tmp_path)])
    one_line(rc, err, "--out")
    f = tmp_path / "f"
    f.write_text("x")
    rc, stdout, err, dt = run_cli(capfd, ["bench", "--out", str(f / "report.md")])
    one_line(rc, err, "--out")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders: nothing to refuse")
def test_read_only_out(tmp_path, capfd):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        rc, _, err, _ = run_cli(capfd, ["codegen", "--out", str(ro / "gen")])
        one_line(rc, err, "not writable")
    finally:
        ro.chmod(0o755)


def test_out_names_that_cannot_be_made_are_refused_before_the_work(tmp_path, capfd, monkeypatch):
    """An empty --out is not the default; a name longer than the file system takes fails at the check, not at
    the mkdir after the work (nor as a traceback from the check's own stat)."""
    _no_work(monkeypatch)
    monkeypatch.chdir(tmp_path)
    long = "a" * 300
    cmds = dict(OUT_COMMANDS, bench=["bench", "--quick"])
    for cmd, argv in cmds.items():
        for out in ("", long, f"x/{long}/y"):
            rc, stdout, err, _ = run_cli(capfd, argv + ["--out", out])
            one_line(rc, err, "--out")
            assert stdout == "" and list(tmp_path.iterdir()) == [], (cmd, out[:8])


def _cli_subprocess(args, stdout=subprocess.PIPE):
    import sys

    return subprocess.run([sys.executable, "-m", "ddtrack.hil.cli", *args], stdout=stdout, stderr=subprocess.PIPE,
                          text=True, timeout=300, stdin=subprocess.DEVNULL)


def test_parameter_files_that_are_not_files(tmp_path, capfd):
    """A folder, an empty file, a file of comments, /dev/null, /dev/zero: one line each, no flood of memory."""
    (tmp_path / "empty.toml").write_text("")
    (tmp_path / "comments.toml").write_text("# nothing but a comment\n")
    cases = {str(tmp_path): "Is a directory", str(tmp_path / "empty.toml"): "is empty",
             str(tmp_path / "comments.toml"): "is empty", os.devnull: "is empty", "/dev/zero": "larger than"}
    for path, why in cases.items():
        rc, stdout, err, _ = run_cli(capfd, ["trajectory", "export", "circle", "--params", path])
        one_line(rc, err, why)
        assert stdout == ""


def test_parameter_file_fifo_does_not_hang(tmp_path):
    fifo = tmp_path / "p.fifo"
    os.mkfifo(fifo)
    r = _cli_subprocess(["trajectory", "export", "circle", "--params", str(fifo)])  # no writer: empty, not a hang
    one_line(r.returncode, r.stderr, "is empty")


def test_parameter_file_from_a_pipe_with_a_writer(tmp_path):
    """A shell's --params <(ddtrack params | sed ...) is a pipe whose writer is there: it still reads."""
    import threading

    r_fd, w_fd = os.pipe()
    text = config.defaults_text().encode()
    t = threading.Thread(target=lambda: (os.write(w_fd, text[:100]), time.sleep(0.2), os.write(w_fd, text[100:]),
                                         os.close(w_fd)))
    t.start()
    try:
        cfg = config.load(f"/dev/fd/{r_fd}")
    finally:
        t.join()
        os.close(r_fd)
    assert cfg == config.load(None)


def test_standard_output_that_cannot_be_written(tmp_path):
    """`ddtrack params > /dev/full` (a full disk): one line, exit 2, not a traceback."""
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    for args in (["params"], ["trajectory", "export", "circle"], ["--help"]):
        with open("/dev/full", "w") as full:
            r = _cli_subprocess(args, stdout=full)
        one_line(r.returncode, r.stderr, "standard output cannot be written (No space left on device)")


# ---- bounded counts, options that do not apply, the option named as typed ------------------------------

BAD_ARGS = [
    (["sweep", "--runs", "1000000000"], "--runs"),
    (["sweep", "--runs", "0"], "--runs"),
    (["sweep", "--jobs", "0"], "--jobs"),
    (["sweep", "--spread", "nan"], "--spread"),
    (["sweep", "--seed", "-1"], "--seed"),
    (["reproduce", "--jobs", "-1"], "--jobs"),
    (["reproduce", "--jobs", "100000"], "--jobs"),
    (["fixed", "--compare", "--jobs", "0"], "--jobs"),
    (["fixed", "--jobs", "2"], "--jobs = 2: applies only with --compare"),
    (["tune-flc", "--jobs", "x"], "--jobs"),
    (["bench", "--repeat", "0"], "--repeat"),
    (["bench", "--quick", "--repeat", "5"], "--repeat"),
    (["bench", "--only", "sim,bogus"], "--only = 'sim,bogus'"),
    (["bench", "--only", "sim", "--update-docs"], "--only = 'sim': cannot be combined with --update-docs"),
    (["hil", "run", "--cmd-timeout", "inf"], "argument --cmd-timeout"),
    (["hil", "run", "--peer-timeout", "nan"], "argument --peer-timeout"),
    (["hil", "run", "--steps", "0"], "argument --steps"),
    (["hil", "run", "--steps", "100000000"], "argument --steps"),
    (["hil", "run", "--interface", "virtual", "--lockstep-wait", "0.1"], "--lockstep-wait = 0.1: applies only"),
    (["hil", "run", "--interface", "virtual", "--can-config", "/no/such/can.conf"], "--can-config"),
    (["hil", "run", "--interface", "virtual", "--plant-fault", "babble@10,dlc=9"], "--plant-fault = 'babble@10,dlc=9'"),
    (["hil", "run", "--interface", "virtual", "--plant-fault", "bogus@1"], "--plant-fault"),
    (["hil", "run", "--interface", "virtual", "--controller-fault", "drop"], "--controller-fault"),
    (["hil", "plant", "--fault", "babble@1,dlc=-1"], "--fault"),
    (["reproduce", "--bogus"], "unrecognized arguments: --bogus"),
    # a fault past the run's last frame would never apply
    (["hil", "run", "--interface", "virtual", "--steps", "10", "--controller-fault", "drop@10"],
     "--controller-fault = 'drop@10': START 10 is past the run's 10 periods"),
    (["hil", "run", "--interface", "virtual", "--plant-fault", "drop@99999999999999999999"], "--plant-fault"),
    (["hil", "run", "--interface", "virtual", "--can-config", "."], "--can-config = '.': is not a regular file"),
    (["hil", "replay", "."], "LOG = '.': is not a regular file"),
    (["codegen", "--trig-bits", "-1"], "argument --trig-bits"),
    (["codegen", "--lut-sub", "1000000000"], "argument --lut-sub"),
]


@pytest.mark.parametrize("argv, name", BAD_ARGS, ids=[" ".join(a[0]) for a in BAD_ARGS])
def test_bad_option_one_line_naming_it(tmp_path, capfd, monkeypatch, argv, name):
    monkeypatch.chdir(tmp_path)  # nothing may be written: a default --out would land here
    capfd.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    out, err = capfd.readouterr()
    one_line(rc, err, name)
    assert out == "" and list(tmp_path.iterdir()) == []


def test_babble_dlc_is_used(tmp_path):
    from ddtrack.hil.can import codec as cc
    from ddtrack.hil.can.faults import parse_fault

    spec = parse_fault("babble@10,dlc=3", cc.Codec(), cc.PLANT_TX)
    assert spec.params["dlc"] == 3
    assert "dlc" not in parse_fault("babble@10", cc.Codec(), cc.PLANT_TX).params  # no dlc: random 0..8 per frame


@pytest.mark.parametrize("argv, name", [(["--timeout", "nan"], "--timeout"), (["--timeout", "inf"], "--timeout"),
                                        (["--cpus", "0"], "--cpus"), (["--memory", "lots"], "--memory")])
def test_vm_options_are_checked_before_booting(capfd, monkeypatch, argv, name):
    from ddtrack.hil.can import vm

    monkeypatch.setattr(vm, "setup", lambda **k: (_ for _ in ()).throw(AssertionError("booted")))
    capfd.readouterr()
    rc = vm.main(argv + ["--", "true"])
    out, err = capfd.readouterr()
    assert rc == 2 and err.count("\n") == 1 and name in err and "Traceback" not in err, err


def test_replay_summary_fifo_does_not_hang(tmp_path):
    fifo = tmp_path / "s.fifo"
    os.mkfifo(fifo)
    log = tmp_path / "controller.log"
    log.write_text("(0.0) vcan0 100#0000000000000000\n")
    r = _cli_subprocess(["hil", "replay", str(log), "--summary", str(fifo)])
    one_line(r.returncode, r.stderr, "--summary")


def test_top_level_help_has_no_internal_notes(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert "register(" not in text and "issue" not in text.lower() and "differential-drive" in text


# ---- all-or-nothing writes ------------------------------------------------------------------------

def test_output_dir_is_whole_or_absent(tmp_path):
    target = tmp_path / "res"
    with pytest.raises(RuntimeError), OutputDir(target) as d:
        (d / "a.txt").write_text("1")
        raise RuntimeError("interrupted half way")
    assert not target.exists() and not list(tmp_path.glob(f"{STAGE_PREFIX}*"))
    with pytest.raises(KeyboardInterrupt), OutputDir(target) as d:
        (d / "a.txt").write_text("1")
        raise KeyboardInterrupt
    assert not target.exists() and not list(tmp_path.glob(f"{STAGE_PREFIX}*"))
    with OutputDir(target) as d:
        (d / "a.txt").write_text("1")
        (d / "figs").mkdir()
        (d / "figs" / "f1.png").write_bytes(b"\x89PNG")
        (d / "figs" / "f2.png").write_bytes(b"\x89PNG")
    assert verify(target) == [] and (target / MANIFEST).read_text().count("\n") == 3
    # a second run replaces the whole earlier set: no stale figure from the first one
    with OutputDir(target) as d:
        (d / "a.txt").write_text("2")
        (d / "figs").mkdir()
        (d / "figs" / "f1.png").write_bytes(b"\x89PNG2")
    assert sorted(p.name for p in target.rglob("*")) == sorted([MANIFEST, "a.txt", "figs", "f1.png"])
    assert verify(target) == []
    (target / "a.txt").write_text("edited")
    assert verify(target) == ["a.txt: changed since it was written"]
    (target / MANIFEST).unlink()
    assert "no MANIFEST" in verify(target)[0]


def test_output_dir_interrupted_inside_enter_leaves_nothing(tmp_path, monkeypatch):
    """A Ctrl-C after the staging folder exists but before `with` has its __exit__ (inside __enter__)."""
    from pathlib import Path

    real_mkdir = Path.mkdir

    def mkdir_then_interrupt(self, *a, **k):
        real_mkdir(self, *a, **k)
        if self.name == "set" and self.parent.name.startswith(STAGE_PREFIX):
            raise KeyboardInterrupt

    monkeypatch.setattr(Path, "mkdir", mkdir_then_interrupt)
    with pytest.raises(KeyboardInterrupt), OutputDir(tmp_path / "res"):
        pass
    assert not list(tmp_path.glob(f"{STAGE_PREFIX}*")) and not (tmp_path / "res").exists()


def test_output_dir_keeps_foreign_files(tmp_path):
    target = tmp_path / "mine"
    target.mkdir()
    (target / "notes.txt").write_text("the user's")
    with OutputDir(target) as d:
        (d / "r.json").write_text("{}")
    assert (target / "notes.txt").read_text() == "the user's" and verify(target) == []


def test_stale_staging_of_a_killed_process_is_removed(tmp_path):
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f"{STAGE_PREFIX}{dead.pid}-res-abc"
    stale.mkdir()
    (stale / "half.json").write_text("{")
    with OutputDir(tmp_path / "res") as d:
        (d / "x").write_text("1")
    assert not stale.exists()


def test_write_file_atomic(tmp_path):
    p = tmp_path / "sub" / "r.md"
    write_file(p, "one")
    assert p.read_text() == "one" and oct(p.stat().st_mode & 0o777) != oct(0o600)
    with pytest.raises(ParamError, match="is a folder"):
        write_file(tmp_path, "x")
    assert sorted(x.name for x in (tmp_path / "sub").iterdir()) == ["r.md"]


def test_check_dir_creates_nothing(tmp_path):
    check_dir("--out", tmp_path / "a" / "b" / "c")
    assert list(tmp_path.iterdir()) == []


# ---- the generated headers are one set; make refuses a mix ----------------------------------------------

@pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None, reason="needs gcc and make")
def test_make_refuses_headers_of_two_parameter_sets(tmp_path, capfd):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["codegen", "--set", "calibrated", "--out", str(a)]) == 0
    assert main(["codegen", "--set", "printed", "--out", str(b)]) == 0
    capfd.readouterr()
    ok = subprocess.run(["make", "-s", "-C", str(C_ROOT), "host", f"GEN={a}", f"BUILD={tmp_path / 'build-a'}"],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    shutil.copy(b / "ddtrack_flc_tables.h", a / "ddtrack_flc_tables.h")  # what a kill between two renames left
    bad = subprocess.run(["make", "-s", "-C", str(C_ROOT), "host", f"GEN={a}", f"BUILD={tmp_path / 'build-b'}"],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "headers from different ddtrack codegen runs" in bad.stderr, bad.stderr
    assert not (tmp_path / "build-b" / "host" / "libddtrack.so").exists()
    # and the C preprocessor refuses the mix too, for a build that does not go through this Makefile
    cc = subprocess.run(["gcc", "-std=c99", "-fsyntax-only", f"-I{C_ROOT / 'include'}", f"-I{a}",
                         str(C_ROOT / "src" / "ddt_flc.c")], capture_output=True, text=True)
    assert cc.returncode != 0 and "from another ddtrack codegen run" in cc.stderr


def test_committed_headers_are_one_set():
    import re

    gen = C_ROOT / "generated"
    sets = {re.search(r"^#define DDT_GEN_SET (0x[0-9a-f]+)$", h.read_text(), re.MULTILINE).group(1)
            for h in gen.glob("ddtrack_*.h")}
    assert len(sets) == 1


@pytest.mark.parametrize("missing", ["unicorn", "elftools"])
def test_pil_without_the_pil_extra_is_one_line(capfd, monkeypatch, missing):
    """A regular `pip install ddtrack` has no unicorn / pyelftools (the `pil` extra): --arith pil-m4 says so."""
    import sys

    from ddtrack.codegen.cbuild import pil

    if missing == "unicorn":
        monkeypatch.setattr(pil, "unicorn", None)
    else:
        monkeypatch.setitem(sys.modules, "elftools", None)  # `import elftools` raises ImportError
    rc, _, err, _ = run_cli(capfd, ["simulate", "--controller", "lqr", "--trajectory", "circle", "--test", "1", "--arith", "pil-m4"])
    one_line(rc, err, "pip install 'ddtrack[pil]'")


def test_codegen_names_the_sources_the_user_can_build(capfd, monkeypatch, tmp_path):
    """Outside a clone (a regular install, another folder) `make -C c_export` would find nothing: the tip
    names the C sources' real folder; inside the clone, the short relative one."""
    monkeypatch.chdir(tmp_path)
    rc, _, err, _ = run_cli(capfd, ["codegen", "--out", str(tmp_path / "gen")])
    assert rc == 0 and f"make -C {C_ROOT.resolve()} GEN={(tmp_path / 'gen').resolve()}" in err, err
    monkeypatch.chdir(C_ROOT.parent)
    rc, _, err, _ = run_cli(capfd, ["codegen", "--out", str(tmp_path / "gen")])
    assert rc == 0 and "make -C c_export GEN=" in err, err
