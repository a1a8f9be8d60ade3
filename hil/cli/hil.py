"""`ddtrack hil ...`: the CAN HIL link (plant, controller, run, replay, vm). See docs/hil.md."""
from __future__ import annotations

import argparse
import json
import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from ddtrack.codegen.config import TRAJECTORIES
from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.output import check_dir, read_input
from ddtrack.hil.can import vm
from ddtrack.hil.can.choices import HIL_ARITHMETICS, LOCKSTEP, MODES, REALTIME
from ddtrack.hil.cli.common import (
    CONTROLLER_HELP,
    MAX_STEPS,
    add_quiet,
    bounded_int,
    check_controller,
    finite_float,
    live_line,
)

# The link itself (ddtrack.hil.can.run: python-can, cantools, numpy) is imported by the commands, not with the
# parser: `ddtrack hil ... --help` stays light.
if TYPE_CHECKING:
    from ddtrack.hil.can.run import RunSpec


def _scenario_args(p: argparse.ArgumentParser, defaults: bool = True) -> None:
    g = p.add_argument_group("scenario (both processes must get the same)")
    d = (lambda v: v) if defaults else (lambda v: None)
    g.add_argument("--params", metavar="FILE", help="parameter file (TOML); see `ddtrack params`")
    g.add_argument("--set", dest="param_set", default=d("calibrated"), help="'calibrated' (default) or 'printed'")
    g.add_argument("--controller", default=d("lqr"), help=CONTROLLER_HELP + " (default lqr)")
    g.add_argument("--arith", choices=HIL_ARITHMETICS, default=d("float"),
                   help="the controller's firmware: Python float (default), Python fixed point, or c: the C firmware "
                        "of c_export/ built for this design (gcc) and run through ctypes")
    g.add_argument("--trajectory", help=f"one of {', '.join(TRAJECTORIES)} or a CSV path file (header t,x,y[,theta]; "
                                        "both processes read it); default: the parameter file's [trajectory] file, "
                                        "else circle")
    g.add_argument("--test", default=d("1"), help="1 (no load torque, default) or 2 (the paper's load torques)")
    g.add_argument("--start", help="'path', 'origin' or 'x,y,theta' (default: the parameter file's)")
    g.add_argument("--steps", type=bounded_int("--steps", 1, MAX_STEPS), metavar="N",
                   help=f"run only the first N samples of the scenario, 1..{MAX_STEPS}")


def _bus_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("bus (python-can configuration; default socketcan on vcan0)")
    g.add_argument("--interface", help="python-can interface (else CAN_INTERFACE, can.conf, or socketcan)")
    g.add_argument("--channel", help="channel (else CAN_CHANNEL, can.conf, or vcan0)")
    g.add_argument("--can-config", metavar="FILE", help="python-can config file to read")
    g.add_argument("--can-context", metavar="SECTION", help="section of the config file (python-can context)")


def _timing_args(p: argparse.ArgumentParser, defaults: bool = True) -> None:
    g = p.add_argument_group("timing")
    g.add_argument("--mode", choices=MODES, default=REALTIME if defaults else None,
                   help="realtime: 10 ms wall clock (default); lockstep: the plant waits for every command")
    g.add_argument("--cmd-timeout", type=finite_float("--cmd-timeout", 0.0, 3600.0), metavar="S", help="plant: zero voltage after S s without a command "
                                                                   "(default 0.05)")
    g.add_argument("--lockstep-wait", type=finite_float("--lockstep-wait", 0.0, 3600.0), metavar="S",
                   help="lockstep: longest wait for one frame before it counts as missing (default 0.25)")
    g.add_argument("--peer-timeout", type=finite_float("--peer-timeout", 0.0, 3600.0), metavar="S",
                   help="abort after S s without a valid frame from the peer (default 2, lockstep max(2, 8 x wait))")
    g.add_argument("--start-timeout", type=finite_float("--start-timeout", 0.0, 3600.0), metavar="S",
                   help="wait S s for the peer to start (default 60)")
    g.add_argument("--rt-priority", type=int, metavar="N", help="run the node threads under SCHED_FIFO priority N "
                                                                 "(1..99; needs root or CAP_SYS_NICE)")


