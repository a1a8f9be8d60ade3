"""Running the HIL nodes: one process each (`hil plant`, `hil controller`), both (`hil run`), replay.

Every node writes, in its output folder: `ROLE.log` (candump format, every
frame it sent (T) and received (R)), `ROLE.json` (summary: result, metrics,
receiver classes, safety events, timing) and `ROLE_timing.txt`. `hil run`
adds `summary.json` and `timing.txt` for the pair.
"""
from __future__ import annotations

import ctypes
import gc
import io
import itertools
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import can
from ddtrack.codegen import config as config_mod
from ddtrack.codegen.errors import DdtrackError, ParamError
from ddtrack.firmware.params import ESTIMATOR_EXTERNAL
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can.bus import LOG_FORMATS, LinkError, Port, bus_config, open_bus
from ddtrack.hil.can.choices import HIL_ARITHMETICS
from ddtrack.hil.can.design import node_design
from ddtrack.hil.can.faults import FaultInjector, parse_fault
from ddtrack.hil.can.nodes import (
    LOCKSTEP,
    MIN_YIELD,
    REALTIME,
    ControllerNode,
    LinkTiming,
    PlantNode,
    link_timing,
)
from ddtrack.hil.can.timing import report_text
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import firmware_for, run_case, split_controller

PARAM_SETS = ("calibrated", "printed")
MAX_BATCH = 1024  # frames one controller step takes off its queue at most (a backlog after a stall)
IN_VM_ENV = "DDTRACK_IN_VM"


class Terminated(Exception):
    """SIGTERM / SIGINT: stop cleanly, write the log and the summary."""


_PARENT: list[int] = []  # in a node process: the pid of the `hil run` that started it


def die_with_parent(sig: int = signal.SIGTERM, parent: int | None = None) -> None:
    """This process gets `sig` when its parent dies (Linux prctl PR_SET_PDEATHSIG); if the parent is gone
    already (it died before this call), at once. Elsewhere a no-op."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        return
    if parent is not None and os.getppid() != parent:
        os.kill(os.getpid(), sig)


def interrupted_reason(signame: str) -> str:
    if _PARENT and os.getppid() != _PARENT[0]:
        return f"{signame}: hil run (pid {_PARENT[0]}) is gone"
    return signame


@dataclass(frozen=True)
class RunSpec:
    trajectory: str
    test: int
    controller: str = "lqr"
    arith: str = "float"
    param_set: str = "calibrated"
    params: str | None = None
    start: str | None = None
    steps: int | None = None

    def as_dict(self) -> dict:
        return {"trajectory": self.trajectory, "test": self.test, "controller": self.controller, "arith": self.arith,
                "param_set": self.param_set, "params": self.params, "start": self.start, "steps": self.steps}


@dataclass
class Context:
    spec: RunSpec
    design: object
    scenario: scenarios.Scenario
    codec: cc.Codec
    timing: LinkTiming
    rt_priority: int | None = None  # SCHED_FIFO priority of the node threads (None: the default scheduler)
    pose_fix: bool = False  # the controller's outer loop uses the external fix: the plant sends it


def parse_start(text: str | None):
    if text is None or text in ("path", "origin"):
        return text
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ParamError("--start", text, "must be 'path', 'origin' or 'x,y,theta'")
    return vals


def truncate(sc: scenarios.Scenario, steps: int | None) -> scenarios.Scenario:
    """The first `steps` samples of a scenario (same poses, same noise)."""
    if steps is None or steps >= sc.n_steps:
        return sc
    if steps < 1:
        raise ParamError("--steps", steps, "must be >= 1")
    return replace(sc, n_steps=steps, zd=sc.zd[: steps + 1], noise=sc.noise[:steps])


def build_context(spec: RunSpec, mode: str = REALTIME, rt_priority: int | None = None, **timing) -> Context:
    if spec.param_set not in PARAM_SETS:
        raise ParamError("--set", spec.param_set, f"must be one of {', '.join(PARAM_SETS)}")
    if spec.arith not in HIL_ARITHMETICS:
        raise ParamError("--arith", spec.arith, f"must be one of {', '.join(HIL_ARITHMETICS)}")
    try:
        kind, outer, estimator = split_controller(spec.controller)
    except ParamError as exc:
        raise ParamError("--controller", spec.controller, exc.reason) from None
    if spec.test not in (1, 2):
        raise ParamError("--test", spec.test, "must be 1 or 2")
    cfg = config_mod.load(spec.params).robot_set(spec.param_set)
    # --trajectory, else the parameter file's [trajectory] file, else the circle (both nodes resolve it alike)
    traj = "circle" if spec.trajectory is None and cfg.trajectory is None else scenarios.resolve(cfg, spec.trajectory)
    spec = replace(spec, trajectory=traj)
    d = node_design(cfg)
    pose_fix = outer and firmware_for(d.firmware, estimator).outer.estimator == ESTIMATOR_EXTERNAL
    sc = truncate(scenarios.build(d.config, spec.trajectory, spec.test, start=parse_start(spec.start)), spec.steps)
    codec = cc.Codec()
    if rt_priority is not None and not 1 <= rt_priority <= 99:
        raise ParamError("--rt-priority", rt_priority, "must be 1..99 (SCHED_FIFO)")
    return Context(spec, d, sc, codec, link_timing(codec, d.config.control.Ts, mode, **timing), rt_priority,
                   pose_fix)


def scheduling(ctx: Context) -> str:
    """Put the calling thread under SCHED_FIFO if the run asks for it; what it got, for the summary."""
    if ctx.rt_priority is None:
        return "default"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(ctx.rt_priority))
    except (OSError, AttributeError) as exc:
        return f"SCHED_FIFO {ctx.rt_priority} refused ({exc}); default"
    return f"SCHED_FIFO {ctx.rt_priority}"


class frozen_gc:
    """Objects that exist before the run are moved out of the cyclic collector's way (no long pauses)."""

    def __enter__(self):
        gc.collect()
        gc.freeze()
        return self

    def __exit__(self, *exc):
        gc.unfreeze()
        return False


