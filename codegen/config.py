"""Parameter file: load, validate, and hold as frozen dataclasses.

Every field is required and checked; a failure raises `ParamError` naming the
field (e.g. ``robot.J``) and its value. Defaults live in `defaults.toml` only.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.output import read_input

DEFAULTS_PATH = Path(__file__).with_name("defaults.toml")
MAX_PARAMS_BYTES = 1 << 20  # a parameter file is a few kB: more is not one (/dev/zero, a wrong file)

CONTROLLERS = ("lqr", "pid", "flc")
TRAJECTORIES = ("circle", "s", "eight")
TESTS = (1, 2)
FLC_MODES = ("incremental", "absolute")
NOISE_CONVENTIONS = ("simulink", "variance")
ESTIMATORS = ("odometry", "external")


@dataclass(frozen=True)
class RobotConfig:
    J: float
    B: float
    Ra: float
    La: float
    km: float
    kb: float
    r: float
    d: float
    v_sat: float


@dataclass(frozen=True)
class ControlConfig:
    Ts: float
    u_max: float


@dataclass(frozen=True)
class LqrConfig:
    Q: tuple[tuple[float, ...], ...]
    R: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class PidConfig:
    kp: float
    ki: float
    kd: float
    N: float


@dataclass(frozen=True)
class FlcConfig:
    e_max: float
    de_max: float
    out_max: float
    resolution: int
    mode: str


@dataclass(frozen=True)
class ScenarioConfig:
    circle_diameter: float
    circle_period: float
    s_duration: float
    figure8_period: float
    noise_power: float
    noise_convention: str
    noise_seed: int
    start: str | tuple[float, float, float]
    substeps: int


@dataclass(frozen=True)
class BeyondConfig:
    """The project's own controllers (SPEC section 4): LQI weights, outer loop, pose estimate."""

    lqi_Q: tuple[tuple[float, ...], ...]  # 6x6 on [w_r, w_l, I_r, I_l, s_r, s_l]
    lqi_R: tuple[tuple[float, ...], ...]  # 2x2
    kx: float
    ky: float
    kth: float
    dv_max: float
    domega_max: float
    wheel_accel_max: float
    estimator: str
    ext_sigma_xy: float
    ext_sigma_theta: float
    # LQG (lqg, lqgi): the wheel estimator's noise model and the weights of the laws on the estimate
    kf_sigma_w: float  # wheel-speed measurement noise the filter assumes [rad/s]
    kf_sigma_i: float  # current measurement noise the filter assumes [A]
    kf_q_w: float  # process noise on the speed equation, std per period [rad/s]
    kf_q_i: float  # process noise on the current equation, std per period [A]
    kf_q_tau: float  # load-torque random walk, std of its step per period [N m]
    lqg_Q: tuple[tuple[float, ...], ...]  # 4x4 on [w_r, w_l, I_r, I_l] (lqg)
    lqg_R: tuple[tuple[float, ...], ...]  # 2x2
    lqgi_Q: tuple[tuple[float, ...], ...]  # 6x6 on [w_r, w_l, I_r, I_l, s_r, s_l] (lqgi)
    lqgi_R: tuple[tuple[float, ...], ...]  # 2x2


@dataclass(frozen=True)
class TrajectoryConfig:
    """The optional [trajectory] table: the user's own path (docs/trajectories.md)."""

    file: str  # CSV path file, resolved against the parameter file's folder


@dataclass(frozen=True)
class Config:
    """The whole parameter file, validated and frozen: one section record per TOML table.

    `robot_set('calibrated')` gives the SPEC's calibrated robot (`ddtrack.load_params` does it by default).
    """

    robot: RobotConfig
    calibrated: tuple[tuple[str, float], ...]  # (robot field, value) for the calibrated set
    control: ControlConfig
    lqr: LqrConfig
    pid: PidConfig
    flc: FlcConfig
    scenario: ScenarioConfig
    beyond: BeyondConfig
    trajectory: TrajectoryConfig | None = None  # the runs' default path instead of --trajectory

    def robot_set(self, name: str) -> Config:
        """'printed' (Table II as printed) or 'calibrated' (with the overrides)."""
        if name == "printed":
            return self
        if name == "calibrated":
            return replace(self, robot=replace(self.robot, **dict(self.calibrated)))
        raise ParamError("parameter set", name, "must be 'printed' or 'calibrated'")


# Constraints per field: (kind, check) where check is one of "pos", "nonneg", "any".
_POS = "pos"
_NONNEG = "nonneg"

