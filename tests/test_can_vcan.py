"""Over a real SocketCAN vcan0, plant and controller as two processes: equality, real time, kill, SIGSTOP.

These need vcan0 (`ip link add dev vcan0 type vcan && ip link set up vcan0`). On a kernel without CAN
they are skipped here and run inside the VM: `python -m ddtrack.hil.can.vm -- python -m pytest -m vcan
tests/test_can_vcan.py`. Inside the VM (software emulation on shared host cores) timing slack is
larger; see `can_helpers.SLACK_S` and docs/hil.md.
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import can
import pytest
from can_helpers import IN_VM, SLACK_S, RunSpec, assert_log_complete, build_context
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can import run as can_run
from ddtrack.hil.can.bus import open_bus, vcan_reason
from ddtrack.hil.can.e2e import Receiver, RxClass

CHANNEL = os.environ.get("DDTRACK_VCAN", "vcan0")
_why = vcan_reason(CHANNEL)
pytestmark = [pytest.mark.vcan,
              pytest.mark.skipif(_why is not None, reason=f"needs SocketCAN {CHANNEL}: {_why or ''}; run these "
                                                          "inside `python -m ddtrack.hil.can.vm -- python -m pytest -m vcan`")]
BUS = {"interface": "socketcan", "channel": CHANNEL}
# Lockstep wait inside the VM: a frame there can take 100+ ms (TCG), and a wait that short would count
# it as lost and break the equality the test checks.
LOCKSTEP_WAIT = 1.0 if IN_VM else 0.25
TIMEOUT = 120.0 if IN_VM else 30.0


def start(role, spec, out, mode="realtime", **timing):
    return can_run.start_node(role, spec, mode, timing, BUS, out, [])


def summary(out: Path, role: str) -> dict:
    import json
    return json.loads((out / f"{role}.json").read_text())


def dump(out: Path) -> str:
    """What the nodes said, for a failure message."""
    import json
    lines = []
    for f in sorted(out.glob("*")):
        if f.suffix == ".txt" and "console" in f.name:
            lines.append(f"--- {f.name}:\n{f.read_text(errors='replace')[-1500:]}")
        elif f.suffix == ".log":
            text = f.read_text(errors="replace")
            lines.append(f"--- {f.name}: {text.count(chr(10))} lines, {text.count(' 100#')} commands, "
                         f"last: {text.splitlines()[-1:]}")
        elif f.suffix == ".json":
            n = json.loads(f.read_text())["node"]
            ev = [(e["event"], e["k"], round(e["t"] % 1000, 3)) for e in n["events"]][:30]
            lines.append(f"--- {f.name}: {n['result']} {n.get('error')} steps {n['steps']} events {ev} "
                         f"timing {json.dumps(n['timing'])[:600]}")
    return "\n".join(lines)


def wait_for_commands(log: Path, n: int, timeout: float = TIMEOUT) -> None:
    """Until the log holds n command frames (the run has reached sample ~n)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.is_file() and log.read_text(errors="replace").count(" 100#") >= n:
            return
        time.sleep(0.02)
    raise AssertionError(f"{log}: fewer than {n} commands after {timeout:g} s\n{dump(log.parent)}")


def join_all(procs, timeout=TIMEOUT):
    deadline = time.monotonic() + timeout
    for p in procs:
        p.join(max(0.1, deadline - time.monotonic()))
    alive = [p.name for p in procs if p.is_alive()]
    for p in procs:
        can_run.stop_process(p)
    assert not alive, f"still running after {timeout:g} s: {alive}"


def after(s, kinds, k0):
    return next((e for e in s["node"]["events"] if e["event"] in kinds and e["k"] >= k0), None)


@pytest.mark.parametrize("trajectory, test, controller, arith, steps", [
    ("circle", 2, "lqr", "float", 300),
    ("eight", 1, "lqi+pose+ext", "float", 200),  # pose-fix frames too
    ("s", 2, "pid+pose+ext", "c", 200),  # the C firmware as the controller process
    # a user path: each process reads the file itself (docs/trajectories.md)
    (str(Path(__file__).resolve().parents[1] / "docs" / "examples" / "lemniscate.csv"), 2, "lqi+pose", "fixed", 200)])
