"""The closed loop, split where the CAN link splits it.

`ControllerSide` is what the MCU does each period (reference generator plus
wheel-speed controller); `PlantSide` is the simulator (plant, measurement noise,
the record the metrics are computed from). `run_case` connects them directly;
the CAN runners connect the same two objects through frames.
"""
from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from ddtrack.codegen.cbuild import C_ARITHMETICS
from ddtrack.codegen.config import RobotConfig
from ddtrack.codegen.errors import ParamError
from ddtrack.firmware import CONTROLLER_KINDS, Measurement, Pose, Voltages
from ddtrack.firmware.signals import PoseQ
from ddtrack.firmware.outer import wrap_pi
from ddtrack.firmware.params import (
    ESTIMATOR_EXTERNAL,
    ESTIMATOR_ODOMETRY,
    FirmwareParams,
)
from ddtrack.firmware.tracker import Tracker
from ddtrack.hil.sim import cplant, metrics
from ddtrack.hil.sim.plant import Plant
from ddtrack.hil.sim.scenarios import Scenario

if TYPE_CHECKING:  # the loop needs only .firmware and .config; importing the design tooling costs seconds
    from ddtrack.codegen.design import Design

# The loop's arithmetics: ddtrack.codegen.cbuild.SIM_ARITHMETICS; C_ARITHMETICS: the C firmware's ddt_tracker_step
# each period (c_tracker below).

# A link maps what one side sends to what the other receives (e.g. CAN signal
# quantization); identity in a plain in-process run.
MeasLink = Callable[[Measurement], None]
VoltLink = Callable[[Voltages], None]


# Every controller name any command accepts (simulate, reproduce --beyond, hil, sweep, fixed --compare):
# the paper's three and the LQI, each alone or with the outer pose loop on the parameter file's estimate,
# the external fix (+ext) or odometry (+odo).
POSE_SUFFIXES = ("", "+pose", "+pose+ext", "+pose+odo")
CONTROLLER_CHOICES = tuple(k + m for k in CONTROLLER_KINDS for m in POSE_SUFFIXES)


def split_controller(name: str) -> tuple[str, bool, int | None]:
    """'lqi+pose+ext' -> ('lqi', True, ESTIMATOR_EXTERNAL): inner kind, outer loop on, pose estimate.

    '+pose' adds the outer loop with the parameter file's estimator, '+pose+ext' / '+pose+odo'
    force the external / odometry estimate. Plain 'lqr', 'pid', 'flc', 'lqi' have no outer loop.
    """
    kind, *mods = name.split("+")
    ok = kind in CONTROLLER_KINDS and mods in ([], ["pose"], ["pose", "ext"], ["pose", "odo"])
    if not ok:
        raise ParamError("controller", name, f"must be one of {', '.join(CONTROLLER_KINDS)}, optionally followed by "
                                             "'+pose', '+pose+ext' or '+pose+odo'")
    estimator = None if len(mods) < 2 else (ESTIMATOR_EXTERNAL if mods[1] == "ext" else ESTIMATOR_ODOMETRY)
    return kind, bool(mods), estimator


def firmware_for(params: FirmwareParams, estimator: int | None) -> FirmwareParams:
    """The firmware parameters with the outer loop's estimator forced (None: as designed)."""
    if estimator is None or params.outer is None:
        return params
    return replace(params, outer=replace(params.outer, estimator=estimator))


_C_LIBS: dict[tuple[str, str], object] = {}