# Physical range of every field, [lo, hi] in the unit of defaults.toml, where each is stated in the
# field's comment (tests/test_robust_params.py checks the two agree). Outside it the design step's
# numbers stop meaning anything (a 1e-308 inertia, a 1e308 s period) long before the numerical
# libraries notice, so a value outside is refused here, naming the field.
RANGES: dict[str, tuple[float, float]] = {
    "robot.J": (1e-6, 10.0), "robot.B": (0.0, 10.0), "robot.Ra": (1e-3, 100.0), "robot.La": (1e-6, 1.0),
    "robot.km": (1e-4, 10.0), "robot.kb": (0.0, 10.0), "robot.r": (1e-3, 1.0), "robot.d": (1e-2, 10.0),
    "robot.v_sat": (0.1, 1000.0),
    "control.Ts": (1e-4, 1.0), "control.u_max": (0.1, 1000.0),
    "lqr.Q": (-1e6, 1e6), "lqr.R": (-1e6, 1e6),
    "pid.kp": (0.0, 1e4), "pid.ki": (0.0, 1e4), "pid.kd": (0.0, 1e4), "pid.N": (1e-3, 1e5),
    "flc.e_max": (1e-3, 1e4), "flc.de_max": (1e-3, 1e4), "flc.out_max": (1e-4, 1000.0),
    "flc.resolution": (2, 1000),
    "scenario.circle_diameter": (0.01, 100.0), "scenario.circle_period": (0.1, 3600.0),
    "scenario.s_duration": (0.1, 3600.0), "scenario.figure8_period": (0.1, 3600.0),
    "scenario.noise_power": (0.0, 1.0), "scenario.noise_seed": (0, 2**63 - 1), "scenario.start": (-1e3, 1e3),
    "scenario.substeps": (1, 1000),
    "beyond.lqi_Q": (-1e6, 1e6), "beyond.lqi_R": (-1e6, 1e6),
    "beyond.kx": (1e-3, 1e3), "beyond.ky": (1e-3, 1e4), "beyond.kth": (1e-3, 1e3), "beyond.dv_max": (1e-3, 100.0),
    "beyond.domega_max": (1e-3, 1000.0), "beyond.wheel_accel_max": (1e-3, 1e5),
    "beyond.ext_sigma_xy": (1e-6, 10.0), "beyond.ext_sigma_theta": (1e-6, 10.0),
    "beyond.kf_sigma_w": (1e-6, 100.0), "beyond.kf_sigma_i": (1e-6, 100.0), "beyond.kf_q_w": (1e-9, 100.0),
    "beyond.kf_q_i": (1e-9, 100.0), "beyond.kf_q_tau": (1e-9, 10.0),
    "beyond.lqg_Q": (-1e6, 1e6), "beyond.lqg_R": (-1e6, 1e6), "beyond.lqgi_Q": (-1e6, 1e6), "beyond.lqgi_R": (-1e6, 1e6),
}


def _in_range(key: str, field: str, value: Any, v: float) -> None:
    lo, hi = RANGES[key]
    if not lo <= v <= hi:
        show = lambda x: str(x) if isinstance(x, int) else f"{x:g}"
        raise ParamError(field, value, f"must lie in [{show(lo)}, {show(hi)}] (its physical range, see `ddtrack params`)")


def _number(section: str, name: str, value: Any, check: str, key: str | None = None) -> float:
    field = f"{section}.{name}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(field, value, "must be a number")
    try:
        v = float(value)
    except OverflowError:  # a TOML integer beyond double range
        raise ParamError(field, value, "must be finite") from None
    if not math.isfinite(v):
        raise ParamError(field, value, "must be finite")
    if check == _POS and not v > 0.0:
        raise ParamError(field, value, "must be > 0")
    if check == _NONNEG and not v >= 0.0:
        raise ParamError(field, value, "must be >= 0")
    _in_range(key or field, field, value, v)
    return v


def _integer(section: str, name: str, value: Any, minimum: int) -> int:
    field = f"{section}.{name}"
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParamError(field, value, "must be an integer")
    if value < minimum:
        raise ParamError(field, value, f"must be >= {minimum}")
    _in_range(field, field, value, value)
    return value


