"""The fixed-point design step: formats from ranges, headroom, quantized gains, refusals."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from ddtrack.codegen import scaling
from ddtrack.codegen.errors import DesignError
from ddtrack.firmware.fixed import INT32_MAX, INT64_MAX, POS_LIMIT, dequantize
from ddtrack.hil.cli import main as cli


@pytest.fixture(scope="module")
def d(cal_design):
    return cal_design


def test_every_format_holds_its_admissible_range_and_no_finer_one_would(d):
    rg = d.scaling.ranges
    fx = d.firmware.fixed
    need = {"speed": 2 * rg.speed, "current": d.firmware.lqr.i_per_w * rg.speed + rg.current, "volt": rg.volt,
            "displacement": rg.speed * d.firmware.refgen.r * d.firmware.refgen.ts}
    for name, r in need.items():
        f = fx.format(name)
        assert f.word == 32 and r <= f.max_real
        assert r > INT32_MAX * 2.0 ** -(f.frac + 1), f"{name}: one more fraction bit would still hold it"
    pos = fx.format("position")
    assert pos.word == 64 and rg.position * 2.0 ** pos.frac <= POS_LIMIT < 2 * rg.position * 2.0 ** pos.frac
    assert all(f.rounding == "Nearest" and f.overflow == "Saturate" for f in fx.formats)


def test_ranges_come_from_the_robot(d):
    rb, rg = d.config.robot, d.scaling.ranges
    assert rg.speed == pytest.approx(scaling.RANGE_MARGIN * rb.v_sat / (rb.kb + rb.Ra * rb.B / rb.km))
    assert rg.current == pytest.approx(scaling.RANGE_MARGIN * rb.v_sat / rb.Ra)
    assert rg.volt == d.config.control.u_max


def test_lqr_headroom_recomputed_from_the_header_integers(d):
    lq = d.firmware.fixed.lqr
    for row in range(2):
        worst = (abs(lq.c_ff) + sum(abs(x) for x in lq.k[4 * row: 4 * row + 4])) * 2 ** 31 + 2 ** (lq.acc_shift - 1)
        assert worst <= INT64_MAX
    # ...and one more accumulator fraction bit would break it or overflow a coefficient.
    k = np.array(d.firmware.lqr.k).reshape(2, 4)
    doubled = [2 * lq.c_ff] + [2 * x for x in lq.k]
    worst2 = max((abs(doubled[0]) + sum(abs(x) for x in doubled[1 + 4 * r: 5 + 4 * r])) * 2 ** 31 for r in range(2))
    assert worst2 > INT64_MAX or max(abs(x) for x in doubled) > INT32_MAX
    assert np.allclose(d.scaling.k, k)


def test_pid_headroom_recomputed(d):
    pq = d.firmware.fixed.pid
    worst = (abs(pq.kp) + abs(pq.n)) * 2 ** 31 + 2 ** (31 + pq.integ_lshift) + 2 ** (pq.acc_shift - 1)
    assert worst <= INT64_MAX


def test_flc_centroid_headroom_recomputed(d):
    fq = d.firmware.fixed.flc
    m, one = len(fq.grid_j), 1 << fq.mu_frac
    num = one * sum(abs(2 * i + 1 - m) for i in range(m)) * fq.out_scale
    den = (one * m) << fq.out_scale_frac
    assert num + den // 2 <= INT64_MAX and fq.out_scale <= INT32_MAX


def test_every_headroom_entry_holds(d):
    assert all(h.holds for h in d.scaling.headroom) and len(d.scaling.headroom) >= 6


def test_quantized_lqr_gain_and_its_loop(d):
    lq = d.firmware.fixed.lqr
    kq = np.array([dequantize(x, lq.acc_frac - (lq.speed_frac if i % 4 < 2 else lq.current_frac))
                   for i, x in enumerate(lq.k)]).reshape(2, 4)
    assert np.array_equal(kq, d.scaling.k_q)
    assert np.max(np.abs(kq - d.scaling.k)) <= 2.0 ** -(lq.acc_frac - lq.speed_frac + 1) + 1e-18
    rho_q = max(abs(np.linalg.eigvals(d.ad - d.bd @ kq)))
    assert rho_q == pytest.approx(d.scaling.rho_q) and rho_q < 1.0


def test_quantization_that_destabilises_the_lqr_loop_is_refused(d):
    """Float K leaves an eigenvalue at -1 + 3e-10; its nearest 29-fraction-bit value puts it on -1."""
    ad = np.diag([1.0, 0.5, 0.5, 0.5])
    bd = np.zeros((4, 2))
    bd[0, 0] = 1.0
    k = (2.0 - 3e-10, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert max(abs(np.linalg.eigvals(ad - bd @ np.array(k).reshape(2, 4)))) < 1.0
    fw = replace(d.firmware, lqr=replace(d.firmware.lqr, k=k))
    with pytest.raises(DesignError, match="quantized LQR gain gives an unstable loop"):
        scaling.design_lqr(fw, d.scaling.ranges, 21, 22, 27, ad, bd)


def test_unstable_derivative_filter_is_refused(d):
    fw = replace(d.firmware, pid=replace(d.firmware.pid, n=250.0))  # N Ts = 2.5
    with pytest.raises(DesignError, match="derivative filter is unstable"):
        scaling.scale(d.config, fw, d.ad, d.bd)


def test_no_finite_speed_range_is_refused(d):
    cfg = replace(d.config, robot=replace(d.config.robot, kb=0.0, B=0.0))
    with pytest.raises(DesignError, match="no finite no-load value"):
        scaling.SignalRanges.from_robot(cfg)


def test_bounds_are_finite_positive_and_grow_only_where_state_integrates(d):
    b = d.scaling.bounds
    assert all(np.isfinite(x.const) and np.isfinite(x.per_step) for x in b.values())
    assert b["lqr"].per_step == 0 and b["lqr"].const > 0 and b["refgen"].per_step == 0
    assert b["pid"].per_step > 0 and b["flc"].per_step > 0  # integrator; incremental FLC
    assert b["lqr"].at(1) < 1e-5 and b["pid"].at(1000) < 1e-3  # volts: far below anything a driver resolves


def test_absolute_flc_has_a_memoryless_bound(d):
    fw = replace(d.firmware, flc=replace(d.firmware.flc, incremental=False, out_max=4.0))
    cfg = replace(d.config, flc=replace(d.config.flc, mode="absolute", out_max=4.0))
    fx, rep = scaling.scale(cfg, fw, d.ad, d.bd)
    assert rep.bounds["flc"].per_step == 0 and rep.bounds["flc"].const > 0
    assert fx.flc.incremental is False


def test_cli_fixed_text_and_json(capsys):
    assert cli.main(["fixed", "--no-lut-bound"]) == 0
    out = capsys.readouterr().out
    assert "speed" in out and "Q10.21" in out and "holds" in out and "FAILS" not in out
    assert cli.main(["fixed", "--json", "--set", "printed", "--no-lut-bound"]) == 0
    f = json.loads(capsys.readouterr().out)
    assert f["lqr"]["rho_q"] < 1.0 and {x["name"] for x in f["formats"]} >= {"speed", "current", "volt"}


def test_cli_fixed_bad_set_is_a_one_line_error(capsys):
    assert cli.main(["fixed", "--set", "nominal"]) == 2
    assert "ddtrack: error: --set" in capsys.readouterr().err


def test_cli_simulate_fixed(capsys):
    assert cli.main(["simulate", "--arith", "fixed", "--controller", "pid", "--trajectory", "s", "--test", "1"]) == 0
    assert "(fixed)" in capsys.readouterr().out


def test_compare_text_summarises_each_family_apart():
    from ddtrack.hil.studies.fixed import compare_text

    def row(c, f, q, **kw):
        return {"trajectory": "s", "test": 1, "controller": c, "float": f, "fixed": q, **kw}

    rows = [row("lqr", 1.0, 1.00001), row("pid", 2.0, 2.0), row("flc", 3.0, 3.003, lut=3.3), row("lqi", 1.0, 1.0),
            row("lqr+pose", 1.0, 1.000002), row("flc+pose", 5.0, 6.0)]
    text = compare_text(rows)
    assert "LQR and PID: largest |EM_fixed / EM_float - 1| = 1.00e-05; FLC (exact path): 1.00e-03." in text
    assert "Outer loop around LQR / PID / LQI: largest |EM_fixed / EM_float - 1| = 2.00e-06; around the FLC 2.00e-01" in text
    assert "flc+pose" in text and "+20.000%" in text and "+10.000%" in text  # the LUT column
