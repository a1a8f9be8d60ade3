"""The design step's checks of derived quantities, and its numerical guard.

`check_derived` refuses, naming the field, the combinations of in-range fields that no design or
run can use (a run under 2 samples, more sub-steps than a run may take, a time constant the
RK4 plant step cannot resolve). `numerics` turns every floating-point warning and numerical
exception inside the design into one `DesignError` that names the field(s) responsible.
"""
from __future__ import annotations

import cmath
import contextlib
import warnings
from collections.abc import Callable, Iterator
from dataclasses import fields, is_dataclass, replace

import numpy as np
from ddtrack.codegen.config import Config
from ddtrack.codegen.errors import _REPR, DdtrackError, DesignError, ParamError

MIN_RUN_SAMPLES = 2
MAX_RUN_SAMPLES = 1_000_000  # one run's arrays: ~100 MB at this length
MAX_RUN_SUBSTEPS = 10_000_000  # RK4 sub-steps of one run (samples x substeps): minutes of plant time at most
RK4_STABLE = 2.5  # h |lambda| limit of the plant's RK4 step (RK4's real-axis limit is 2.785)
MAX_TS_OVER_TAU = 500.0  # exp(-Ts/tau) beyond this underflows in the ZOH model

DURATION_FIELDS = {"circle": "circle_period", "s": "s_duration", "eight": "figure8_period"}


def motor_rate(robot) -> float:
    """Largest |eigenvalue| of one wheel's [w, I] dynamics [1/s] (closed form, no numerics library)."""
    tr = robot.B / robot.J + robot.Ra / robot.La
    det = (robot.B * robot.Ra + robot.km * robot.kb) / (robot.J * robot.La)
    disc = cmath.sqrt(tr * tr / 4.0 - det)
    return max(abs(-tr / 2.0 + disc), abs(-tr / 2.0 - disc))


def check_derived(cfg: Config) -> None:
    ts, sc = cfg.control.Ts, cfg.scenario
    for name in DURATION_FIELDS.values():
        value = getattr(sc, name)
        n = round(value / ts)
        if n < MIN_RUN_SAMPLES:
            raise ParamError(f"scenario.{name}", value, f"gives a run of {n} sample(s) at control.Ts = {ts:g}; "
                                                        f"it needs at least {MIN_RUN_SAMPLES}")
        if n > MAX_RUN_SAMPLES:
            raise ParamError(f"scenario.{name}", value, f"gives a run of {n} samples at control.Ts = {ts:g}; "
                                                        f"at most {MAX_RUN_SAMPLES} are allowed")
        if n * sc.substeps > MAX_RUN_SUBSTEPS:
            raise ParamError("scenario.substeps", sc.substeps, f"x {n} samples (scenario.{name}) = "
                                                               f"{n * sc.substeps} RK4 sub-steps per run; at most "
                                                               f"{MAX_RUN_SUBSTEPS} are allowed")
    rate = motor_rate(cfg.robot)
    if rate * ts / sc.substeps > RK4_STABLE:
        raise ParamError("scenario.substeps", sc.substeps,
                         f"the plant's RK4 step Ts/substeps = {ts / sc.substeps:.3g} s does not resolve its fastest "
                         f"time constant {1.0 / rate:.3g} s (robot.La/robot.Ra, robot.J/robot.B); "
                         f"need substeps >= {int(rate * ts / RK4_STABLE) + 1}")
    if rate * ts > MAX_TS_OVER_TAU:
        raise ParamError("control.Ts", ts, f"is {rate * ts:.3g} times the plant's fastest time constant "
                                           f"{1.0 / rate:.3g} s; at most {MAX_TS_OVER_TAU:g} times")


# Numerical failures: every numpy/scipy/python-control floating-point problem arrives as one of these
# once warnings are errors and numpy raises.
NUMERICAL = (ArithmeticError, np.linalg.LinAlgError, ValueError, IndexError, Warning)


@contextlib.contextmanager
def raising() -> Iterator[None]:
    """Inside: numpy raises on overflow, invalid and divide (not underflow: a tiny result is fine), and every
    warning is an exception."""
    with np.errstate(over="raise", invalid="raise", divide="raise"), warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def _leaves(obj, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if is_dataclass(v):
            out.update(_leaves(v, key + "."))
        else:
            out[key] = v
    return out


def _with(cfg: Config, key: str, value) -> Config:
    section, name = key.split(".", 1)
    return replace(cfg, **{section: replace(getattr(cfg, section), **{name: value})})


def blame(cfg: Config, reference: Config, run: Callable[[Config], object], limit: int = 6) -> list[str]:
    """The fields of `cfg` that alone make `run` fail when set on `reference` (which passes)."""
    mine, ref = _leaves(cfg), _leaves(reference)
    differ = [k for k in mine if "." in k and mine[k] != ref[k]]
    guilty = []
    for key in differ[:limit]:
        try:
            with raising():
                run(_with(reference, key, mine[key]))
        except (DdtrackError, *NUMERICAL):
            guilty.append(key)
    return guilty or differ[:limit]


def guarded(run: Callable[[Config], object], cfg: Config, reference: Callable[[Config], Config]):
    """`run(cfg)` with numerical warnings as errors; a numerical failure becomes one DesignError naming the
    responsible field(s) (`reference(cfg)` gives the matching default set to compare with)."""
    try:
        with raising():
            return run(cfg)
    except DdtrackError:
        raise
    except NUMERICAL as exc:
        what = f"{type(exc).__name__}: {exc}".splitlines()[0][:160]
        try:
            keys = blame(cfg, reference(cfg), run)
        except Exception:  # the blame is a courtesy; the failure itself is what is reported
            keys = []
        leaves = _leaves(cfg)
        named = ", ".join(f"{k} = {_REPR.repr(leaves[k])}" for k in keys) or "the parameter file"
        raise DesignError(f"{named}: the design fails numerically ({what}); choose a value nearer the default "
                          f"(`ddtrack params`)") from None