def register(sub) -> None:
    top = sub.add_parser("hil", help="CAN HIL link: plant and controller processes over python-can")
    hs = top.add_subparsers(dest="hil_command", required=True, parser_class=type(top))

    for role, what, func in (("plant", "the plant simulator process", cmd_plant),
                             ("controller", "the controller (firmware) process", cmd_controller)):
        p = hs.add_parser(role, help=what)
        _scenario_args(p)
        _bus_args(p)
        _timing_args(p)
        p.add_argument("--fault", action="append", default=[], metavar="SPEC", help=f"fault on the {role}'s frames")
        p.add_argument("--out", default="out/hil", metavar="DIR", help="log and summary folder (default out/hil)")
        p.set_defaults(func=func)

    p = hs.add_parser("run", help="start plant and controller, run a scenario, report EM/REM/LEM and timing")
    _scenario_args(p)
    _bus_args(p)
    _timing_args(p)
    p.add_argument("--plant-fault", action="append", default=[], metavar="SPEC", help="fault on the plant's frames")
    p.add_argument("--controller-fault", action="append", default=[], metavar="SPEC",
                   help="fault on the controller's frames")
    p.add_argument("--out", default="out/hil", metavar="DIR", help="logs and summaries (default out/hil)")
    p.add_argument("--strict", action="store_true", help="a path beyond the motor is an error (exit 2), a verdict "
                                                         "other than OK exit 3")
    p.add_argument("--log-format", choices=("log", "asc", "blf"), default="log",
                   help="the nodes' logs: log (candump -L, default), asc or blf (python-can's writers)")
    p.add_argument("--allow-degraded", action="store_true",
                   help="exit 0 after a run with FAULT, SAFE or missed deadlines (default: exit status 3)")
    p.set_defaults(func=cmd_run)

    p = hs.add_parser("replay", help="run the controller again on a recorded log, compare its commands")
    p.add_argument("log", metavar="LOG", help="log of a run (controller.log: exact; plant.log; .log, .asc or .blf)")
    p.add_argument("--summary", metavar="JSON", help="the run's summary (default: controller.json or plant.json "
                                                     "beside LOG); gives the scenario and timing")
    _scenario_args(p, defaults=False)
    _timing_args(p, defaults=False)
    p.set_defaults(func=cmd_replay)

    p = hs.add_parser("vm", help="run CMD inside a small VM that has a real vcan0 (for hosts without CAN)")
    vm.add_arguments(p)
    p.set_defaults(func=vm.run_from_args)


# -- helpers ----------------------------------------------------------------------------------------------------

def _spec(args) -> RunSpec:
    from ddtrack.hil.can.run import RunSpec

    check_controller("--controller", args.controller)
    try:
        test = int(args.test)
    except (TypeError, ValueError):
        raise ParamError("--test", args.test, "must be 1 or 2") from None
    return RunSpec(trajectory=args.trajectory, test=test, controller=args.controller, arith=args.arith,
                   param_set=args.param_set, params=args.params, start=args.start, steps=args.steps)


def _check_options(args) -> None:
    """Options that do not apply to the chosen mode are errors, not silently ignored."""
    mode = getattr(args, "mode", None)
    if getattr(args, "lockstep_wait", None) is not None and mode is not None and mode != LOCKSTEP:
        raise ParamError("--lockstep-wait", args.lockstep_wait, f"applies only with --mode {LOCKSTEP}")
    cfg_file = getattr(args, "can_config", None)
    if cfg_file is not None and not Path(cfg_file).is_file():
        raise ParamError("--can-config", cfg_file, "is not a regular file" if Path(cfg_file).exists() else "no such file")


