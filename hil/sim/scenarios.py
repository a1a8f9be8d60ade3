"""The one scenario definition (SPEC section 3): trajectory, test, start pose, noise.

A `Scenario` holds everything a run needs, sampled once: the desired poses
Z_d(k) for k = 0..N (N+1 rows, the reference generator reads k and k+1), the
load-torque function, the start pose and the seeded measurement noise. The
same object serves the in-process runs, the CAN nodes and the sweep.

A trajectory is one of the paper's built-ins (`circle`, `s`, `eight`) or the
user's own path: a CSV file (`from_csv`, header `t,x,y` and optionally `theta`)
or arrays (`from_arrays`), resampled onto the controller's grid (docs/trajectories.md).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from math import pi
from pathlib import Path

import numpy as np
from ddtrack.codegen.config import TRAJECTORIES, Config, noise_sigma
from ddtrack.codegen.errors import DdtrackError, ParamError
from ddtrack.codegen.output import read_input
from ddtrack.hil.sim import metrics
from ddtrack.hil.sim.plant import TorqueFn, torque_for_test

TRAJECTORY_NAMES = {"circle": "Circle", "s": "S-shape", "eight": "8-shape"}
N_NOISE_CHANNELS = 4  # w_r, w_l, I_r, I_l
CSV_COLUMNS = ("t", "x", "y", "theta")  # theta optional
MAX_CSV_BYTES = 128 << 20  # a million samples of four full-precision numbers, with room
_USER_STREAM = len(TRAJECTORIES)  # the noise stream index of a user path (the built-ins use 0..2)
# Below this share of the path's top speed the tangent heading is held: at a stop it is undefined, and the
# spline through a stop rings (moves back and forth by micrometres), which would flip the tangent.
_STOPPED = 1e-3


class TrajectoryError(DdtrackError, ValueError):
    """A user path that cannot be run: names the file (or 'arrays'), the line and the column."""

    def __init__(self, source: str, line: int | None, column: str | None, reason: str) -> None:
        unit = "sample" if source == "arrays" else "line"  # arrays: the sample's index
        where = ", ".join(w for w in (source, None if line is None else f"{unit} {line}",
                                      None if column is None else f"column {column}") if w)
        super().__init__(f"trajectory {where}: {reason}")


def duration(cfg: Config, trajectory: str) -> float:
    sc = cfg.scenario
    return {"circle": sc.circle_period, "s": sc.s_duration, "eight": sc.figure8_period}[trajectory]


def path_xy(cfg: Config, trajectory: str, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Desired x, y and their time derivatives at times t."""
    sc = cfg.scenario
    if trajectory == "circle":
        rad, w = sc.circle_diameter / 2.0, 2.0 * pi / sc.circle_period
        return (rad * np.cos(w * t), rad * np.sin(w * t), -rad * w * np.sin(w * t), rad * w * np.cos(w * t))
    if trajectory == "s":
        # SPEC: the logistic S; the printed 1/e^(-3X) diverges.
        xx = t - sc.s_duration / 2.0
        from scipy.special import expit  # 1 / (1 + e^(-3X)) without overflow far from the middle

        yy = expit(3.0 * xx)
        return xx, yy, np.ones_like(t), 3.0 * yy * (1.0 - yy)
    if trajectory == "eight":
        # SPEC: X = 1.4 + 0.7 sin(pi t/15), Y = 0.6 + 0.7 sin(2 pi t/15); figure8_period is X's period.
        w = 2.0 * pi / sc.figure8_period
        return (1.4 + 0.7 * np.sin(w * t), 0.6 + 0.7 * np.sin(2.0 * w * t),
                0.7 * w * np.cos(w * t), 1.4 * w * np.cos(2.0 * w * t))
    raise ParamError("trajectory", trajectory, f"must be one of {', '.join(TRAJECTORIES)}")


def desired_poses(cfg: Config, trajectory: str, t: np.ndarray) -> np.ndarray:
    """(len(t), 3) array of x_d, y_d, theta_d (tangent heading, unwrapped)."""
    x, y, dx, dy = path_xy(cfg, trajectory, t)
    return np.column_stack([x, y, np.unwrap(np.arctan2(dy, dx))])


# ---- the user's own path --------------------------------------------------------------------------

@dataclass(frozen=True)
class UserPath:
    """A path as given: time stamps, positions, optional heading, and where each sample came from."""

    source: str  # the file name, or 'arrays'
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray | None  # unwrapped; None: the tangent heading
    lines: np.ndarray  # the file line of each sample (arrays: the sample index)

    def line_at(self, time: float) -> int:
        """The line of the last sample at or before `time` (run time, from the first stamp)."""
        i = int(np.searchsorted(self.t - self.t[0], time, side="right")) - 1
        return int(self.lines[max(0, min(i, len(self.lines) - 1))])


