"""SIGINT / SIGTERM at random moments: every command ends within 2 s with exit 130 / 143, one line, no
traceback from any process, no process left behind, and no partial output left looking complete.

Moments are drawn from the first line of ddtrack's code on (the interpreter's own start-up, importing
`site`, is beyond any Python program's reach). Each command runs in its own session (start_new_session), so every process it starts, workers
included, can be found afterwards in /proc by its session id. A Ctrl-C reaches a terminal's whole
foreground process group: half of the SIGINTs go to the group, half to the parent alone.
"""
from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from ddtrack.codegen import config
from ddtrack.codegen.output import STAGE_PREFIX, verify

MOMENTS = 20  # per command
CONCURRENT = 4
GRACE_S = 2.0
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}
LINE = {130: "ddtrack: interrupted (SIGINT)", 143: "ddtrack: terminated (SIGTERM)"}


def _short_params(path: Path) -> str:
    text = config.defaults_text()
    for name in ("circle_period", "s_duration", "figure8_period"):
        text, n = re.subn(rf"^{name} = [0-9.]+", f"{name} = 0.3", text, flags=re.MULTILINE)
        assert n == 1
    path.write_text(text)
    return str(path)


def _session_pids(sid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[3]) == sid and fields[0] != "Z":  # field 6 of stat: the session id
            out.append(int(d.name))
    return out


def _wait_until_ddtrack_runs(proc, timeout: float = 120.0) -> None:
    """Moments count from the first line of ddtrack's own code (`import ddtrack` catches SIGTERM from there on):
    before it the interpreter is still importing `site`, where no Python program can handle a signal."""
    end = time.monotonic() + timeout
    status = Path(f"/proc/{proc.pid}/status")
    while proc.poll() is None and time.monotonic() < end:
        try:
            caught = int(re.search(r"^SigCgt:\s*([0-9a-f]+)$", status.read_text(), re.M).group(1), 16)
        except (OSError, AttributeError):
            return
        if caught & (1 << (signal.SIGTERM - 1)):
            return
        time.sleep(0.005)


def _complete(cmd: str, out: Path) -> list[str]:
    if cmd == "codegen":
        heads = sorted(out.glob("ddtrack_*.h"))
        sets = {re.search(r"^#define DDT_GEN_SET (0x[0-9a-f]+)$", h.read_text(), re.MULTILINE).group(1) for h in heads}
        return [] if len(heads) == 4 and len(sets) == 1 else [f"{len(heads)} headers, sets {sets}"]
    return verify(out)


def _trial(argv_for, cmd: str, root: Path, k: int, delay: float, sig: int, group: bool) -> str | None:
    """One run, signalled after `delay` s; the problem found, or None."""
    work = root / f"t{k}"
    work.mkdir()
    out = work / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ddtrack.hil.cli", *argv_for(out, k)], cwd=work,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    sent = threading.Event()

    def fire():
        _wait_until_ddtrack_runs(proc)
        time.sleep(delay)
        if proc.poll() is None:
            (os.killpg if group else os.kill)(proc.pid, sig)
            sent.set()

    th = threading.Thread(target=fire)
    th.start()
    th.join()
    t_sig = time.monotonic()
    try:
        _, err = proc.communicate(timeout=GRACE_S if sent.is_set() else 600)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return f"{cmd} #{k}: still running {GRACE_S} s after {signal.Signals(sig).name} at {delay:.2f} s"
    took = time.monotonic() - t_sig
    where = f"{cmd} #{k} ({signal.Signals(sig).name} {'group' if group else 'parent'} at {delay:.2f} s, rc {proc.returncode})"
    for _ in range(20):
        left = _session_pids(proc.pid)
        if not left:
            break
        time.sleep(0.05)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        return f"{where}: processes left behind: {left}"
    if "Traceback" in err or "Error" in err.replace("ddtrack: error", ""):
        return f"{where}: a traceback or error on stderr:\n{err[-2000:]}"
    stray = [p.name for p in work.iterdir() if p.name.startswith(STAGE_PREFIX)]
    stray += [p.name for p in out.glob(f"{STAGE_PREFIX}*")] if out.is_dir() else []
    if stray:
        return f"{where}: staging folders left: {stray}"
    rc = proc.returncode
    if rc == 0:  # finished before the signal arrived: then the output is whole
        problems = _complete(cmd, out)
        return f"{where}: finished but the output is not whole: {problems}" if problems else None
    if rc == -sig and err == "":  # before Python installed its handlers: the default action, silent
        return None if not out.exists() else f"{where}: killed at start-up but {out} exists"
    if rc != EXIT[sig]:
        return f"{where}: exit {rc}, stderr {err[-500:]!r}"
    if took > GRACE_S:
        return f"{where}: took {took:.2f} s to end"
    # progress lines read "ddtrack CMD: ..."; the 0.3 s paths are beyond the motor, which the run warns of before
    # any work ("ddtrack: warning: ...", issue 11): not a line about the interruption
    lines = [ln for ln in err.splitlines() if ln.startswith("ddtrack: ") and not ln.startswith("ddtrack: warning: ")]
    if err.splitlines()[-1:] != [LINE[rc]] or lines != [LINE[rc]]:
        return f"{where}: stderr does not end in the one line {LINE[rc]!r}: {err[-500:]!r}"
    # A signal during the final renames waits for them: then the output is there, and whole.
    if out.exists() and _complete(cmd, out):
        return f"{where}: interrupted, and {out} is a partial set: {_complete(cmd, out)}"
    return None


def _reference_time(argv_for, root: Path, k: int) -> float:
    out = root / f"ref{k}"
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "ddtrack.hil.cli", *argv_for(out, k)], cwd=root, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return time.monotonic() - t0


# Small options keep each run short. The figures (18 PNGs in two workers) cost most of a reproduce run:
# one trial in four writes them.
COMMANDS = {
    "codegen": lambda params: (lambda out, k: ["codegen", "--params", params, "--out", str(out)]),
    "reproduce": lambda params: (lambda out, k: ["reproduce", "--params", params, "--no-studies", "--jobs", "2",
                                                 "--out", str(out)] + ([] if k % 4 == 0 else ["--no-figures"])),
    "sweep": lambda params: (lambda out, k: ["sweep", "--params", params, "--runs", "4", "--controllers", "lqr,pid",
                                             "--jobs", "2", "--out", str(out)]),
}


@pytest.mark.parametrize("cmd", list(COMMANDS))
def test_signal_at_random_moments(tmp_path, cmd):
    params = _short_params(tmp_path / "short.toml")
    argv_for = COMMANDS[cmd](params)
    # the runs' lengths (uninterrupted, whole output): trial k's moment is drawn over its own variant's length
    ref = {k: _reference_time(argv_for, tmp_path, k) for k in ((0, 1) if cmd == "reproduce" else (0,))}
    rng = random.Random(f"{cmd}-14")
    trials = []
    for k in range(MOMENTS):
        sig = signal.SIGTERM if k % 5 == 4 else signal.SIGINT
        length = ref[0] if cmd != "reproduce" or k % 4 == 0 else ref[1]
        trials.append((k, rng.uniform(0.0, 1.2 * length), sig, sig == signal.SIGINT and k % 2 == 0))
    with ThreadPoolExecutor(CONCURRENT) as ex:
        problems = [p for p in ex.map(lambda t: _trial(argv_for, cmd, tmp_path, *t), trials) if p]
    assert not problems, "\n".join(problems)
