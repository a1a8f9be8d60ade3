"""The C fixed-point firmware (`c_export/`) loaded with ctypes, behind the Python firmware's API.

`CLib` declares the C functions and checks the struct layouts and the parameter hash
against the library. `make_controller` / `make_refgen` / `CTracker` return objects with
the API of `firmware_py` (the float `step(meas, ref)` quantizes at the boundary exactly as
the Python fixed controllers do, because it *is* their `step`, only `step_q` runs in C), so
`ddtrack.hil.sim.loop.run_case(..., tracker=CTracker(...))` drives the Python plant with the C firmware.

`replay(backend, vectors)` runs a vector set (plain lists of integers, JSON-able) through
`PyBackend` (the Python fixed-point firmware, the oracle) or `CBackend` (the C library):
the conformance tests compare the two step by step, in this process and, with the
AddressSanitizer build, in a subprocess (`python -m ddtrack.codegen.cbuild.build replay`).
"""
from __future__ import annotations

import ctypes
from ctypes import (
    POINTER,
    Structure,
    Union,
    byref,
    c_bool,
    c_char_p,
    c_int,
    c_int32,
    c_int64,
    c_size_t,
    c_uint8,
    c_uint32,
)
from math import isfinite

from ddtrack.codegen.errors import DdtrackError
from ddtrack.firmware import fixed as fx
from ddtrack.firmware.flc_fixed import FlcControllerQ
from ddtrack.firmware.lqg_fixed import LqgControllerQ
from ddtrack.firmware.lqi_fixed import LqiControllerQ
from ddtrack.firmware.lqr_fixed import LqrControllerQ
from ddtrack.firmware.outer_fixed import PoseEstimatorQ, PoseLawQ
from ddtrack.firmware.params import (
    ESTIMATOR_EXTERNAL,
    ESTIMATOR_ODOMETRY,
    FirmwareParams,
    FixedParams,
)
from ddtrack.firmware.pid_fixed import PidControllerQ
from ddtrack.firmware.refgen_fixed import RefGenQ, cos_bam, sin_bam
from ddtrack.firmware.signals import MeasurementQ, PoseQ, Voltages, WheelRef, WheelRefQ
from ddtrack.firmware.tracker import Tracker


class CFirmwareError(DdtrackError):
    pass


# ---- the C records ----------------------------------------------------------------------------------

class MeasQ(Structure):
    _fields_ = [("w_r", c_int32), ("w_l", c_int32), ("i_r", c_int32), ("i_l", c_int32)]


class WheelRefQ_(Structure):
    _fields_ = [("w_r", c_int32), ("w_l", c_int32)]


class PoseQ_(Structure):
    _fields_ = [("x", c_int64), ("y", c_int64), ("theta", c_uint32)]


class VoltQ(Structure):
    _fields_ = [("v_r", c_int32), ("v_l", c_int32), ("status", c_uint8)]


class RefGenS(Structure):
    _fields_ = [("out", WheelRefQ_)]


class LqrS(Structure):
    _fields_ = [("out", VoltQ)]


class PidWheelS(Structure):
    _fields_ = [("integ", c_int32), ("filt", c_int32), ("saturated", c_bool)]


class PidS(Structure):
    _fields_ = [("right", PidWheelS), ("left", PidWheelS), ("out", VoltQ)]


class FlcWheelS(Structure):
    _fields_ = [("e_prev", c_int32), ("u_prev", c_int32), ("saturated", c_bool)]


class FlcS(Structure):
    _fields_ = [("right", FlcWheelS), ("left", FlcWheelS), ("out", VoltQ)]


class LqiS(Structure):
    _fields_ = [("s_r", c_int32), ("s_l", c_int32), ("out", VoltQ)]
class LqgS(Structure):
    _fields_ = [("w_r", c_int32), ("i_r", c_int32), ("t_r", c_int32), ("w_l", c_int32), ("i_l", c_int32),
                ("t_l", c_int32), ("s_r", c_int32), ("s_l", c_int32), ("out", VoltQ)]


LQG_STATE = ("w_r", "i_r", "t_r", "w_l", "i_l", "t_l", "s_r", "s_l")  # the vectors' state order


class PoseEstS(Structure):
    _fields_ = [("pose", PoseQ_), ("w_r_prev", c_int32), ("w_l_prev", c_int32), ("primed", c_uint8),
                ("has_fix", c_uint8), ("external", c_uint8)]


class PoseLawS(Structure):
    _fields_ = [("out", WheelRefQ_), ("e_x", c_int32), ("e_y", c_int32), ("e_th", c_int32), ("limited", c_uint8)]


class CtlU(Union):
    _fields_ = [("lqr", LqrS), ("pid", PidS), ("flc", FlcS), ("lqi", LqiS), ("lqg", LqgS)]


class TrackerS(Structure):
    _fields_ = [("kind", c_uint8), ("outer", c_uint8), ("refgen", RefGenS), ("ctl", CtlU), ("est", PoseEstS),
                ("law", PoseLawS), ("fault_out", VoltQ)]