def c_tracker(params: FirmwareParams, controller: str, arith: str, flc_path: str = "exact"):
    """The C top level `ddt_tracker_step` behind Tracker's API (bindings.CTopTracker), for `arith` in
    C_ARITHMETICS; the host library and the Cortex-M ELFs are built once (cached by content)."""
    from ddtrack.codegen import cgen
    from ddtrack.codegen.cbuild import build as cbuild
    from ddtrack.codegen.cbuild import pil
    from ddtrack.codegen.cbuild.bindings import CTopTracker
    from ddtrack.codegen.errors import DdtrackError

    if arith not in C_ARITHMETICS:
        raise ParamError("--arith", arith, f"must be one of {', '.join(C_ARITHMETICS)}")
    kind, outer, estimator = split_controller(controller)
    try:
        if arith == "c":
            key = (arith, cgen.provenance(params))
            if key not in _C_LIBS:
                _C_LIBS[key] = cbuild.load(params, sanitize="")  # as the MCU build: no sanitizer
            lib = _C_LIBS[key]
        else:  # a fresh emulated core per run: its counters are this run's
            lib = pil.load(params, arith.removeprefix("pil-"))
        return CTopTracker(lib, firmware_for(params, estimator), kind, flc_path, outer=outer)
    except (DdtrackError, OSError) as exc:
        raise ParamError("--arith", arith, f"the C firmware cannot be built or loaded here ({exc})") from None


class ControllerSide:
    """Firmware for one run: the scenario's desired poses fed to a `Tracker`."""

    def __init__(self, design: Design, scenario: Scenario, controller: str, arith: str = "float",
                 flc_path: str = "exact", tracker: Tracker | None = None) -> None:
        self.scenario = scenario
        # `tracker`: another implementation with Tracker's API (e.g. ddtrack.codegen.cbuild.bindings.CTracker, the C firmware)
        if tracker is None and arith in C_ARITHMETICS:
            tracker = c_tracker(design.firmware, controller, arith, flc_path)
        elif tracker is None:
            kind, outer, estimator = split_controller(controller)
            tracker = Tracker(firmware_for(design.firmware, estimator), kind, arith, flc_path, outer=outer)
        self.tracker = tracker
        self._zd_now = Pose()
        self._zd_next = Pose()
        self.tracker.set_pose(*scenario.start)  # odometry starts from the known start pose

    def reset(self) -> None:
        self.tracker.reset()
        self.tracker.set_pose(*self.scenario.start)

    @functools.cached_property
    def _zd(self) -> list[list[float]]:
        """The desired poses as plain floats (cheaper per step than indexing numpy), made on first use:
        the C plant's fast paths read the scenario's array directly."""
        return self.scenario.zd.tolist()

    def step(self, k: int, meas: Measurement) -> Voltages:
        zd = self._zd
        self._zd_now.set(*zd[k])
        self._zd_next.set(*zd[k + 1])
        return self.tracker.step(meas, self._zd_now, self._zd_next)


@dataclass
class Record:
    """Per-sample log, k = 0..N-1, sampled before U(k) is applied."""

    n: int
    pose: np.ndarray = field(init=False)
    wheel: np.ndarray = field(init=False)  # true w_r, w_l
    wheel_ref: np.ndarray = field(init=False)
    torque: np.ndarray = field(init=False)
    volt: np.ndarray = field(init=False)  # as applied (after plant saturation)

    def __post_init__(self) -> None:
        for name in ("wheel", "wheel_ref", "torque", "volt"):
            setattr(self, name, np.zeros((self.n, 2)))
        self.pose = np.zeros((self.n, 3))


def fill_measurement(m: Measurement, true_wi, noise, true_pose, pose_noise) -> Measurement:
    """The measurement of one sample: true (w_r, w_l, i_r, i_l) + noise; with `pose_noise`, the
    external fix: true pose + noise, heading wrapped as a localization system reports it."""
    m.w_r = float(true_wi[0] + noise[0])
    m.w_l = float(true_wi[1] + noise[1])
    m.i_r = float(true_wi[2] + noise[2])
    m.i_l = float(true_wi[3] + noise[3])
    if pose_noise is not None:
        m.x = float(true_pose[0] + pose_noise[0])
        m.y = float(true_pose[1] + pose_noise[1])
        m.theta = wrap_pi(float(true_pose[2] + pose_noise[2]))
        m.has_pose = True
    return m


