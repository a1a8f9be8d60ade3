"""Plant and controller as real processes: no orphans, summaries whatever kills `hil run`, resume after SIGSTOP
within the bound, exact replay of runs with stops.

The bus that links processes: on this host python-can's udp_multicast (loopback multicast, a group and port
of the test's own); with the `vcan` marker SocketCAN vcan0, inside the VM
(`python -m ddtrack.hil.can.vm -- python -m pytest -m vcan tests/test_can_procs.py`).
"""
from __future__ import annotations

import itertools
import json
import multiprocessing
import os
import random
import signal
import statistics
import time
from pathlib import Path

import pytest
from can_helpers import (
    HOST_SLACK_S,
    IN_VM,
    SLACK_S,
    RunSpec,
    assert_log_complete,
    build_context,
)
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can import run as can_run
from ddtrack.hil.can.bus import open_bus, vcan_reason
from ddtrack.hil.cli import hil as hil_cli

VID = cc.Codec().specs[cc.VOLTAGE].frame_id
SPEED_ID = cc.Codec().specs[cc.SPEED].frame_id
TIMEOUT = 180.0 if IN_VM else 60.0


def _udp_reason() -> str | None:
    if os.environ.get("DDTRACK_NETNS") != "1":
        # A multicast group is joined on a network: only inside a namespace of the test run's own (run_all.sh
        # runs this file under `unshare -n` with only loopback, DDTRACK_NETNS=1).
        return ("python-can udp_multicast runs only inside a private network namespace: "
                "DDTRACK_NETNS=1 unshare -n (tests/run_all.sh does it)")
    try:
        open_bus({"interface": "udp_multicast", "channel": "239.74.163.2"}).shutdown()
    except Exception as exc:  # no multicast route, no msgpack, ...
        return f"python-can udp_multicast unavailable here: {exc}"
    return None


_VCAN = vcan_reason("vcan0")


@pytest.fixture(params=[
    pytest.param("udp", marks=pytest.mark.skipif(IN_VM, reason="inside the VM the vcan run covers it")),
    pytest.param("vcan", marks=[pytest.mark.vcan, pytest.mark.skipif(_VCAN is not None, reason=f"{_VCAN}")])])
def bus(request, tmp_path):
    """(python-can config, config file for the CLI) of a bus linking processes, private to this test."""
    if request.param == "vcan":
        cfg = {"interface": "socketcan", "channel": "vcan0"}
    else:
        why = _udp_reason()
        if why:
            pytest.skip(why)
        r = random.Random()
        cfg = {"interface": "udp_multicast", "channel": f"239.{r.randrange(1, 255)}.{r.randrange(255)}.{r.randrange(1, 255)}",
               "port": r.randrange(40000, 60000)}
    conf = tmp_path / "can.conf"
    conf.write_text("[default]\n" + "".join(f"{k} = {v}\n" for k, v in cfg.items()))
    return cfg, conf


def commands_in(log: Path) -> int:
    return log.read_text(errors="replace").count(" 100#") if log.is_file() else 0


