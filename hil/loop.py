"""The closed loop, split where the CAN link splits it.

`ControllerSide` is what the MCU does each period (reference generator plus
wheel-speed controller); `PlantSide` is the simulator (plant, measurement noise,
the record the metrics are computed from). `run_case` connects them directly;
the CAN runners connect the same two objects through frames.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from firmware_py import Measurement, Pose, Voltages
from firmware_py.tracker import Tracker

from . import metrics
from .plant import Plant
from .scenarios import Scenario

if TYPE_CHECKING:  # the loop needs only .firmware and .config; importing the design tooling costs seconds
    from codegen.design import Design

# A link maps what one side sends to what the other receives (e.g. CAN signal
# quantization); identity in a plain in-process run.
MeasLink = Callable[[Measurement], None]
VoltLink = Callable[[Voltages], None]


class ControllerSide:
    """Firmware for one run: the scenario's desired poses fed to a `Tracker`."""

    def __init__(self, design: Design, scenario: Scenario, controller: str, arith: str = "float") -> None:
        self.scenario = scenario
        self.tracker = Tracker(design.firmware, controller, arith)
        self._zd_now = Pose()
        self._zd_next = Pose()

    def reset(self) -> None:
        self.tracker.reset()

    def step(self, k: int, meas: Measurement) -> Voltages:
        zd = self.scenario.zd
        self._zd_now.set(float(zd[k, 0]), float(zd[k, 1]), float(zd[k, 2]))
        self._zd_next.set(float(zd[k + 1, 0]), float(zd[k + 1, 1]), float(zd[k + 1, 2]))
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


class PlantSide:
    """Simulator for one run: voltages in, noisy measurements out, true pose logged."""

    def __init__(self, design: Design, scenario: Scenario) -> None:
        cfg = design.config
        self.scenario = scenario
        self.plant = Plant(cfg.robot, scenario.ts, scenario.substeps, scenario.load)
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
        nz = self.scenario.noise[k]
        m = self.meas
        m.w_r = p.w_r + nz[0]
        m.w_l = p.w_l + nz[1]
        m.i_r = p.i_r + nz[2]
        m.i_l = p.i_l + nz[3]
        return m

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
             meas_link: MeasLink | None = None, volt_link: VoltLink | None = None) -> CaseResult:
    """One closed-loop run in this process."""
    ctl = ControllerSide(design, scenario, controller, arith)
    sim = PlantSide(design, scenario)
    wheel_ref = sim.record.wheel_ref
    ref = ctl.tracker.ref
    for k in range(scenario.n_steps):
        meas = sim.measure()
        if meas_link is not None:
            meas_link(meas)
        out = ctl.step(k, meas)
        wheel_ref[k] = (ref.w_r, ref.w_l)
        if volt_link is not None:
            volt_link(out)
        sim.apply(out.v_r, out.v_l)
    return CaseResult(controller=controller, arith=arith, scenario=scenario, record=sim.record, metrics=sim.metrics())