# ddt_tracker.h DDT_CTL_*: the inner controller of the C top level.
TRACKER_KINDS = {("lqr", "exact"): 0, ("pid", "exact"): 1, ("flc", "exact"): 2, ("flc", "lut"): 3, ("lqi", "exact"): 4,
                 ("lqg", "exact"): 5, ("lqgi", "exact"): 6}
TRACKER_INVALID = 255


# The order of ddt_test_layout() in c_export/test/ddt_test_shim.c.
_LAYOUT = (ctypes.sizeof(MeasQ), ctypes.sizeof(WheelRefQ_), ctypes.sizeof(PoseQ_), PoseQ_.theta.offset,
           ctypes.sizeof(VoltQ), VoltQ.status.offset, ctypes.sizeof(RefGenS), ctypes.sizeof(LqrS),
           ctypes.sizeof(PidWheelS), ctypes.sizeof(PidS), PidS.left.offset, PidS.out.offset,
           ctypes.sizeof(FlcWheelS), ctypes.sizeof(FlcS), FlcS.left.offset, FlcS.out.offset,
           ctypes.sizeof(LqiS), LqiS.s_l.offset, LqiS.out.offset,
           ctypes.sizeof(PoseEstS), PoseEstS.w_r_prev.offset, PoseEstS.primed.offset, PoseEstS.external.offset,
           ctypes.sizeof(PoseLawS), PoseLawS.e_x.offset, PoseLawS.limited.offset,
           ctypes.sizeof(TrackerS), TrackerS.refgen.offset, TrackerS.ctl.offset, TrackerS.est.offset,
           TrackerS.law.offset, TrackerS.fault_out.offset)

_API = {
    "ddt_params_sha256": (c_char_p, []),
    "ddt_refgen_init": (None, [POINTER(RefGenS)]),
    "ddt_refgen_reset": (None, [POINTER(RefGenS)]),
    "ddt_refgen_step": (POINTER(WheelRefQ_), [POINTER(RefGenS), POINTER(PoseQ_), POINTER(PoseQ_)]),
    "ddt_sin_bam": (c_int32, [c_uint32]),
    "ddt_cos_bam": (c_int32, [c_uint32]),
    "ddt_lqr_init": (None, [POINTER(LqrS)]),
    "ddt_lqr_reset": (None, [POINTER(LqrS)]),
    "ddt_lqr_step": (POINTER(VoltQ), [POINTER(LqrS), POINTER(MeasQ), POINTER(WheelRefQ_)]),
    "ddt_pid_init": (None, [POINTER(PidS)]),
    "ddt_pid_reset": (None, [POINTER(PidS)]),
    "ddt_pid_step": (POINTER(VoltQ), [POINTER(PidS), POINTER(MeasQ), POINTER(WheelRefQ_)]),
    "ddt_flc_init": (None, [POINTER(FlcS)]),
    "ddt_flc_reset": (None, [POINTER(FlcS)]),
    "ddt_flc_step_exact": (POINTER(VoltQ), [POINTER(FlcS), POINTER(MeasQ), POINTER(WheelRefQ_)]),
    "ddt_flc_step_lut": (POINTER(VoltQ), [POINTER(FlcS), POINTER(MeasQ), POINTER(WheelRefQ_)]),
    "ddt_flc_infer_exact": (c_int32, [c_int32, c_int32]),
    "ddt_flc_infer_lut": (c_int32, [c_int32, c_int32]),
    "ddt_lqi_init": (None, [POINTER(LqiS)]),
    "ddt_lqi_reset": (None, [POINTER(LqiS)]),
    "ddt_lqi_step": (POINTER(VoltQ), [POINTER(LqiS), POINTER(MeasQ), POINTER(WheelRefQ_)]),
    "ddt_lqg_init": (None, [POINTER(LqgS)]),
    "ddt_lqg_reset": (None, [POINTER(LqgS)]),
    "ddt_lqg_step": (POINTER(VoltQ), [POINTER(LqgS), POINTER(MeasQ), POINTER(WheelRefQ_)]),
    "ddt_lqgi_step": (POINTER(VoltQ), [POINTER(LqgS), POINTER(MeasQ), POINTER(WheelRefQ_)]),
    "ddt_pose_est_init": (None, [POINTER(PoseEstS), c_uint8]),
    "ddt_pose_est_reset": (None, [POINTER(PoseEstS), POINTER(PoseQ_)]),
    "ddt_pose_est_step": (POINTER(PoseQ_), [POINTER(PoseEstS), POINTER(MeasQ), POINTER(PoseQ_)]),
    "ddt_tracker_init": (None, [POINTER(TrackerS), c_uint8, c_uint8, c_uint8]),
    "ddt_tracker_reset": (None, [POINTER(TrackerS)]),
    "ddt_tracker_set_pose": (None, [POINTER(TrackerS), POINTER(PoseQ_)]),
    "ddt_tracker_step": (POINTER(VoltQ), [POINTER(TrackerS), POINTER(MeasQ), POINTER(PoseQ_), POINTER(PoseQ_),
                                          POINTER(PoseQ_)]),
    "ddt_tracker_ref": (POINTER(WheelRefQ_), [POINTER(TrackerS)]),
    "ddt_pose_law_init": (None, [POINTER(PoseLawS)]),
    "ddt_pose_law_reset": (None, [POINTER(PoseLawS)]),
    "ddt_pose_law_step": (POINTER(WheelRefQ_), [POINTER(PoseLawS), POINTER(WheelRefQ_), POINTER(PoseQ_),
                                                POINTER(PoseQ_)]),
}
_SHIM = {
    "ddt_test_sat32": (c_int32, [c_int64]),
    "ddt_test_rshift_round": (c_int64, [c_int64, c_int]),
    "ddt_test_mul_shift": (c_int32, [c_int32, c_int32, c_int]),
    "ddt_test_div_nearest": (c_int64, [c_int64, c_int64]),
    "ddt_test_wrap_bam": (c_int32, [c_uint32]),
    "ddt_test_lshift": (c_int64, [c_int64, c_int]),
    "ddt_test_layout": (c_size_t, [c_int]),
    "ddt_test_fault_overflow": (c_int32, [c_int32]),
    "ddt_test_fault_oob": (c_int32, [c_int]),
}


