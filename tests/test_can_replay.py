"""Runs that tell the truth under stalls, on python-can's virtual bus (both nodes in one process):
exact replay of real-time runs with stalls and CPU hogs, own echoes, honest deadlines, loud degradation,
logs other tools read. The same with real processes (SIGSTOP, SIGKILL of `hil run`): test_can_procs.py."""
from __future__ import annotations

import json
import multiprocessing
import subprocess
import sys

import pytest
from can_helpers import (
    IN_VM,
    SLACK_S,
    RunSpec,
    assert_log_complete,
    build_context,
    virtual_run,
)
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can import run as can_run
from ddtrack.hil.can.bus import vcan_reason
from ddtrack.hil.cli import main as cli

SPEC = RunSpec("circle", 1, "lqr", steps=250)
VID = cc.Codec().specs[cc.VOLTAGE].frame_id


def replay_same(out, spec, mode="realtime", log="controller.log", controller_faults=()):
    """Replay the controller's log: the same commands and the same FAULT / RECOVER decisions."""
    r = can_run.replay(build_context(spec, mode), out / log, controller_faults)
    live = json.loads((out / "controller.json").read_text())["node"]
    assert r["exact"] and r["broken_lines"] == []
    assert r["identical"], (r["first_difference"], r["commands_replayed"], r["commands_recorded"])
    assert r["commands_recorded"] == r["commands_replayed"] == live["commands_sent"]  # none lost, none twice
    assert can_run.decisions(r["controller"]) == can_run.decisions(live)
    return r, live


def monotonic(msgs) -> bool:
    return all(b.timestamp >= a.timestamp for a, b in zip(msgs, msgs[1:]))


def test_stalled_controller_resumes_without_reacting_to_its_backlog_and_replays_exactly(tmp_path):
    # The controller stops for 0.5 s right after command 100 (as SIGSTOP would): the plant goes SAFE within its
    # bound; the controller, resumed, takes its whole backlog first (E2E: all in sequence), acts on the newest
    # sample only, and does not FAULT: the feedback did come, it was the one not looking.
    res = virtual_run(tmp_path, SPEC, "realtime", controller_faults=["stall@100,ms=500"])
    p, c = res["plant"]["node"], res["controller"]["node"]
    t = build_context(SPEC).timing
    safe = [e for e in p["events"] if e["event"] == "SAFE"]
    assert safe and t.cmd_timeout * 1e3 <= safe[0]["since_last_command_ms"] <= (t.safe_bound + SLACK_S) * 1e3
    assert c["faults"] == 0 and c["skipped_cycles"] >= 25, c["skipped_cycles"]  # ~50 queued, fewer if the plant stalled too
    assert c["rx_totals"]["WRONG_SEQUENCE"] == 0 and c["rx_totals"]["BAD_CRC"] == 0
    # Its first reaction: the command right after the stall answers the plant's newest sample.
    msgs = assert_log_complete(tmp_path / "controller.log", res["controller"])
    assert monotonic(msgs)
    cmds = [m for m in msgs if m.arbitration_id == VID and not m.is_rx]
    gap = max(range(1, len(cmds)), key=lambda i: cmds[i].timestamp - cmds[i - 1].timestamp)
    assert cmds[gap].timestamp - cmds[gap - 1].timestamp >= 0.5
    ticks = cc.Codec()
    after = ticks.decode(cc.VOLTAGE, bytes(cmds[gap].data))["SampleTick"]
    newest = max(ticks.decode(cc.SPEED, bytes(m.data))["SampleTick"] for m in msgs
                 if m.arbitration_id == 0x110 and m.timestamp <= cmds[gap].timestamp)
    assert after == newest
    assert p["result"] == c["result"] == "DONE"
    assert any(e["event"] == "RECOVER" for e in p["events"])
    replay_same(tmp_path, SPEC, controller_faults=["stall@100,ms=500"])