def test_lockstep_over_vcan_equals_inprocess(tmp_path, trajectory, test, controller, arith, steps):
    spec = RunSpec(trajectory, test, controller, arith=arith, steps=steps)
    ctx = build_context(spec, "lockstep", lockstep_wait=LOCKSTEP_WAIT)
    res = can_run.run_processes(ctx, BUS, {"lockstep_wait": LOCKSTEP_WAIT}, tmp_path, [], [], TIMEOUT)
    p, c = res["plant"]["node"], res["controller"]["node"]
    assert res["plant_exitcode"] == 0 and res["controller_exitcode"] == 0, res
    assert p["timing"]["command_deadline_misses"] == 0
    assert c["result"] == "DONE" and c["faults"] == 0 and c["steps"] == steps
    assert c["pose_fix"]["used"] == (steps if controller.endswith("+ext") else 0)
    assert p["metrics"] == can_run.inprocess_reference(ctx).metrics.as_dict()
    assert p["verdict"]["verdict"] == "OK"
    assert res["plant"]["interface"] == "socketcan" and not res["plant"]["plant_in_thread"]
    assert_log_complete(tmp_path / "plant.log", res["plant"])
    assert_log_complete(tmp_path / "controller.log", res["controller"])
    r = can_run.replay(ctx, tmp_path / "plant.log")
    assert r["identical"] and r["commands_recorded"] == steps


# Under qemu TCG a 10 ms period is not held (no KVM: the guest's timers fire when the emulator's threads get
# the host's cores). So the run is judged against the machine's own wake-up latency measured in the same
# seconds in the same place (cyclictest, else a Python timer loop: `bench_hil.start_floor`), the issue-15
# rule; inside the VM the run is shorter and its peer timeout longer than the emulator's stalls (once, on a
# loaded host, a 2 s stall aborted the controller at step 131).
RT_STEPS = 200 if IN_VM else 300
RT_TIMING = {"peer_timeout": 8.0} if IN_VM else {}


# Diagnosed in the VM (session 5, host load ~18; `-k realtime` of the VM stage's command): cyclictest beside
# the run had p50 8.2 / p99 62 / max 181 ms, the plant only 4 wake-ups in 200 periods (p50 lateness 883 ms,
# 197 samples skipped): under TCG the Python harness's own work per period takes far more than 10 ms, so the
# assertion below fails there, as it should. On a quiet machine the VM has kept p50 under 10 ms: not strict.
@pytest.mark.xfail(IN_VM, strict=False, reason="under qemu TCG the harness's work per period can exceed the 10 ms "
                                               "period: its lateness is then far above the floor measured beside it")
def test_realtime_over_vcan(tmp_path):
    from ddtrack.hil.studies import bench_hil

    spec = RunSpec("circle", 1, "pid", steps=RT_STEPS)
    ctx = build_context(spec, "realtime", **RT_TIMING)
    floor = bench_hil.start_floor(RT_STEPS * ctx.timing.period + 30.0)
    try:
        res = can_run.run_processes(ctx, BUS, RT_TIMING, tmp_path, [], [], TIMEOUT)
    finally:
        fl = floor.stop()
    p, c = res["plant"]["node"], res["controller"]["node"]
    t = p["timing"]
    lat = t["tick_lateness"]
    print(f"floor {fl}\nlateness {lat}\nmissed {t['missed_deadlines']} skipped {t['skipped_samples']} "
          f"longest stall {t['longest_stall_ms']} ms; controller {c['result']} faults {c['faults']}")
    assert p["result"] == "DONE" and p["steps"] == RT_STEPS, res.get("plant_console")
    assert c["result"] == "DONE", res.get("controller_console")
    assert lat["n"] + t["skipped_samples"] == RT_STEPS + 1  # one per wake-up; a stall skips samples
    assert fl["n"] >= RT_STEPS // 2, fl
    # The harness's wake-ups are as punctual as the machine's own timer loop at the same time, within one period
    # at the median (a loop that lags, blocks or overruns its period fails this wherever it runs); on a host
    # also in absolute terms (the timing itself, p99 within 0.5 ms of the floor, is the bench's business).
    assert lat["p50_ms"] - fl["p50_ms"] < ctx.timing.period * 1e3, (lat, fl)
    if not IN_VM:
        assert lat["p50_ms"] < 2.0
    assert_log_complete(tmp_path / "plant.log", res["plant"])
    assert_log_complete(tmp_path / "controller.log", res["controller"])