class CLib:
    """The loaded C library. `expect_sha256`: refuse a library built from other parameters."""

    def __init__(self, path, expect_sha256: str | None = None) -> None:
        try:
            self.dll = ctypes.CDLL(str(path))
        except OSError as exc:
            raise CFirmwareError(f"cannot load the C firmware {path}: {exc}") from None
        for name, (res, args) in _API.items():
            f = getattr(self.dll, name)
            f.restype, f.argtypes = res, args
            setattr(self, name[4:], f)
        self.has_shim = hasattr(self.dll, "ddt_test_layout")
        if self.has_shim:
            for name, (res, args) in _SHIM.items():
                f = getattr(self.dll, name)
                f.restype, f.argtypes = res, args
                setattr(self, name[4:], f)
            c_layout = tuple(self.test_layout(i) for i in range(len(_LAYOUT)))
            if c_layout != _LAYOUT:
                raise CFirmwareError(f"struct layouts differ between C {c_layout} and ctypes {_LAYOUT}")
        self.sha256 = self.params_sha256().decode()
        if expect_sha256 is not None and self.sha256 != expect_sha256:
            raise CFirmwareError(f"{path} was built from parameters {self.sha256[:12]}..., "
                                 f"not {expect_sha256[:12]}...: rebuild it")


# ---- the firmware_py API over C -------------------------------------------------------------------

def _meas_in(dst: MeasQ, m: MeasurementQ) -> None:
    dst.w_r, dst.w_l, dst.i_r, dst.i_l = m.w_r, m.w_l, m.i_r, m.i_l


def _ref_in(dst: WheelRefQ_, r: WheelRefQ) -> None:
    dst.w_r, dst.w_l = r.w_r, r.w_l


class CRefGen(RefGenQ):
    """`RefGenQ` whose `step_q` runs `ddt_refgen_step`."""

    __slots__ = ("lib", "s", "_c0", "_c1")

    def __init__(self, lib: CLib, q) -> None:
        super().__init__(q)
        self.lib = lib
        self.s = RefGenS()
        self._c0, self._c1 = PoseQ_(), PoseQ_()
        lib.refgen_init(byref(self.s))

    def reset(self) -> None:
        super().reset()
        self.lib.refgen_reset(byref(self.s))

    def step_q(self, p0: PoseQ, p1: PoseQ) -> WheelRefQ:
        c0, c1 = self._c0, self._c1
        c0.x, c0.y, c0.theta = p0.x, p0.y, p0.theta
        c1.x, c1.y, c1.theta = p1.x, p1.y, p1.theta
        o = self.lib.refgen_step(byref(self.s), byref(c0), byref(c1)).contents
        out = self.out_q
        out.w_r, out.w_l = o.w_r, o.w_l
        return out


class _CController:
    """Mixin: `step_q` and `reset` in C; the float `step` stays the Python controller's."""

    __slots__ = ()

    def _c_setup(self, lib: CLib, state, init, reset, step) -> None:
        self.lib = lib
        self.s = state
        self._reset = reset
        self._step = step
        self._cm, self._cr = MeasQ(), WheelRefQ_()
        init(byref(state))

    def reset(self) -> None:
        fx.reset_outputs(self.out, self.out_q)
        fx.reset_inputs(self._m, self._r)
        self._reset(byref(self.s))

    def step_q(self, m: MeasurementQ, r: WheelRefQ):
        cm, cr = self._cm, self._cr
        _meas_in(cm, m)
        _ref_in(cr, r)
        o = self._step(byref(self.s), byref(cm), byref(cr)).contents
        out = self.out_q
        out.v_r, out.v_l, out.status = o.v_r, o.v_l, o.status
        return out