def test_stalled_plant_fault_within_bound_missed_deadlines_counted_and_replay_exact(tmp_path):
    res = virtual_run(tmp_path, SPEC, "realtime", plant_faults=["stall@100,ms=300"])
    p, c = res["plant"]["node"], res["controller"]["node"]
    t = build_context(SPEC).timing
    fault = next(e for e in c["events"] if e["event"] == "FAULT" and e["k"] >= 95)
    assert t.fault_bound * 1e3 <= fault["since_last_good_frame_ms"] <= (t.fault_bound + SLACK_S) * 1e3
    assert any(e["event"] == "RECOVER" for e in c["events"])
    tm = p["timing"]
    # 300 ms without running: at least 29 periods ended without their command, none hidden as "overrun" only
    assert tm["overruns"] >= 1 and tm["skipped_samples"] >= 28 and tm["longest_stall_ms"] >= 290
    assert tm["missed_deadlines"] >= tm["skipped_samples"] + 1 and tm["first_missed_k"] <= 101
    assert tm["periods"] == SPEC.steps == p["steps"]  # the world kept wall time: every period integrated
    # the plant did not go SAFE because of its own stall (its backlog held the controller's FAULT commands)
    assert not [e for e in p["events"] if e["event"] == "SAFE" and 95 <= e["k"] <= 135]
    assert monotonic(assert_log_complete(tmp_path / "plant.log", res["plant"]))
    replay_same(tmp_path, SPEC)


def _hog(seconds):
    import time
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def test_replay_exact_under_cpu_hogs(tmp_path):
    ctx = multiprocessing.get_context("fork")
    hogs = [ctx.Process(target=_hog, args=(4.0,), daemon=True) for _ in range(3)]
    for h in hogs:
        h.start()
    try:
        spec = RunSpec("eight", 2, "pid", steps=300)
        res = virtual_run(tmp_path, spec, "realtime")
    finally:
        for h in hogs:
            h.kill()
            h.join()
    assert res["controller"]["node"]["result"] == "DONE"
    replay_same(tmp_path, spec)


def test_own_echoes_are_recognised_and_never_counted_twice(tmp_path):
    # A bus that hands every node its own frames back (python-can marks them is_rx=False).
    spec = RunSpec("circle", 1, "pid", steps=120)
    ctx = build_context(spec, "lockstep")
    res = can_run.run_virtual(ctx, {"interface": "virtual", "channel": None, "receive_own_messages": True},
                              tmp_path)
    c, p = res["controller"], res["plant"]
    for s in (c, p):  # every frame it sent came back (but the last few, sent as it stopped listening)
        assert s["port"]["tx"] - 4 <= s["port"]["echoes"] <= s["port"]["tx"], s["port"]
    assert c["node"]["rx_totals"]["UNKNOWN_ID"] == 0  # its own frames never reached the receiver
    assert p["node"]["metrics"] == can_run.inprocess_reference(ctx).metrics.as_dict()
    msgs = assert_log_complete(tmp_path / "controller.log", c)
    assert sum(1 for m in msgs if m.arbitration_id == VID) == 120
    for log in ("controller.log", "plant.log"):
        r = can_run.replay(ctx, tmp_path / log)
        assert r["identical"] and r["commands_recorded"] == 120


def test_logs_are_monotonic_and_name_the_channel_the_user_gave(tmp_path):
    spec = RunSpec("circle", 1, "pid", steps=150)
    ctx = build_context(spec, "realtime")
    for chan, want in ((None, "vcan0"), ("bench7", "bench7")):
        out = tmp_path / str(want)
        res = can_run.run_virtual(ctx, {"interface": "virtual", "channel": chan}, out)
        for role in ("plant", "controller"):
            msgs = assert_log_complete(out / f"{role}.log", res[role])
            assert monotonic(msgs), role
            assert {m.channel for m in msgs} == {want} and res[role]["channel"] == want
            assert all(f" {want} " in line for line in (out / f"{role}.log").read_text().splitlines())


