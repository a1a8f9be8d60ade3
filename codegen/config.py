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

DEFAULTS_PATH = Path(__file__).with_name("defaults.toml")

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

    def robot_set(self, name: str) -> "Config":
        """'printed' (Table II as printed) or 'calibrated' (with the overrides)."""
        if name == "printed":
            return self
        if name == "calibrated":
            return replace(self, robot=replace(self.robot, **dict(self.calibrated)))
        raise ParamError("parameter set", name, "must be 'printed' or 'calibrated'")


# Constraints per field: (kind, check) where check is one of "pos", "nonneg", "any".
_POS = "pos"
_NONNEG = "nonneg"


def _number(section: str, name: str, value: Any, check: str) -> float:
    field = f"{section}.{name}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(field, value, "must be a number")
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(field, value, "must be finite")
    if check == _POS and not v > 0.0:
        raise ParamError(field, value, "must be > 0")
    if check == _NONNEG and not v >= 0.0:
        raise ParamError(field, value, "must be >= 0")
    return v


def _integer(section: str, name: str, value: Any, minimum: int) -> int:
    field = f"{section}.{name}"
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParamError(field, value, "must be an integer")
    if value < minimum:
        raise ParamError(field, value, f"must be >= {minimum}")
    return value


def _beyond(t: dict) -> BeyondConfig:
    sec = "beyond"
    _take(sec, t, BeyondConfig)
    if t["estimator"] not in ESTIMATORS:
        raise ParamError("beyond.estimator", t["estimator"], f"must be one of {', '.join(ESTIMATORS)}")
    return BeyondConfig(
        lqi_Q=_matrix(sec, "lqi_Q", t["lqi_Q"], 6), lqi_R=_matrix(sec, "lqi_R", t["lqi_R"], 2),
        kx=_number(sec, "kx", t["kx"], _POS), ky=_number(sec, "ky", t["ky"], _POS),
        kth=_number(sec, "kth", t["kth"], _POS),
        dv_max=_number(sec, "dv_max", t["dv_max"], _POS), domega_max=_number(sec, "domega_max", t["domega_max"], _POS),
        wheel_accel_max=_number(sec, "wheel_accel_max", t["wheel_accel_max"], _POS),
        estimator=t["estimator"],
        ext_sigma_xy=_number(sec, "ext_sigma_xy", t["ext_sigma_xy"], _POS),
        ext_sigma_theta=_number(sec, "ext_sigma_theta", t["ext_sigma_theta"], _POS),
    )


def _matrix(section: str, name: str, value: Any, n: int) -> tuple[tuple[float, ...], ...]:
    field = f"{section}.{name}"
    if not isinstance(value, list) or len(value) != n or not all(
        isinstance(row, list) and len(row) == n for row in value
    ):
        raise ParamError(field, value, f"must be a {n}x{n} matrix (list of {n} lists of {n} numbers)")
    return tuple(
        tuple(_number(section, f"{name}[{i}][{j}]", x, "any") for j, x in enumerate(row))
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
        return tuple(_number("scenario", f"start[{i}]", v, "any") for i, v in enumerate(value))  # type: ignore[return-value]
    raise ParamError("scenario.start", value, "must be 'path', 'origin' or [x, y, theta]")


def parse(data: dict) -> Config:
    """Validate a parsed TOML document into a `Config`."""
    for key in data:
        if key not in ("robot", "calibrated", "control", "lqr", "pid", "flc", "scenario", "beyond"):
            raise ParamError(key, data[key], "unknown section")
    robot = _robot(_table(data, "robot"))
    cal_t = _table(data, "calibrated")
    calibrated = {}
    for k, v in cal_t.items():
        if k not in _ROBOT_CHECKS:
            raise ParamError(f"calibrated.{k}", v, "unknown field (must be a robot field)")
        calibrated[k] = _number("calibrated", k, v, _ROBOT_CHECKS[k])

    t = _take("control", _table(data, "control"), ControlConfig)
    control = ControlConfig(Ts=_number("control", "Ts", t["Ts"], _POS),
                            u_max=_number("control", "u_max", t["u_max"], _POS))

    t = _take("lqr", _table(data, "lqr"), LqrConfig)
    lqr = LqrConfig(Q=_matrix("lqr", "Q", t["Q"], 4), R=_matrix("lqr", "R", t["R"], 2))

    t = _take("pid", _table(data, "pid"), PidConfig)
    pid = PidConfig(kp=_number("pid", "kp", t["kp"], _NONNEG), ki=_number("pid", "ki", t["ki"], _NONNEG),
                    kd=_number("pid", "kd", t["kd"], _NONNEG), N=_number("pid", "N", t["N"], _POS))

    t = _take("flc", _table(data, "flc"), FlcConfig)
    mode = t["mode"]
    if mode not in FLC_MODES:
        raise ParamError("flc.mode", mode, f"must be one of {', '.join(FLC_MODES)}")
    flc = FlcConfig(e_max=_number("flc", "e_max", t["e_max"], _POS),
                    de_max=_number("flc", "de_max", t["de_max"], _POS),
                    out_max=_number("flc", "out_max", t["out_max"], _POS),
                    resolution=_integer("flc", "resolution", t["resolution"], 2), mode=mode)

    t = _take("scenario", _table(data, "scenario"), ScenarioConfig)
    if t["noise_convention"] not in NOISE_CONVENTIONS:
        raise ParamError("scenario.noise_convention", t["noise_convention"],
                         f"must be one of {', '.join(NOISE_CONVENTIONS)}")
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
                  scenario=scenario, beyond=beyond)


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
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParamError("params file", str(p), f"cannot be read ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamError("params file", str(p), f"is not valid TOML ({exc})") from None
    return parse(data)


def defaults_text() -> str:
    return DEFAULTS_PATH.read_text(encoding="utf-8")