_C_SLOTS = ("lib", "s", "_reset", "_step", "_cm", "_cr")


class CLqr(_CController, LqrControllerQ):
    __slots__ = _C_SLOTS

    def __init__(self, lib: CLib, q) -> None:
        LqrControllerQ.__init__(self, q)
        self._c_setup(lib, LqrS(), lib.lqr_init, lib.lqr_reset, lib.lqr_step)


class CLqi(_CController, LqiControllerQ):
    """The integral states live in self.s (C); `s_r` / `s_l` read them."""

    __slots__ = _C_SLOTS

    def __init__(self, lib: CLib, q) -> None:
        LqiControllerQ.__init__(self, q)
        self._c_setup(lib, LqiS(), lib.lqi_init, lib.lqi_reset, lib.lqi_step)

    def reset(self) -> None:
        _CController.reset(self)
        LqiControllerQ.reset(self)

    def step_q(self, m: MeasurementQ, r: WheelRefQ):
        out = _CController.step_q(self, m, r)
        self.s_r, self.s_l = self.s.s_r, self.s.s_l
        return out


class CLqg(_CController, LqgControllerQ):
    __slots__ = _C_SLOTS

    def __init__(self, lib: CLib, q) -> None:
        LqgControllerQ.__init__(self, q)
        self._c_setup(lib, LqgS(), lib.lqg_init, lib.lqg_reset, lib.lqgi_step if q.integral else lib.lqg_step)

    def reset(self) -> None:
        _CController.reset(self)
        LqgControllerQ.reset(self)

    def step_q(self, m: MeasurementQ, r: WheelRefQ):
        out = _CController.step_q(self, m, r)
        for f in LQG_STATE:  # the estimate and the integral states, readable as the Python controller's
            setattr(self, f, getattr(self.s, f))
        return out


class CPid(_CController, PidControllerQ):
    __slots__ = _C_SLOTS

    def __init__(self, lib: CLib, q) -> None:
        PidControllerQ.__init__(self, q)
        self.right = self.left = None  # the state is in self.s (C), not in Python wheels
        self._c_setup(lib, PidS(), lib.pid_init, lib.pid_reset, lib.pid_step)


class CFlc(_CController, FlcControllerQ):
    __slots__ = _C_SLOTS

    def __init__(self, lib: CLib, q, path: str = "exact") -> None:
        FlcControllerQ.__init__(self, q, path)
        self.right = self.left = None
        step = lib.flc_step_lut if path == "lut" else lib.flc_step_exact
        self._c_setup(lib, FlcS(), lib.flc_init, lib.flc_reset, step)


class CPoseEstimator(PoseEstimatorQ):
    """`PoseEstimatorQ` whose `reset_q` / `step_q` run `ddt_pose_est_reset` / `ddt_pose_est_step`."""

    __slots__ = ("lib", "s", "_cm", "_cf", "_cp")

    def __init__(self, lib: CLib, q, estimator: int | None = None) -> None:
        self.lib = lib
        self.s = PoseEstS()
        self._cm, self._cf, self._cp = MeasQ(), PoseQ_(), PoseQ_()
        est = q.estimator if estimator is None else estimator
        lib.pose_est_init(byref(self.s), ESTIMATOR_EXTERNAL if est == ESTIMATOR_EXTERNAL else ESTIMATOR_ODOMETRY)
        super().__init__(q, estimator)

    def reset_q(self, start: PoseQ | None = None) -> None:
        super().reset_q(start)
        if start is None:
            self.lib.pose_est_reset(byref(self.s), None)
        else:
            cp = self._cp
            cp.x, cp.y, cp.theta = start.x, start.y, start.theta
            self.lib.pose_est_reset(byref(self.s), byref(cp))

    def step_q(self, m: MeasurementQ, fix: PoseQ | None) -> PoseQ:
        cm = self._cm
        _meas_in(cm, m)
        if fix is None:
            o = self.lib.pose_est_step(byref(self.s), byref(cm), None).contents
        else:
            cf = self._cf
            cf.x, cf.y, cf.theta = fix.x, fix.y, fix.theta
            o = self.lib.pose_est_step(byref(self.s), byref(cm), byref(cf)).contents
        p = self.pose_q
        p.x, p.y, p.theta = o.x, o.y, o.theta
        self.primed, self.has_fix = bool(self.s.primed), bool(self.s.has_fix)
        return p


class CPoseLaw(PoseLawQ):
    """`PoseLawQ` whose `step_q` and `reset` run in C."""

    __slots__ = ("lib", "s", "_cff", "_cz", "_ce")

    def __init__(self, lib: CLib, q) -> None:
        self.lib = lib
        self.s = PoseLawS()
        self._cff, self._cz, self._ce = WheelRefQ_(), PoseQ_(), PoseQ_()
        lib.pose_law_init(byref(self.s))
        super().__init__(q)

    def reset(self) -> None:
        super().reset()
        self.lib.pose_law_reset(byref(self.s))

    def step_q(self, ff: WheelRefQ, zd: PoseQ, est: PoseQ) -> WheelRefQ:
        cff, cz, ce = self._cff, self._cz, self._ce
        _ref_in(cff, ff)
        cz.x, cz.y, cz.theta = zd.x, zd.y, zd.theta
        ce.x, ce.y, ce.theta = est.x, est.y, est.theta
        o = self.lib.pose_law_step(byref(self.s), byref(cff), byref(cz), byref(ce)).contents
        s = self.s
        self.e_x, self.e_y, self.e_th, self.limited = s.e_x, s.e_y, s.e_th, bool(s.limited)
        out = self.out_q
        out.w_r, out.w_l = o.w_r, o.w_l
        return out