def wait_for(pred, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def processes_of(out: Path) -> list[int]:
    """Live processes started for this run (forked, so their command line is the parent's; found by the
    node console files they hold open)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            fds = [os.readlink(f) for f in (d / "fd").iterdir()]
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z" and any(f.startswith(str(out)) for f in fds):
            pids.append(int(d.name))
    return pids


def descendants(pid: int) -> set[int]:
    """Every live process below `pid` (the nodes, cyclictest)."""
    out, todo = set(), [pid]
    while todo:
        q = todo.pop()
        try:
            for task in Path(f"/proc/{q}/task").iterdir():
                kids = [int(x) for x in (task / "children").read_text().split()]
                out.update(kids)
                todo.extend(kids)
        except OSError:
            pass
    return out


def alive(pids) -> list[int]:
    live = []
    for pid in pids:
        try:
            if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
                live.append(pid)
        except OSError:
            pass
    return live


def _hil_run(argv):
    # `ddtrack hil` in a forked child: its modules imported once by this test module, not in each child (and
    # without the other commands), which under TCG costs tens of seconds a time
    os._exit(hil_cli.main(argv[1:]))


MODE = "lockstep" if IN_VM else "realtime"
TIMING = ["--lockstep-wait", "0.3", "--peer-timeout", "4"] if IN_VM else []


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_killing_hil_run_leaves_no_process_and_a_marked_summary(tmp_path, bus, sig):
    cfg, conf = bus
    out = tmp_path / "out"
    argv = ["hil", "run", "--can-config", str(conf), "--mode", MODE, *TIMING, "--steps", "3000", "--out", str(out)]
    parent = multiprocessing.get_context("fork").Process(target=_hil_run, args=(argv,))
    parent.start()
    kids: set[int] = set()
    try:
        wait_for(lambda: commands_in(out / "controller.log") >= 50, TIMEOUT, "50 commands")
        kids = descendants(parent.pid)
        assert len(set(processes_of(out)) & kids) >= 2, (kids, processes_of(out))
        os.kill(parent.pid, sig)
        parent.join(TIMEOUT)
        assert not parent.is_alive()
        wait_for(lambda: not alive(kids | set(processes_of(out))), TIMEOUT, "the node processes (and cyclictest) to end")
    finally:
        if parent.is_alive():
            parent.kill()
        for pid in alive(kids | set(processes_of(out))):
            os.kill(pid, signal.SIGKILL)
    s = json.loads((out / "summary.json").read_text())  # valid JSON whatever happened
    nodes = {r: json.loads((out / f"{r}.json").read_text()) for r in ("plant", "controller")}
    for r, n in nodes.items():
        assert n["interrupted"], r  # each node wrote its summary, marked
        assert_log_complete(out / f"{r}.log", n)
    if sig == signal.SIGKILL:
        assert s["status"] == "running" and s["interrupted"] is None  # never finished: says so
        assert any("is gone" in n["interrupted"] for n in nodes.values()), [n["interrupted"] for n in nodes.values()]
    else:
        assert parent.exitcode == 128 + sig
        assert s["status"] == "interrupted" and s["interrupted"].startswith(sig.name)
        assert s["plant"]["node"]["steps"] >= 50 and s["controller"]["interrupted"]
        assert (out / "timing.txt").read_text().startswith(f"INTERRUPTED ({sig.name}")


def _first_tx_after(log: Path, fid: int, t: float):
    msgs, bad = can_run.read_log(log)
    return next((m for m in msgs if m.arbitration_id == fid and not m.is_rx and m.timestamp >= t), None), msgs


def reaction_bound(t, msgs, fid: int, t_stop: float) -> tuple[float, float]:
    """(bound, measured cycle) [s] of a resumed node's first frame: the stated bound (one period, plus the host's
    scheduling slack) in the run's own time, i.e. times the node's measured cycle (median interval of its frames
    before the stop) over the nominal period where the link ran slower than real time (lockstep under TCG)."""
    ts = [m.timestamp for m in msgs if m.arbitration_id == fid and not m.is_rx and m.timestamp < t_stop]
    cycle = statistics.median(b - a for a, b in itertools.pairwise(ts))
    return (t.period + HOST_SLACK_S) * max(1.0, cycle / t.period), cycle


@pytest.mark.parametrize("victim", ["plant", "controller"])
def test_a_node_stopped_half_a_second_resumes_within_its_bound(tmp_path, bus, victim):
    cfg, _ = bus
    # sized for the VM there (a lockstep cycle under TCG is several periods): 60 cycles before the stop, 100 after
    spec = RunSpec("circle", 1, "lqr", steps=160 if IN_VM else 400)
    before = 60 if IN_VM else 100
    kw = {"lockstep_wait": 0.3, "peer_timeout": 4.0} if IN_VM else {"peer_timeout": 1.5}
    t = build_context(spec, MODE, **kw).timing
    procs = {r: can_run.start_node(r, spec, MODE, kw, cfg, tmp_path, []) for r in ("controller", "plant")}
    try:
        wait_for(lambda: commands_in(tmp_path / "controller.log") >= before, TIMEOUT, f"{before} commands")
        t_stop = time.monotonic()  # the clock of the logs (CLOCK_MONOTONIC, system-wide)
        os.kill(procs[victim].pid, signal.SIGSTOP)
        time.sleep(0.5)
        t_cont = time.monotonic()
        os.kill(procs[victim].pid, signal.SIGCONT)
        for p in procs.values():
            p.join(TIMEOUT)
    finally:
        for p in procs.values():
            can_run.stop_process(p)
    p = json.loads((tmp_path / "plant.json").read_text())["node"]
    c = json.loads((tmp_path / "controller.json").read_text())["node"]
    assert p["result"] == c["result"] == "DONE", (p["error"], c["error"])
    during = lambda e: t_stop - 0.05 <= e["t"] <= t_cont + 0.1  # noqa: E731
    if victim == "controller":
        # The survivor: SAFE within its bound (real time: the plant's clock keeps running).
        if t.mode == "realtime":
            safe = [e for e in p["events"] if e["event"] == "SAFE" and during(e)]
            assert safe and safe[0]["since_last_command_ms"] <= (t.safe_bound + SLACK_S) * 1e3, p["events"]
        # The resumed controller: its first command comes at once, for the newest sample it had, and it does
        # not FAULT on its own backlog.
        first, msgs = _first_tx_after(tmp_path / "controller.log", VID, t_cont)
        bound, cycle = reaction_bound(t, msgs, VID, t_stop)
        assert first is not None and first.timestamp - t_cont <= bound, (first, bound, cycle)
        assert not [e for e in c["events"] if e["event"] == "FAULT" and during(e)], c["events"]
        assert c["skipped_cycles"] >= (25 if t.mode == "realtime" else 0)
    else:
        if t.mode == "realtime":
            fault = [e for e in c["events"] if e["event"] == "FAULT" and during(e)]
            assert fault and fault[0]["since_last_good_frame_ms"] <= (t.fault_bound + SLACK_S) * 1e3, c["events"]
            assert p["timing"]["skipped_samples"] >= 40 and p["timing"]["longest_stall_ms"] >= 450
        first, msgs = _first_tx_after(tmp_path / "plant.log", SPEED_ID, t_cont)
        bound, cycle = reaction_bound(t, msgs, SPEED_ID, t_stop)
        assert first is not None and first.timestamp - t_cont <= bound, (first, bound, cycle)
        # its backlog held the controller's frames: the plant does not go SAFE on its own stall
        assert not [e for e in p["events"] if e["event"] == "SAFE" and during(e)], p["events"]
    for role in ("plant", "controller"):
        assert_log_complete(tmp_path / f"{role}.log", json.loads((tmp_path / f"{role}.json").read_text()))
    r = can_run.replay(build_context(spec, MODE, **kw), tmp_path / "controller.log")
    assert r["exact"] and r["identical"], r["first_difference"]
    assert can_run.decisions(r["controller"]) == can_run.decisions(c)