def _faults(option: str, texts: list[str], ctx, own) -> None:
    """Parse every fault now, reporting it under the option the user typed. A fault that starts past the run's
    last frame would never apply (every message is sent at most once a period): an error, not a no-op."""
    from ddtrack.hil.can import run as can_run

    n = ctx.scenario.n_steps
    for f in texts:
        try:
            spec = can_run.parse_fault(f, ctx.codec, own)
        except ParamError as exc:
            raise ParamError(option, exc.value, exc.reason) from None
        if spec.start >= n:
            raise ParamError(option, f, f"START {spec.start} is past the run's {n} periods: the fault would never "
                                        "apply")


def _timing_kw(args) -> dict:
    return {"cmd_timeout": args.cmd_timeout, "lockstep_wait": args.lockstep_wait,
            "peer_timeout": args.peer_timeout, "start_timeout": args.start_timeout}


def _context(args):
    from ddtrack.hil.can import run as can_run

    _check_options(args)
    return can_run.build_context(_spec(args), args.mode, rt_priority=args.rt_priority, **_timing_kw(args))


def _bus(args) -> dict:
    from ddtrack.hil.can.bus import bus_config

    return bus_config(args.interface, args.channel, args.can_config, args.can_context)


def _out(args) -> Path:
    out = check_dir("--out", args.out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _single_process_bus(cfg: dict, role: str) -> None:
    if cfg.get("interface") == "virtual":
        raise ParamError("--interface", "virtual", f"a virtual bus only connects buses inside one process; use "
                                                   f"`ddtrack hil run --interface virtual` (the plant then runs in a "
                                                   f"thread), or socketcan for a separate {role} process")


def _node_line(role: str, s: dict) -> str:
    n = s["node"]
    if role == "plant":
        m = n.get("metrics") or {}
        v = n.get("verdict") or {}
        extra = (f"{v.get('verdict', '?')}  EM {m.get('EM', float('nan')):.6g}  REM {m.get('REM', float('nan')):.6g}  "
                 f"LEM {m.get('LEM', float('nan')):.6g}; SAFE entries {n['safe_entries']}, "
                 f"command deadline misses {n['timing']['command_deadline_misses']}")
    else:
        extra = f"faults {n['faults']}, commands {n['commands_sent']} ({n['zero_commands']} zero)"
    inv = sum(v for k, v in n["rx_totals"].items() if k in ("BAD_CRC", "WRONG_DLC", "WRONG_SEQUENCE"))
    return (f"{role} {n['result'] or '?'}: {n['steps']} of {n['n_steps']} samples; {extra}; rx invalid {inv}, "
            f"unknown ID {n['rx_totals']['UNKNOWN_ID']}")


def _status(role: str, node) -> str:
    """The live line: where the run is, what went wrong so far, how late the ticks are."""
    if role == "plant":
        safe = sum(1 for e in list(node.events) if e["event"] == "SAFE")
        line = (f"hil plant: cycle {node.k}/{node.n}  SAFE entries {safe}  command misses {node.cmd_misses}  "
                f"fault commands {node.fault_commands}")
        late = node.lateness.values
        if len(late):
            line += f"  tick lateness {late[-1] * 1e3:.2f} ms (max {max(late) * 1e3:.2f})  overruns {node.overruns}"
        return line
    faults = sum(1 for e in list(node.events) if e["event"] == "FAULT")
    return f"hil controller: cycle {node.steps}/{node.n}  faults {faults}  zero commands {node.zero_commands}"


@contextmanager
def _live(args, role: str):
    """A live status line on stderr for the node `role` while it runs (in its own process too), unless -q."""
    if getattr(args, "quiet", False):
        yield
        return
    from ddtrack.hil.can import run as can_run

    fd = os.dup(2)  # the forked node processes send their own stderr to a console file
    can_run.watch = lambda r, node: live_line(lambda: _status(r, node), fd) if r == role else (lambda: None)
    try:
        yield
    finally:
        can_run.watch = None
        os.close(fd)


# -- commands ---------------------------------------------------------------------------------------------------

def _one_node(args, role: str, process) -> int:
    """Run one node (`plant` or `controller`) in this process and report it."""
    from ddtrack.hil.can import codec as cc
    from ddtrack.hil.can import run as can_run
    from ddtrack.hil.can.bus import LinkError

    check_dir("--out", args.out)
    ctx = _context(args)
    _faults("--fault", args.fault, ctx, cc.PLANT_TX if role == "plant" else cc.CTRL_TX)
    cfg = _bus(args)
    _single_process_bus(cfg, role)
    with can_run.frozen_gc(), _live(args, role):
        s = process(ctx, cfg, _out(args), args.fault)
    print(_node_line(role, s))
    print(can_run.timing_text(role, s))
    err = can_run.exit_error(s, role)
    if err:
        raise LinkError(err)
    return 0


def cmd_plant(args) -> int:
    from ddtrack.hil.can import run as can_run

    return _one_node(args, "plant", can_run.plant_process)


def cmd_controller(args) -> int:
    from ddtrack.hil.can import run as can_run

    return _one_node(args, "controller", can_run.controller_process)


EXIT_DEGRADED = 3


def cmd_run(args) -> int:
    check_dir("--out", args.out)  # before the run, not after it
    import signal

    from ddtrack.hil.can import codec as cc
    from ddtrack.hil.can import run as can_run
    from ddtrack.hil.can.bus import LinkError
    from ddtrack.hil.sim import scenarios

    ctx = _context(args)
    scenarios.check_reachable(ctx.design.config, ctx.scenario, args.strict, lambda m: print(m, file=sys.stderr))
    _faults("--plant-fault", args.plant_fault, ctx, cc.PLANT_TX)
    _faults("--controller-fault", args.controller_fault, ctx, cc.CTRL_TX)
    cfg = {**_bus(args), "log_ext": "." + args.log_format}
    out = _out(args)
    sc, spec = ctx.scenario, ctx.spec
    # Written first, replaced at the end: after a SIGKILL of this process it says the run never finished.
    can_run.write_json(out / "summary.json", {"status": "running", "interrupted": None, "pid": os.getpid(),
                                              "plant": None, "controller": None})
    res: dict = {}
    interrupted = None
    floor = fl = None
    virtual = cfg.get("interface") == "virtual"
    with can_run._Signals():  # SIGTERM / SIGINT: stop the nodes, still write summary.json and timing.txt
        try:
            if ctx.timing.mode == REALTIME:
                # the floor: cyclictest over the same seconds
                from ddtrack.hil.studies import bench_hil

                floor = bench_hil.start_floor(sc.n_steps * ctx.timing.period + 10.0, args.rt_priority)
            with _live(args, "plant"):
                if virtual:
                    res = can_run.run_virtual(ctx, cfg, out, args.plant_fault, args.controller_fault)
                else:
                    res = can_run.run_processes(ctx, cfg, {**_timing_kw(args), "rt_priority": args.rt_priority},
                                                out, args.plant_fault, args.controller_fault,
                                                can_run.run_timeout(ctx))
        except can_run.Terminated as exc:
            interrupted = str(exc)
        finally:
            if floor is not None:
                fl = floor.stop()
    interrupted = interrupted or res.get("interrupted")
    if virtual:
        where = "virtual bus; the plant runs in a thread of this process" + (
            "" if res.get("cpu") is None else f", both threads on CPU {res['cpu']}")
    else:
        where = "two processes"
    p, c = res.get("plant"), res.get("controller")
    chan = f"{cfg.get('interface')} {(p or c or {}).get('channel', cfg.get('channel'))}"
    print(f"ddtrack hil run: {spec.controller} ({spec.arith}) on {sc.name}, {spec.param_set} set, "
          f"{sc.n_steps} samples, {ctx.timing.mode} over {chan} ({where})")
    summary = {"status": "interrupted" if interrupted else "finished", "interrupted": interrupted,
               "plant": p, "controller": c, "where": where}
    if p and fl is not None:
        from ddtrack.hil.studies import bench_hil

        t = p["node"]["timing"]
        t["floor"] = fl
        t["lateness_above_floor"] = bench_hil.above_floor(t["tick_lateness"], fl)
        summary["floor"] = fl
    if p and (p["node"].get("metrics")):
        m = p["node"]["metrics"]
        v = p["node"].get("verdict") or {}
        line = f"  {v.get('verdict', '?')}  EM {m['EM']:.6g}  REM {m['REM']:.6g}  LEM {m['LEM']:.6g}"
        if ctx.timing.mode == LOCKSTEP and p["node"]["result"] == "DONE" and not interrupted:
            ref = can_run.inprocess_reference(ctx).metrics.as_dict()
            same = ref == m
            summary["inprocess_same_quantization"] = ref
            summary["identical_to_inprocess"] = same
            ref_name = "in-process Python fixed point" if spec.arith == "c" else "in-process"
            line += f"   ({ref_name}, same CAN quantization: {'identical' if same else 'DIFFERENT: ' + str(ref)})"
        print(line)
        cps = p["node"].get("cycles_per_s")
        if cps:
            print(f"  {p['node']['steps']} cycles in {p['node']['duration_s']:.2f} s: {cps:.0f} cycles/s")
    for role, s in (("plant", p), ("controller", c)):
        if s:
            print("  " + _node_line(role, s))
    deg = can_run.degradation(p, c)
    summary["degradation"] = deg
    head = f"INTERRUPTED ({interrupted}): the run did not finish\n\n" if interrupted else ""
    text = head + "\n\n".join(can_run.timing_text(r, s) for r, s in (("plant", p), ("controller", c)) if s)
    (out / "timing.txt").write_text(text + "\n\n" + deg["line"] + "\n", encoding="utf-8")
    can_run.write_json(out / "summary.json", summary)
    print(text)
    ext = cfg["log_ext"]
    print(f"wrote {out}/: plant{ext}, controller{ext}, plant.json, controller.json, summary.json, timing.txt")
    v = ((p or {}).get("node") or {}).get("verdict") or {}
    if v:
        print(f"  verdict {v['verdict']}: saturated {100 * v['sat_share_r']:.1f} % / {100 * v['sat_share_l']:.1f} % of "
              f"samples R / L; peak feedforward wheel speed {v['peak_wheel_ref']:.4g} of {v['reachable_speed']:.4g} "
              "rad/s reachable")
    print(deg["line"])  # the run's last line: CLEAN or DEGRADED
    if interrupted:
        print(f"ddtrack: error: interrupted ({interrupted}); summary.json and timing.txt say so", file=sys.stderr)
        sig = next((x for x in (signal.SIGINT, signal.SIGTERM) if interrupted.startswith(x.name)), signal.SIGTERM)
        return 128 + int(sig)
    errors = [e for e in (can_run.exit_error(p, "plant"), can_run.exit_error(c, "controller")) if e]
    if errors:
        for role in ("plant", "controller"):
            if res.get(f"{role}_console"):
                print(f"--- {role} output ---\n{res[f'{role}_console']}")
        raise LinkError("; ".join(errors))
    if args.strict and v.get("verdict") != "OK":
        return 3
    if deg["degraded"] and not args.allow_degraded:
        return EXIT_DEGRADED
    return 0


def _read_summary(path: Path, what: str) -> dict:
    try:
        s = json.loads(read_input(path, 64 << 20).decode("utf-8"))  # a FIFO or /dev/zero: no hang, no flood
        if not isinstance(s["scenario"], dict) or not isinstance(s["node"]["link"], dict):
            raise TypeError("scenario or node.link is not a table")
        return s
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ParamError(what, str(path), f"not a ddtrack hil node summary ({exc})") from None


def cmd_replay(args) -> int:
    from ddtrack.hil.can import run as can_run
    from ddtrack.hil.can.run import RunSpec

    log = Path(args.log)
    if not log.is_file():
        raise ParamError("LOG", str(log), "is not a regular file" if log.exists() else "no such file")
    role = "plant" if log.stem.startswith("plant") else "controller"
    near = [log.parent / f"{n}.json" for n in (role, "controller", "plant")]
    summ_path = Path(args.summary) if args.summary else next((n for n in near if n.is_file()), None)
    base: dict = {}
    link: dict = {}
    if summ_path is not None:
        s = _read_summary(summ_path, "--summary")
        base, link = s["scenario"], s["node"]["link"]
    ctrl_path = log.parent / "controller.json"
    ctrl = _read_summary(ctrl_path, "controller.json") if ctrl_path.is_file() else None
    pick = lambda name, default=None: getattr(args, name) if getattr(args, name) is not None else base.get(name, default)
    spec = RunSpec(trajectory=pick("trajectory", "circle"), test=int(pick("test", 1)),
                   controller=pick("controller", "lqr"), arith=pick("arith", "float"),
                   param_set=pick("param_set", "calibrated"), params=pick("params"), start=pick("start"),
                   steps=pick("steps"))
    mode = args.mode or link.get("mode", REALTIME)
    if args.lockstep_wait is not None and mode != LOCKSTEP:
        raise ParamError("--lockstep-wait", args.lockstep_wait, f"applies only with --mode {LOCKSTEP}")
    kw = {k: (v if v is not None else link.get(k)) for k, v in _timing_kw(args).items()}
    ctx = can_run.build_context(spec, mode, **kw)
    faults = [f["fault"] for f in ((ctrl or {}).get("faults") or {}).get("faults", [])]
    r = can_run.replay(ctx, log, faults)
    c = r["controller"]
    how = ("the controller's own receive times and steps: exact" if r["exact"] else
           "the plant's time stamps (the controller's receive times are in controller.log): exact only if no "
           "timer of the controller decided anything")
    print(f"ddtrack hil replay: {log} ({r['frames']} frames, a {r['log_role']} log; {r['frames_fed']} frames fed to a "
          f"fresh {spec.controller} controller, {mode}, at {how})")
    if r["broken_lines"]:
        print(f"  {len(r['broken_lines'])} part(s) could not be read and were skipped: {r['broken_lines'][:5]}")
    print(f"  controller {c['result'] or 'still running at the end of the log'}: {c['steps']} steps, "
          f"{c['faults']} faults, {c['zero_commands']} zero commands")
    for e in c["events"]:
        if e["event"] in ("FAULT", "RECOVER", "ABORT"):
            print(f"    {e['event']} at step {e['k']}: {e.get('reason', '')}")
    tot = {k: v for k, v in c["rx_totals"].items() if v}
    print(f"  receiver classes: {tot}")
    same_events = None
    if ctrl is not None:
        same_events = can_run.decisions(ctrl["node"]) == can_run.decisions(c)
        print(f"  FAULT / RECOVER decisions: {'identical to' if same_events else 'DIFFERENT from'} {ctrl_path}")
    if r["commands_recorded"]:
        verdict = ("identical to the recording" if r["identical"] else
                   f"DIFFERENT from the recording from command {r['first_difference']} on")
        print(f"  {r['commands_replayed']} commands replayed, {r['commands_recorded']} recorded: {verdict}")
        return 0 if r["identical"] and same_events is not False else 1
    print(f"  {r['commands_replayed']} commands (the log holds no recorded commands to compare with)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m ddtrack.hil.cli.hil ...` = `ddtrack hil ...` without loading the other commands (and their imports)."""
    import sys

    from ddtrack.hil.cli.main import _Parser, run_command

    def parse(a):
        parser = _Parser(prog="ddtrack", description=__doc__.splitlines()[0])
        register(parser.add_subparsers(dest="command", required=True, parser_class=_Parser))
        add_quiet(parser)
        return parser.parse_args(["hil", *(sys.argv[1:] if a is None else a)])

    return run_command(argv, parse=parse, final=argv is None)


if __name__ == "__main__":
    raise SystemExit(main())