def _fixed_of(params: FirmwareParams) -> FixedParams:
    if params.fixed is None:
        raise CFirmwareError("these parameters carry no fixed-point scaling")
    return params.fixed


def make_controller(lib: CLib, kind: str, params: FirmwareParams, flc_path: str = "exact"):
    """The C controller `kind` with the API of `firmware_py.make_controller(kind, params, 'fixed', flc_path)`."""
    q = _fixed_of(params)
    if kind == "lqr":
        return CLqr(lib, q.lqr)
    if kind == "pid":
        return CPid(lib, q.pid)
    if kind == "flc":
        return CFlc(lib, q.flc, flc_path)
    if kind == "lqi":
        if q.lqi is None:
            raise CFirmwareError("controller = 'lqi': these parameters carry no fixed-point LQI scaling")
        return CLqi(lib, q.lqi)
    if kind in ("lqg", "lqgi"):
        pq = q.lqg if kind == "lqg" else q.lqgi
        if pq is None:
            raise CFirmwareError(f"controller = {kind!r}: these parameters carry no fixed-point LQG scaling")
        return CLqg(lib, pq)
    raise CFirmwareError(f"controller = {kind!r}: must be one of lqr, pid, flc, lqi, lqg, lqgi")


def make_refgen(lib: CLib, params: FirmwareParams) -> CRefGen:
    return CRefGen(lib, _fixed_of(params).refgen)


class CTracker(Tracker):
    """`firmware_py.tracker.Tracker` with the C reference generator, controller and (with
    `outer=True`) the C outer loop; the estimator option is `params.outer.estimator`."""

    __slots__ = ()

    def __init__(self, lib: CLib, params: FirmwareParams, kind: str, flc_path: str = "exact",
                 outer: bool = False) -> None:
        self.kind = kind
        self.arith = "fixed"
        self.refgen = make_refgen(lib, params)
        self.ctl = make_controller(lib, kind, params, flc_path)
        self.estimator = None
        self.law = None
        self._est_q = None
        if outer:
            oq = _fixed_of(params).outer
            if oq is None or params.outer is None:
                raise CFirmwareError("outer=True: these parameters carry no (fixed-point) outer loop")
            self.estimator = CPoseEstimator(lib, oq, params.outer.estimator)
            self.law = CPoseLaw(lib, oq)
            self._est_q = self.estimator.pose_q


