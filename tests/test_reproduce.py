"""End to end: the closed loop, the 18-case reproduction and its files, the conclusion checks."""
import json
import re
from pathlib import Path

import numpy as np
from PIL import Image
from ddtrack.hil.cli.main import main
from ddtrack.hil.sim import loop, scenarios
from ddtrack.hil.studies import reproduce


def docblocks_of(path: Path) -> dict[str, str]:
    """The `<!-- ddtrack: NAME -->` code blocks of a committed doc, by name."""
    return {m.group(1): m.group(2) for m in re.finditer(r"<!-- ddtrack: ([\w:.-]+) -->\n```[^\n]*\n(.*?)^```$",
                                                          path.read_text(encoding="utf-8"), re.DOTALL | re.M)}


def _shape(line: str) -> str:
    """A table line without its numbers and column padding."""
    return " ".join(re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", line).split())


def test_closed_loop_without_noise_tracks_closely(cal_design):
    from dataclasses import replace
    sc = scenarios.build(cal_design.config, "circle", 1)
    sc = replace(sc, noise=np.zeros_like(sc.noise))
    for ctl in ("lqr", "pid"):
        res = loop.run_case(cal_design, sc, ctl)
        # No noise, no load: only the start-up transient is left (robot starts at rest).
        assert res.metrics.em < 1.0, (ctl, res.metrics)
        assert np.all(np.abs(res.record.wheel[-100:] - res.record.wheel_ref[-100:]) < 0.05)


def test_run_is_deterministic(cal_design):
    sc = scenarios.build(cal_design.config, "s", 2)
    a = loop.run_case(cal_design, sc, "flc").metrics
    b = loop.run_case(cal_design, sc, "flc").metrics
    assert a == b


def test_simulate_command(capsys, tmp_path):
    assert main(["simulate", "--controller", "pid", "--trajectory", "s", "--test", "2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "EM" in out and "paper: EM 13.93" in out
    csv = np.loadtxt(tmp_path / "pid_s_test2_calibrated.csv", delimiter=",", skiprows=1)
    assert csv.shape == (1000, 15)
    head = (tmp_path / "pid_s_test2_calibrated.csv").read_text().splitlines()[0].split(",")
    assert head[0] == "t [s]" and head[-1] == "tau_l [N m]"
    with Image.open(tmp_path / "pid_s_test2_calibrated.png") as im:  # the figure --out promises
        assert im.info["dpi"][0] >= 149.9 and im.size[0] >= 1000


def test_reproduce_writes_table_checks_and_files(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--no-studies", "--jobs", "2"]) == 0
    out = capsys.readouterr().out
    assert "UNSTABLE" in out and "STABLE" in out
    doc = json.loads((tmp_path / "results.json").read_text())
    rows = doc["results"]
    assert len(rows) == 36
    assert {(r["param_set"], r["trajectory"], r["test"], r["controller"]) for r in rows} == {
        (ps, tr, te, c) for ps in ("printed", "calibrated") for tr in ("circle", "s", "eight") for te in (1, 2)
        for c in ("lqr", "pid", "flc")}
    assert all(np.isfinite(r["EM"]) for r in rows)
    assert len(doc["checks"]) == 6
    assert doc["design"]["printed"]["pid_stable"] is False and doc["design"]["calibrated"]["pid_stable"] is True
    # The unstable printed PID is flagged, not hidden.
    assert all(r["diverged"] for r in rows if r["param_set"] == "printed" and r["controller"] == "pid")
    # ... and the verdict says so, in both files and in the table, beside EM
    assert all(r["verdict"] == "DIVERGED" for r in rows if r["param_set"] == "printed" and r["controller"] == "pid")
    assert all(r["verdict"] in ("OK", "SATURATED", "CANNOT FOLLOW", "DIVERGED") for r in rows)
    assert all(r["peak_wheel_ref"] < r["reachable_speed"] for r in rows)
    assert "| DIVERGED " in out and "| OK " in out
    head = (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    assert {"verdict", "sat_share_r", "sat_share_l", "peak_wheel_ref", "reachable_speed"} <= set(head)
    pngs = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert len(pngs) == 11 and "lqr_circle.png" in pngs
    assert {"flc_membership.png", "flc_surface.png"} <= set(pngs)  # the paper's Figs. 6 and 7
    for name in pngs:
        with Image.open(tmp_path / "figures" / name) as im:
            assert im.info["dpi"][0] >= 149.9, name
    assert (tmp_path / "results.csv").read_text().count("\n") == 37
    head = (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    assert {"EM [m s]", "REM [N^2 m^2 s]", "LEM [N^2 m^2 s]", "paper_EM [m s]"} <= set(head)
    assert doc["units"]["REM"] == "N^2 m^2 s"
    # The committed docs/reproduction.md has this run's layout (`reproduce --update-docs` writes it): every
    # block but the studies (not run here) is, numbers aside, the printed text line for line.
    committed = docblocks_of(Path(__file__).resolve().parents[1] / "docs" / "reproduction.md")
    lines = out.splitlines()
    for name, block in committed.items():
        if name == "reproduce:studies":
            continue
        want = block.splitlines()
        start = lines.index(want[0])
        assert [_shape(ln) for ln in lines[start:start + len(want)]] == [_shape(ln) for ln in want], name


def test_checks_detect_a_violated_claim(cfg):
    """The conclusion checks can fail: feed rows where the PID is best on S."""
    rows = []
    for tr in ("circle", "s", "eight"):
        for te in (1, 2):
            for c in ("lqr", "pid", "flc"):
                em = {"lqr": 1.0, "pid": 0.5, "flc": 2.0}[c]
                rows.append(reproduce.Row(reproduce.Task("calibrated", tr, te, c), em=em, rem=1, lem=1 + te,
                                          chatter={"flc": 3.0}.get(c, 1.0), final_error=0, duration=10,
                                          diverged=False))
    checks = {c.claim: c for c in reproduce.check_conclusions(rows)}
    assert not checks["On S and 8 the LQR has the lowest EM"].holds
    assert checks["The FLC chatters most"].holds
    assert checks["Test 2 raises the left wheel's effort"].holds