def _string(field: str, value: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ParamError(field, value, f"must be one of {', '.join(choices)}")
    return value


def _beyond(t: dict) -> BeyondConfig:
    sec = "beyond"
    _take(sec, t, BeyondConfig)
    _string("beyond.estimator", t["estimator"], ESTIMATORS)
    return BeyondConfig(
        lqi_Q=_matrix(sec, "lqi_Q", t["lqi_Q"], 6), lqi_R=_matrix(sec, "lqi_R", t["lqi_R"], 2),
        kx=_number(sec, "kx", t["kx"], _POS), ky=_number(sec, "ky", t["ky"], _POS),
        kth=_number(sec, "kth", t["kth"], _POS),
        dv_max=_number(sec, "dv_max", t["dv_max"], _POS), domega_max=_number(sec, "domega_max", t["domega_max"], _POS),
        wheel_accel_max=_number(sec, "wheel_accel_max", t["wheel_accel_max"], _POS),
        estimator=t["estimator"],
        ext_sigma_xy=_number(sec, "ext_sigma_xy", t["ext_sigma_xy"], _POS),
        ext_sigma_theta=_number(sec, "ext_sigma_theta", t["ext_sigma_theta"], _POS),
        kf_sigma_w=_number(sec, "kf_sigma_w", t["kf_sigma_w"], _POS),
        kf_sigma_i=_number(sec, "kf_sigma_i", t["kf_sigma_i"], _POS),
        kf_q_w=_number(sec, "kf_q_w", t["kf_q_w"], _NONNEG), kf_q_i=_number(sec, "kf_q_i", t["kf_q_i"], _NONNEG),
        kf_q_tau=_number(sec, "kf_q_tau", t["kf_q_tau"], _NONNEG),
        lqg_Q=_matrix(sec, "lqg_Q", t["lqg_Q"], 4), lqg_R=_matrix(sec, "lqg_R", t["lqg_R"], 2),
        lqgi_Q=_matrix(sec, "lqgi_Q", t["lqgi_Q"], 6), lqgi_R=_matrix(sec, "lqgi_R", t["lqgi_R"], 2),
    )


def _matrix(section: str, name: str, value: Any, n: int) -> tuple[tuple[float, ...], ...]:
    field = f"{section}.{name}"
    if not isinstance(value, list) or len(value) != n or not all(
        isinstance(row, list) and len(row) == n for row in value
    ):
        raise ParamError(field, value, f"must be a {n}x{n} matrix (list of {n} lists of {n} numbers)")
    return tuple(
        tuple(_number(section, f"{name}[{i}][{j}]", x, "any", key=field) for j, x in enumerate(row))
        for i, row in enumerate(value)
    )


def _table(data: dict, section: str) -> dict:
    if section not in data:
        raise ParamError(section, None, "section is missing")
    t = data[section]
    if not isinstance(t, dict):
        raise ParamError(section, t, "must be a table")
    return t


def _take(section: str, table: dict, cls: type) -> dict:
    """Check that `table` has exactly the fields of `cls`."""
    names = [f.name for f in fields(cls)]
    for key in table:
        if key not in names:
            raise ParamError(f"{section}.{key}", table[key], f"unknown field (expected one of {', '.join(names)})")
    for key in names:
        if key not in table:
            raise ParamError(f"{section}.{key}", None, "field is missing")
    return table


_ROBOT_CHECKS = {"J": _POS, "B": _NONNEG, "Ra": _POS, "La": _POS, "km": _POS, "kb": _NONNEG,
                 "r": _POS, "d": _POS, "v_sat": _POS}


def _robot(t: dict, section: str = "robot") -> RobotConfig:
    _take(section, t, RobotConfig)
    return RobotConfig(**{k: _number(section, k, t[k], _ROBOT_CHECKS[k]) for k in _ROBOT_CHECKS})


def _start(value: Any) -> str | tuple[float, float, float]:
    if isinstance(value, str):
        if value not in ("path", "origin"):
            raise ParamError("scenario.start", value, "must be 'path', 'origin' or [x, y, theta]")
        return value
    if isinstance(value, list) and len(value) == 3:
        return tuple(_number("scenario", f"start[{i}]", v, "any", key="scenario.start")  # type: ignore[return-value]
                     for i, v in enumerate(value))  # type: ignore[return-value]
    raise ParamError("scenario.start", value, "must be 'path', 'origin' or [x, y, theta]")


def _trajectory(data: dict, base: Path | None) -> TrajectoryConfig | None:
    """[trajectory] file = "path.csv": optional; a relative name is relative to the parameter file."""
    if "trajectory" not in data:
        return None
    t = _take("trajectory", _table(data, "trajectory"), TrajectoryConfig)
    f = t["file"]
    if not isinstance(f, str) or not f:
        raise ParamError("trajectory.file", f, "must be a file name (a CSV with header t,x,y[,theta])")
    p = Path(f)
    if base is not None and not p.is_absolute():
        p = base / p
    if not p.is_file():
        raise ParamError("trajectory.file", f, f"no such file ({p})")
    return TrajectoryConfig(file=str(p))


def parse(data: dict, base: Path | None = None) -> Config:
    """Validate a parsed TOML document into a `Config` (`base`: the folder relative file names start from)."""
    for key in data:
        if key not in ("robot", "calibrated", "control", "lqr", "pid", "flc", "scenario", "beyond", "trajectory"):
            raise ParamError(key, data[key], "unknown section")
    robot = _robot(_table(data, "robot"))
    cal_t = _table(data, "calibrated")
    calibrated = {}
    for k, v in cal_t.items():
        if k not in _ROBOT_CHECKS:
            raise ParamError(f"calibrated.{k}", v, "unknown field (must be a robot field)")
        calibrated[k] = _number("calibrated", k, v, _ROBOT_CHECKS[k], key=f"robot.{k}")

    t = _take("control", _table(data, "control"), ControlConfig)
    control = ControlConfig(Ts=_number("control", "Ts", t["Ts"], _POS),
                            u_max=_number("control", "u_max", t["u_max"], _POS))

    t = _take("lqr", _table(data, "lqr"), LqrConfig)
    lqr = LqrConfig(Q=_matrix("lqr", "Q", t["Q"], 4), R=_matrix("lqr", "R", t["R"], 2))

    t = _take("pid", _table(data, "pid"), PidConfig)
    pid = PidConfig(kp=_number("pid", "kp", t["kp"], _NONNEG), ki=_number("pid", "ki", t["ki"], _NONNEG),
                    kd=_number("pid", "kd", t["kd"], _NONNEG), N=_number("pid", "N", t["N"], _POS))

    t = _take("flc", _table(data, "flc"), FlcConfig)
    mode = _string("flc.mode", t["mode"], FLC_MODES)
    flc = FlcConfig(e_max=_number("flc", "e_max", t["e_max"], _POS),
                    de_max=_number("flc", "de_max", t["de_max"], _POS),
                    out_max=_number("flc", "out_max", t["out_max"], _POS),
                    resolution=_integer("flc", "resolution", t["resolution"], 2), mode=mode)

    t = _take("scenario", _table(data, "scenario"), ScenarioConfig)
    _string("scenario.noise_convention", t["noise_convention"], NOISE_CONVENTIONS)
    scenario = ScenarioConfig(
        circle_diameter=_number("scenario", "circle_diameter", t["circle_diameter"], _POS),
        circle_period=_number("scenario", "circle_period", t["circle_period"], _POS),
        s_duration=_number("scenario", "s_duration", t["s_duration"], _POS),
        figure8_period=_number("scenario", "figure8_period", t["figure8_period"], _POS),
        noise_power=_number("scenario", "noise_power", t["noise_power"], _NONNEG),
        noise_convention=t["noise_convention"],
        noise_seed=_integer("scenario", "noise_seed", t["noise_seed"], 0),
        start=_start(t["start"]),
        substeps=_integer("scenario", "substeps", t["substeps"], 1),
    )
    beyond = _beyond(_table(data, "beyond"))
    return Config(robot=robot, calibrated=tuple(calibrated.items()), control=control, lqr=lqr, pid=pid, flc=flc,
                  scenario=scenario, beyond=beyond, trajectory=_trajectory(data, base))


def noise_sigma(cfg: Config) -> float:
    """Measurement noise standard deviation from the paper's "noise power"."""
    sc = cfg.scenario
    # Simulink's band-limited white noise block: variance = power / sample time.
    var = sc.noise_power / cfg.control.Ts if sc.noise_convention == "simulink" else sc.noise_power
    return math.sqrt(var)


def load(path: str | Path | None = None) -> Config:
    """Load and validate a parameter file (the defaults when `path` is None)."""
    p = Path(path) if path is not None else DEFAULTS_PATH
    try:
        raw = read_input(p, MAX_PARAMS_BYTES) if path is not None else p.read_bytes()
    except OSError as exc:
        raise ParamError("params file", str(p), f"cannot be read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParamError("params file", str(p), f"is not UTF-8 text (byte 0x{raw[exc.start]:02X} at offset "
                                                f"{exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamError("params file", str(p), f"is not valid TOML ({exc})") from None
    except RecursionError:
        raise ParamError("params file", str(p), "nests arrays or tables too deeply to be a parameter file") from None
    if not data:
        raise ParamError("params file", str(p), "is empty (`ddtrack params` prints a complete one)")
    return parse(data, p.parent)


def defaults_text() -> str:
    return DEFAULTS_PATH.read_text(encoding="utf-8")