def test_socketcan_odd_frames_are_classified_not_fatal():
    codec = cc.Codec()
    tx, rxbus = open_bus(BUS), open_bus(BUS)
    try:
        rx = Receiver([codec.specs[cc.SPEED]])
        good = codec.encode(cc.SPEED, {"WheelSpeedR": 1.0, "WheelSpeedL": 1.0, "SampleTick": 0}, 0)
        sent = [can.Message(arbitration_id=0x110, data=good, is_extended_id=False),
                can.Message(arbitration_id=0x110, data=good, is_extended_id=True),
                can.Message(arbitration_id=0x110, is_remote_frame=True, dlc=8, is_extended_id=False),
                can.Message(arbitration_id=0x110, data=good[:5], is_extended_id=False),
                can.Message(arbitration_id=0x5A5, data=b"\x00", is_extended_id=False)]
        for m in sent:
            tx.send(m)
        got = [rx.classify(rxbus.recv(5.0))[0] for _ in sent]
        assert got == [RxClass.OK, RxClass.UNKNOWN_ID, RxClass.UNKNOWN_ID, RxClass.WRONG_DLC, RxClass.UNKNOWN_ID]
    finally:
        tx.shutdown()
        rxbus.shutdown()


def test_babbling_node_over_vcan(tmp_path):
    spec = RunSpec("circle", 1, "lqr", steps=200)
    ctx = build_context(spec, "lockstep", lockstep_wait=LOCKSTEP_WAIT)
    res = can_run.run_processes(ctx, BUS, {"lockstep_wait": LOCKSTEP_WAIT}, tmp_path,
                                ["babble@20+60,ids=unused,rate=300"], [], TIMEOUT)
    p, c = res["plant"], res["controller"]
    assert p["node"]["result"] == c["node"]["result"] == "DONE"
    assert c["node"]["rx_totals"]["UNKNOWN_ID"] > 5 and p["node"]["rx_totals"]["UNKNOWN_ID"] > 5
    assert c["node"]["rx_totals"]["BAD_CRC"] == 0 and c["node"]["faults"] == 0
    if p["node"]["timing"]["command_deadline_misses"] == 0:
        # No frame took longer than the lockstep wait (the babbler shares the plant's interpreter; in the
        # VM it can starve it): then the babble changed nothing at all.
        assert p["node"]["metrics"] == can_run.inprocess_reference(ctx).metrics.as_dict()


# -- kill and SIGSTOP: the survivor reaches its safe state within the bound; logs stay complete -------------
#
# On a host these run in real time. Inside the VM (TCG on shared cores) a 10 ms period cannot be held, so
# there they run in lockstep: the same safety logic, with the bounds counted in lockstep waits.

MODE_KILL = "lockstep" if IN_VM else "realtime"
KILL_TIMING = ({"lockstep_wait": 0.3, "peer_timeout": 4.0} if IN_VM else {"peer_timeout": 1.0})
SPEC_RT = RunSpec("circle", 1, "lqr", steps=400)


def _timing():
    return build_context(SPEC_RT, MODE_KILL, **KILL_TIMING).timing


def _pair(tmp_path):
    ctrl = start("controller", SPEC_RT, tmp_path, MODE_KILL, **KILL_TIMING)
    plant = start("plant", SPEC_RT, tmp_path, MODE_KILL, **KILL_TIMING)
    return plant, ctrl


def _safe_wall_bound(t) -> float:
    """Longest wall time from the last command to the plant's SAFE event (before scheduling slack) [s]."""
    return t.safe_bound if t.mode == "realtime" else (t.cmd_timeout / t.period + 1) * t.lockstep_wait