def _cli(capsys, *argv):
    code = cli.main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def run_tool(module: str, argv: list[str], stdin=None, timeout: float = 120.0) -> tuple[int, str, str]:
    """`python -m module ARGV`: a new interpreter on a host. Inside the VM the same module's `__main__` code in a
    forked child of this process (runpy, as -m does), its imports already loaded here: a new interpreter costs
    tens of seconds of imports under TCG."""
    if not IN_VM:
        r = subprocess.run([sys.executable, "-m", module, *argv], stdin=stdin, capture_output=True, text=True,
                           timeout=timeout, check=False)
        return r.returncode, r.stdout, r.stderr
    import importlib
    import io
    import os
    import runpy
    import tempfile
    import time

    importlib.import_module(module.rpartition(".")[0] or module)  # the package, in this process once
    if module == "cantools":
        # its command line loads every subcommand, `plot` imports matplotlib: minutes under TCG in each child
        import pkgutil

        import cantools.subparsers as subs
        for m in pkgutil.iter_modules(subs.__path__):
            importlib.import_module(f"cantools.subparsers.{m.name}")
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        pid = os.fork()
        if pid == 0:  # pragma: no cover (child)
            code = 70
            try:
                if stdin is not None:
                    os.dup2(stdin.fileno(), 0)
                os.dup2(out.fileno(), 1)
                os.dup2(err.fileno(), 2)
                sys.stdin = io.TextIOWrapper(os.fdopen(0, "rb", closefd=False))
                sys.stdout = io.TextIOWrapper(os.fdopen(1, "wb", closefd=False), write_through=True)
                sys.stderr = io.TextIOWrapper(os.fdopen(2, "wb", closefd=False), write_through=True)
                sys.argv = [module, *argv]
                try:
                    runpy.run_module(module + (".__main__" if module == "cantools" else ""), run_name="__main__",
                                     alter_sys=True)
                    code = 0
                except SystemExit as exc:
                    code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            except BaseException:  # noqa: BLE001 (a traceback, as the interpreter would print it)
                import traceback
                traceback.print_exc()
                code = 1
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        end = time.monotonic() + timeout
        while (done := os.waitpid(pid, os.WNOHANG))[0] == 0 and time.monotonic() < end:
            time.sleep(0.05)
        if done[0] == 0:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            raise AssertionError(f"python -m {module} {argv}: still running after {timeout:g} s")
        out.seek(0)
        err.seek(0)
        return os.waitstatus_to_exitcode(done[1]), out.read().decode(errors="replace"), err.read().decode(errors="replace")


_VCAN = vcan_reason("vcan0")
LINKS = [pytest.param("virtual", marks=pytest.mark.skipif(IN_VM, reason="inside the VM the vcan run covers it")),
         pytest.param("vcan", marks=[pytest.mark.vcan, pytest.mark.skipif(_VCAN is not None, reason=f"{_VCAN}")])]


@pytest.mark.parametrize("link", LINKS)
@pytest.mark.parametrize("fmt", ["log", "asc", "blf"])
def test_log_formats_convert_decode_and_replay(capsys, tmp_path, fmt, link):
    out = tmp_path / "run"
    # vcan: two processes over SocketCAN vcan0, in lockstep inside the VM (TCG cannot hold a 10 ms period)
    bus = ["--interface", "virtual"] if link == "virtual" else ["--interface", "socketcan", "--channel", "vcan0"]
    mode = ["--mode", "lockstep", "--lockstep-wait", "1.0"] if link == "vcan" and IN_VM else ["--mode", "realtime"]
    code, text, err = _cli(capsys, "hil", "run", *bus, *mode, "--steps", "120",
                           "--log-format", fmt, "--out", str(out), "--allow-degraded")
    assert code == 0, text + err
    for role in ("plant", "controller"):
        log = out / f"{role}.{fmt}"
        assert log.is_file()
        msgs, bad = can_run.read_log(log)
        s = json.loads((out / f"{role}.json").read_text())
        assert bad == [] and len(msgs) == s["port"]["tx"] + s["port"]["rx"] and monotonic(msgs)
        if link == "vcan":
            assert s["channel"] == "vcan0" and not s["plant_in_thread"]
            if fmt == "log":
                assert all(" vcan0 " in line for line in log.read_text().splitlines())
        # python-can's own converter, to each other format
        for other in ("log", "asc", "blf"):
            if other == fmt:
                continue
            dst = tmp_path / f"{role}-{fmt}.{other}"
            rc, _, stderr = run_tool("can.logconvert", [str(log), str(dst)])
            assert rc == 0 and dst.is_file(), stderr
            back, bad = can_run.read_log(dst)
            assert bad == [] and [bytes(m.data) for m in back] == [bytes(m.data) for m in msgs]
            assert [m.is_rx for m in back] == [m.is_rx for m in msgs]
        # cantools decode reads the candump form of every log
        cand = log if fmt == "log" else tmp_path / f"{role}-{fmt}.log"
        with open(cand) as f:
            rc, stdout, stderr = run_tool("cantools", ["decode", "--single-line", str(cc.DBC_PATH)], stdin=f)
        assert rc == 0 and stdout.count("PlantWheelSpeed(") >= 100, stderr[-500:]
        assert stdout.count("CtrlMotorVoltage(") >= 100
        # hil replay reads every format; the controller's log replays exactly (the plant's has the plant's time
        # stamps, not the controller's: identical only when no timer of the controller decided anything)
        code, text, err = _cli(capsys, "hil", "replay", str(log))
        assert f"({len(msgs)} frames, a {role} log;" in text, text + err
        if role == "controller":
            assert code == 0 and "identical to the recording" in text and "decisions: identical" in text, text


