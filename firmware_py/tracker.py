"""The firmware's top level for one robot: desired poses in, motor voltages out.

Each period: the reference generator turns Z_d(k), Z_d(k+1) into desired wheel
speeds, and the wheel-speed controller turns those and the measurement into
voltages. The HIL controller process and the in-process loop both run this.
"""
from __future__ import annotations

from . import make_controller, make_refgen
from .params import FirmwareParams
from .signals import Measurement, Pose, Voltages, WheelRef


class Tracker:
    __slots__ = ("refgen", "ctl", "kind", "arith")

    def __init__(self, params: FirmwareParams, kind: str, arith: str = "float", flc_path: str = "exact") -> None:
        self.kind = kind
        self.arith = arith
        self.refgen = make_refgen(params, arith)
        self.ctl = make_controller(kind, params, arith, flc_path)

    @property
    def ref(self) -> WheelRef:
        """The wheel-speed reference of the last step."""
        return self.refgen.out

    def reset(self) -> None:
        self.refgen.reset()
        self.ctl.reset()

    def step(self, meas: Measurement, zd_now: Pose, zd_next: Pose) -> Voltages:
        return self.ctl.step(meas, self.refgen.step(zd_now, zd_next))