def is_builtin(trajectory: str) -> bool:
    return trajectory in TRAJECTORIES


def _check_samples(source: str, t: np.ndarray, cols: dict[str, np.ndarray], lines: np.ndarray, t_label: str) -> None:
    for name, v in cols.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise TrajectoryError(source, int(lines[bad[0]]), name, f"{float(v[bad[0]])!r} is not a finite number")
    if len(t) < 2:
        raise TrajectoryError(source, int(lines[-1]) if len(lines) else None, t_label,
                              f"a path needs at least 2 samples, this one has {len(t)}")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = bad[0] + 1
        raise TrajectoryError(source, int(lines[i]), t_label, f"time {float(t[i])!r} does not increase (the sample before "
                                                          f"is at {float(t[i - 1])!r}): time stamps must be strictly "
                                                          "increasing")


def user_path(t, x, y, theta=None, *, source: str = "arrays", lines=None, labels=None) -> UserPath:
    """A UserPath from arrays (seconds, metres, radians; theta wrapped or not), checked.
    `lines` / `labels`: how errors name a sample and a column (default: the index, the array name)."""
    cols = {"t": np.asarray(t, dtype=float), "x": np.asarray(x, dtype=float), "y": np.asarray(y, dtype=float)}
    if theta is not None:
        cols["theta"] = np.asarray(theta, dtype=float)
    n = len(cols["t"])
    label = {name: name for name in cols} | (labels or {})
    for name, v in cols.items():
        if v.ndim != 1 or len(v) != n:
            raise TrajectoryError(source, None, label[name], f"must be a 1-D array as long as t ({n}), has shape "
                                                             f"{v.shape}")
    lines = np.arange(n) if lines is None else np.asarray(lines)
    _check_samples(source, cols["t"], {label[k]: v for k, v in cols.items()}, lines, label["t"])
    th = None
    if theta is not None:
        th = np.unwrap(cols["theta"])
        step = np.abs(np.diff(th))
        bad = np.flatnonzero(step >= pi)
        if bad.size:  # a wrapped heading that turns by pi between two samples: either way is as likely
            i = bad[0] + 1
            raise TrajectoryError(source, int(lines[i]), label["theta"], f"the heading steps by {step[bad[0]]:.4g} rad "
                                  "from the sample before: pi or more is ambiguous (which way to turn?)")
    return UserPath(source, cols["t"], cols["x"], cols["y"], th, lines)


def read_csv(path: str | Path) -> UserPath:
    """Read and check a path file: header `t,x,y` (+ `theta`), one sample a line; '#' lines are comments."""
    source = str(path)
    try:
        text = read_input(path, MAX_CSV_BYTES).decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(source, None, None, f"cannot be read ({getattr(exc, 'strerror', None) or exc})") from None
    header = None
    rows: list[list[float]] = []
    lines: list[int] = []
    for lineno, fields in enumerate(csv.reader(io.StringIO(text)), 1):
        if not fields or not "".join(fields).strip() or fields[0].lstrip().startswith("#"):
            continue
        fields = [f.strip() for f in fields]
        if header is None:
            header = fields
            for j, name in enumerate(header, 1):
                if name not in CSV_COLUMNS:
                    raise TrajectoryError(source, lineno, f"{j} ({name!r})", "unknown column: the header is t,x,y "
                                                                            "and optionally theta")
                if header.count(name) > 1:
                    raise TrajectoryError(source, lineno, f"{j} ({name!r})", "column named twice")
            for name in CSV_COLUMNS[:3]:
                if name not in header:
                    raise TrajectoryError(source, lineno, None, f"the header has no '{name}' column (it needs "
                                                                "t,x,y and optionally theta)")
            continue
        if len(fields) != len(header):
            raise TrajectoryError(source, lineno, None, f"{len(fields)} fields, the header has {len(header)}")
        vals = []
        for j, (name, f) in enumerate(zip(header, fields), 1):
            try:
                vals.append(float(f))
            except ValueError:
                raise TrajectoryError(source, lineno, f"{j} ({name})", f"{f!r} is not a number") from None
        rows.append(vals)
        lines.append(lineno)
    if header is None:
        raise TrajectoryError(source, None, None, "is empty (it needs a header t,x,y and at least 2 samples)")
    a = np.array(rows, dtype=float).reshape(len(rows), len(header))
    col = {name: a[:, j] for j, name in enumerate(header)}
    ln = np.array(lines if lines else [1 + len(text.splitlines())], dtype=int)
    return user_path(col["t"], col["x"], col["y"], col.get("theta"), source=source, lines=ln,
                     labels={name: f"{j} ({name})" for j, name in enumerate(header, 1)})