class PlantSide:
    """Simulator for one run: voltages in, noisy measurements out, true pose logged."""

    def __init__(self, design: Design, scenario: Scenario, robot: RobotConfig | None = None,
                 plant: str = "auto") -> None:
        cfg = design.config
        self.scenario = scenario
        # `robot`: a plant that differs from the one the controllers were designed for (robustness sweep).
        # `plant`: 'c' (compiled, hil/sim/cplant.py), 'python' (plant.py) or 'auto' (C when it can be had).
        kind = cplant.choose(plant, scenario.load)
        self.plant = (cplant.CPlant if kind == "c" else Plant)(robot or cfg.robot, scenario.ts, scenario.substeps,
                                                                scenario.load)
        self.u_max = cfg.control.u_max
        self.plant.reset(*scenario.start)
        self.meas = Measurement()
        self.record = Record(scenario.n_steps)
        self.k = 0

    def measure(self) -> Measurement:
        """Sample k: log the true state, return the noisy measurement."""
        p, k, rec = self.plant, self.k, self.record
        rec.pose[k] = (p.x, p.y, p.theta)
        rec.wheel[k] = (p.w_r, p.w_l)
        rec.torque[k] = p.torques()
        pn = self.scenario.pose_noise
        return fill_measurement(self.meas, (p.w_r, p.w_l, p.i_r, p.i_l), self.scenario.noise[k],
                                (p.x, p.y, p.theta), None if pn is None else pn[k])

    def apply(self, v_r: float, v_l: float) -> None:
        """Hold (v_r, v_l) over period k and advance to k+1."""
        self.plant.step(v_r, v_l)
        self.record.volt[self.k] = (self.plant.v_r, self.plant.v_l)
        self.k += 1

    def metrics(self) -> metrics.Metrics:
        n = self.k
        rec = self.record
        return metrics.compute(rec.pose[:n], self.scenario.zd[:n], rec.torque[:n], self.scenario.ts)

    def verdict(self, wheel_ref: np.ndarray | None = None) -> metrics.Verdict:
        """OK / SATURATED / CANNOT FOLLOW / DIVERGED of the samples so far, against the firmware's
        wheel-speed reference (`record.wheel_ref`, filled by run_case) or, where this side does not
        see it (the CAN plant node), `wheel_ref`: the path's feedforward (scenarios.feedforward)."""
        n, rec, robot = self.k, self.record, self.plant.robot
        ref = rec.wheel_ref if wheel_ref is None else wheel_ref
        return metrics.verdict(rec.pose[:n], rec.wheel[:n], ref[:n], rec.volt[:n],
                               metrics.supply_limit(robot, self.u_max), metrics.reachable_speed(robot, self.u_max))


@dataclass
class CaseResult:
    controller: str
    arith: str
    scenario: Scenario
    record: Record = field(repr=False)  # per-sample arrays: the repr stays one readable line
    metrics: metrics.Metrics
    verdict: metrics.Verdict | None = None


def run_case(design: Design, scenario: Scenario, controller: str, arith: str = "float", *,
             meas_link: MeasLink | None = None, volt_link: VoltLink | None = None,
             flc_path: str = "exact", robot: RobotConfig | None = None,
             observer: Callable[[int, ControllerSide], None] | None = None,
             tracker: Tracker | None = None, plant: str = "auto") -> CaseResult:
    """One closed-loop run in this process (`robot`: plant parameters other than the design's;
    `observer(k, controller_side)` after each firmware step, e.g. to log the outer loop's estimate;
    `tracker`: see ControllerSide; `plant`: see PlantSide). Without links and observer, a C plant is
    stepped by one C call a period that also logs and measures; with the C firmware's top level
    (`CTopTracker`, unless its estimator takes the external fix) the whole run is one C call. Every
    path gives the same numbers to the last bit (tests/test_plant.py)."""
    ctl = ControllerSide(design, scenario, controller, arith, flc_path, tracker)
    sim = PlantSide(design, scenario, robot, plant)
    if isinstance(sim.plant, cplant.CPlant) and meas_link is None and volt_link is None and observer is None:
        if arith == "c" and _is_c_top(ctl.tracker) and not _uses_fix(ctl.tracker):  # PIL steps run on the emulator
            _run_c_both(ctl, sim)
        elif type(ctl.tracker) is Tracker and ctl.tracker.arith == "fixed" and not _uses_fix(ctl.tracker):
            _run_c_plant_q(ctl, sim)
        else:
            _run_c_plant(ctl, sim)
    else:
        wheel_ref = sim.record.wheel_ref
        ref = ctl.tracker.ref
        for k in range(scenario.n_steps):
            meas = sim.measure()
            if meas_link is not None:
                meas_link(meas)
            out = ctl.step(k, meas)
            if observer is not None:
                observer(k, ctl)
            wheel_ref[k] = (ref.w_r, ref.w_l)
            if volt_link is not None:
                volt_link(out)
            sim.apply(out.v_r, out.v_l)
    return CaseResult(controller=controller, arith=arith, scenario=scenario, record=sim.record, metrics=sim.metrics(),
                      verdict=sim.verdict())


