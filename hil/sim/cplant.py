"""The plant compiled: `plant_c.c` (beside this file) built with the host C compiler and loaded with ctypes.

Why C and not numba: the project already builds C for the host (codegen/cbuild) and binds it with
ctypes, so this adds no dependency and no JIT warm-up to every process (numba's import and first
compile cost about a second, more than a whole simulation run); and the C plant can be driven
together with the C firmware without Python in between (`loop.run_case` with a `CTopTracker`).

Same equations, same RK4, same order of operations as `plant.Plant` (the readable reference):
compiled with -ffp-contract=off, it is bit-identical to it (tests/test_plant.py checks this, and
checks the compiled plant against solve_ivp as it checks the Python one).

`lib()` builds once per source and compiler into the ddtrack build cache (as codegen.cbuild.build
does) and returns None when there is no compiler or the build fails: callers fall back to the
Python plant. `DDTRACK_PLANT=python` forces the fallback. Where this Python's headers are at hand the
same .so is also the extension module `_ddtrack_plant` (plant_c.c's end): the two calls a fast run makes
once a period go through it (`Recorder.period`, `Recorder.period_q`), since ctypes' argument conversion
and libffi set-up per call cost more than the firmware step between them; everything else uses ctypes.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sysconfig
import tempfile
from importlib.machinery import ExtensionFileLoader
from importlib.util import module_from_spec, spec_from_loader
from ctypes import POINTER, Structure, byref, c_bool, c_double, c_int32, c_int64, c_void_p
from pathlib import Path

import numpy as np
from ddtrack.codegen.cbuild.build import cache_root, compiler_id
from ddtrack.codegen.config import RobotConfig
from ddtrack.hil.sim.plant import Plant, TorqueFn, no_torque, torque_test2

SOURCE = Path(__file__).with_name("plant_c.c")
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-Wall", "-Wextra")
LOADS = {no_torque: 0, torque_test2: 1}  # the load functions the C plant has in C
PLANTS = ("auto", "c", "python")


class Params(Structure):
    _fields_ = [(n, c_double) for n in ("b_j", "km_j", "inv_j", "kb_l", "ra_l", "inv_l", "r2", "rd",
                                        "km", "v_sat", "ts", "h")] + [("substeps", c_int32), ("load", c_int32)]


class State(Structure):
    _fields_ = [(n, c_double) for n in ("x", "y", "th", "wr", "wl", "ir", "il", "t", "v_r", "v_l")]


class CMeas(Structure):
    """firmware_py's Measurement record, in C memory: the C plant writes it, the firmware reads it."""

    _fields_ = [(n, c_double) for n in ("w_r", "w_l", "i_r", "i_l", "x", "y", "theta")] + [("has_pose", c_bool)]


class CMeasQ(Structure):
    """firmware_py's MeasurementQ record (the ADC's integers), in C memory: written by ddp_period_q."""

    _fields_ = [(n, c_int32) for n in ("w_r", "w_l", "i_r", "i_l")]


class RecordS(Structure):
    _fields_ = [("p", POINTER(Params)), ("s", POINTER(State)), ("n", c_int32)] + \
               [(n, POINTER(c_double)) for n in ("pose", "wheel", "torque", "volt", "wheel_ref", "noise", "pose_noise")] + \
               [("meas", CMeas), ("k", c_int32), ("cmd", c_double * 4), ("meas_q", CMeasQ),
                ("frac", c_int32 * 3)]


_LIB: ctypes.CDLL | None = None
_TRIED = False
_WHY = ""


def _py_flags() -> tuple[str, ...]:
    """The flags that also make the library this Python's extension module `_ddtrack_plant` (the per-period
    calls without ctypes, plant_c.c's end), or () where this Python has no headers."""
    inc = sysconfig.get_paths().get("include")
    ok = inc and (Path(inc) / "Python.h").is_file()
    return ("-std=c11", "-DDDP_PYTHON_MODULE", f"-I{inc}") if ok else ()  # newer Python headers want C11