def sample(up: UserPath, ts: float) -> np.ndarray:
    """The path on the controller's grid t0 + k Ts, k = 0..N, N = whole periods between the first and
    the last stamp: (N+1, 3) poses.

    Interpolant: scipy's CubicSpline (not-a-knot) through the samples, for x, y and a given theta.
    It passes through every sample, and it is twice continuously differentiable, so the tangent
    heading is C1 and the curvature continuous: the feedforward wheel speeds the firmware derives
    from consecutive poses have no steps between samples (a PCHIP or Akima interpolant is only C1:
    the curvature, hence the wheel-speed reference, would jump at every sample). With 2 samples the
    spline is the straight line, with 3 the parabola.
    """
    from scipy.interpolate import CubicSpline

    span = float(up.t[-1] - up.t[0])
    q = span / ts
    n = round(q) if abs(q - round(q)) < 1e-6 else math.floor(q)
    if n < 1:
        raise TrajectoryError(up.source, int(up.lines[-1]), "t", f"the path lasts {span:.6g} s, less than one "
                                                                  f"control period ({ts:g} s)")
    tk = up.t[0] + np.arange(n + 1) * ts
    tk[-1] = min(tk[-1], up.t[-1])  # rounding must not extrapolate past the last stamp
    sx, sy = CubicSpline(up.t, up.x), CubicSpline(up.t, up.y)
    x, y = sx(tk), sy(tk)
    if up.theta is not None:
        th = CubicSpline(up.t, up.theta)(tk)
        col = "theta"
    else:
        dx, dy = sx(tk, 1), sy(tk, 1)
        th = np.arctan2(dy, dx)
        speed = np.hypot(dx, dy)
        moving = speed > _STOPPED * speed.max()
        if not speed.max() > 0.0:
            raise TrajectoryError(up.source, int(up.lines[0]), "x,y", "the path never moves: give a theta column "
                                                                      "to turn on the spot")
        # Where the path stops the tangent is undefined: hold the last heading (the first one before it).
        idx = np.where(moving, np.arange(len(th)), 0)
        np.maximum.accumulate(idx, out=idx)
        idx[: int(np.argmax(moving))] = int(np.argmax(moving))
        th = np.unwrap(th[idx])
        col = "x,y (tangent heading)"
    step = np.abs(np.diff(th))
    bad = np.flatnonzero(step >= pi)
    if bad.size:
        k = int(bad[0])
        raise TrajectoryError(up.source, up.line_at((k + 1) * ts), col,
                              f"the heading steps by {step[k]:.4g} rad in one control period at t = {(k + 1) * ts:.4g} s"
                              " (a hairpin?): pi or more is ambiguous, the float and the fixed-point firmware "
                              "may turn opposite ways")
    return np.column_stack([x, y, th])
@dataclass(frozen=True)
class Scenario:
    trajectory: str  # a built-in name, or the user path's source (file name or 'arrays')
    test: int
    ts: float
    n_steps: int
    zd: np.ndarray  # (n_steps + 1, 3)
    start: tuple[float, float, float]
    noise: np.ndarray  # (n_steps, 4): additive noise on w_r, w_l, I_r, I_l
    substeps: int
    load: TorqueFn
    # (n_steps, 3): additive noise of the external pose fix on x, y, theta (outer loop's 'external' option)
    pose_noise: np.ndarray | None = None
    path: UserPath | None = None  # the user's samples (None for a built-in)

    @property
    def name(self) -> str:
        traj = TRAJECTORY_NAMES.get(self.trajectory) or Path(self.trajectory).name
        return f"{traj} / Test {self.test}"

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.n_steps) * self.ts

    def __repr__(self) -> str:  # one line: the arrays (poses, noise) are its fields, not its name
        start = ", ".join(f"{v:.4g}" for v in self.start)
        return (f"Scenario({self.trajectory!r}, test={self.test}, ts={self.ts:g}, n_steps={self.n_steps}, "
                f"start=({start}))")