class CTopTracker:
    """The C top level `ddt_tracker_step` (c_export/src/ddt_tracker.c) with `Tracker`'s API: one C call
    a period, quantized at the boundary as the fixed `Tracker`'s modules do (measurement, fix, poses)."""

    __slots__ = ("lib", "s", "kind", "arith", "estimator", "q", "out", "_ref", "_ff", "_m", "_fix", "_z0", "_z1",
                 "_start")

    class _Estimator:
        """What the HIL needs to know of the estimate: whether it uses external fixes."""

        __slots__ = ("external",)

        def __init__(self, external: bool) -> None:
            self.external = external

    def __init__(self, lib: CLib, params: FirmwareParams, kind: str, flc_path: str = "exact",
                 outer: bool = False) -> None:
        fq = _fixed_of(params)
        if (kind, flc_path) not in TRACKER_KINDS:
            raise CFirmwareError(f"controller = {kind!r}, path {flc_path!r}: the C tracker has "
                                 f"{', '.join(f'{k}/{p}' for k, p in TRACKER_KINDS)}")
        if kind == "lqi" and fq.lqi is None:
            raise CFirmwareError("controller = 'lqi': these parameters carry no fixed-point LQI scaling")
        if kind in ("lqg", "lqgi") and getattr(fq, kind) is None:
            raise CFirmwareError(f"controller = {kind!r}: these parameters carry no fixed-point LQG scaling")
        external = False
        if outer:
            if fq.outer is None or params.outer is None:
                raise CFirmwareError("outer=True: these parameters carry no (fixed-point) outer loop")
            external = params.outer.estimator == ESTIMATOR_EXTERNAL
        self.lib, self.kind, self.arith = lib, kind, "fixed"
        self.q = fq
        self.estimator = self._Estimator(external) if outer else None
        self.s = TrackerS()
        self.out = Voltages()
        self._ref, self._ff = WheelRef(), WheelRef()
        self._m, self._fix, self._z0, self._z1, self._start = MeasQ(), PoseQ_(), PoseQ_(), PoseQ_(), PoseQ_()
        lib.tracker_init(byref(self.s), TRACKER_KINDS[(kind, flc_path)], 1 if outer else 0,
                         ESTIMATOR_EXTERNAL if external else ESTIMATOR_ODOMETRY)

    @property
    def ref(self) -> WheelRef:
        """The reference of the last step (one record, updated in place by `step`, as Tracker's)."""
        return self._ref

    @property
    def feedforward(self) -> WheelRef:
        return self._ff

    def _refs_out(self) -> None:
        f = self.q.refgen.speed_frac
        r = self.lib.tracker_ref(byref(self.s)).contents
        self._ref.w_r, self._ref.w_l = fx.dequantize(r.w_r, f), fx.dequantize(r.w_l, f)
        r = self.s.refgen.out
        self._ff.w_r, self._ff.w_l = fx.dequantize(r.w_r, f), fx.dequantize(r.w_l, f)

    def _pose_in(self, dst: PoseQ_, p) -> None:
        fx.quantize_pose(dst, p.x, p.y, p.theta, self.q.refgen.pos_frac)

    def set_pose(self, x: float, y: float, theta: float) -> None:
        st = fx.quantize_pose(self._start, x, y, theta, self.q.refgen.pos_frac)
        self.lib.tracker_set_pose(byref(self.s), byref(st))

    def reset(self) -> None:
        self.lib.tracker_reset(byref(self.s))
        self._refs_out()

    def step(self, meas, zd_now, zd_next) -> Voltages:
        q = self.q.lqr  # the speed, current and volt formats every controller shares
        m = fx.quantize_measurement(self._m, meas, q.speed_frac, q.current_frac)
        fix = None
        if meas.has_pose and isfinite(meas.x) and isfinite(meas.y) and isfinite(meas.theta):
            fix = self._fix
            self._pose_in(fix, meas)
        self._pose_in(self._z0, zd_now)
        self._pose_in(self._z1, zd_next)
        o = self.lib.tracker_step(byref(self.s), byref(m), None if fix is None else byref(fix), byref(self._z0),
                                  byref(self._z1)).contents
        fx.dequantize_voltages(self.out, o, q.volt_frac)
        self._refs_out()
        return self.out


# ---- vector replay ----------------------------------------------------------------------------------
# A vector: {"unit": name, "state": [ints] or None, "steps": [[ints], ...]}; a result: one list of
# ints per step. Controller steps take (m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l) and give
# (v_r, v_l, status, *state after the step); the refgen takes (x0, y0, th0, x1, y1, th1) and
# gives (w_r, w_l); functions take their arguments and give (value,). The LQI's state is
# [s_r, s_l] (start state and after each step).

CONTROLLER_UNITS = ("lqr", "pid", "flc_exact", "flc_lut", "lqi", "lqg", "lqgi")
# The LQG's state is LQG_STATE (w_r, i_r, t_r, w_l, i_l, t_l, s_r, s_l) plus the previous output (v_r, v_l),
# start state and after each step.
FUNCTION_UNITS = ("sin", "cos", "infer_exact", "infer_lut")
HELPER_UNITS = ("sat32", "rshift_round", "mul_shift", "div_nearest", "wrap_bam", "lshift")
# Outer loop. Estimator steps take (w_r, w_l, has_fix, x_f, y_f, th_f) and give (x, y, theta, primed,
# has_fix); its start state is (x, y, theta, w_r_prev, w_l_prev, primed, has_fix). Law steps take
# (ff.w_r, ff.w_l, x_d, y_d, th_d, x, y, th) and give (w_r, w_l, limited, e_x, e_y, e_th); start
# state (out.w_r, out.w_l).
OUTER_UNITS = ("pose_est_odo", "pose_est_ext", "pose_law")
UNITS = CONTROLLER_UNITS + ("refgen",) + FUNCTION_UNITS + HELPER_UNITS + OUTER_UNITS


def _run_stateful(vec: dict, reset, set_state, step) -> list[list[int]]:
    reset()
    if vec.get("state"):
        set_state(vec["state"])
    return [list(step(a)) for a in vec["steps"]]


def _wheel_fields(unit: str) -> tuple[str, ...]:
    if unit == "pid":
        return ("integ", "filt", "saturated")
    if unit.startswith("flc"):
        return ("e_prev", "u_prev", "saturated")
    return ()


