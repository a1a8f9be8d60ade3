"""The closed loop over CAN on python-can's virtual bus (plant in a thread): equality, logs, replay, CLI."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from can_helpers import RunSpec, assert_log_complete, build_context, virtual_run
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can import run as can_run
from ddtrack.hil.can import vm
from ddtrack.hil.can.bus import af_can_reason, bus_config
from ddtrack.hil.cli import main as cli
from ddtrack.hil.sim.loop import run_case


@pytest.mark.parametrize("controller, trajectory, test, steps", [
    ("lqr", "circle", 1, None), ("pid", "eight", 2, 800), ("flc", "s", 1, 400),
    ("lqi", "eight", 2, 500), ("pid+pose+odo", "s", 2, 600), ("lqi+pose", "circle", 1, 600),
    ("lqi+pose+ext", "eight", 2, 600), ("flc+pose+ext", "circle", 1, None)])
def test_lockstep_over_can_equals_inprocess_with_the_same_quantization(tmp_path, controller, trajectory, test,
                                                                      steps):
    spec = RunSpec(trajectory, test, controller, steps=steps)
    res = virtual_run(tmp_path, spec, "lockstep")
    p, c = res["plant"]["node"], res["controller"]["node"]
    assert p["result"] == "DONE" and c["result"] == "DONE"
    assert p["timing"]["command_deadline_misses"] == 0 and c["faults"] == 0
    ctx = build_context(spec, "lockstep")
    ref = can_run.inprocess_reference(ctx).metrics.as_dict()
    assert p["metrics"] == ref  # exactly, not approximately
    assert p["steps"] == c["steps"] == ctx.scenario.n_steps
    ext = controller.endswith("+ext")  # only then the plant sends the pose fix, and every step uses it
    assert c["pose_fix"] == {"expected": ext, "used": c["steps"] if ext else 0, "missing": 0}
    assert c["rx_classes"].get(cc.POSITION, {}).get("OK", 0) == (c["steps"] if ext else 0)
    # The quantization is not a no-op: without it the numbers differ.
    plain = run_case(ctx.design, ctx.scenario, controller).metrics.as_dict()
    assert plain["EM"] != ref["EM"]


def test_realtime_run_over_the_virtual_bus(tmp_path):
    spec = RunSpec("circle", 1, "lqr", steps=150)
    res = virtual_run(tmp_path, spec, "realtime")
    p, c = res["plant"]["node"], res["controller"]["node"]
    assert p["result"] == "DONE" and c["result"] == "DONE" and res["plant"]["plant_in_thread"]
    t = p["timing"]
    # one lateness sample per wake-up of the plant's clock (as cyclictest counts); a stall skips samples
    assert t["tick_lateness"]["n"] + t["skipped_samples"] == 151 and t["round_trip"]["n"] >= 140 - t["missed_deadlines"]
    assert {m["message"] for m in c["timing"]["messages"]} == {cc.SPEED, cc.CURRENT, cc.PLANT_STATUS}
    spd = next(m for m in c["timing"]["messages"] if m["message"] == cc.SPEED)
    assert spd["period_ms"] == 10.0 and spd["jitter"]["n"] >= 140 - t["skipped_samples"]
    if t["command_deadline_misses"] == 0 and t["overruns"] == 0:
        # Every command arrived within its period: real time gives the lockstep numbers.
        ref = can_run.inprocess_reference(build_context(spec, "realtime")).metrics.as_dict()
        assert p["metrics"] == ref


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("lockstep")
    spec = RunSpec("circle", 2, "pid", steps=300)
    return out, spec, virtual_run(out, spec, "lockstep")


def test_logs_are_complete_candump_files(lockstep_run):
    out, spec, res = lockstep_run
    plant = assert_log_complete(out / "plant.log", res["plant"])
    ctrl = assert_log_complete(out / "controller.log", res["controller"])
    vid = cc.Codec().specs[cc.VOLTAGE].frame_id
    assert sum(1 for m in ctrl if m.arbitration_id == vid and not m.is_rx) == 300
    assert sum(1 for m in plant if m.arbitration_id == vid and m.is_rx) == 300
    first = (out / "plant.log").read_text().splitlines()[0]
    assert first.startswith("(") and "#" in first and first.endswith((" T", " R"))
    for name in ("plant.json", "controller.json"):
        json.loads((out / name).read_text())
    assert "tick lateness" not in (out / "plant_timing.txt").read_text()  # lockstep: cycle times instead
    assert "cycle time (lockstep)" in (out / "plant_timing.txt").read_text()


def test_cantools_decode_reads_the_log(lockstep_run):
    out, _, _ = lockstep_run
    log = (out / "plant.log").read_text().splitlines()[:40]
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", str(cc.DBC_PATH)],
                       input="\n".join(log) + "\n", capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "PlantWheelSpeed(" in r.stdout and "WheelSpeedR:" in r.stdout and "CtrlMotorVoltage(" in r.stdout
    assert "PlantState: RUN" in r.stdout or "PlantState: WAIT" in r.stdout


@pytest.mark.parametrize("log", ["plant.log", "controller.log"])
def test_replay_reproduces_the_commands(lockstep_run, log):
    out, spec, res = lockstep_run
    r = can_run.replay(build_context(spec, "lockstep"), out / log)
    assert r["commands_recorded"] == 300 and r["identical"], r["first_difference"]
    assert r["controller"]["steps"] == 300 and r["broken_lines"] == []


def test_replay_of_a_cut_log_reports_the_broken_line(lockstep_run, tmp_path):
    out, spec, _ = lockstep_run
    text = (out / "plant.log").read_text()
    cut = tmp_path / "cut.log"
    cut.write_text(text[: len(text) // 2] + "(12.5) vca")  # killed mid-line
    r = can_run.replay(build_context(spec, "lockstep"), cut)
    assert len(r["broken_lines"]) == 1 and r["commands_replayed"] > 100


def _cli(capsys, *argv):
    try:
        code = cli.main(list(argv))
    except SystemExit as exc:  # argparse's own checks (an option's type and bound)
        code = exc.code
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_cli_run_virtual(tmp_path, capsys):
    code, out, err = _cli(capsys, "hil", "run", "--interface", "virtual", "--mode", "lockstep", "--steps", "120",
                          "--controller", "pid", "--out", str(tmp_path))
    assert code == 0, err
    assert "the plant runs in a thread of this process" in out
    assert "in-process, same CAN quantization: identical" in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["identical_to_inprocess"] is True and s["plant"]["node"]["steps"] == 120
    assert (tmp_path / "timing.txt").is_file()
    # ... and `hil replay` finds the scenario in the summary beside the log.
    code, out, err = _cli(capsys, "hil", "replay", str(tmp_path / "plant.log"))
    assert code == 0 and "identical to the recording" in out, out + err


@pytest.mark.parametrize("argv, message", [
    (["hil", "plant", "--interface", "virtual"], "virtual bus only connects buses inside one process"),
    (["hil", "run", "--interface", "virtual", "--plant-fault", "bogus@3"], "kind must be one of"),
    (["hil", "run", "--interface", "virtual", "--plant-fault", "drop:CtrlMotorVoltage@3"], "one this node sends"),
    (["hil", "run", "--interface", "virtual", "--controller", "mpc"], "--controller = 'mpc'"),
    (["hil", "run", "--interface", "virtual", "--controller", "lqr+pose+gps"], "--controller = 'lqr+pose+gps'"),
    (["hil", "run", "--interface", "virtual", "--test", "3"], "--test = 3"),
    (["hil", "run", "--interface", "virtual", "--steps", "0"], "argument --steps"),
    (["hil", "run", "--interface", "virtual", "--lockstep-wait", "-1"], "--lockstep-wait"),
    (["hil", "run", "--interface", "nonesuch"], "python-can configuration"),
    (["hil", "replay", "/nonexistent.log"], "no such file"),
])
def test_cli_errors_are_one_line(capsys, tmp_path, argv, message):
    code, out, err = _cli(capsys, *argv, *([] if argv[1] == "replay" else ["--out", str(tmp_path)]))
    assert code == 2 and message in err and "Traceback" not in err, err


def test_cli_refuses_a_period_the_dbc_does_not_have(capsys, tmp_path):
    from ddtrack.codegen import config
    text = config.defaults_text().replace("Ts = 0.01", "Ts = 0.015")  # N Ts < 2: the design accepts it, the DBC does not
    (tmp_path / "p.toml").write_text(text)
    code, out, err = _cli(capsys, "hil", "run", "--interface", "virtual", "--params", str(tmp_path / "p.toml"),
                          "--out", str(tmp_path))
    assert code == 2 and "control.Ts = 0.015" in err and "GenMsgCycleTime" in err


@pytest.mark.skipif(af_can_reason() is None, reason="this kernel has SocketCAN: the no-CAN error path cannot occur")
def test_socketcan_without_kernel_support_says_what_to_do(capsys, tmp_path, monkeypatch):
    for k in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    code, out, err = _cli(capsys, "hil", "controller", "--steps", "5", "--out", str(tmp_path))
    assert code == 2 and "no SocketCAN" in err and "--interface virtual" in err and "hil vm" in err


def test_vm_command_is_wired():
    args = cli.build_parser().parse_args(["hil", "vm", "--timeout", "5", "--", "true"])
    assert args.func is vm.run_from_args and vm._strip_dashdash(args.cmd) == ["true"]


def test_bus_config_precedence(tmp_path, monkeypatch):
    for k in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG", "CAN_BITRATE"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    assert (bus_config()["interface"], bus_config()["channel"]) == ("socketcan", "vcan0")
    conf = tmp_path / "can.conf"
    conf.write_text("[default]\ninterface = virtual\nchannel = fromfile\nbitrate = 500000\n")
    c = bus_config(config_file=str(conf))
    assert (c["interface"], c["channel"], c["bitrate"]) == ("virtual", "fromfile", 500000)
    monkeypatch.setenv("CAN_CHANNEL", "fromenv")
    assert bus_config(config_file=str(conf))["channel"] == "fromenv"
    assert bus_config(channel="fromarg", config_file=str(conf))["channel"] == "fromarg"
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    assert bus_config(config_file=str(conf))["interface"] == "socketcan"


def test_node_modules_do_not_import_the_design_tooling():
    # A node process must start fast (inside the VM importing python-control takes minutes).
    code = ("import sys, ddtrack.hil.cli.hil, ddtrack.hil.can.run, ddtrack.hil.can.nodes; "
            "bad = [m for m in ('control', 'matplotlib', 'scipy') if m in sys.modules]; print(bad); "
            "sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("arith, controller", [("fixed", "lqr"), ("fixed", "lqi+pose+ext"), ("c", "pid"),
                                               ("c", "flc+pose+ext")])
def test_fixed_point_and_c_firmware_pass_through(capsys, tmp_path, arith, controller):
    """--arith c: the C firmware (ctypes) is the controller node; its run over CAN equals the in-process
    Python fixed-point run bit for bit."""
    code, out, err = _cli(capsys, "hil", "run", "--interface", "virtual", "--mode", "lockstep", "--arith", arith,
                          "--controller", controller, "--steps", "100", "--out", str(tmp_path))
    assert code == 0 and "same CAN quantization: identical" in out, out + err
    node = json.loads((tmp_path / "controller.json").read_text())["node"]
    assert node["arith"] == arith and node["controller"] == controller
    assert node["pose_fix"]["used"] == (100 if controller.endswith("+ext") else 0)


def test_design_cache_is_exact_and_keyed(tmp_path, monkeypatch, cfg):
    from dataclasses import replace

    from ddtrack.codegen.design import design
    from ddtrack.hil.can import design as can_design
    monkeypatch.setenv(can_design.CACHE_ENV, str(tmp_path))
    c = cfg.robot_set("calibrated")
    fresh = can_design.node_design(c)  # computed, then stored
    assert len(list(tmp_path.glob("*.pickle"))) == 1
    cached = can_design.node_design(c)
    assert cached.firmware == fresh.firmware == design(c).firmware and cached.config is c
    longer = replace(c, scenario=replace(c.scenario, circle_period=60.0))
    assert can_design.design_key(longer) == can_design.design_key(c)  # the design does not read the scenario
    other = replace(c, pid=replace(c.pid, kp=0.08))
    assert can_design.design_key(other) != can_design.design_key(c)
    assert can_design.node_design(other).firmware == design(other).firmware
    (tmp_path / f"{can_design.design_key(c)}.pickle").write_bytes(b"garbage")  # a broken entry is recomputed
    assert can_design.node_design(c).firmware == fresh.firmware


def test_one_cpu_pins_this_thread_and_its_children_then_restores():
    import os
    import threading

    from ddtrack.hil.can.run import one_cpu

    before = os.sched_getaffinity(0)
    seen = {}
    with one_cpu() as cpu:
        assert cpu in before
        assert os.sched_getaffinity(0) == {cpu}
        th = threading.Thread(target=lambda: seen.setdefault("child", os.sched_getaffinity(0)))
        th.start()
        th.join()
    assert seen["child"] == {cpu}
    assert os.sched_getaffinity(0) == before
    with one_cpu(enabled=False) as cpu:
        assert cpu is None and os.sched_getaffinity(0) == before


def test_a_lost_pose_fix_means_dead_reckoning_not_fault(tmp_path):
    spec = RunSpec("eight", 1, "lqr+pose+ext", steps=300)
    res = virtual_run(tmp_path, spec, "lockstep", plant_faults=["drop:PlantHeading@100+20"])
    p, c = res["plant"]["node"], res["controller"]["node"]
    assert p["result"] == "DONE" and c["result"] == "DONE" and c["faults"] == 0
    # 20 fixes dropped, and the first one after them refused by E2E (its counter jumped by 21 mod 15 = 6 >
    # the max delta 3: WRONG_SEQUENCE, the receiver resynchronises on it).
    assert c["rx_classes"][cc.HEADING]["WRONG_SEQUENCE"] == 1
    assert c["pose_fix"] == {"expected": True, "used": 279, "missing": 21}
    ref = can_run.inprocess_reference(build_context(spec, "lockstep")).metrics.as_dict()
    assert p["metrics"] != ref  # those 20 steps ran on odometry alone


def test_pose_frames_round_trip_and_wrap_the_heading():
    import math

    from ddtrack.firmware import Measurement

    q = cc.Codec()
    m = Measurement()
    m.x, m.y, m.theta, m.has_pose = 1.00012, -2.5, math.pi, True
    q.quantize_measurement(m, pose=True)
    assert (m.x, m.y, m.has_pose) == (1.0, -2.5, True)
    assert m.theta == -math.pi and q.saturations == {}  # pi is sent as -pi, the same angle: no saturation
    m.x, m.has_pose = 9.0, True
    q.quantize_measurement(m, pose=True)
    assert m.x == 8.19175 and q.saturations == {f"{cc.POSITION}.PositionX": 1}
    q.quantize_measurement(m, pose=False)
    assert m.has_pose is False
