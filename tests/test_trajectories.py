"""The user's own paths (issue 11, part 2): CSV and array input, its checks, the resampling, the
[trajectory] table, `ddtrack trajectory export`, and runs of a CSV path in float and fixed point.

The resampling oracles are the closed forms of the paths the files sample, not the production code.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest
from ddtrack.codegen import config
from ddtrack.hil.cli.main import main
from ddtrack.hil.sim import scenarios

ROOT = Path(__file__).resolve().parents[1]
LEMNISCATE = ROOT / "docs" / "examples" / "lemniscate.csv"


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _circle_csv(path: Path, dt: float, duration: float = 6.0, theta: str | None = None, r: float = 2.0,
                period: float = 30.0) -> Path:
    t = np.arange(round(duration / dt) + 1) * dt
    w = 2 * math.pi / period
    cols = [t, r * np.cos(w * t), r * np.sin(w * t)]
    head = "t,x,y"
    if theta is not None:
        th = w * t + math.pi / 2
        cols.append(np.angle(np.exp(1j * th)) if theta == "wrapped" else th)
        head += ",theta"
    lines = [head] + [",".join(repr(float(v)) for v in row) for row in zip(*cols)]
    return _write(path, "\n".join(lines) + "\n")


def _simulate_error(capsys, path, *extra):
    code = main(["simulate", "--controller", "lqr", "--trajectory", str(path), "--test", "1", *extra])
    err = capsys.readouterr().err.strip()
    return code, err


# ---- every bad file class: one line naming file, line and column, exit 2 -----------------------------------

BAD_FILES = {
    # name: (file text, line, column text in the message, reason fragment)
    "not finite": ("t,x,y\n0,0,0\n0.5,nan,0\n1,1,0\n", 3, "column 2 (x)", "not a finite number"),
    "infinite": ("t,x,y\n0,0,0\n0.5,0.5,inf\n1,1,0\n", 3, "column 3 (y)", "not a finite number"),
    "not a number": ("t,x,y\n0,0,0\n0.5,abc,0\n1,1,0\n", 3, "column 2 (x)", "is not a number"),
    "time not increasing": ("t,x,y\n0,0,0\n1,0.5,0\n1,1,0\n", 4, "column 1 (t)", "strictly increasing"),
    "time going back": ("# a comment line\nt,x,y\n0,0,0\n2,0.5,0\n1,1,0\n", 5, "column 1 (t)", "strictly increasing"),
    "fewer than 2 samples": ("t,x,y\n0,0,0\n", 2, "column 1 (t)", "at least 2 samples"),
    "no samples": ("t,x,y\n", 2, "column 1 (t)", "at least 2 samples"),
    "heading step of pi (theta)": (("t,x,y,theta\n0,0,0,0\n0.01,0.001,0,0\n0.02,0.002,0,3.141592653589793\n"
                                    "0.03,0.003,0,3.141592653589793\n"), 4, "column 4 (theta)", "ambiguous"),
    "hairpin (tangent heading)": ("t,x,y\n0,0,0\n1,0.1,0\n2,0,0\n", None, "column x,y (tangent heading)",
                                  "ambiguous"),
    "missing column": ("t,x\n0,0\n1,1\n", 1, None, "no 'y' column"),
    "unknown column": ("t,x,y,z\n0,0,0,0\n1,1,0,0\n", 1, "column 4 ('z')", "unknown column"),
    "short row": ("t,x,y\n0,0,0\n1,1\n", 3, None, "2 fields, the header has 3"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_is_one_line_error_naming_file_line_column(tmp_path, capsys, case):
    text, line, column, reason = BAD_FILES[case]
    path = _write(tmp_path / "bad path.csv", text)
    code, err = _simulate_error(capsys, path)
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("ddtrack: error: trajectory ")
    assert str(path) in err and reason in err
    if line is not None:
        assert f"line {line}," in err or err.count(f"line {line}:") == 1
    else:
        assert "line " in err
    if column is not None:
        assert column in err


def test_hairpin_error_names_the_sample_of_the_turn(tmp_path, capsys):
    # Out 1 m along x in 1 s, back in the next: the tangent flips between the samples at t = 1 s (line 3).
    path = _write(tmp_path / "hairpin.csv", "t,x,y\n0,0,0\n1,1,0\n2,0,0\n")
    code, err = _simulate_error(capsys, path)
    assert code == 2 and ", line 3, column x,y (tangent heading)" in err and "hairpin" in err


def test_unreadable_and_unknown_names(tmp_path, capsys):
    code, err = _simulate_error(capsys, tmp_path / "missing.csv")
    assert code == 2 and len(err.splitlines()) == 1 and "missing.csv" in err and "CSV file" in err


def test_path_beyond_the_motor_warns_and_strict_makes_it_an_error(tmp_path, capsys):
    # 40 m straight in 2 s: 20 m/s, 216 rad/s at the wheels; the motor reaches 169.8 rad/s at 12 V.
    path = _write(tmp_path / "fast.csv", "t,x,y\n0,0,0\n1,20,0\n2,40,0\n")
    code = main(["simulate", "--controller", "pid", "--trajectory", str(path), "--test", "1"])
    cap = capsys.readouterr()
    assert code == 0
    warn = [ln for ln in cap.err.splitlines() if ln.startswith("ddtrack: warning:")]
    assert len(warn) == 1 and "216.2 rad/s" in warn[0] and "169.8 rad/s" in warn[0] and "t = 0 s" in warn[0]
    assert "CANNOT FOLLOW" in cap.out
    code, err = _simulate_error(capsys, path, "--strict")
    assert code == 2 and len(err.splitlines()) == 1 and "216.2 rad/s" in err and "at t = " in err


# ---- resampling: the closed form is the oracle ----------------------------------------------------------------

def test_coarse_samples_resampled_by_the_cubic_spline(tmp_path, cfg):
    """A circle sampled every 0.5 s, on the 10 ms grid. Away from the ends (two sample intervals),
    each coordinate within the cubic spline's error bound (5/384) h^4 max|d4x/dt4| = (5/384) h^4 R w^4
    and the tangent heading within the derivative's bound h^3 R w^4 / 24 over the speed R w. The
    not-a-knot end conditions are worse in the end intervals: the whole run within 1e-5 m and
    3e-4 rad (measured 6.8e-6 m and 2.1e-4 rad, 2x and 10x the interior bounds)."""
    r, period, h = 2.0, 30.0, 0.5
    w = 2 * math.pi / period
    sc = scenarios.from_csv(cfg, _circle_csv(tmp_path / "c.csv", h, duration=10.0), 1)
    assert sc.n_steps == 1000 and sc.zd.shape == (1001, 3)
    t = np.arange(1001) * 0.01
    ex, ey = np.abs(sc.zd[:, 0] - r * np.cos(w * t)), np.abs(sc.zd[:, 1] - r * np.sin(w * t))
    eth = np.abs(sc.zd[:, 2] - (w * t + math.pi / 2))
    inner = slice(100, -100)
    assert max(ex[inner].max(), ey[inner].max()) < 5 / 384 * h ** 4 * r * w ** 4
    assert eth[inner].max() < h ** 3 * r * w ** 4 / 24 / (r * w)
    assert max(ex.max(), ey.max()) < 1e-5 and eth.max() < 3e-4
    assert sc.start == pytest.approx((r, 0.0, math.pi / 2), abs=3e-4)


@pytest.mark.parametrize("theta", ["wrapped", "unwrapped"])
def test_theta_column_is_unwrapped_and_interpolated(tmp_path, cfg, theta):
    w = 2 * math.pi / 3.0  # three laps in 9 s: the wrapped column jumps by 2 pi every lap
    sc = scenarios.from_csv(cfg, _circle_csv(tmp_path / "c.csv", 0.1, duration=9.0, theta=theta, period=3.0), 1)
    t = np.arange(sc.n_steps + 1) * 0.01
    assert np.max(np.abs(sc.zd[:, 2] - (w * t + math.pi / 2))) < 1e-3
    assert sc.zd[-1, 2] == pytest.approx(3 * 2 * math.pi + math.pi / 2, abs=1e-3)


def test_irregular_stamps_run_first_to_last_and_start_on_the_path(tmp_path, cfg):
    # Straight line at 0.2 m/s, stamps at irregular times from 0.5 s to 10.5 s.
    t = np.array([0.5, 0.73, 1.9, 2.0, 4.4, 7.25, 9.0, 10.5])
    _write(tmp_path / "line.csv", "t,x,y\n" + "".join(f"{tk},{0.2 * tk},{1.0}\n" for tk in t))
    sc = scenarios.from_csv(cfg, tmp_path / "line.csv", 2)
    assert sc.n_steps == 1000  # (10.5 - 0.5) / 0.01
    assert sc.zd[:, 0] == pytest.approx(0.2 * (0.5 + np.arange(1001) * 0.01), abs=1e-12)
    assert sc.zd[:, 1] == pytest.approx(1.0, abs=1e-12) and sc.zd[:, 2] == pytest.approx(0.0, abs=1e-12)
    assert sc.start == pytest.approx((0.1, 1.0, 0.0), abs=1e-12)
    assert scenarios.from_csv(cfg, tmp_path / "line.csv", 2, start="origin").start == (0.0, 0.0, 0.0)
    assert scenarios.from_csv(cfg, tmp_path / "line.csv", 2, start=(1.0, 2.0, 3.0)).start == (1.0, 2.0, 3.0)


def test_a_stop_holds_the_heading(cfg):
    """Along +y at 0.1 m/s, a smooth stop over [1.5, 2] s, still until 4 s, off again: the tangent is
    undefined while still and the spline rings there (micrometres back and forth); the heading holds."""
    t = np.arange(0, 6.001, 0.01)
    ramp_down, ramp_up = np.cos((t - 1.5) * np.pi) ** 2, np.sin((t - 4) * np.pi) ** 2
    v = 0.1 * np.where(t < 1.5, 1.0, np.where(t < 2, ramp_down, np.where(t < 4, 0.0, np.where(t < 4.5, ramp_up, 1.0))))
    y = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * 0.01)])
    sc = scenarios.from_arrays(cfg, t, np.zeros_like(t), y, test=1)
    assert sc.zd[:, 2] == pytest.approx(math.pi / 2, abs=1e-12)
    # Still for the first 2 s: the heading is the first moving sample's (here -y).
    v = 0.1 * np.where(t < 2, 0.0, np.where(t < 2.5, np.sin((t - 2) * np.pi) ** 2, 1.0))
    y = -np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * 0.01)])
    sc = scenarios.from_arrays(cfg, t, np.zeros_like(t), y, test=1)
    assert sc.zd[:, 2] == pytest.approx(-math.pi / 2, abs=1e-12)


def test_arrays_api_equals_the_file(tmp_path, cfg):
    path = _circle_csv(tmp_path / "c.csv", 0.25, duration=5.0)
    a = np.loadtxt(path, delimiter=",", skiprows=1)
    by_file = scenarios.from_csv(cfg, path, 2)
    by_arrays = scenarios.from_arrays(cfg, a[:, 0], a[:, 1], a[:, 2], test=2)
    assert np.array_equal(by_file.zd, by_arrays.zd) and np.array_equal(by_file.noise, by_arrays.noise)
    with pytest.raises(scenarios.TrajectoryError, match="arrays, sample 2, column t"):
        scenarios.from_arrays(cfg, [0.0, 1.0, 1.0], [0, 1, 2], [0, 0, 0])


# ---- export, round trip, TOML ----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["circle", "s", "eight"])
def test_export_reads_back_as_the_builtin(tmp_path, capsys, cfg, name):
    assert main(["trajectory", "export", name]) == 0
    path = _write(tmp_path / f"{name}.csv", capsys.readouterr().out)
    back = scenarios.from_csv(cfg, path, 1)
    ref = scenarios.build(cfg, name, 1)
    assert back.n_steps == ref.n_steps and back.start == pytest.approx(ref.start, abs=1e-15)
    assert np.max(np.abs(back.zd - ref.zd)) < 1e-12


@pytest.mark.parametrize("test", [1, 2])
def test_exported_eight_runs_as_the_builtin_bit_for_bit(tmp_path, capsys, test):
    """`trajectory export eight > e.csv; simulate --trajectory e.csv` is the built-in run, noise included."""
    assert main(["trajectory", "export", "eight"]) == 0
    path = _write(tmp_path / "eight.csv", capsys.readouterr().out)
    runs = []
    for i, traj in enumerate(("eight", str(path))):
        assert main(["simulate", "--controller", "lqr", "--trajectory", traj, "--test", str(test),
                     "--out", str(tmp_path / str(i))]) == 0
        capsys.readouterr()
        res = json.loads((tmp_path / str(i) / f"lqr_eight_test{test}_calibrated.json").read_text())
        rec = (tmp_path / str(i) / f"lqr_eight_test{test}_calibrated.csv").read_text()
        runs.append(({k: res[k] for k in ("EM", "REM", "LEM", "chatter", "verdict")}, rec))
    assert runs[1] == runs[0]


def test_a_path_off_the_builtin_by_a_nanometre_is_a_user_path(tmp_path, capsys, cfg):
    assert main(["trajectory", "export", "eight"]) == 0
    lines = capsys.readouterr().out.splitlines()
    t, x, y, th = lines[500].split(",")
    lines[500] = ",".join([t, repr(float(x) + 1e-9), y, th])
    path = _write(tmp_path / "eight.csv", "\n".join(lines) + "\n")
    ref, user = scenarios.build(cfg, "eight", 1), scenarios.build(cfg, str(path), 1)
    assert np.max(np.abs(user.zd - ref.zd)) < 2e-9  # the same path to a nanometre ...
    assert not np.array_equal(user.noise, ref.noise)  # ... but not the built-in: the user paths' noise stream


def test_no_noise_is_noise_power_zero(tmp_path, capsys):
    toml = config.defaults_text().replace("noise_power = 0.0015", "noise_power = 0.0")
    _write(tmp_path / "quiet.toml", toml)
    outs = []
    for extra in (["--no-noise"], ["--params", str(tmp_path / "quiet.toml")], []):
        assert main(["simulate", "--controller", "pid", "--trajectory", "s", "--test", "1", *extra]) == 0
        outs.append(capsys.readouterr().out.split("EM ")[1].split()[0])
    assert outs[0] == outs[1] != outs[2]


def test_trajectory_table_relative_to_the_toml(tmp_path, capsys):
    sub = tmp_path / "cfg"
    sub.mkdir()
    _circle_csv(sub / "mine.csv", 0.5, duration=4.0)
    _write(sub / "p.toml", config.defaults_text() + '\n[trajectory]\nfile = "mine.csv"\n')
    cfg = config.load(sub / "p.toml")
    assert Path(cfg.trajectory.file) == sub / "mine.csv"
    assert main(["simulate", "--params", str(sub / "p.toml"), "--controller", "pid", "--test", "1"]) == 0
    assert "mine.csv T1 pid" in capsys.readouterr().out
    _write(sub / "q.toml", config.defaults_text() + '\n[trajectory]\nfile = "nowhere.csv"\n')
    assert main(["simulate", "--params", str(sub / "q.toml"), "--controller", "pid", "--test", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "trajectory.file" in err and "nowhere.csv" in err


# ---- a CSV path through simulate, float and fixed point --------------------------------------------------------

@pytest.mark.parametrize("controller", ["lqr", "pid", "flc", "lqi", "lqr+pose", "pid+pose", "flc+pose", "lqi+pose"])
def test_csv_path_float_and_fixed_agree(tmp_path, capsys, controller):
    """The worked example (docs/trajectories.md), Test 2, through `simulate` in float and fixed point:
    fixed within 2 % of float, except the FLC under the outer loop, which is chaotic in float already
    (docs/fixed_point.md, test_flc_with_outer_loop_is_chaotic_in_float): it runs, and says so."""
    em = {}
    for arith in ("float", "fixed"):
        assert main(["simulate", "--controller", controller, "--trajectory", str(LEMNISCATE), "--test", "2",
                     "--arith", arith, "--out", str(tmp_path / arith)]) == 0
        out = capsys.readouterr().out
        doc = json.loads((tmp_path / arith / f"{controller}_lemniscate_test2_calibrated.json").read_text())
        assert doc["trajectory"] == str(LEMNISCATE) and f"({arith}): {doc['verdict']}  EM " in out
        em[arith] = doc["EM"]
        if controller != "flc+pose":
            assert doc["verdict"] == "OK"
    if controller != "flc+pose":
        assert em["fixed"] == pytest.approx(em["float"], rel=0.02)


def test_sweep_and_hil_take_a_path_file_and_check_it_first(tmp_path, capsys):
    path = _circle_csv(tmp_path / "short.csv", 0.5, duration=3.0)
    out = tmp_path / "sw"
    assert main(["sweep", "--trajectory", str(path), "--runs", "2", "--controllers", "pid", "--test", "1",
                 "--jobs", "1", "--no-figure", "--out", str(out)]) == 0
    capsys.readouterr()
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["spec"]["trajectory"] == str(path) and sum(doc["summary"]["pid"]["verdicts"].values()) == 2
    bad = _write(tmp_path / "bad.csv", "t,x,y\n0,0,0\n0,1,0\n")
    for argv in (["sweep", "--trajectory", str(bad), "--runs", "1", "--out", str(out)],
                 ["hil", "run", "--interface", "virtual", "--trajectory", str(bad), "--out", str(tmp_path / "h")]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "bad.csv, line 3, column 1 (t)" in err and "strictly increasing" in err


def test_a_reader_that_leaves_early_ends_the_command_quietly():
    """`ddtrack trajectory export eight | head`: exit 141 (as on SIGPIPE), no traceback."""
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-m", "ddtrack.hil.cli", "trajectory", "export", "eight"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # the reader is gone before the command writes: its write fails (EPIPE)
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141 and err == "", err
