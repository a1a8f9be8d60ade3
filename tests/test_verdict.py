"""Runs that say when they fail (issue 11, part 3): the verdict OK / SATURATED / CANNOT FOLLOW /
DIVERGED, its figures, and where it is shown (simulate, reproduce, sweep, HIL summary), with
--strict. The cases are real runs: a 20 m circle in 3.14 s (beyond the motor), in 4.5 s (reachable,
but at the voltage limit a third of the time), the printed set's unstable PID, the paper's 8."""
import csv
import json
import math

import numpy as np
import pytest
from ddtrack.codegen import config
from ddtrack.hil.cli.main import main
from ddtrack.hil.sim import metrics
from scipy.integrate import solve_ivp


def _circle_toml(tmp_path, period: float):
    text = config.defaults_text()
    text = text.replace("circle_diameter = 4.0", "circle_diameter = 20.0")
    text = text.replace("circle_period = 30.0 ", f"circle_period = {period} ")
    path = tmp_path / f"circle20_{period}.toml"
    path.write_text(text, encoding="utf-8")
    assert config.load(path).scenario.circle_period == period
    return str(path)


def test_reachable_speed_is_the_motor_at_rest_load_at_the_supply_limit(cfg):
    r = cfg.robot
    def motor(t, s):  # the DC motor written again: J w' = km I - B w, La I' = V - kb w - Ra I
        w, i = s
        return [(r.km * i - r.B * w) / r.J, (r.v_sat - r.kb * w - r.Ra * i) / r.La]
    sol = solve_ivp(motor, (0.0, 60.0), [0.0, 0.0], method="LSODA", rtol=1e-10, atol=1e-10)
    assert metrics.reachable_speed(r, cfg.control.u_max) == pytest.approx(sol.y[0, -1], rel=1e-6)
    assert metrics.reachable_speed(r, cfg.control.u_max) == pytest.approx(169.811, abs=1e-3)
    assert metrics.reachable_speed(r, 6.0) == pytest.approx(169.811 / 2, abs=1e-3)  # the controller's limit


def _record(n=100):
    pose = np.zeros((n, 3))
    ref = np.full((n, 2), 10.0)
    return pose, ref.copy(), ref, np.zeros((n, 2))


def test_verdict_on_constructed_records():
    pose, wheel, ref, volt = _record()
    assert metrics.verdict(pose, wheel, ref, volt, 12.0, 169.8).verdict == metrics.OK
    volt[:5, 0] = 12.0  # 5 % of the samples: not more than the stated share
    v = metrics.verdict(pose, wheel, ref, volt, 12.0, 169.8)
    assert v.verdict == metrics.OK and v.sat_share_r == 0.05 and v.sat_share_l == 0.0
    volt[:6, 1] = -12.0 * (1 - 1e-7)  # 6 %, a fixed-point LSB short of the limit still counts
    v = metrics.verdict(pose, wheel, ref, volt, 12.0, 169.8)
    assert v.verdict == metrics.SATURATED and v.sat_share_l == 0.06
    ref2 = ref.copy()
    ref2[50, 0] = 170.0
    v = metrics.verdict(pose, ref2, ref2, volt, 12.0, 169.8)
    assert v.verdict == metrics.CANNOT_FOLLOW and v.peak_ref == 170.0 and v.reachable == 169.8
    wheel[:] = -10.0  # the wheels turn the wrong way: the loop does not follow (and that outranks the rest)
    assert metrics.verdict(pose, wheel, ref2, volt, 12.0, 169.8).verdict == metrics.DIVERGED
    pose[10, 0] = math.nan
    assert metrics.verdict(pose, ref, ref, volt, 12.0, 169.8).verdict == metrics.DIVERGED


# ---- simulate: one run per verdict --------------------------------------------------------------