def _build(dest: Path, cc: str) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".plant-", suffix=".so", dir=dest.parent)
    os.close(fd)
    try:
        cmd = [cc, *CFLAGS, "-o", tmp, str(SOURCE), "-lm"]
        try:
            subprocess.run([*cmd, *_py_flags()], check=True, capture_output=True, text=True)
        except subprocess.CalledProcessError:  # headers unusable: the plain library (ctypes calls only)
            subprocess.run(cmd, check=True, capture_output=True, text=True)
        os.replace(tmp, dest)  # atomic: concurrent builders of the same key all end with a whole file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def lib() -> ctypes.CDLL | None:
    """The loaded plant library, built if needed; None (and `why()` says why) when it cannot be had."""
    global _LIB, _TRIED, _WHY
    if _TRIED:
        return _LIB
    _TRIED = True
    if os.environ.get("DDTRACK_PLANT") == "python":
        _WHY = "DDTRACK_PLANT=python"
        return None
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        _WHY = f"no C compiler ({cc})"
        return None
    try:
        abi = repr((_py_flags(), sysconfig.get_config_var("EXT_SUFFIX"))).encode()  # the extension is per Python
        key = hashlib.sha256(SOURCE.read_bytes() + repr(CFLAGS).encode() + compiler_id(cc).encode() + abi).hexdigest()[:20]
        for base in (cache_root(), Path(tempfile.gettempdir()) / "ddtrack-cbuild"):
            path = base / "plant" / f"ddtrack_plant_{key}.so"
            try:
                if not path.exists():
                    _build(path, cc)
                break
            except OSError:  # read-only cache (as in the VM): the next folder
                continue
        dll = ctypes.CDLL(str(path))
    except Exception as exc:  # noqa: BLE001 - any failure to build or load: the Python plant
        _WHY = f"C plant build failed: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
        return None
    dll.ddp_step.argtypes = [POINTER(Params), POINTER(State), c_double, c_double]
    dll.ddp_sample.argtypes = [POINTER(RecordS), c_int32]
    dll.ddp_advance.argtypes = [POINTER(RecordS), c_int32, c_double, c_double, c_double, c_double]
    dll.ddp_quantize_meas.argtypes = [POINTER(RecordS), c_void_p, c_void_p]
    dll.ddp_run_fw.argtypes = [POINTER(RecordS), c_void_p, c_void_p, c_void_p, c_void_p, c_int64, c_void_p, c_void_p]
    for f in (dll.ddp_step, dll.ddp_sample, dll.ddp_advance, dll.ddp_quantize_meas, dll.ddp_run_fw):
        f.restype = None
    # Called once a period with a byref() record: no argtypes, so ctypes passes the pointer as it is
    # (argtypes conversion costs about as much as the plant's arithmetic).
    period = ctypes.CDLL(str(path)).ddp_period
    period.restype = None
    dll.period = period
    period_q = ctypes.CDLL(str(path)).ddp_period_q
    period_q.restype = None
    dll.period_q = period_q
    dll.ext = _extension(path)
    _LIB = dll
    return _LIB


def _extension(path: Path):
    """The library as the extension module `_ddtrack_plant` (its `period`, `period_q`), or None where it
    was built without (no Python headers) or cannot be loaded as one."""
    try:
        loader = ExtensionFileLoader("_ddtrack_plant", str(path))
        mod = module_from_spec(spec_from_loader("_ddtrack_plant", loader))
        loader.exec_module(mod)
        return mod
    except ImportError:
        return None


def why() -> str:
    return _WHY


def supports(load: TorqueFn, batch: bool = False) -> bool:
    """Whether the C plant can run this plant (scalar, a load torque it has in C)."""
    return not batch and load in LOADS


def choose(plant: str, load: TorqueFn, batch: bool = False) -> str:
    """'c' or 'python' for the option `plant` ('auto': C when it can be built and runs this load)."""
    if plant not in PLANTS:
        raise ValueError(f"plant = {plant!r}: must be one of {', '.join(PLANTS)}")
    if plant == "python":
        return "python"
    ok = supports(load, batch) and lib() is not None
    if plant == "c" and not ok:
        raise RuntimeError(f"plant='c' unavailable: {why() or 'this load torque or batch mode has no C version'}")
    return "c" if ok else "python"