class _VectorBackend:
    """The vector-unit dispatch both backends share; each gives its types, functions and steps."""

    funcs: dict

    def run(self, vec: dict) -> list[list[int]]:
        unit = vec["unit"]
        if unit in self.funcs:
            f = self.funcs[unit]
            return [[int(f(*a))] for a in vec["steps"]]
        if unit == "pose_law":
            return self._pose_law(vec)
        if unit.startswith("pose_est"):
            return self._pose_est(vec)
        if unit == "refgen":
            self._refgen_reset()
            p0, p1 = self._Pose(), self._Pose()
            out = []
            for a in vec["steps"]:
                p0.x, p0.y, p0.theta, p1.x, p1.y, p1.theta = a
                o = self._refgen_step(p0, p1)
                out.append([o.w_r, o.w_l])
            return out
        s, step = self._controller(unit)
        m, r = self._Meas(), self._Ref()
        if unit == "lqi":
            return _run_lqi(s, vec, step, m, r)
        if unit in ("lqg", "lqgi"):
            return _run_lqg(s, getattr(s, self._OUT), vec, step, m, r)
        fields = _wheel_fields(unit)
        if vec.get("state"):
            st = vec["state"]
            for i, w in enumerate((s.right, s.left)):
                for j, f in enumerate(fields):
                    setattr(w, f, bool(st[3 * i + j]) if f == "saturated" else st[3 * i + j])
        out = []
        for a in vec["steps"]:
            m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l = a
            o = step(m, r)
            row = [o.v_r, o.v_l, o.status]
            if fields:
                for w in (s.right, s.left):
                    row.extend(int(getattr(w, f)) for f in fields)
            out.append(row)
        return out


class PyBackend(_VectorBackend):
    """The Python fixed-point firmware (the oracle)."""

    def __init__(self, params: FirmwareParams) -> None:
        from ddtrack.firmware import make_controller as py_make
        from ddtrack.firmware import make_refgen as py_refgen

        self.fixed = _fixed_of(params)
        self.ctl = {"lqr": py_make("lqr", params, "fixed"), "pid": py_make("pid", params, "fixed"),
                    "flc_exact": py_make("flc", params, "fixed", "exact"),
                    "flc_lut": py_make("flc", params, "fixed", "lut"), "lqi": py_make("lqi", params, "fixed")}
        for kind in ("lqg", "lqgi"):
            if getattr(self.fixed, kind) is not None:
                self.ctl[kind] = py_make(kind, params, "fixed")
        self.refgen = py_refgen(params, "fixed")
        q = self.fixed
        self._wheel = {"exact": self.ctl["flc_exact"].right, "lut": self.ctl["flc_lut"].right}
        rg = q.refgen
        self.funcs = {
            "sin": lambda b: sin_bam(b, rg),
            "cos": lambda b: cos_bam(b, rg),
            "infer_exact": self._wheel["exact"].infer_exact,
            "infer_lut": self._wheel["lut"].infer_lut,
            "sat32": fx.sat32, "rshift_round": fx.rshift_round, "mul_shift": fx.mul_shift,
            "div_nearest": fx.div_nearest, "wrap_bam": fx.wrap_bam, "lshift": lambda x, s: x * (1 << s),
        }
        if q.outer is not None:
            self.est = {"pose_est_odo": PoseEstimatorQ(q.outer, ESTIMATOR_ODOMETRY),
                        "pose_est_ext": PoseEstimatorQ(q.outer, ESTIMATOR_EXTERNAL)}
            self.law = PoseLawQ(q.outer)

    def _pose_est(self, vec: dict) -> list[list[int]]:
        e = self.est[vec["unit"]]
        m, fix = MeasurementQ(), PoseQ()

        def set_state(st):
            e.pose_q.x, e.pose_q.y, e.pose_q.theta = st[0], st[1], st[2]
            e._w_r_prev, e._w_l_prev, e.primed, e.has_fix = st[3], st[4], bool(st[5]), bool(st[6])

        def step(a):
            m.w_r, m.w_l = a[0], a[1]
            fix.x, fix.y, fix.theta = a[3], a[4], a[5]
            p = e.step_q(m, fix if a[2] else None)
            return p.x, p.y, p.theta, int(e.primed), int(e.has_fix)

        return _run_stateful(vec, e.reset_q, set_state, step)

    def _pose_law(self, vec: dict) -> list[list[int]]:
        law = self.law
        ff, zd, est = WheelRefQ(), PoseQ(), PoseQ()

        def set_state(st):
            law.out_q.w_r, law.out_q.w_l = st

        def step(a):
            ff.w_r, ff.w_l, zd.x, zd.y, zd.theta, est.x, est.y, est.theta = a
            o = law.step_q(ff, zd, est)
            return o.w_r, o.w_l, int(law.limited), law.e_x, law.e_y, law.e_th

        return _run_stateful(vec, law.reset, set_state, step)

    _Meas, _Ref, _Pose, _OUT = MeasurementQ, WheelRefQ, PoseQ, "out_q"

    def _refgen_reset(self) -> None:
        self.refgen.reset()

    def _refgen_step(self, p0, p1):
        return self.refgen.step_q(p0, p1)

    def _controller(self, unit: str):
        ctl = self.ctl[unit]
        ctl.reset()
        return ctl, ctl.step_q


