"""ddtrack: tracking control of a two-wheel differential-drive robot, as MCU firmware.

The handful of things a controls engineer scripts with::

    import ddtrack
    params = ddtrack.load_params()              # the calibrated set, as every command uses
    d = ddtrack.design(params)                  # gains, frozen firmware parameters, StateSpace models
    sc = ddtrack.scenario("eight", test=2)      # a built-in path (or a CSV file of your own)
    res = ddtrack.run(d, sc, "lqr", arith="fixed")
    print(res.metrics)

Subpackages: `ddtrack.firmware` (what runs on the MCU), `ddtrack.codegen` (offline design,
fixed-point scaling, C generator and C build), `ddtrack.hil` (plant, scenarios, metrics, CAN
link, studies, command line). Importing `ddtrack` is cheap: the design tooling (python-control,
scipy) and matplotlib load when a function that needs them is first called.
"""
from __future__ import annotations

import os as _os
import signal as _signal
import sys as _sys


def _early_exit(signum, frame) -> None:  # pragma: no cover - exercised by tests/test_interrupt.py
    name = "interrupted (SIGINT)" if signum == _signal.SIGINT else "terminated (SIGTERM)"
    _os.write(2, f"ddtrack: {name}\n".encode())
    _os._exit(128 + signum)


# Run as the `ddtrack` command (not imported by a script): a Ctrl-C or SIGTERM while the modules load,
# before the command line's own handling starts (hil/cli/main.py), ends with the same one line and no
# traceback; nothing has been written yet.
if "ddtrack.hil.cli" in _sys.orig_argv[1:3] or _os.path.basename(_sys.orig_argv[1] if len(_sys.orig_argv) > 1
                                                                   else "") == "ddtrack":
    _signal.signal(_signal.SIGINT, _early_exit)
    _signal.signal(_signal.SIGTERM, _early_exit)

import importlib as _importlib  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import TYPE_CHECKING  # noqa: E402

from ddtrack.codegen.errors import DdtrackError, DesignError, ParamError  # noqa: E402
from ddtrack.codegen.cbuild import SIM_ARITHMETICS as ARITHMETICS  # noqa: E402  (what `run` takes)
from ddtrack.firmware.signals import Measurement, Pose, Voltages, WheelRef  # noqa: E402
from ddtrack.hil.cli.main import package_version  # noqa: E402

# Name -> module, loaded on first use (PEP 562): the parameter file's module is more than `ddtrack --help` needs.
_LAZY = {
    "CONTROLLERS": "ddtrack.codegen.config", "TESTS": "ddtrack.codegen.config",
    "TRAJECTORIES": "ddtrack.codegen.config", "Config": "ddtrack.codegen.config",
}
if TYPE_CHECKING:
    from ddtrack.codegen.config import CONTROLLERS, TESTS, TRAJECTORIES, Config
    from ddtrack.codegen.design import Design
    from ddtrack.hil.sim.loop import CaseResult
    from ddtrack.hil.sim.scenarios import Scenario


def __getattr__(name: str):
    if name == "__version__":  # asked for each time: importlib.metadata costs a tenth of a second
        return package_version()
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value = getattr(_importlib.import_module(_LAZY[name]), name)  # later lookups skip this
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY, "__version__"})


PARAM_SETS = ("calibrated", "printed")

# Every public name, the lazy ones of _LAZY included (tests/test_startup.py checks the two agree with __dir__).
__all__ = [
    "__version__", "load_params", "design", "scenario", "run", "controllers", "figure",
    "Config", "Measurement", "Pose", "Voltages", "WheelRef",
    "DdtrackError", "ParamError", "DesignError",
    "CONTROLLERS", "TRAJECTORIES", "TESTS", "ARITHMETICS", "PARAM_SETS",
]


def load_params(path: str | Path | None = None, *, param_set: str = "calibrated") -> Config:
    """Load and validate a parameter file.

    Parameters
    ----------
    path : str or Path, optional
        A TOML parameter file (write one with ``ddtrack params > my.toml``). The defaults when None.
    param_set : {'calibrated', 'printed'}
        'calibrated' (default, as every ``ddtrack`` command): Table II with the SPEC's calibration
        (La = 3.6 mH); 'printed': Table II as printed.

    Returns
    -------
    Config
        The frozen parameter record.

    Raises
    ------
    ParamError
        A field is missing, out of range or of the wrong type; the message names it.
    """
    from ddtrack.codegen import config

    return config.load(path).robot_set(param_set)


