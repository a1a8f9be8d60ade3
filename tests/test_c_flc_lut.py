"""The FLC LUT path against the issue-12 targets: its instruction counts (x86-64 callgrind on the step
alone, Cortex-M4 emulator worst case over a closed-loop run), its int32 arithmetic (the generator's
bounds re-checked cell by cell), the table budget, and the closed-loop EM against the exact path.
"""
from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from ddtrack.codegen import cgen
from ddtrack.codegen.cbuild import pil
from ddtrack.codegen.cbuild.bindings import CTracker
from ddtrack.codegen.config import TESTS, TRAJECTORIES
from ddtrack.firmware.fixed import INT32_MAX
from ddtrack.firmware.flc_fixed import lut_pos
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import run_case
from ddtrack.hil.studies import bench_c

X86_TARGET = 120  # instructions per ddt_flc_step_lut call, both wheels (issue 12)
M4_TARGET = 150
LUT_BYTES = 4096


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_x86_step_count_within_target():
    n = bench_c.step_counts(("flc_lut",))["flc_lut"]
    assert 40 < n <= X86_TARGET  # > 40: the count saw the step (two inferences, two clamps)


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None or pil.unicorn is None,
                    reason="needs arm-none-eabi-gcc and the unicorn package")
def test_cortex_m4_worst_case_within_target(cal_design, c_build_root):
    d = cal_design
    elf = pil.build_elfs(d.firmware, c_build_root)["m4"]
    lib = pil.PilLib(elf, "m4", expect_sha256=cgen.provenance(d.firmware))
    bench_c.run_driver(lib, "flc_lut", 300)  # bench_steps.c's inputs: clamps and cells all over the grid
    sc = scenarios.build(d.config, *bench_c.CLOSED_LOOP)
    run_case(d, sc, "flc+pose", "pil-m4", flc_path="lut", tracker=CTracker(lib, d.firmware, "flc", "lut", outer=True))
    st = lib.stats["ddt_flc_step_lut"]
    assert st.calls == 300 + sc.n_steps
    assert 40 < st.mean <= st.worst <= M4_TARGET


def test_int32_interpolation_cannot_overflow(cal_design):
    """Every cell's a0, a1 (at both ends of t: they are linear in t) and a1 - a0, the rounding constant
    and V(k-1) + out, against int32, from the table itself (not from the generator's check)."""
    fq = cal_design.firmware.fixed.flc
    n_e, n_de, f = fq.lut_n_e, fq.lut_n_de, fq.lut_e_shift
    g = 32 + fq.lut_lshift - f
    u = np.array(fq.lut, dtype=np.int64).reshape(n_e, n_de)
    worst = 0
    for t in (0, (1 << f) - 1):
        a = u[:-1, :] * (1 << f) + (u[1:, :] - u[:-1, :]) * t  # a0 of cell (i, j) is a[i, j], a1 is a[i, j + 1]
        worst = max(worst, int(np.abs(a).max()) + (1 << (31 - g)), int(np.abs(np.diff(a, axis=1)).max()),
                    int(np.abs((u[1:, :] - u[:-1, :]) * t).max()))
    assert worst <= INT32_MAX
    assert fq.u_max + (int(np.abs(u).max()) << fq.lut_lshift) + 1 <= INT32_MAX
    assert g >= fq.lut_de_shift and 1 <= g <= 31


def test_positions_stay_inside_the_grid(cal_design):
    """The cell index is < n - 1 for every int32 input, so the C needs no index clamp."""
    fq = cal_design.firmware.fixed.flc
    for off, top, scale, frac, n in ((fq.e_off, fq.lut_e_top, fq.lut_e_scale, fq.lut_e_shift, fq.lut_n_e),
                                     (fq.de_off, fq.lut_de_top, fq.lut_de_scale, fq.lut_de_shift, fq.lut_n_de)):
        for x in (-(1 << 31), -off - 1, -off, 0, top - off, top - off + 1, (1 << 31) - 1):
            assert 0 <= lut_pos(x, off, top, scale) >> frac <= n - 2
        assert lut_pos(top - off, off, top, scale) == ((n - 1) << frac) - 1  # one step before the last node


def test_table_budget(cal_design):
    fq = cal_design.firmware.fixed.flc
    assert len(fq.lut) * fq.lut_word // 8 <= LUT_BYTES


@pytest.mark.xfail(strict=True, reason="issue 12: on one noise realisation the closed-loop EM of this FLC is "
                                       "chaotic (docs/c_export.md: any per-step perturbation of the LUT's size puts "
                                       "about 3/4 of the realisations outside 2 %): circle/Test 2 -5.65 %, "
                                       "eight/Test 1 -3.60 %")