def _simulate(capsys, tmp_path, *args):
    code = main(["simulate", *args, "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    doc = json.loads(next((tmp_path / "o").glob("*.json")).read_text())
    for f in (tmp_path / "o").iterdir():
        f.unlink()
    return code, cap, doc


def test_simulate_ok_on_the_paper_eight(tmp_path, capsys):
    code, cap, doc = _simulate(capsys, tmp_path, "--controller", "lqr", "--trajectory", "eight", "--test", "1",
                               "--strict")
    assert code == 0 and doc["verdict"] == "OK" and "(float): OK  EM " in cap.out
    assert doc["peak_wheel_ref"] == pytest.approx(3.555, abs=1e-3) and doc["sat_share_r"] < 0.01


def test_simulate_cannot_follow_a_20m_circle_in_pi_seconds(tmp_path, capsys):
    p = _circle_toml(tmp_path, 3.14)
    code, cap, doc = _simulate(capsys, tmp_path, "--params", p, "--controller", "lqr", "--trajectory", "circle",
                               "--test", "1")
    assert code == 0 and doc["verdict"] == "CANNOT FOLLOW" and "(float): CANNOT FOLLOW  EM 84.7" in cap.out
    assert doc["sat_share_r"] == 1.0 and doc["sat_share_l"] == 1.0  # at +-12 V on every sample
    assert doc["peak_wheel_ref"] == pytest.approx(220.3, abs=0.1) and doc["reachable_speed"] < 170
    assert "ddtrack: warning:" in cap.err and "CANNOT FOLLOW" in cap.err
    # --strict: an error before the run, naming time and speed
    assert main(["simulate", "--params", p, "--controller", "lqr", "--trajectory", "circle", "--test", "1",
                 "--strict"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "220.3 rad/s at t = " in err


def test_simulate_saturated_on_a_20m_circle_in_4_5_seconds(tmp_path, capsys):
    p = _circle_toml(tmp_path, 4.5)
    code, cap, doc = _simulate(capsys, tmp_path, "--params", p, "--controller", "lqr", "--trajectory", "circle",
                               "--test", "1")
    assert code == 0 and doc["verdict"] == "SATURATED" and "(float): SATURATED  EM " in cap.out
    assert doc["peak_wheel_ref"] < doc["reachable_speed"]  # reachable, ...
    assert max(doc["sat_share_r"], doc["sat_share_l"]) > 0.25  # ... at the limit a quarter of the time and more
    assert "warning" not in cap.err
    code, _, _ = _simulate(capsys, tmp_path, "--params", p, "--controller", "lqr", "--trajectory", "circle",
                           "--test", "1", "--strict")
    assert code == 3


def test_simulate_diverged_printed_pid(tmp_path, capsys):
    code, cap, doc = _simulate(capsys, tmp_path, "--set", "printed", "--controller", "pid", "--trajectory", "s",
                               "--test", "1", "--strict")
    assert code == 3 and doc["verdict"] == "DIVERGED" and doc["diverged"] is True
    assert "(float): DIVERGED  EM " in cap.out


# ---- sweep and HIL summary ------------------------------------------------------------------------

def test_sweep_counts_verdicts_per_controller(tmp_path, capsys):
    p = _circle_toml(tmp_path, 4.5)
    out = tmp_path / "sw"
    args = ["sweep", "--params", p, "--runs", "3", "--controllers", "lqr,pid", "--trajectory", "circle", "--test", "1",
            "--jobs", "1", "--no-figure", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "OK SATURATED CANNOT FOLLOW DIVERGED" in text
    doc = json.loads((out / "sweep.json").read_text())
    with open(out / "sweep.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    for c in ("lqr", "pid"):
        counts = doc["summary"][c]["verdicts"]
        assert sum(counts.values()) == 3
        assert counts == {v: sum(1 for r in rows if r["controller"] == c and r["verdict"] == v) for v in metrics.VERDICTS}
        line = next(ln for ln in text.splitlines() if ln.startswith(f"{c} "))
        assert line.split("|")[-1].split() == [str(counts[v]) for v in metrics.VERDICTS]
    assert doc["summary"]["lqr"]["verdicts"]["SATURATED"] == 3  # the LQR saturates on every plant
    assert main(args + ["--strict"]) == 3
    capsys.readouterr()


def test_hil_summary_has_the_verdict(tmp_path, capsys):
    p = _circle_toml(tmp_path, 3.14)
    out = tmp_path / "hil"
    assert main(["hil", "run", "--interface", "virtual", "--mode", "lockstep", "--params", p, "--trajectory", "circle",
                 "--out", str(out)]) == 0
    cap = capsys.readouterr()
    s = json.loads((out / "summary.json").read_text())
    v = s["plant"]["node"]["verdict"]
    assert v["verdict"] == "CANNOT FOLLOW" and v["sat_share_r"] == 1.0
    assert v["peak_wheel_ref"] == pytest.approx(220.3, abs=0.1)
    assert "  CANNOT FOLLOW  EM 84.7" in cap.out and "verdict CANNOT FOLLOW" in cap.out
    assert "ddtrack: warning:" in cap.err


# ---- every verdict in reproduce, sweep and the HIL summary ----------------------------------------------------
# One parameter file gives all four: the 20 m circle in 3.14 s (CANNOT FOLLOW), the 8 in 1.5 s
# (the LQR SATURATED, the FLC OK), the printed set's PID (DIVERGED).

def _fast_toml(tmp_path):
    text = open(_circle_toml(tmp_path, 3.14), encoding="utf-8").read()
    text = text.replace("figure8_period = 30.0 ", "figure8_period = 1.5 ")
    path = tmp_path / "fast.toml"
    path.write_text(text, encoding="utf-8")
    assert config.load(path).scenario.figure8_period == 1.5
    return str(path)


def test_reproduce_shows_every_verdict(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["reproduce", "--params", _fast_toml(tmp_path), "--no-studies", "--no-figures", "--jobs", "2",
                 "--out", str(out), "-q"]) == 0
    text = capsys.readouterr().out
    rows = {(r["param_set"], r["trajectory"], r["controller"], r["test"]): r
            for r in json.loads((out / "results.json").read_text())["results"]}
    with open(out / "results.csv", encoding="utf-8") as f:
        csv_v = {(r["param_set"], r["trajectory"], r["controller"], int(r["test"])): r["verdict"]
                 for r in csv.DictReader(f)}
    assert {k: r["verdict"] for k, r in rows.items()} == csv_v
    cal = lambda tr, c: rows[("calibrated", tr, c, 1)]["verdict"]
    assert cal("circle", "lqr") == "CANNOT FOLLOW" and cal("eight", "lqr") == "SATURATED"
    assert cal("eight", "flc") == "OK" and rows[("printed", "s", "pid", 1)]["verdict"] == "DIVERGED"
    table = text.split("Printed set")[0]
    for v, row in (("CANNOT FOLLOW", "Circle        1 LQR"), ("SATURATED", "8-shape       1 LQR"),
                   ("OK", "8-shape       1 FLC")):
        assert next(ln for ln in table.splitlines() if ln.startswith(row)).split("|")[1].startswith(f" {v} ")
    assert next(ln for ln in text.split("Printed set")[1].splitlines()
                if ln.startswith("S-shape       1 PID")).split("|")[1].startswith(" DIVERGED ")


def test_sweep_counts_every_verdict(tmp_path, capsys):
    p = _fast_toml(tmp_path)
    counts = {}
    for name, extra in (("eight", ["--trajectory", "eight", "--controllers", "lqr,flc"]),
                        ("circle", ["--trajectory", "circle", "--controllers", "lqr"]),
                        ("printed", ["--trajectory", "eight", "--controllers", "pid", "--set", "printed"])):
        out = tmp_path / name
        assert main(["sweep", "--params", p, "--runs", "2", "--test", "1", "--jobs", "1", "--no-figure",
                     "--out", str(out), "-q", *extra]) == 0
        text = capsys.readouterr().out
        for c, s in json.loads((out / "sweep.json").read_text())["summary"].items():
            counts[(name, c)] = s["verdicts"]
            line = next(ln for ln in text.splitlines() if ln.startswith(f"{c} "))
            assert line.split("|")[-1].split() == [str(s["verdicts"][v]) for v in metrics.VERDICTS]
    assert counts[("eight", "lqr")]["SATURATED"] == 2 and counts[("eight", "flc")]["OK"] == 2
    assert counts[("circle", "lqr")]["CANNOT FOLLOW"] == 2
    assert counts[("printed", "pid")]["DIVERGED"] >= 1  # not on every +-20 % plant: some are stable


@pytest.mark.parametrize("extra, verdict", [(["--controller", "flc"], "OK"), (["--controller", "lqr"], "SATURATED"),
                                            (["--controller", "pid", "--set", "printed"], "DIVERGED")])
def test_hil_summary_shows_every_verdict(tmp_path, capsys, extra, verdict):
    out = tmp_path / "hil"
    code = main(["hil", "run", "--interface", "virtual", "--mode", "lockstep", "--params", _fast_toml(tmp_path),
                 "--trajectory", "eight", "--out", str(out), "--strict", *extra])
    cap = capsys.readouterr()
    assert code == (0 if verdict == "OK" else 3)
    assert json.loads((out / "summary.json").read_text())["plant"]["node"]["verdict"]["verdict"] == verdict
    assert f"  {verdict}  EM " in cap.out and f"verdict {verdict}:" in cap.out
