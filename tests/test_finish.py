"""The finish of the command line, the figures and the tables (issue 14): help texts, one list of
controller names, -q, where bench and codegen write, figure resolution, units, shared scales."""
import argparse
import csv
import math
import re

import numpy as np
import pytest
from PIL import Image

from ddtrack.hil.cli import common
from ddtrack.hil.cli.main import build_parser, main
from ddtrack.hil.sim.loop import CONTROLLER_CHOICES, split_controller
from ddtrack.hil.studies import report
from ddtrack.hil.studies.reproduce import Row, Task


def _parsers(p, path=("ddtrack",)):
    yield path, p
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, child in a.choices.items():
                yield from _parsers(child, path + (name,))


def _leaves():
    return [(path, p) for path, p in _parsers(build_parser())
            if not any(isinstance(a, argparse._SubParsersAction) for a in p._actions)]


# ---- help texts, -q ---------------------------------------------------------------------------------------------

def test_every_option_of_every_command_has_a_help_text_without_internal_notes():
    seen = 0
    for path, p in _parsers(build_parser()):
        p.format_help()  # a '%' in a help string would raise here
        for a in p._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            if isinstance(a, argparse._SubParsersAction):
                for choice in a._choices_actions:  # the one-line help of each subcommand
                    assert choice.help, (path, choice.dest)
                continue
            where = (" ".join(path), a.option_strings or a.dest)
            assert a.help and a.help != argparse.SUPPRESS, where
            assert not re.search(r"\bissues?\b|issue[- ]?\d", a.help, re.I), where
            seen += 1
    assert seen > 80  # the walk reached the nested hil commands too


def test_quiet_on_every_command():
    leaves = _leaves()
    assert len(leaves) >= 13
    for path, p in leaves:
        q = p._option_string_actions.get("-q")
        assert q is not None and q is p._option_string_actions.get("--quiet"), path
        assert q.dest == "quiet" and q.const is True and q.default is False, path
    args = build_parser().parse_args(["hil", "vm", "-q", "--setup-only"])  # vm's own --quiet, now also -q
    assert args.quiet is True