def test_closed_loop_em_within_2_percent_of_exact(cal_design):
    d = cal_design
    worst = 0.0
    for tr in TRAJECTORIES:
        for te in TESTS:
            sc = scenarios.build(d.config, tr, te)
            with np.errstate(all="ignore"):
                ex = run_case(d, sc, "flc", "fixed", flc_path="exact").metrics.em
                lu = run_case(d, sc, "flc", "fixed", flc_path="lut").metrics.em
            worst = max(worst, abs(lu / ex - 1))
    assert worst <= 0.02


def test_fixed_lut_seeds_command(capsys, cfg, cal_design):
    """`ddtrack fixed --lut-seeds N`: per case the paired LUT/exact ratio over seeds noise_seed + 1 .. + N."""
    import json

    from ddtrack.hil.cli import main as cli

    assert cli.main(["fixed", "--no-lut-bound", "--lut-seeds", "-1"]) == 2
    assert "--lut-seeds" in capsys.readouterr().err
    assert cli.main(["fixed", "--no-lut-bound", "--lut-seeds", "1", "--jobs", "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["lut_seeds"]
    assert [(r["trajectory"], r["test"]) for r in rows] == [(tr, te) for tr in TRAJECTORIES for te in TESTS]
    sc = scenarios.build(cal_design.config, "s", 2, seed=cfg.scenario.noise_seed + 1)
    with np.errstate(all="ignore"):
        ex = run_case(cal_design, sc, "flc", "fixed", flc_path="exact").metrics.em
        lu = run_case(cal_design, sc, "flc", "fixed", flc_path="lut").metrics.em
    r = next(r for r in rows if (r["trajectory"], r["test"]) == ("s", 2))
    assert r["n"] == 1 and r["exact_mean"] == ex and r["ratio_mean"] == r["ratio_min"] == lu / ex - 1


def test_seed_stats_against_independent_oracles():
    """`seed_stats`: the point statistics against the standard library, the bootstrap intervals against
    scipy.stats.bootstrap (paired percentile intervals; both resample, so they agree to a part of the width)."""
    import statistics

    from ddtrack.hil.studies.fixed import seed_stats
    from scipy import stats

    rng = np.random.default_rng(7)
    ex = rng.lognormal(2.0, 0.5, 80)
    lu = ex * np.exp(rng.standard_t(2, 80) * 0.05 + 0.01)  # heavy-tailed paired ratios
    r = seed_stats(ex, lu)
    assert r["n"] == 80
    assert r["log_median"] == pytest.approx(math.expm1(statistics.median([math.log(b / a) for a, b in zip(ex, lu)])))
    assert r["ratio_median"] == pytest.approx(statistics.median([b / a - 1 for a, b in zip(ex, lu)]))
    assert r["mean_ratio"] == pytest.approx(math.fsum(lu) / math.fsum(ex) - 1)
    assert r["ratio_se"] == pytest.approx(statistics.stdev([b / a - 1 for a, b in zip(ex, lu)]) / math.sqrt(80))
    med = stats.bootstrap((np.log(lu / ex),), np.median, n_resamples=10_000, method="percentile",
                          random_state=1).confidence_interval
    rom = stats.bootstrap((ex, lu), lambda a, b: np.mean(b) / np.mean(a) - 1, paired=True, vectorized=False,
                          n_resamples=4000, method="percentile", random_state=1).confidence_interval
    for got, want in ((r["log_median_ci"], np.expm1([med.low, med.high])), (r["mean_ratio_ci"], [rom.low, rom.high])):
        width = want[1] - want[0]
        assert got[0] < got[1] and abs(got[0] - want[0]) < 0.15 * width and abs(got[1] - want[1]) < 0.15 * width


def test_lut_seed_distribution_on_the_s_shape(cfg):
    """Where the closed loop is not chaotic (the S-shape: the exact path's EM varies 16 to 31 % over seeds, not
    50 %), the LUT path matches the exact path per realisation and in distribution over 20 seeds. A LUT with a
    3 % gain error fails (1 and 3 of 20 within 2 %, median +5.0 % on S 1: docs/c_export.md)."""
    from ddtrack.hil.studies.fixed import lut_seeds

    for r in lut_seeds(cfg, "calibrated", 20, 1, cases=[("s", 1), ("s", 2)]):
        assert r["n"] == 20
        assert r["within_2pct"] >= 18, r
        assert abs(r["log_median"]) <= 0.01, r
        assert abs(r["mean_ratio"]) <= 0.02, r