def test_kill_plant(tmp_path):
    plant, ctrl = _pair(tmp_path)
    try:
        wait_for_commands(tmp_path / "controller.log", 100)
        os.kill(plant.pid, signal.SIGKILL)
        plant.join(10)
        join_all([ctrl])
    finally:
        for p in (plant, ctrl):
            can_run.stop_process(p)
    c = summary(tmp_path, "controller")
    t = _timing()
    fault = after(c, ("FAULT",), 90)
    assert fault is not None or c["node"]["events"][-2]["event"] == "FAULT", dump(tmp_path)
    if fault is not None:
        assert fault["since_last_good_frame_ms"] <= (t.fault_bound + SLACK_S) * 1e3, dump(tmp_path)
    assert c["node"]["result"] == "ABORT" and "no valid frame from the plant" in c["node"]["error"]
    assert_log_complete(tmp_path / "controller.log", c)
    assert_log_complete(tmp_path / "plant.log")  # killed: complete up to its last wait, no torn line
    assert not (tmp_path / "plant.json").exists()


def test_kill_controller(tmp_path):
    plant, ctrl = _pair(tmp_path)
    try:
        wait_for_commands(tmp_path / "controller.log", 100)
        os.kill(ctrl.pid, signal.SIGKILL)
        ctrl.join(10)
        join_all([plant])
    finally:
        for p in (plant, ctrl):
            can_run.stop_process(p)
    s = summary(tmp_path, "plant")
    t = _timing()
    safe = after(s, ("SAFE",), 90)
    assert safe is not None, dump(tmp_path)
    assert t.cmd_timeout * 1e3 <= safe["since_last_command_ms"], dump(tmp_path)
    assert safe["wall_since_last_command_ms"] <= (_safe_wall_bound(t) + SLACK_S) * 1e3, dump(tmp_path)
    assert s["node"]["result"] == "ABORT" and s["node"]["safe_periods"] > 0, dump(tmp_path)
    assert_log_complete(tmp_path / "plant.log", s)
    assert_log_complete(tmp_path / "controller.log")


@pytest.mark.parametrize("victim", ["plant", "controller"])
def test_sigstop_and_continue(tmp_path, victim):
    t = _timing()
    # Stopped longer than the victim's peer needs to reach its safe state, shorter than the peer timeout.
    need = t.fault_bound if victim == "plant" else _safe_wall_bound(t)
    stop_s = min(need + 0.3, 0.5 * (need + t.peer_timeout))
    plant, ctrl = _pair(tmp_path)
    procs = {"plant": plant, "controller": ctrl}
    try:
        wait_for_commands(tmp_path / "controller.log", 100)
        os.kill(procs[victim].pid, signal.SIGSTOP)
        time.sleep(stop_s)
        os.kill(procs[victim].pid, signal.SIGCONT)
        join_all([plant, ctrl])
    finally:
        for p in procs.values():
            can_run.stop_process(p)
    p, c = summary(tmp_path, "plant"), summary(tmp_path, "controller")
    if victim == "plant":
        # The controller sees the feedback stop: FAULT within the bound, then recovers.
        fault = after(c, ("FAULT",), 90)
        assert fault is not None, dump(tmp_path)
        assert fault["since_last_good_frame_ms"] <= (t.fault_bound + SLACK_S) * 1e3, dump(tmp_path)
        assert after(c, ("RECOVER",), fault["k"]) is not None, dump(tmp_path)
        if t.mode == "realtime":
            assert p["node"]["timing"]["overruns"] >= 1, dump(tmp_path)  # the plant noticed its own stall
    else:
        safe = after(p, ("SAFE",), 90)
        assert safe is not None, dump(tmp_path)
        assert safe["wall_since_last_command_ms"] <= (_safe_wall_bound(t) + SLACK_S) * 1e3, dump(tmp_path)
        assert after(p, ("RECOVER",), safe["k"]) is not None, dump(tmp_path)
    assert p["node"]["result"] == "DONE" and c["node"]["result"] == "DONE", dump(tmp_path)
    assert p["node"]["steps"] == SPEC_RT.steps
    assert_log_complete(tmp_path / "plant.log", p)
    assert_log_complete(tmp_path / "controller.log", c)
