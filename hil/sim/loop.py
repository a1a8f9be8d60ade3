"""The closed loop, split where the CAN link splits it.

`ControllerSide` is what the MCU does each period (reference generator plus
wheel-speed controller); `PlantSide` is the simulator (plant, measurement noise,
the record the metrics are computed from). `run_case` connects them directly;
the CAN runners connect the same two objects through frames.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Callable

import numpy as np
from ddtrack.codegen.config import RobotConfig
from ddtrack.codegen.errors import ParamError
from ddtrack.firmware import CONTROLLER_KINDS, Measurement, Pose, Voltages
from ddtrack.firmware.outer import wrap_pi
from ddtrack.firmware.params import (
    ESTIMATOR_EXTERNAL,
    ESTIMATOR_ODOMETRY,
    FirmwareParams,
)
from ddtrack.firmware.tracker import Tracker
from ddtrack.hil.sim import metrics
from ddtrack.hil.sim.plant import Plant
from ddtrack.hil.sim.scenarios import Scenario

if TYPE_CHECKING:  # the loop needs only .firmware and .config; importing the design tooling costs seconds
    from ddtrack.codegen.design import Design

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


class ControllerSide:
    """Firmware for one run: the scenario's desired poses fed to a `Tracker`."""

    def __init__(self, design: Design, scenario: Scenario, controller: str, arith: str = "float",
                 flc_path: str = "exact", tracker: Tracker | None = None) -> None:
        self.scenario = scenario
        # `tracker`: another implementation with Tracker's API (e.g. ddtrack.codegen.cbuild.bindings.CTracker, the C firmware)
        if tracker is None:
            kind, outer, estimator = split_controller(controller)
            tracker = Tracker(firmware_for(design.firmware, estimator), kind, arith, flc_path, outer=outer)
        self.tracker = tracker
        self._zd_now = Pose()
        self._zd_next = Pose()
        self._zd = scenario.zd.tolist()  # plain floats: cheaper per step than indexing numpy
        self.tracker.set_pose(*scenario.start)  # odometry starts from the known start pose

    def reset(self) -> None:
        self.tracker.reset()
        self.tracker.set_pose(*self.scenario.start)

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

    def __init__(self, design: Design, scenario: Scenario, robot: RobotConfig | None = None) -> None:
        cfg = design.config
        self.scenario = scenario
        # `robot`: a plant that differs from the one the controllers were designed for (robustness sweep).
        self.plant = Plant(robot or cfg.robot, scenario.ts, scenario.substeps, scenario.load)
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


@dataclass
class CaseResult:
    controller: str
    arith: str
    scenario: Scenario
    record: Record
    metrics: metrics.Metrics


def run_case(design: Design, scenario: Scenario, controller: str, arith: str = "float", *,
             meas_link: MeasLink | None = None, volt_link: VoltLink | None = None,
             flc_path: str = "exact", robot: RobotConfig | None = None,
             observer: Callable[[int, ControllerSide], None] | None = None,
             tracker: Tracker | None = None) -> CaseResult:
    """One closed-loop run in this process (`robot`: plant parameters other than the design's;
    `observer(k, controller_side)` after each firmware step, e.g. to log the outer loop's estimate;
    `tracker`: see ControllerSide)."""
    ctl = ControllerSide(design, scenario, controller, arith, flc_path, tracker)
    sim = PlantSide(design, scenario, robot)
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
    return CaseResult(controller=controller, arith=arith, scenario=scenario, record=sim.record, metrics=sim.metrics())
