"""ddtrack firmware: what would run on the MCU, and nothing else.

No plant, no CAN, no plotting, no design tooling is imported here. Every
controller is created once from frozen parameters and offers `reset()` and
`step(measurement, reference) -> Voltages`.
"""
from __future__ import annotations

import importlib as _importlib
from typing import TYPE_CHECKING

# Name -> module, loaded on first use (PEP 562): `ddtrack --help` and the CLI's name lists need only the names,
# and make_controller loads only the module of the controller it builds.
_LAZY = {
    "FirmwareParams": "ddtrack.firmware.params", "FLC_PATHS": "ddtrack.firmware.flc_fixed",
    "LqrController": "ddtrack.firmware.lqr", "PidController": "ddtrack.firmware.pid",
    "FlcController": "ddtrack.firmware.flc", "LqiController": "ddtrack.firmware.lqi",
    "LqgController": "ddtrack.firmware.lqg", "RefGen": "ddtrack.firmware.refgen",
    "LqrControllerQ": "ddtrack.firmware.lqr_fixed", "PidControllerQ": "ddtrack.firmware.pid_fixed",
    "FlcControllerQ": "ddtrack.firmware.flc_fixed", "LqiControllerQ": "ddtrack.firmware.lqi_fixed",
    "LqgControllerQ": "ddtrack.firmware.lqg_fixed", "RefGenQ": "ddtrack.firmware.refgen_fixed",
}
if TYPE_CHECKING:
    from ddtrack.firmware.flc import FlcController
    from ddtrack.firmware.flc_fixed import FLC_PATHS, FlcControllerQ
    from ddtrack.firmware.lqg import LqgController
    from ddtrack.firmware.lqg_fixed import LqgControllerQ
    from ddtrack.firmware.lqi import LqiController
    from ddtrack.firmware.lqi_fixed import LqiControllerQ
    from ddtrack.firmware.lqr import LqrController
    from ddtrack.firmware.lqr_fixed import LqrControllerQ
    from ddtrack.firmware.params import FirmwareParams
    from ddtrack.firmware.pid import PidController
    from ddtrack.firmware.pid_fixed import PidControllerQ
    from ddtrack.firmware.refgen import RefGen
    from ddtrack.firmware.refgen_fixed import RefGenQ


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value = getattr(_importlib.import_module(_LAZY[name]), name)  # later lookups skip this
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


from ddtrack.firmware.signals import Measurement, Pose, Voltages, WheelRef  # noqa: E402

CONTROLLER_KINDS = ("lqr", "pid", "flc", "lqi", "lqg", "lqgi")  # lqi, lqg, lqgi: the project's own (SPEC section 4)
ARITHMETICS = ("float", "fixed")
# (arith, kind) -> its class (a name of _LAZY); each takes the parameter record of the same name as the kind.
_CLASSES = {
    ("float", "lqr"): "LqrController", ("float", "pid"): "PidController", ("float", "flc"): "FlcController",
    ("float", "lqi"): "LqiController", ("float", "lqg"): "LqgController", ("float", "lqgi"): "LqgController",
    ("fixed", "lqr"): "LqrControllerQ", ("fixed", "pid"): "PidControllerQ", ("fixed", "flc"): "FlcControllerQ",
    ("fixed", "lqi"): "LqiControllerQ", ("fixed", "lqg"): "LqgControllerQ", ("fixed", "lqgi"): "LqgControllerQ",
}
# The optional controllers' records: what a parameter set without one lacks, (float, fixed).
_OPTIONAL = {"lqi": ("LQI gains", "LQI scaling"), "lqg": ("LQG design", "LQG scaling"),
             "lqgi": ("LQG design", "LQG scaling")}


def _fixed(params: FirmwareParams):
    if params.fixed is None:
        raise ValueError("arith = 'fixed': these parameters carry no fixed-point scaling "
                         "(build them with codegen.design.design)")
    return params.fixed


def make_controller(kind: str, params: FirmwareParams, arith: str = "float", flc_path: str = "exact"):
    """The wheel-speed controller `kind` (one of CONTROLLER_KINDS) in `arith` ('float' or 'fixed').

    `flc_path` picks the fixed FLC's evaluation: 'exact' (Mamdani inference and
    centroid) or 'lut' (the control-surface table, bilinear); the float FLC is
    always exact. Every controller has `reset()` and `step(meas, ref) -> Voltages`;
    the fixed ones also `step_q(MeasurementQ, WheelRefQ) -> VoltagesQ`.
    """
    if arith not in ARITHMETICS:
        raise ValueError(f"arith = {arith!r}: must be one of {', '.join(ARITHMETICS)}")
    if flc_path != "exact" and flc_path not in __getattr__("FLC_PATHS"):  # 'exact' needs no FLC module loaded
        raise ValueError(f"flc_path = {flc_path!r}: must be one of {', '.join(__getattr__('FLC_PATHS'))}")
    if arith == "float" and flc_path != "exact":
        raise ValueError(f"flc_path = {flc_path!r}: the LUT is the fixed-point fast path (arith='fixed')")
    if kind not in CONTROLLER_KINDS:
        raise ValueError(f"controller = {kind!r}: must be one of {', '.join(CONTROLLER_KINDS)}")
    fixed = arith == "fixed"
    record = getattr(_fixed(params) if fixed else params, kind)
    if record is None and kind in _OPTIONAL:
        raise ValueError(f"controller = {kind!r}: these {'fixed-point' if fixed else 'firmware'} parameters carry "
                         f"no {_OPTIONAL[kind][fixed]}")
    cls = __getattr__(_CLASSES[arith, kind])  # only this controller's module is imported
    return cls(record, flc_path) if fixed and kind == "flc" else cls(record)


def make_refgen(params: FirmwareParams, arith: str = "float"):
    """The wheel-speed reference generator in `arith`: `step(zd_now, zd_next) -> WheelRef`."""
    if arith not in ARITHMETICS:
        raise ValueError(f"arith = {arith!r}: must be one of {', '.join(ARITHMETICS)}")
    if arith == "fixed":
        return __getattr__("RefGenQ")(_fixed(params).refgen)
    return __getattr__("RefGen")(params.refgen)


# Every public name, the lazy ones of _LAZY included (tests/test_startup.py checks the two agree with __dir__).
__all__ = ["ARITHMETICS", "CONTROLLER_KINDS", "Measurement", "Pose", "Voltages", "WheelRef", "make_controller",
           "make_refgen", "FirmwareParams", "FLC_PATHS", "LqrController", "PidController", "FlcController",
           "LqiController", "LqgController", "RefGen", "LqrControllerQ", "PidControllerQ", "FlcControllerQ",
           "LqiControllerQ", "LqgControllerQ", "RefGenQ"]