def start_pose(spec: str | tuple[float, float, float], zd0: np.ndarray) -> tuple[float, float, float]:
    if spec == "path":
        return float(zd0[0]), float(zd0[1]), float(zd0[2])
    if spec == "origin":
        return 0.0, 0.0, 0.0
    return tuple(float(v) for v in spec)  # type: ignore[return-value]


def _scenario(cfg: Config, trajectory: str, stream: int, zd: np.ndarray, test: int, start, seed: int | None,
              path: UserPath | None = None) -> Scenario:
    if test not in (1, 2):
        raise ParamError("test", test, "must be 1 or 2")
    n = zd.shape[0] - 1
    sc = cfg.scenario
    sigma = noise_sigma(cfg)
    base = sc.noise_seed if seed is None else seed
    # One noise stream per (trajectory, test): every controller sees the same noise.
    rng = np.random.default_rng(np.random.SeedSequence([base, stream, test]))
    noise = sigma * rng.standard_normal((n, N_NOISE_CHANNELS))
    # The external fix's noise: its own stream, so the wheel and current noise above stay as they were.
    b = cfg.beyond
    rng_pose = np.random.default_rng(np.random.SeedSequence([base, stream, test, 1]))
    pose_noise = rng_pose.standard_normal((n, 3)) * np.array([b.ext_sigma_xy, b.ext_sigma_xy, b.ext_sigma_theta])
    return Scenario(trajectory=trajectory, test=test, ts=cfg.control.Ts, n_steps=n, zd=zd,
                    start=start_pose(sc.start if start is None else start, zd[0]),
                    noise=noise, substeps=sc.substeps, load=torque_for_test(test), pose_noise=pose_noise, path=path)


def from_path(cfg: Config, up: UserPath, test: int = 1, *, start: str | tuple[float, float, float] | None = None,
              seed: int | None = None) -> Scenario:
    """The scenario of a user path: resampled onto the controller's grid (`sample`), run from the first
    to the last stamp (the load torques of Test 2 see t = 0 at the first stamp), started at the path's
    first pose unless `start` (or the parameter file's scenario.start) says otherwise.

    A path that is a built-in one sample for sample (as `ddtrack trajectory export` writes it) runs as
    that built-in, with its noise stream: the exported file gives the built-in's run bit for bit."""
    same = _as_builtin(cfg, up)
    if same is not None:
        return _scenario(cfg, up.source, TRAJECTORIES.index(same[0]), same[1], test, start, seed, up)
    return _scenario(cfg, up.source, _USER_STREAM, sample(up, cfg.control.Ts), test, start, seed, up)


def _as_builtin(cfg: Config, up: UserPath, tol: float = 1e-12) -> tuple[str, np.ndarray] | None:
    """(name, poses) of the built-in path `up` holds at t = k Ts, k = 0..N, heading included; else None."""
    if up.theta is None:
        return None
    ts = cfg.control.Ts
    for name in TRAJECTORIES:
        n = int(round(duration(cfg, name) / ts))
        tk = np.arange(n + 1) * ts
        if len(up.t) != n + 1 or np.max(np.abs(up.t - tk)) > 1e-9:
            continue
        zd = desired_poses(cfg, name, tk)
        if np.max(np.abs(np.column_stack([up.x, up.y, up.theta]) - zd)) <= tol:
            return name, zd
    return None


def from_csv(cfg: Config, path: str | Path, test: int = 1, **kw) -> Scenario:
    """The scenario of a CSV path file (header t,x,y and optionally theta): `read_csv` + `from_path`."""
    return from_path(cfg, read_csv(path), test, **kw)


def from_arrays(cfg: Config, t, x, y, theta=None, test: int = 1, **kw) -> Scenario:
    """The scenario of a path given as arrays (seconds, metres, radians): `user_path` + `from_path`."""
    return from_path(cfg, user_path(t, x, y, theta), test, **kw)


def build(cfg: Config, trajectory: str, test: int, *, start: str | tuple[float, float, float] | None = None,
          seed: int | None = None) -> Scenario:
    """A built-in path by name, or a CSV path file by its name (every run type builds it here)."""
    if not is_builtin(trajectory):
        if not Path(trajectory).is_file():
            raise ParamError("trajectory", trajectory, f"must be one of {', '.join(TRAJECTORIES)} or a CSV file "
                                                       "(header t,x,y[,theta]; docs/trajectories.md)")
        return from_csv(cfg, trajectory, test, start=start, seed=seed)
    if test not in (1, 2):
        raise ParamError("test", test, "must be 1 or 2")
    ts = cfg.control.Ts
    n = int(round(duration(cfg, trajectory) / ts))
    zd = desired_poses(cfg, trajectory, np.arange(n + 1) * ts)
    return _scenario(cfg, trajectory, TRAJECTORIES.index(trajectory), zd, test, start, seed)