def design(params: Config | None = None) -> Design:
    """The offline design: LQR gain, PID and FLC parameters, LQI and outer loop, fixed-point scaling.

    Parameters
    ----------
    params : Config, optional
        From `load_params`; the calibrated defaults when None.

    Returns
    -------
    Design
        ``.ad``, ``.bd`` (ZOH model), ``.k`` (LQR gain), ``.firmware`` (the frozen parameters the C
        headers carry), and python-control objects: ``.wheel_model`` (the discrete wheel pair),
        ``.lqr_closed_loop`` and ``.pid_closed_loop``.

    Raises
    ------
    DesignError
        Uncontrollable model, bad weights, no stabilising Riccati solution, a scaling that does not fit.
    """
    from ddtrack.codegen.design import design as _design

    return _design(load_params() if params is None else params)


def scenario(trajectory: str | Path, test: int = 1, *, params: Config | None = None,
             start: str | tuple[float, float, float] | None = None, seed: int | None = None) -> Scenario:
    """One run's definition: desired poses on the controller's grid, load torques, start pose, noise.

    Parameters
    ----------
    trajectory : str or Path
        'circle', 's' or 'eight' (SPEC section 3), or the path of a CSV file with columns
        ``t,x,y[,theta]`` (see docs/trajectories.md).
    test : {1, 2}
        1: no load torque; 2: the paper's load torques.
    params : Config, optional
        From `load_params`; the calibrated defaults when None.
    start : {'path', 'origin'} or (x, y, theta), optional
        Start pose; the parameter file's choice when None.
    seed : int, optional
        Noise seed; the parameter file's when None.

    Returns
    -------
    Scenario
    """
    from ddtrack.hil.sim import scenarios

    cfg = load_params() if params is None else params
    return scenarios.build(cfg, str(trajectory), test, start=start, seed=seed)


def controllers() -> tuple[str, ...]:
    """Every controller name `run` takes.

    Returns
    -------
    tuple of str
        The paper's three ('lqr', 'pid', 'flc'), then the project's own (LQI, LQG, pose-tracking outer loop).
    """
    from ddtrack.codegen.config import CONTROLLERS
    from ddtrack.hil.studies.beyond import BEYOND_CONTROLLERS

    return CONTROLLERS + tuple(BEYOND_CONTROLLERS)


def run(design: Design, scenario: Scenario, controller: str, arith: str = "float", *,
        flc_path: str = "exact") -> CaseResult:
    """One closed-loop run in this process: the plant simulator and the firmware, every 10 ms.

    Parameters
    ----------
    design : Design
        From `design`.
    scenario : Scenario
        From `scenario`.
    controller : str
        One of `controllers()`, e.g. 'lqr', 'pid', 'flc', 'lqi', 'lqr+pose', 'lqi+pose+ext'.
    arith : str
        'float' or 'fixed' (the int32/int64 firmware the C mirrors), 'c' (the C firmware in this
        process), 'pil-m4' / 'pil-m0' (its Cortex-M4F / M0 build on the unicorn emulator): `ARITHMETICS`.
    flc_path : {'exact', 'lut'}
        The fixed FLC's evaluation: Mamdani inference, or the control-surface table.

    Returns
    -------
    CaseResult
        ``.metrics`` (EM, REM, LEM), ``.verdict`` (OK, SATURATED, CANNOT FOLLOW or DIVERGED, with its
        figures), ``.record`` (pose, wheel speeds, references, voltages, torques per sample) and
        ``.scenario``.
    """
    from ddtrack.hil.sim.loop import run_case

    return run_case(design, scenario, controller, arith, flc_path=flc_path)


def figure(result: CaseResult, path: str | Path | None = None):
    """The figure of one run, as ``ddtrack simulate --out`` draws it.

    Parameters
    ----------
    result : CaseResult
        From `run`.
    path : str or Path, optional
        Also write it there (PNG, 150 dpi).

    Returns
    -------
    matplotlib.figure.Figure
        Desired and actual path with heading arrows, wheel speeds and their references, motor torques.
    """
    from ddtrack.codegen.config import TESTS
    from ddtrack.hil.studies import report, reproduce

    sc = result.scenario
    task = reproduce.Task("", sc.trajectory, sc.test, result.controller, result.arith, keep_record=True)
    row = reproduce.row_from_result(task, result)
    fig = report.case_fig([row if te == sc.test else None for te in TESTS],
                          f"{result.controller}, {sc.name} ({result.arith})")
    if path is not None:
        fig.savefig(path, dpi=report.DPI)
    return fig