def test_quiet_silences_the_progress(tmp_path, capsys):
    f = tmp_path / "p.toml"
    from ddtrack.codegen import config

    f.write_text(config.defaults_text().replace("s_duration = 10.0", "s_duration = 1.0"))
    argv = ["sweep", "--params", str(f), "--runs", "1", "--controllers", "pid", "--trajectory", "s", "--test", "1",
            "--out", str(tmp_path / "sw"), "--jobs", "1", "--no-figure"]
    assert main(argv) == 0
    loud = capsys.readouterr()
    assert "runs" in loud.err and "wrote" in loud.err
    assert main(argv + ["-q"]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == ""
    strip = lambda t: re.sub(r"wall time .*", "", t)  # noqa: E731 (the one line that differs run to run)
    assert strip(quiet.out) == strip(loud.out) and "median" in quiet.out


def test_progress_counter_and_live_line(tmp_path, capsys):
    show = common.counter(argparse.Namespace(quiet=False), "thing:")
    show(1, 4, "first")
    show(4, 4, "last")
    err = capsys.readouterr().err
    assert "thing:" in err and "1/4" in err and "4/4" in err and "last" in err
    assert common.counter(argparse.Namespace(quiet=True), "thing:") is None
    # The live line: written from its own thread to a file descriptor, the final state at stop().
    path = tmp_path / "line.txt"
    state = {"k": 0}
    with open(path, "wb") as f:
        stop = common.live_line(lambda: f"cycle {state['k']}", f.fileno(), period=0.01, log_period=0.01)
        for k in range(1, 30):
            state["k"] = k
            import time

            time.sleep(0.002)
        stop()
    lines = path.read_text().splitlines()
    assert lines[-1] == "cycle 29" and len(lines) >= 2


# ---- one list of controller names ------------------------------------------------------------------------------

def test_one_controller_list_and_its_parts():
    # Independent spelling of what the list must hold: 6 inner controllers x 4 outer-loop forms.
    expected = {f"{k}{m}" for k in ("lqr", "pid", "flc", "lqi", "lqg", "lqgi")
                for m in ("", "+pose", "+pose+ext", "+pose+odo")}
    assert set(CONTROLLER_CHOICES) == expected and len(CONTROLLER_CHOICES) == 24
    for c in CONTROLLER_CHOICES:
        split_controller(c)
    # What reproduce --beyond, fixed --compare and sweep run by default come from that list.
    from ddtrack.hil.cli.sweep import DEFAULT_CONTROLLERS
    from ddtrack.hil.studies import beyond, fixed

    assert set(beyond.BEYOND_CONTROLLERS) <= expected
    assert set(fixed.BEYOND) <= expected
    assert set(DEFAULT_CONTROLLERS.split(",")) <= expected


class _Accepted(Exception):
    """Raised where the work would start: the name passed every check before it."""


@pytest.fixture
def stop_at_work(monkeypatch):
    from ddtrack.hil.can import run as can_run
    from ddtrack.hil.studies import reproduce, sweep

    def stop(*a, **k):
        raise _Accepted

    monkeypatch.setattr(reproduce, "run_task", stop)
    monkeypatch.setattr(sweep, "run_sweep", stop)
    monkeypatch.setattr(can_run, "run_virtual", stop)
    monkeypatch.setattr(can_run, "build_context", stop)


COMMANDS = {
    "simulate": lambda c: ["simulate", "--controller", c, "--trajectory", "s", "--test", "1"],
    "hil run": lambda c: ["hil", "run", "--controller", c, "--interface", "virtual", "--steps", "3"],
    "sweep": lambda c: ["sweep", "--controllers", c, "--runs", "1"],
}


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_accepts_exactly_the_same_names(command, stop_at_work, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for c in CONTROLLER_CHOICES:
        with pytest.raises(_Accepted):
            main(COMMANDS[command](c))
    capsys.readouterr()
    for bad in ("lqr+odo", "LQR", "lqi+ext", "pid+pose+pose", "lqr pid"):
        assert main(COMMANDS[command](bad)) == 2, bad
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("ddtrack: error: --controller"), err
        assert ", ".join(CONTROLLER_CHOICES) in err[0]


def test_the_help_names_the_same_controllers():
    helps = {}
    for path, p in _parsers(build_parser()):
        for a in p._actions:
            if a.dest in ("controller", "controllers"):
                helps[" ".join(path)] = a.help
    assert {"ddtrack simulate", "ddtrack hil run", "ddtrack hil plant", "ddtrack sweep"} <= set(helps)
    for where, h in helps.items():
        assert common.CONTROLLER_HELP in h, where
    for part in ("lqr", "pid", "flc", "lqi", "+pose", "+pose+ext", "+pose+odo"):
        assert part in common.CONTROLLER_HELP


# ---- bench and codegen write into out/ -------------------------------------------------------------------------

def test_codegen_writes_out_by_default_and_committed_only_on_request(tmp_path, monkeypatch, capsys):
    from ddtrack.hil.cli import codegen

    before = {p.name: p.read_bytes() for p in codegen.COMMITTED.iterdir()}
    monkeypatch.chdir(tmp_path)
    assert main(["codegen"]) == 0
    written = sorted(p.name for p in (tmp_path / "out" / "codegen").iterdir())
    assert written == sorted(before)
    assert {p.name: p.read_bytes() for p in codegen.COMMITTED.iterdir()} == before
    assert main(["codegen", "--update-committed", "--out", "x"]) == 2
    assert "--update-committed" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_bench_writes_out_by_default(tmp_path, monkeypatch, capsys):
    from ddtrack.hil.cli import bench as bench_cli
    from ddtrack.hil.studies import bench

    sec = bench.Section("t", ["line"])
    for name in ("sim_speed", "alloc_per_step", "peak_rss_reproduce"):
        monkeypatch.setattr(bench, name, lambda *a, **k: sec)
    monkeypatch.setattr(bench, "EXTRA_SECTIONS", {"x": lambda args: sec})
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--quick"]) == 0
    assert (tmp_path / bench_cli.DEFAULT_OUT).read_text().startswith("# Benchmarks")
    assert not (tmp_path / "docs").exists()
    assert main(["bench", "--update-docs", "--out", "y.md"]) == 2
    assert not (tmp_path / "y.md").exists()
    assert main(["bench", "--quick", "--update-docs"]) == 0
    assert "--update-docs" in (tmp_path / bench_cli.DOCS).read_text()


# ---- tables and CSV --------------------------------------------------------------------------------------------

def _row(ctl, tr, te, em, rem=0.1, lem=0.2, record=None):
    return Row(task=Task("calibrated", tr, te, ctl), em=em, rem=rem, lem=lem, chatter=1.0, final_error=0.0,
               duration=10.0, diverged=False, record=record)


def test_wide_numbers_keep_the_columns_aligned():
    rows = [_row("lqr", "circle", 1, 1.5), _row("pid", "circle", 1, 123456789.0, rem=1e-12),
            _row("flc", "circle", 1, math.inf, lem=-2.5e300)]
    text = report.main_table(rows, "calibrated", "title").splitlines()
    table = [ln for ln in text if ln.count("|") == 5]  # bars after the names, the verdict and each metric group
    assert len(table) == 5  # two header lines, three rows
    bars = {tuple(i for i, ch in enumerate(ln) if ch == "|") for ln in table}
    assert len(bars) == 1, table  # every '|' at the same place in every line
    assert any("1.235e+08" in ln for ln in table) and any("-2.5e+300" in ln for ln in table)
    assert any("m s" in ln for ln in table) and any("N^2 m^2 s" in ln for ln in table)


def test_csv_headers_carry_the_units(tmp_path):
    report.write_results([_row("lqr", "circle", 1, 1.5)], [], {}, tmp_path)
    with open(tmp_path / "results.csv", newline="") as f:
        head = next(csv.reader(f))
    assert "EM [m s]" in head and "REM [N^2 m^2 s]" in head and "LEM [N^2 m^2 s]" in head
    assert "chatter [N m/s]" in head and "trajectory" in head


# ---- figures ---------------------------------------------------------------------------------------------------

def _record(scale: float, n: int = 400):
    t = np.arange(n) * 0.01
    ang = 2 * np.pi * t / t[-1]
    zd = np.column_stack([2 * np.cos(ang), 2 * np.sin(ang), ang + np.pi / 2])
    pose = zd * (1 + 0.05 * scale)
    wheel = np.column_stack([5 + scale * np.sin(t), 4 - scale * np.cos(t)])
    torque = np.column_stack([0.2 * scale * np.sin(7 * t), 0.1 * np.cos(3 * t)])
    return {"t": t, "zd": zd, "pose": pose, "wheel": wheel, "wheel_ref": wheel * 0 + [5, 4], "torque": torque}


def test_case_figure_panels_share_one_scale_per_row(tmp_path):
    rows = [_row("lqr", "circle", 1, 1.0, record=_record(1.0)), _row("lqr", "circle", 2, 2.0, record=_record(6.0))]
    fig = report.case_fig(rows, "t")
    axes = np.array(fig.axes).reshape(3, 2)
    for r in range(3):
        assert axes[r, 0].get_ylim() == axes[r, 1].get_ylim(), r
        assert axes[r, 0].get_xlim() == axes[r, 1].get_xlim(), r
    # The shared torque scale holds Test 2's larger torques: 0.2 * 6 = 1.2 N m.
    lo, hi = axes[2, 0].get_ylim()
    assert hi >= 1.2 and lo <= -1.2
    # tau_r under tau_l: drawn first, wider, translucent; the heading arrows have a legend entry.
    tau_r, tau_l = axes[2, 0].get_lines()[:2]
    assert tau_r.get_zorder() < tau_l.get_zorder() and tau_r.get_linewidth() > tau_l.get_linewidth()
    assert tau_r.get_alpha() < 1.0
    assert "heading (actual)" in [t.get_text() for t in axes[0, 0].get_legend().get_texts()]
    assert "m$\\cdot$s" in axes[0, 0].get_title() and "N$^2$m$^2$s" in axes[2, 0].get_title()
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_figures_are_150_dpi(tmp_path):
    rows = [_row("lqr", "circle", 1, 1.0, record=_record(1.0)), _row("lqr", "circle", 2, 2.0, record=_record(2.0))]
    p = report.case_figure(rows, "t", tmp_path / "a.png")
    with Image.open(p) as im:
        assert im.info["dpi"][0] >= 149.9
        assert im.size == (round(11 * 150), round(12 * 150))  # figsize (11, 12) in at 150 dpi


def test_flc_figures(tmp_path, cal_design):
    paths = report.flc_figures(cal_design.firmware.flc, tmp_path, n=9)
    assert [p.name for p in paths] == ["flc_membership.png", "flc_surface.png"]
    for p in paths:
        with Image.open(p) as im:
            assert im.info["dpi"][0] >= 149.9 and min(im.size) >= 900


def test_hil_run_realtime_has_a_live_line_on_stderr(tmp_path, capfd):
    # --allow-degraded: a real-time run on a loaded machine may miss deadlines (exit 3 otherwise, issue 15)
    argv = ["hil", "run", "--interface", "virtual", "--mode", "realtime", "--steps", "120", "--out", str(tmp_path),
            "--allow-degraded"]
    assert main(argv) == 0
    err = capfd.readouterr().err
    # The last state, written when the plant ends: cycle, faults, lateness.
    assert re.search(r"hil plant: cycle 120/120  SAFE entries \d+  command misses \d+  fault commands \d+  "
                     r"tick lateness [\d.]+ ms \(max [\d.]+\)", err), err
    assert main(argv + ["-q"]) == 0
    assert "hil plant:" not in capfd.readouterr().err


def test_fixed_compare_reports_progress(monkeypatch, cfg):
    from ddtrack.hil.studies import fixed

    monkeypatch.setattr(fixed, "_em_case", lambda t: (t[2], t[3], t[4], t[5] if t[6] == "exact" else "lut", 1.0))
    seen = []
    rows = fixed.compare(cfg, "calibrated", 1, lambda i, n, text: seen.append((i, n, text)))
    n = seen[0][1]
    assert [s[0] for s in seen] == list(range(1, n + 1)) and n == sum(2 + (r["controller"] == "flc") for r in rows)
    assert seen[-1][2].startswith("eight T2")