def test_a_degraded_run_exits_3_and_says_so(capsys, tmp_path):
    argv = ["hil", "run", "--interface", "virtual", "--mode", "lockstep", "--lockstep-wait", "0.1", "--steps", "200",
            "--controller", "pid", "--plant-fault", "burst@100+5", "--out", str(tmp_path)]
    code, out, err = _cli(capsys, *argv)
    assert code == 3, out + err
    last = out.strip().splitlines()[-1]
    assert last.startswith("DEGRADED: 1 FAULT episode (longest ") and "first at step 99" in last
    assert "missed deadline" in last and "FAULT LATCHED" not in last
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["degradation"]["degraded"] and s["degradation"]["fault_episodes"] == 1 and s["status"] == "finished"
    assert (tmp_path / "timing.txt").read_text().strip().endswith(last)
    code, out, err = _cli(capsys, *argv, "--allow-degraded")
    assert code == 0 and "DEGRADED" in out
    code, out, err = _cli(capsys, "hil", "run", "--interface", "virtual", "--mode", "lockstep", "--steps", "100",
                          "--out", str(tmp_path / "clean"))
    assert code == 0 and out.strip().splitlines()[-1].startswith("CLEAN")


def test_a_latched_fault_names_its_cause(capsys, tmp_path):
    # A flood of wrong-DLC frames on the wheel-speed ID: the controller faults and can never count 5 good cycles.
    code, out, err = _cli(capsys, "hil", "run", "--interface", "virtual", "--mode", "lockstep", "--lockstep-wait",
                          "0.1", "--steps", "300", "--plant-fault", "babble@50+100000,ids=0x110,dlc=3,rate=3000",
                          "--out", str(tmp_path))
    assert code == 3, out + err
    last = out.strip().splitlines()[-1]
    assert "FAULT LATCHED from step" in last and "WRONG_DLC PlantWheelSpeed" in last, last
    lat = json.loads((tmp_path / "summary.json").read_text())["degradation"]["latched_fault"]
    assert "WRONG_DLC PlantWheelSpeed" in lat["cause"]
    c = json.loads((tmp_path / "controller.json").read_text())["node"]
    assert c["latched_fault"]["kept_by"].get("WRONG_DLC PlantWheelSpeed", 0) > 10


def test_timing_report_defines_misses_and_gives_the_floor(capsys, tmp_path):
    code, out, err = _cli(capsys, "hil", "run", "--interface", "virtual", "--mode", "realtime", "--steps", "200",
                          "--out", str(tmp_path), "--allow-degraded")
    assert code == 0, out + err
    s = json.loads((tmp_path / "summary.json").read_text())
    fl = s["floor"]
    assert fl["n"] >= 150 and fl["p50_ms"] is not None and fl["p999_ms"] >= fl["p99_ms"] >= fl["p50_ms"]
    t = s["plant"]["node"]["timing"]
    lat = t["tick_lateness"]
    assert t["lateness_above_floor"]["p99_ms"] == pytest.approx(lat["p99_ms"] - fl["p99_ms"])
    text = (tmp_path / "timing.txt").read_text()
    for words in ("p99.9", "floor: ", "tick lateness minus floor", "missed deadlines", "of 200 periods",
                  "longest stall"):
        assert words in text, words


def test_stall_fault_is_parsed():
    from ddtrack.hil.can.faults import parse_fault
    f = parse_fault("stall@100,ms=250", cc.Codec(), cc.CTRL_TX)
    assert (f.kind, f.start, f.params) == ("stall", 100, {"ms": 250.0})
    f = parse_fault("babble@1,ids=0x110,dlc=3", cc.Codec(), cc.PLANT_TX)
    assert f.params["dlc"] == 3