def _is_c_top(tracker) -> bool:
    from ddtrack.codegen.cbuild.bindings import CTopTracker  # only when a C plant runs: ctypes records

    return isinstance(tracker, CTopTracker)


def _uses_fix(tracker) -> bool:
    return tracker.estimator is not None and bool(getattr(tracker.estimator, "external", False))


def _recorder(sim: PlantSide) -> cplant.Recorder:
    sc, rec = sim.scenario, sim.record
    return cplant.Recorder(sim.plant, sc.n_steps, sc.noise, sc.pose_noise, rec.pose, rec.wheel, rec.torque,
                           rec.volt, rec.wheel_ref)


def _run_c_plant(ctl: ControllerSide, sim: PlantSide) -> None:
    """The Python firmware on the C plant: per period one firmware step and one C call; the measurement
    record the firmware reads is the C plant's (a CMeas, Measurement's fields in C memory)."""
    sc = sim.scenario
    cr = _recorder(sim)
    sim.plant.lib.ddp_sample(cr.ref, 0)
    period, arg = cr.period, cr.arg
    cr.r.k = 0
    m = cr.r.meas
    tracker = ctl.tracker
    step, ref = tracker.step, tracker.ref
    zd = list(map(Pose, *sim.scenario.zd.T.tolist()))  # N+1 records made once: no per-step copies
    for z0, z1 in zip(zd, zd[1:]):
        out = step(m, z0, z1)
        period(arg, out.v_r, out.v_l, ref.w_r, ref.w_l)
    sim.k = sc.n_steps


def _run_c_plant_q(ctl: ControllerSide, sim: PlantSide) -> None:
    """firmware_py's fixed point on the C plant, integers across the boundary as in `_run_c_both`: the
    desired poses quantized once, then per period `Tracker.step_q` and one C call that dequantizes its
    volts and reference and quantizes the next measurement (the conversions of firmware_py/fixed.py,
    bit for bit; tests/test_plant.py compares the paths)."""
    from ddtrack.firmware import fixed as fx

    tr, sc = ctl.tracker, sim.scenario
    cq = tr.ctl.q  # every controller reads the shared speed, current and volt formats (PID and FLC: no currents)
    xs, ys, ths = (c.tolist() for c in _quantize_pose_columns(sc.zd, tr.refgen.q.pos_frac, fx))
    cr = _recorder(sim)
    r, pr, dll = cr.r, cr.ref, sim.plant.lib
    r.frac[:] = (cq.speed_frac, getattr(cq, "current_frac", cq.speed_frac), cq.volt_frac)
    dll.ddp_sample(pr, 0)
    dll.ddp_quantize_meas(pr, _field_address(r, "meas_q"), _field_address(r, "frac"))
    r.k = 0
    m, period_q, arg, ref = r.meas_q, cr.period_q, cr.arg, tr.ref_q
    z0, z1 = PoseQ(xs[0], ys[0], ths[0]), PoseQ()  # Z_d(k) and Z_d(k+1), as the MCU's receive buffers
    if tr.law is None:  # Tracker.step_q without the outer loop is refgen, then controller: one call fewer
        ref_step, ctl_step = tr.refgen.step_q, tr.ctl.step_q
        for x, y, th in zip(xs[1:], ys[1:], ths[1:]):
            z1.x, z1.y, z1.theta = x, y, th
            out = ctl_step(m, ref_step(z0, z1))
            period_q(arg, out.v_r, out.v_l, ref.w_r, ref.w_l)
            z0, z1 = z1, z0
    else:
        step = tr.step_q
        for x, y, th in zip(xs[1:], ys[1:], ths[1:]):
            z1.x, z1.y, z1.theta = x, y, th
            out = step(m, None, z0, z1)
            period_q(arg, out.v_r, out.v_l, ref.w_r, ref.w_l)
            z0, z1 = z1, z0
    sim.k = sc.n_steps


