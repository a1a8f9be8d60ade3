"""The firmware's top level for one robot: desired poses in, motor voltages out.

Each period: the reference generator turns Z_d(k), Z_d(k+1) into desired wheel
speeds, and the wheel-speed controller turns those and the measurement into
voltages. With `outer=True` the pose-tracking outer loop (`outer.py`) sits in
between: it estimates the pose from the measurement and corrects the wheel-speed
reference towards Z_d(k). The HIL controller process and the in-process loop
both run this.
"""
from __future__ import annotations

from . import make_controller, make_refgen
from .outer import PoseEstimator, PoseLaw
from .outer_fixed import PoseEstimatorQ, PoseLawQ
from .params import FirmwareParams
from .signals import Measurement, MeasurementQ, Pose, PoseQ, Voltages, VoltagesQ, WheelRef, WheelRefQ


class Tracker:
    __slots__ = ("refgen", "ctl", "kind", "arith", "estimator", "law", "_est_q")

    def __init__(self, params: FirmwareParams, kind: str, arith: str = "float", flc_path: str = "exact",
                 outer: bool = False) -> None:
        self.kind = kind
        self.arith = arith
        self.refgen = make_refgen(params, arith)
        self.ctl = make_controller(kind, params, arith, flc_path)
        self.estimator: PoseEstimator | PoseEstimatorQ | None = None
        self.law: PoseLaw | PoseLawQ | None = None
        self._est_q = None  # fixed point: the estimator's integer pose, handed to the law as is
        if outer:
            if params.outer is None:
                raise ValueError("outer=True: these firmware parameters carry no outer-loop gains")
            if arith == "fixed":
                oq = params.fixed.outer if params.fixed is not None else None
                if oq is None:
                    raise ValueError("outer=True, arith='fixed': these parameters carry no fixed-point outer loop")
                self.estimator = PoseEstimatorQ(oq, params.outer.estimator)
                self.law = PoseLawQ(oq)
                self._est_q = self.estimator.pose_q
            else:
                self.estimator = PoseEstimator(params.outer)
                self.law = PoseLaw(params.outer)

    @property
    def ref(self) -> WheelRef:
        """The wheel-speed reference of the last step (after the outer loop, if any)."""
        return self.law.out if self.law is not None else self.refgen.out

    @property
    def feedforward(self) -> WheelRef:
        """The reference generator's wheel speeds of the last step."""
        return self.refgen.out

    def set_pose(self, x: float, y: float, theta: float) -> None:
        """Initial pose for the outer loop's estimate (no effect without it)."""
        if self.estimator is not None:
            self.estimator.reset(x, y, theta)

    def reset(self) -> None:
        self.refgen.reset()
        self.ctl.reset()
        if self.estimator is not None:
            self.estimator.reset()
            self.law.reset()

    def step(self, meas: Measurement, zd_now: Pose, zd_next: Pose) -> Voltages:
        ref = self.refgen.step(zd_now, zd_next)
        if self.law is not None:
            est = self.estimator.step(meas)
            ref = self.law.step(ref, zd_now, est if self._est_q is None else self._est_q)
        return self.ctl.step(meas, ref)

    def step_q(self, m: MeasurementQ, fix: PoseQ | None, zd_now: PoseQ, zd_next: PoseQ) -> VoltagesQ:
        """Fixed point, all integer (c_export ddt_tracker_step): the measurement as the ADC gives it, an
        external pose fix or None, the desired poses quantized (refgen's pos_frac). The float records
        (`ref`, the controller's `out`) are not written; `ref_q` is the reference of this step."""
        if self.law is None:
            return self.ctl.step_q(m, self.refgen.step_q(zd_now, zd_next))
        ref = self.law.step_q(self.refgen.step_q(zd_now, zd_next), zd_now, self.estimator.step_q(m, fix))
        return self.ctl.step_q(m, ref)

    @property
    def ref_q(self) -> WheelRefQ:
        """Fixed point: the integer wheel-speed reference of the last step (`ref` before dequantizing)."""
        return self.law.out_q if self.law is not None else self.refgen.out_q