class CPlant:
    """`plant.Plant`'s API (scalar mode) on the compiled plant; state lives in a C struct."""

    __slots__ = ("robot", "ts", "substeps", "load", "batch", "lib", "p", "s", "_pp", "_ps", "_step")

    def __init__(self, robot: RobotConfig, ts: float, substeps: int = 10, load: TorqueFn = no_torque,
                 batch: bool = False) -> None:
        dll = lib()
        if dll is None or not supports(load, batch):
            raise RuntimeError(f"C plant unavailable: {why() or 'unsupported load or batch mode'}")
        self.robot, self.ts, self.substeps, self.load, self.batch, self.lib = robot, ts, substeps, load, False, dll
        ref = Plant(robot, ts, substeps, load)  # the coefficients exactly as the reference derives them
        self.p = Params(*ref._c, robot.km, robot.v_sat, ts, ref._h, substeps, LOADS[load])
        self.s = State()
        self._pp, self._ps = byref(self.p), byref(self.s)
        self._step = dll.ddp_step
        self.reset()

    def reset(self, x: float = 0.0, y: float = 0.0, theta: float = 0.0, w_r: float = 0.0, w_l: float = 0.0,
              i_r: float = 0.0, i_l: float = 0.0, t: float = 0.0) -> None:
        s = self.s
        s.x, s.y, s.th, s.wr, s.wl, s.ir, s.il, s.t = x, y, theta, w_r, w_l, i_r, i_l, t
        s.v_r = s.v_l = 0.0

    def _field(name: str):  # a property factory, used in the class body only
        return property(lambda self: getattr(self.s, name), lambda self, v: setattr(self.s, name, v))

    x, y, theta, w_r, w_l = _field("x"), _field("y"), _field("th"), _field("wr"), _field("wl")
    i_r, i_l, t, v_r, v_l = _field("ir"), _field("il"), _field("t"), _field("v_r"), _field("v_l")
    del _field

    def state(self) -> tuple[float, ...]:
        s = self.s
        return (s.x, s.y, s.th, s.wr, s.wl, s.ir, s.il)

    def torques(self) -> tuple[float, float]:
        km = self.robot.km
        return km * self.s.ir, km * self.s.il

    def saturate(self, v: float) -> float:
        lim = self.robot.v_sat
        if v != v:
            return 0.0
        return lim if v > lim else (-lim if v < -lim else v)

    def step(self, v_r: float, v_l: float) -> None:
        self._step(self._pp, self._ps, v_r, v_l)


def _dptr(a: np.ndarray | None):
    return None if a is None else a.ctypes.data_as(POINTER(c_double))


class Recorder:
    """The C side of one fast run: the plant's parameters and state, the record arrays (numpy, written
    by C) and the current measurement (`r.meas`, a CMeas)."""

    def __init__(self, plant: CPlant, n: int, noise: np.ndarray, pose_noise: np.ndarray | None, pose, wheel, torque,
                 volt, wheel_ref) -> None:
        # C reads and writes these through raw pointers: contiguous float64, kept alive here.
        self.noise = np.ascontiguousarray(noise, dtype=np.float64)
        self.pose_noise = None if pose_noise is None else np.ascontiguousarray(pose_noise, dtype=np.float64)
        for a in (pose, wheel, torque, volt, wheel_ref):
            if not (a.flags.c_contiguous and a.dtype == np.float64 and len(a) >= n):
                raise ValueError("record arrays must be C-contiguous float64 of n rows")
        if len(self.noise) < n or (self.pose_noise is not None and len(self.pose_noise) < n):
            raise ValueError("noise arrays must have n rows")
        self.plant = plant
        self.out = (pose, wheel, torque, volt, wheel_ref)
        self.r = RecordS(ctypes.pointer(plant.p), ctypes.pointer(plant.s), n, _dptr(pose), _dptr(wheel),
                         _dptr(torque), _dptr(volt), _dptr(wheel_ref), _dptr(self.noise), _dptr(self.pose_noise))
        self.ref = byref(self.r)
        # The per-period calls, `period(arg, v_r, v_l, wd_r, wd_l)` (floats) and `period_q(arg, ...)` (the
        # firmware's integers): the extension module's where there is one (arg: the record's address), else
        # ctypes' (arg: byref of the record). The same C either way.
        ext = plant.lib.ext
        if ext is not None:
            self.arg, self.period, self.period_q = ctypes.addressof(self.r), ext.period, ext.period_q
        else:
            self.arg, self.period, self.period_q = self.ref, self._period_ctypes, plant.lib.period_q

    def _period_ctypes(self, ref, v_r: float, v_l: float, wd_r: float, wd_l: float) -> None:
        cmd = self.r.cmd
        cmd[0], cmd[1], cmd[2], cmd[3] = v_r, v_l, wd_r, wd_l
        self.plant.lib.period(ref)