def c_tracker(ctx: Context):
    """The C firmware (c_export/, built for this design by ddtrack.codegen.cbuild.build, cached) behind Tracker's API."""
    from ddtrack.codegen.cbuild import build as cbuild
    from ddtrack.codegen.cbuild.bindings import CTopTracker

    kind, outer, estimator = split_controller(ctx.spec.controller)
    try:
        lib = cbuild.load(ctx.design.firmware, sanitize="")  # as the MCU build: no sanitizer
        # The C top level: one ddt_tracker_step() a period, as the MCU's control task calls it.
        return CTopTracker(lib, firmware_for(ctx.design.firmware, estimator), kind, outer=outer)
    except (DdtrackError, OSError) as exc:
        raise ParamError("--arith", "c", f"the C firmware cannot be built or loaded here ({exc})") from None


def make_controller_node(ctx: Context) -> ControllerNode:
    tracker = c_tracker(ctx) if ctx.spec.arith == "c" else None
    try:
        return ControllerNode(ctx.design, ctx.scenario, ctx.spec.controller, ctx.spec.arith, ctx.codec, ctx.timing,
                              tracker=tracker)
    except NotImplementedError as exc:
        raise ParamError("--arith", ctx.spec.arith, f"not available in this build ({exc})") from None


# -- output ---------------------------------------------------------------------------------------------------