def resolve(cfg: Config, trajectory: str | None) -> str:
    """The trajectory a command runs: the option's (a built-in name or an existing file), else the
    parameter file's [trajectory] file."""
    if trajectory is not None:
        if not is_builtin(trajectory) and not Path(trajectory).is_file():
            raise ParamError("--trajectory", trajectory, f"must be one of {', '.join(TRAJECTORIES)} or a CSV file "
                                                         "(header t,x,y[,theta]; docs/trajectories.md)")
        return trajectory
    if cfg.trajectory is not None:
        return cfg.trajectory.file
    raise ParamError("--trajectory", None, f"is required: one of {', '.join(TRAJECTORIES)} or a CSV file "
                                           "(or a [trajectory] table in the parameter file)")


# ---- what the path asks of the motors -------------------------------------------------------------

def feedforward(zd: np.ndarray, ts: float, r: float, d: float) -> np.ndarray:
    """(N, 2) wheel speeds w_r, w_l [rad/s] that move the robot from Z_d(k) to Z_d(k+1) in one period
    (the reference generator's least-squares solution, paper eq. 5-7)."""
    dx, dy, dth = np.diff(zd, axis=0).T
    lin = (np.cos(zd[:-1, 2]) * dx + np.sin(zd[:-1, 2]) * dy) / (r * ts)
    rot = d * dth / (2.0 * r * ts)
    return np.column_stack([lin + rot, lin - rot])


def reachability(cfg: Config, sc: Scenario) -> str | None:
    """None if the path's feedforward wheel speeds stay within the motor's no-load speed at the
    supply limit (metrics.reachable_speed of the design's robot); else what and where."""
    robot = cfg.robot
    ff = np.abs(feedforward(sc.zd, sc.ts, robot.r, robot.d))
    reach = float(metrics.reachable_speed(robot, cfg.control.u_max))
    k, j = np.unravel_index(int(np.argmax(ff)), ff.shape)
    if ff[k, j] <= reach:
        return None
    over = np.flatnonzero(ff.max(axis=1) > reach)
    line = f", line {sc.path.line_at(over[0] * sc.ts)}" if sc.path is not None else ""
    return (f"trajectory {sc.trajectory}: the {'right' if j == 0 else 'left'} wheel's feedforward speed reaches "
            f"{ff[k, j]:.4g} rad/s at t = {k * sc.ts:.4g} s (first beyond at t = {over[0] * sc.ts:.4g} s{line}); "
            f"the motor reaches {reach:.4g} rad/s with no load at "
            f"{float(metrics.supply_limit(robot, cfg.control.u_max)):g} V: it CANNOT FOLLOW")


def check_reachable(cfg: Config, sc: Scenario, strict: bool, warn) -> None:
    """Before a run: a path beyond the motor is a warning (`warn(text)`), or an error with --strict."""
    msg = reachability(cfg, sc)
    if msg is None:
        return
    if strict:
        raise DdtrackError(f"{msg} (--strict)")
    warn(f"ddtrack: warning: {msg}")


def export_csv(cfg: Config, trajectory: str) -> str:
    """A built-in path as a path file at the controller's grid (t,x,y,theta; theta unwrapped), printed
    with 17 significant digits: read back, it gives the built-in's poses."""
    if not is_builtin(trajectory):
        raise ParamError("NAME", trajectory, f"must be one of {', '.join(TRAJECTORIES)}")
    ts = cfg.control.Ts
    n = int(round(duration(cfg, trajectory) / ts))
    t = np.arange(n + 1) * ts
    zd = desired_poses(cfg, trajectory, t)
    out = io.StringIO()
    out.write(f"# ddtrack trajectory export {trajectory}: {TRAJECTORY_NAMES[trajectory]}, Ts = {ts:g} s "
              "(docs/trajectories.md)\n")
    out.write("t,x,y,theta\n")
    for tk, (x, y, th) in zip(t, zd):
        out.write(f"{float(tk)!r},{float(x)!r},{float(y)!r},{float(th)!r}\n")  # numpy 2 reprs np.float64(...)
    return out.getvalue()


__all__ = [
    "Scenario",
    "TrajectoryError",
    "UserPath",
    "build",
    "check_reachable",
    "export_csv",
    "feedforward",
    "from_arrays",
    "from_csv",
    "from_path",
    "reachability",
    "read_csv",
    "resolve",
    "sample",
    "user_path",
]