class CBackend(_VectorBackend):
    """The C firmware through ctypes (the firmware's own API, plus the test shim for the helpers)."""

    def __init__(self, lib: CLib) -> None:
        self.lib = lib
        self.states = {"lqr": LqrS(), "pid": PidS(), "flc_exact": FlcS(), "flc_lut": FlcS(), "lqi": LqiS(),
                       "lqg": LqgS(), "lqgi": LqgS()}
        self.steps = {"lqr": lib.lqr_step, "pid": lib.pid_step, "flc_exact": lib.flc_step_exact,
                      "flc_lut": lib.flc_step_lut, "lqi": lib.lqi_step, "lqg": lib.lqg_step, "lqgi": lib.lqgi_step}
        self.resets = {"lqr": lib.lqr_reset, "pid": lib.pid_reset, "flc_exact": lib.flc_reset,
                       "flc_lut": lib.flc_reset, "lqi": lib.lqi_reset, "lqg": lib.lqg_reset, "lqgi": lib.lqg_reset}
        self.inits = {"lqr": lib.lqr_init, "pid": lib.pid_init, "flc_exact": lib.flc_init, "flc_lut": lib.flc_init,
                      "lqi": lib.lqi_init, "lqg": lib.lqg_init, "lqgi": lib.lqg_init}
        for unit, s in self.states.items():
            self.inits[unit](byref(s))
        self.rg = RefGenS()
        lib.refgen_init(byref(self.rg))
        self.funcs = {"sin": lib.sin_bam, "cos": lib.cos_bam, "infer_exact": lib.flc_infer_exact,
                      "infer_lut": lib.flc_infer_lut}
        if lib.has_shim:
            self.funcs.update({u: getattr(lib, "test_" + u) for u in HELPER_UNITS})
        self.est = {"pose_est_odo": PoseEstS(), "pose_est_ext": PoseEstS()}
        lib.pose_est_init(byref(self.est["pose_est_odo"]), ESTIMATOR_ODOMETRY)
        lib.pose_est_init(byref(self.est["pose_est_ext"]), ESTIMATOR_EXTERNAL)
        self.law = PoseLawS()
        lib.pose_law_init(byref(self.law))

    def _pose_est(self, vec: dict) -> list[list[int]]:
        lib, s = self.lib, self.est[vec["unit"]]
        m, fix = MeasQ(), PoseQ_()

        def set_state(st):
            s.pose.x, s.pose.y, s.pose.theta, s.w_r_prev, s.w_l_prev, s.primed, s.has_fix = st

        def step(a):
            m.w_r, m.w_l = a[0], a[1]
            fix.x, fix.y, fix.theta = a[3], a[4], a[5]
            p = lib.pose_est_step(byref(s), byref(m), byref(fix) if a[2] else None).contents
            return p.x, p.y, p.theta, s.primed, s.has_fix

        return _run_stateful(vec, lambda: lib.pose_est_reset(byref(s), None), set_state, step)

    def _pose_law(self, vec: dict) -> list[list[int]]:
        lib, s = self.lib, self.law
        ff, zd, est = WheelRefQ_(), PoseQ_(), PoseQ_()

        def set_state(st):
            s.out.w_r, s.out.w_l = st

        def step(a):
            ff.w_r, ff.w_l, zd.x, zd.y, zd.theta, est.x, est.y, est.theta = a
            o = lib.pose_law_step(byref(s), byref(ff), byref(zd), byref(est)).contents
            return o.w_r, o.w_l, s.limited, s.e_x, s.e_y, s.e_th

        return _run_stateful(vec, lambda: lib.pose_law_reset(byref(s)), set_state, step)

    _Meas, _Ref, _Pose, _OUT = MeasQ, WheelRefQ_, PoseQ_, "out"

    def _refgen_reset(self) -> None:
        self.lib.refgen_reset(byref(self.rg))

    def _refgen_step(self, p0, p1):
        return self.lib.refgen_step(byref(self.rg), byref(p0), byref(p1)).contents

    def _controller(self, unit: str):
        s, step = self.states[unit], self.steps[unit]
        self.resets[unit](byref(s))
        return s, lambda m, r: step(byref(s), byref(m), byref(r)).contents


def _run_lqi(state, vec: dict, step, m, r) -> list[list[int]]:
    """Both backends: `state` has s_r, s_l (the Python controller or the C record)."""
    if vec.get("state"):
        state.s_r, state.s_l = vec["state"]
    out = []
    for a in vec["steps"]:
        m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l = a
        o = step(m, r)
        out.append([o.v_r, o.v_l, o.status, state.s_r, state.s_l])
    return out


def _run_lqg(state, out, vec: dict, step, m, r) -> list[list[int]]:
    """Both backends: `state` has LQG_STATE's fields and `out` the previous output (v_r, v_l)."""
    if vec.get("state"):
        st = vec["state"]
        for f, v in zip(LQG_STATE, st):
            setattr(state, f, v)
        out.v_r, out.v_l = st[8], st[9]
    rows = []
    for a in vec["steps"]:
        m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l = a
        o = step(m, r)
        rows.append([o.v_r, o.v_l, o.status] + [getattr(state, f) for f in LQG_STATE])
    return rows


def replay(backend, vectors: list[dict]) -> list[list[list[int]]]:
    return [backend.run(v) for v in vectors]