def _field_address(struct, name: str) -> int:
    """The address of field `name` of the ctypes Structure `struct`."""
    import ctypes

    return ctypes.addressof(struct) + getattr(type(struct), name).offset


def _run_c_both(ctl: ControllerSide, sim: PlantSide) -> None:
    """The C firmware (c_export, fixed point) on the C plant, the whole run in one C call: the desired
    poses quantized once, then per period `ddt_tracker_step` and the plant, which applies its integer
    volts and quantizes the measurement into its integer record as CTopTracker.step's boundary does."""
    import ctypes
    from ctypes import byref, c_int32

    from ddtrack.codegen.cbuild.bindings import PoseQ_
    from ddtrack.firmware import fixed as fx

    tr, sc = ctl.tracker, sim.scenario
    q = tr.q.lqr  # the speed, current and volt formats every controller shares
    frac = (c_int32 * 3)(q.speed_frac, q.current_frac, q.volt_frac)
    zq = _quantize_poses(sc.zd, tr.q.refgen.pos_frac, PoseQ_, fx)
    cr = _recorder(sim)
    sref = byref(tr.s)
    fw = ctypes.cast(tr.lib.dll.ddt_tracker_step, ctypes.c_void_p)
    sim.plant.lib.ddp_run_fw(cr.ref, fw, sref, tr.lib.tracker_ref(sref), zq, ctypes.sizeof(PoseQ_), byref(tr._m),
                             frac)
    tr._refs_out()
    sim.k = sc.n_steps


def _quantize_pose_columns(zd: np.ndarray, frac: int, fx) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """fixed.quantize_pose on every row of zd: the columns x, y (int64) and theta (binary angle, 0 ..
    2**32 - 1, int64); vectorized where it is exact (finite, inside the position limit, |theta| < 2^20
    rad: ldexp and floor are exact on doubles), else row by row."""
    with np.errstate(over="ignore", invalid="ignore"):  # a pose out of range takes the row-by-row way
        xy = np.ldexp(zd[:, :2], frac)
        exact = bool(np.all(np.isfinite(zd)) and np.abs(xy).max() < fx.POS_LIMIT and np.abs(zd[:, 2]).max() < 2.0**20)
    if exact:
        n = np.floor(xy)
        n += (xy - n) >= 0.5
        bam = zd[:, 2] * fx.BAM_PER_RAD
        b = np.floor(bam)
        b += (bam - b) >= 0.5
        return n[:, 0].astype(np.int64), n[:, 1].astype(np.int64), b.astype(np.int64) & 0xFFFFFFFF
    rows = [fx.quantize_pose(PoseQ(), x, y, th, frac) for x, y, th in zd.tolist()]
    return tuple(np.array([getattr(p, f) for p in rows], dtype=np.int64) for f in ("x", "y", "theta"))


def _quantize_poses(zd: np.ndarray, frac: int, pose_t, fx):
    """`_quantize_pose_columns` into a ctypes array of `pose_t` (the C firmware's records)."""
    import ctypes

    out = (pose_t * len(zd))()
    dt = np.dtype({"names": ["x", "y", "theta"], "formats": ["<i8", "<i8", "<u4"],
                   "offsets": [pose_t.x.offset, pose_t.y.offset, pose_t.theta.offset], "itemsize": ctypes.sizeof(pose_t)})
    view = np.frombuffer(out, dtype=dt)
    view["x"], view["y"], view["theta"] = _quantize_pose_columns(zd, frac, fx)
    return out