def _clean(o):
    """JSON without NaN/inf (null instead)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".json.part")
    tmp.write_text(json.dumps(_clean(data), indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def node_summary(role: str, ctx: Context, node, port: Port | None, injector, bus_cfg: dict, *,
                 in_thread: bool = False) -> dict:
    s = {"role": role, "interface": bus_cfg.get("interface"),
         "channel": str(bus_cfg.get("log_channel") or bus_cfg.get("channel")),
         "mode": ctx.timing.mode, "in_vm": os.environ.get(IN_VM_ENV) == "1", "plant_in_thread": in_thread,
         "scenario": {**ctx.spec.as_dict(), "n_steps": ctx.scenario.n_steps, "name": ctx.scenario.name},
         "log": f"{role}{bus_cfg.get('log_ext', '.log')}", "node": node.summary(), "interrupted": None,
         "port": None if port is None else {"tx": port.tx, "rx": port.rx, "tx_errors": port.tx_errors,
                                            "tx_error_reasons": port.tx_error_reasons, "echoes": port.echoes},
         "faults": None if injector is None else injector.report()}
    return s


def write_node_outputs(out: Path, role: str, summary: dict) -> None:
    write_json(out / f"{role}.json", summary)
    (out / f"{role}_timing.txt").write_text(timing_text(role, summary) + "\n", encoding="utf-8")


def timing_text(role: str, s: dict) -> str:
    where = " (inside the VM: software emulation, see docs/hil.md for its tolerances)" if s.get("in_vm") else ""
    return report_text(f"{role} timing, {s['mode']} over {s['interface']} {s['channel']}{where}:",
                       s["node"]["timing"])


# -- processes ------------------------------------------------------------------------------------------------

class _Signals:
    """SIGTERM / SIGINT raise Terminated in the main thread while active."""

    def __enter__(self):
        self.old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self.old[sig] = signal.signal(sig, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        raise Terminated(interrupted_reason(signal.Signals(signum).name))

    def __exit__(self, *exc):
        for sig, h in self.old.items():
            signal.signal(sig, h)
        return False


def _injector(ctx: Context, faults: list[str], own: tuple[str, ...], cyclic: str, bus_factory) -> FaultInjector | None:
    specs = [parse_fault(f, ctx.codec, own) for f in faults or ()]
    return FaultInjector(specs, ctx.codec, cyclic, bus_factory) if specs else None


def bus_only(bus_cfg: dict) -> dict:
    """The python-can arguments of a configuration (without ddtrack's own keys)."""
    return {k: v for k, v in bus_cfg.items() if k not in ("log_channel", "log_ext")}


def _port(bus_cfg: dict, out: Path, role: str, injector, own: tuple[str, ...], codec: cc.Codec) -> Port:
    out.mkdir(parents=True, exist_ok=True)
    ext = bus_cfg.get("log_ext", ".log")
    bus = open_bus(bus_only(bus_cfg))
    try:
        return Port(bus, out / f"{role}{ext}", str(bus_cfg.get("log_channel") or bus_cfg.get("channel")), injector,
                    own_ids=[codec.specs[n].frame_id for n in own])
    except OSError as exc:
        bus.shutdown()
        raise LinkError(f"cannot write {out / (role + ext)}: {exc.strerror}") from exc


# watch(role, node) -> stop(): called when a node starts to run, in the node's own process too (set it before
# the fork); the CLI's live status line. stop() is called when the node ends.
watch: Callable[[str, object], Callable[[], None]] | None = None


def _watch(role: str, node) -> Callable[[], None]:
    return watch(role, node) if watch is not None else (lambda: None)


def drive_controller(node: ControllerNode, port: Port, stop: threading.Event | None = None) -> None:
    """The controller's loop: each step takes every queued frame (one time stamp, the node's own clock),
    runs the node, and sends what it decided stamped with the same time, so the log is the node's input."""
    vid = node.codec.specs[cc.VOLTAGE].frame_id

    def send(frames, t):
        answered = node.answered_cycle
        for fid, data in frames:
            port.send(fid, data, at=t)
            if answered and fid == vid:
                node.latency.add(port.clock() - t)

    last = port.now()
    send(node.start(last), last)
    while not node.finished:
        if stop is not None and stop.is_set():
            raise Terminated("stop requested")
        timeout = min(node.next_wakeup() - port.clock(), 0.1)
        t, batch = port.recv_batch(timeout, MAX_BATCH, after=last, release=False)
        send(node.step(batch, t), t)
        port.release_due(t)  # delayed frames (fault injection) go out within a logged step
        last = t
        if len(batch) == MAX_BATCH:
            time.sleep(MIN_YIELD)  # flooded: never monopolise the CPU (SCHED_FIFO)


def controller_process(ctx: Context, bus_cfg: dict, out: Path, faults: list[str] | None = None,
                       stop: threading.Event | None = None) -> dict:
    """`ddtrack hil controller`: the firmware on its own bus connection."""
    node = make_controller_node(ctx)
    injector = _injector(ctx, faults, cc.CTRL_TX, cc.VOLTAGE, lambda: open_bus(bus_only(bus_cfg)))
    port = _port(bus_cfg, out, "controller", injector, cc.CTRL_TX, ctx.codec)
    sched = scheduling(ctx)
    interrupted = None
    unwatch = _watch("controller", node)
    try:
        with _Signals():
            try:
                drive_controller(node, port, stop)
            except Terminated as exc:
                interrupted = str(exc)
                node.finish(port.now(), cc.CTRL_ABORT, f"terminated ({exc})", [])
    finally:
        unwatch()
        port.close()
        summary = node_summary("controller", ctx, node, port, injector, bus_cfg)
        summary["scheduling"] = sched
        summary["interrupted"] = interrupted
        write_node_outputs(out, "controller", summary)
    return summary


def plant_process(ctx: Context, bus_cfg: dict, out: Path, faults: list[str] | None = None,
                  stop: threading.Event | None = None, in_thread: bool = False) -> dict:
    """`ddtrack hil plant`: the simulator on its own bus connection."""
    node = PlantNode(ctx.design, ctx.scenario, ctx.codec, ctx.timing, pose_fix=ctx.pose_fix)
    node.stop = stop
    injector = _injector(ctx, faults, cc.PLANT_TX, cc.SPEED, lambda: open_bus(bus_only(bus_cfg)))
    port = _port(bus_cfg, out, "plant", injector, cc.PLANT_TX, ctx.codec)
    sched = scheduling(ctx)
    interrupted = None
    unwatch = _watch("plant", node)
    try:
        with _Signals():
            try:
                node.run(port)
            except Terminated as exc:
                interrupted = str(exc)
                node.result, node.error = "ABORT", f"terminated ({exc})"
            except LinkError:
                pass  # node.error says why; the summary carries it
    finally:
        unwatch()
        port.close()
        summary = node_summary("plant", ctx, node, port, injector, bus_cfg, in_thread=in_thread)
        summary["scheduling"] = sched
        summary["interrupted"] = interrupted
        write_node_outputs(out, "plant", summary)
    return summary


def _this_cpu() -> int | None:
    """The CPU this thread last ran on (field 39 of /proc/thread-self/stat), None if unknown."""
    try:
        with open("/proc/thread-self/stat", "rb") as f:
            return int(f.read().rsplit(b")", 1)[1].split()[36])
    except (OSError, ValueError, IndexError):
        return None


@contextmanager
def one_cpu(enabled: bool = True):
    """Run this thread, and the threads it starts, on one CPU; yields that CPU or None.

    Under the GIL the plant thread and the controller never run at once, so a second CPU
    buys nothing, while each lockstep handoff becomes a cross-CPU wake-up, which on a
    virtual machine costs ~90 us instead of ~10 us on one CPU (measured here:
    `python -m ddtrack.hil.studies.bench_hil` prints both). Linux affinity is per thread: restored on exit."""
    if not enabled or not hasattr(os, "sched_setaffinity"):
        yield None
        return
    try:
        old = os.sched_getaffinity(0)
        cpu = _this_cpu()
        cpu = cpu if cpu in old else min(old)
        os.sched_setaffinity(0, {cpu})
    except OSError:
        yield None
        return
    try:
        yield cpu
    finally:
        try:
            os.sched_setaffinity(0, old)
        except OSError:
            pass


def run_virtual(ctx: Context, bus_cfg: dict, out: Path, plant_faults=None, controller_faults=None,
                pin_cpu: bool = True) -> dict:
    """Both nodes in this process on a python-can virtual bus; the plant runs in a thread.

    With `pin_cpu` both threads run on one CPU (`one_cpu`); the result's 'cpu' says which."""
    make_controller_node(ctx)  # a controller that cannot be built fails here, not after the plant started
    for f in plant_faults or ():
        parse_fault(f, ctx.codec, cc.PLANT_TX)
    for f in controller_faults or ():
        parse_fault(f, ctx.codec, cc.CTRL_TX)
    cfg = dict(bus_cfg)
    # A virtual bus of its own (two runs in one process must not meet); the logs name the channel as the user did.
    cfg.setdefault("log_channel", cfg.get("channel") or "vcan0")
    cfg["channel"] = f"ddtrack-{os.getpid()}-{time.monotonic_ns()}"
    stop_plant, plant_failed = threading.Event(), threading.Event()
    result: dict = {}
    # Separate codecs: each node owns its saturation counters, as two processes would.
    pctx = replace(ctx, codec=cc.Codec())

    def plant() -> None:
        try:
            result["plant"] = plant_process(pctx, cfg, out, plant_faults, stop=stop_plant, in_thread=True)
        except BaseException as exc:  # re-raised in the main thread
            result["plant_error"] = exc
            plant_failed.set()

    with frozen_gc(), one_cpu(pin_cpu) as cpu:
        th = threading.Thread(target=plant, name="ddtrack-plant", daemon=True)
        th.start()
        controller = None
        try:
            controller = controller_process(ctx, cfg, out, controller_faults, stop=plant_failed)
        finally:
            if controller is None or controller.get("interrupted"):
                stop_plant.set()  # interrupted: the plant stops now, not after its peer timeout
            th.join(timeout=ctx.timing.peer_timeout + 5.0)
            if th.is_alive():
                stop_plant.set()
                th.join(timeout=5.0)
    if "plant_error" in result:
        raise result["plant_error"]
    return {"plant": result.get("plant"), "controller": controller, "cpu": cpu,
            "interrupted": controller.get("interrupted")}


def _node_main(role: str, spec: RunSpec, mode: str, timing_kw: dict, bus_cfg: dict, out: Path,
               faults: list[str], parent: int) -> None:
    """Body of a forked node process: builds its own context from the run's arguments. It dies with the
    process that started it (SIGTERM on its death: the node still writes its log and summary)."""
    _PARENT[:] = [parent]
    die_with_parent(signal.SIGTERM, parent)
    with open(out / f"{role}.console.txt", "w", encoding="utf-8") as console:
        os.dup2(console.fileno(), 1)
        os.dup2(console.fileno(), 2)
    sys.stdout = io.TextIOWrapper(os.fdopen(1, "wb", 0), write_through=True)
    sys.stderr = io.TextIOWrapper(os.fdopen(2, "wb", 0), write_through=True)
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    gc.collect()
    gc.freeze()  # this process only runs the node: nothing made before it needs collecting
    try:
        ctx = build_context(spec, mode, **timing_kw)
        run = plant_process if role == "plant" else controller_process
        s = run(ctx, bus_cfg, out, faults)
        err = exit_error(s, role)
        if err:
            print(f"ddtrack: error: {err}", file=sys.stderr)
        code = 0 if err is None else 2
    except DdtrackError as exc:
        print(f"ddtrack: error: {exc}", file=sys.stderr)
        code = 2
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def start_node(role: str, spec: RunSpec, mode: str, timing_kw: dict, bus_cfg: dict, out: Path,
               faults: list[str] | None = None) -> multiprocessing.process.BaseProcess:
    """Start one node as a separate process (forked: nothing is imported again, so it starts in
    milliseconds, which matters inside the VM where importing numpy alone takes tens of seconds)."""
    p = multiprocessing.get_context("fork").Process(
        target=_node_main, args=(role, spec, mode, timing_kw, bus_cfg, out, list(faults or ()), os.getpid()),
        name=f"ddtrack-hil-{role}", daemon=False)
    p.start()
    return p


def stop_process(p, timeout: float = 5.0) -> None:
    """End a node process we started: SIGTERM (it writes its log and summary), then SIGKILL."""
    if p.is_alive():
        try:
            os.kill(p.pid, signal.SIGCONT)  # a stopped process cannot handle SIGTERM
        except ProcessLookupError:
            pass
        p.terminate()
        p.join(timeout)
    if p.is_alive():
        p.kill()
        p.join(timeout)


def run_processes(ctx: Context, bus_cfg: dict, timing_kw: dict, out: Path, plant_faults, controller_faults,
                  timeout: float) -> dict:
    """Plant and controller as two processes (socketcan and any other interface that links processes)."""
    make_controller_node(ctx)  # fail before forking if the controller cannot be built ...
    open_bus(bus_only(bus_cfg)).shutdown()  # ... or the bus cannot be opened
    procs = {}
    interrupted = None
    try:
        with _Signals():
            try:
                for role, faults in (("controller", controller_faults), ("plant", plant_faults)):
                    procs[role] = start_node(role, ctx.spec, ctx.timing.mode, timing_kw, bus_cfg, out, faults)
                deadline = time.monotonic() + timeout
                for p in procs.values():
                    p.join(max(0.1, deadline - time.monotonic()))
            except Terminated as exc:
                interrupted = str(exc)
    finally:
        grace = 60.0 if os.environ.get(IN_VM_ENV) == "1" else 10.0  # software emulation writes slowly
        for p in procs.values():
            stop_process(p, grace)  # SIGTERM: each writes its log and summary
    res = {"interrupted": interrupted}
    for role, p in procs.items():
        path = out / f"{role}.json"
        res[role] = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None
        res[f"{role}_exitcode"] = p.exitcode
        if p.exitcode != 0:
            res[f"{role}_console"] = (out / f"{role}.console.txt").read_text(encoding="utf-8",
                                                                            errors="replace")[-2000:]
    return res


def inprocess_reference(ctx: Context):
    """The same scenario in this process, with the CAN signal quantization as links."""
    q = cc.Codec()
    arith = "fixed" if ctx.spec.arith == "c" else ctx.spec.arith
    return run_case(ctx.design, ctx.scenario, ctx.spec.controller, arith,
                    meas_link=lambda m: q.quantize_measurement(m, ctx.pose_fix), volt_link=q.quantize_voltages)


# -- replay -----------------------------------------------------------------------------------------------------

def read_log(path: Path) -> tuple[list[can.Message], list]:
    """Frames of a log (candump `.log`, `.asc` or `.blf`, by extension, through python-can's readers) and
    what could not be read: candump line numbers that do not parse (a killed node's torn last line), or for
    ASC / BLF the reader's error at the point where it stopped."""
    path = Path(path)
    if path.suffix not in LOG_FORMATS:
        raise ParamError("LOG", str(path), f"the format must be one of {', '.join(LOG_FORMATS)} (by extension)")
    msgs, bad = [], []
    if path.suffix != ".log":
        try:
            with can.LogReader(str(path)) as reader:
                for m in reader:
                    msgs.append(m)
        except OSError as exc:
            if not msgs and not path.is_file():
                raise ParamError("LOG", str(path), exc.strerror or str(exc)) from None
            bad.append(f"after frame {len(msgs)}: {exc}")
        except Exception as exc:  # a truncated BLF / ASC: what was read is kept
            bad.append(f"after frame {len(msgs)}: {type(exc).__name__}: {exc}")
        return msgs, bad
    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except OSError as exc:
        raise ParamError("LOG", str(path), exc.strerror or str(exc)) from None
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            msgs.extend(can.CanutilsLogReader(io.StringIO(line + "\n")))
        except (ValueError, IndexError):
            bad.append(i)
    return msgs, bad


def log_role(msgs, codec: cc.Codec) -> str:
    """Whose log: 'controller' or 'plant' (the node that sent frames of its own IDs), else 'bus' (a capture
    by a third party: every frame received)."""
    ctrl = {codec.specs[n].frame_id for n in cc.CTRL_TX}
    plant = {codec.specs[n].frame_id for n in cc.PLANT_TX}
    tx = {m.arbitration_id for m in msgs if not m.is_rx}
    return "controller" if tx & ctrl else "plant" if tx & plant else "bus"


def _rel_us(msgs) -> list[int]:
    """Each frame's time in whole microseconds after the log's first frame (formats store the offset apart)."""
    t0 = msgs[0].timestamp
    return [round((m.timestamp - t0) * 1e6) for m in msgs]


def replay(ctx: Context, log: Path, controller_faults=()) -> dict:
    """Run a fresh controller on a recorded log and compare its commands with the recorded ones.

    A controller log holds the controller's input exactly: the frames it received, stamped with the time it
    took them (one stamp per step), and every step that decided anything (it sent a frame). The replay runs
    the same steps at the same times (whole microseconds after the first frame, so ASC and BLF files replay
    as the candump log does), and passes the commands through the same count-based fault script
    (`controller_faults`) the run had. Exact whatever happened in the run.

    A plant log or a capture of the bus does not hold the controller's receive times: the plant's frames are
    fed at their own time stamps, one step each, with the timers run in between (`exact` False: it reproduces
    the run when no timer of the controller decided anything, e.g. a lockstep run without stalls)."""
    msgs, bad = read_log(log)
    codec = ctx.codec
    if not msgs:
        raise ParamError("LOG", str(log), "holds no frames")
    role = log_role(msgs, codec)
    vid = codec.specs[cc.VOLTAGE].frame_id
    plant_ids = {codec.specs[n].frame_id for n in cc.PLANT_TX}
    node = make_controller_node(ctx)
    specs = [parse_fault(f, codec, cc.CTRL_TX) for f in controller_faults or ()]
    clock = [0.0]
    inj = FaultInjector(specs, codec, cc.VOLTAGE, None, clock=lambda: clock[0]) if specs else None
    produced: list[bytes] = []

    def take(frames, t):
        clock[0] = t
        for fid, data in frames:
            if inj is None:
                if fid == vid:
                    produced.append(data)
                continue
            for m in inj.on_tx(can.Message(arbitration_id=fid, data=data, is_extended_id=False)):
                if m.arbitration_id == vid:
                    produced.append(bytes(m.data))

    def release(t):
        if inj is not None:
            produced.extend(bytes(m.data) for m in inj.due(t) if m.arbitration_id == vid)

    us = _rel_us(msgs)
    if role == "controller":
        recorded = [bytes(m.data) for m in msgs if m.arbitration_id == vid and not m.is_rx]
        fed = 0
        started = False
        for u, group in itertools.groupby(zip(us, msgs), key=lambda x: x[0]):
            t = u / 1e6
            rx = [m for _, m in group if m.is_rx]
            if not started:
                take(node.start(t), t)
                started = True
                if not rx:
                    release(t)
                    continue
            if node.finished:
                break
            fed += len(rx)
            take(node.step(rx, t) if rx else node.poll(t), t)
            release(t)
        exact = True
    else:
        recorded = [bytes(m.data) for m in msgs if m.arbitration_id == vid and (m.is_rx or role == "bus")]
        feed = [(u, m) for u, m in zip(us, msgs) if m.arbitration_id in plant_ids and (not m.is_rx or role == "bus")]
        if not feed:
            raise ParamError("LOG", str(log), "has no frames from the plant")
        fed = len(feed)
        take(node.start(feed[0][0] / 1e6), feed[0][0] / 1e6)
        for u, m in feed:
            t = u / 1e6
            while not node.finished and node.next_wakeup() < t:
                w = node.next_wakeup()
                take(node.poll(w), w)
            if node.finished:
                break
            take(node.step([m], t), t)
        end = feed[-1][0] / 1e6 + ctx.timing.peer_timeout + ctx.timing.done_grace + 1.0
        while not node.finished and node.next_wakeup() <= end:
            w = node.next_wakeup()
            take(node.poll(w), w)
        exact = False
    first_diff = next((i for i, (a, b) in enumerate(zip(produced, recorded)) if a != b), None)
    if first_diff is None and len(produced) != len(recorded) and recorded:
        first_diff = min(len(produced), len(recorded))
    return {"log": str(log), "log_role": role, "exact": exact, "frames": len(msgs), "frames_fed": fed,
            "plant_frames_fed": fed, "broken_lines": bad, "commands_replayed": len(produced),
            "commands_recorded": len(recorded), "identical": bool(recorded) and first_diff is None,
            "first_difference": first_diff, "controller": node.summary()}


def decisions(node_summary: dict) -> list[tuple]:
    """The controller's safety decisions of a run, as a replay must reproduce them."""
    return [(e["event"], e["k"], e.get("reason")) for e in node_summary["events"]
            if e["event"] in ("RUN", "FAULT", "RECOVER")]


def run_timeout(ctx: Context) -> float:
    t = ctx.timing
    per = t.period * 1.5 if t.mode == REALTIME else 0.01
    return t.start_timeout + ctx.scenario.n_steps * per + 4 * t.peer_timeout + 30.0


def _safe_episodes(plant: dict) -> list[dict]:
    """The plant's SAFE episodes: first step, length in periods (to its RECOVER, or to the end)."""
    eps, cur = [], None
    for e in plant["events"]:
        if e["event"] == "SAFE":
            cur = {"start_k": e["k"], "end_k": None}
            eps.append(cur)
        elif e["event"] == "RECOVER" and cur is not None:
            cur["end_k"] = e["k"]
            cur = None
    for ep in eps:
        ep["periods"] = (plant["steps"] if ep["end_k"] is None else ep["end_k"]) - ep["start_k"]
    return eps


def degradation(plant: dict | None, controller: dict | None) -> dict:
    """What went wrong in a run that may still have ended DONE: FAULT and SAFE episodes, missed deadlines, a
    latched FAULT and its cause. `line` says it in one line; `degraded` is what makes `hil run` exit 3."""
    parts, d = [], {"fault_episodes": 0, "safe_episodes": 0, "missed_deadlines": 0, "latched_fault": None}
    c = (controller or {}).get("node")
    p = (plant or {}).get("node")
    if c:
        eps = c.get("fault_episodes", [])
        d["fault_episodes"] = len(eps)
        if eps:
            longest = max((e["duration_ms"] or 0.0) for e in eps)
            parts.append(f"{len(eps)} FAULT episode{'s' * (len(eps) != 1)} (longest {longest:.0f} ms, first at "
                         f"step {eps[0]['start_k']}: {eps[0]['trigger']})")
        lat = c.get("latched_fault")
        if lat:
            kept = sorted(lat["kept_by"].items(), key=lambda kv: -kv[1])
            cause = lat["trigger"] + (f"; kept by {', '.join(f'{n} x {r}' for r, n in kept[:3])}" if kept else "")
            d["latched_fault"] = {"from_k": lat["start_k"], "cause": cause}
            parts.append(f"FAULT LATCHED from step {lat['start_k']} to the end ({c['zero_commands']} zero commands): "
                         f"{cause}")
    if p:
        eps = _safe_episodes(p)
        d["safe_episodes"] = len(eps)
        if eps:
            parts.append(f"{len(eps)} SAFE episode{'s' * (len(eps) != 1)} (longest {max(e['periods'] for e in eps)} "
                         f"periods, first at step {eps[0]['start_k']})")
        t = p["timing"]
        miss = t.get("missed_deadlines", t.get("command_deadline_misses", 0))
        d["missed_deadlines"] = miss
        if miss:
            stall = f", longest stall {t['longest_stall_ms']:.0f} ms" if "longest_stall_ms" in t else ""
            parts.append(f"{miss} missed deadline{'s' * (miss != 1)} of {p['steps']} periods (longest run "
                         f"{t['max_consecutive_command_misses']}, first at step {t.get('first_missed_k')}{stall})")
    d["degraded"] = bool(parts)
    d["line"] = ("DEGRADED: " + "; ".join(parts)) if parts else "CLEAN: no FAULT, no SAFE, no missed deadline"
    return d


def exit_error(summary: dict | None, role: str) -> str | None:
    if summary is None:
        return f"the {role} wrote no summary"
    node = summary["node"]
    if node.get("result") != "DONE":
        return f"{role}: {node.get('error') or node.get('result') or 'did not finish'}"
    return None


__all__ = ["Context", "DdtrackError", "LOCKSTEP", "REALTIME", "RunSpec", "build_context", "bus_config",
           "controller_process", "plant_process", "replay", "run_processes", "run_virtual"]
