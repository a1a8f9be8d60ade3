"""The fixed-point design step: formats from ranges, headroom, quantized gains, refusals."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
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


def _rnd(x: int, s: int) -> int:
    return (x + (1 << (s - 1))) >> s if s > 0 else x


def _sat32(x: int) -> int:
    return max(-(1 << 31), min(INT32_MAX, x))


def _i_d_max(ipw: int, sh: int) -> int:
    """max |I_d| over int32 speeds, I_d = sat32(rnd(ipw w >> sh)) monotone in w: the ends."""
    return max(abs(_sat32(_rnd(ipw * w, sh))) for w in (-(1 << 31), INT32_MAX))


def test_lqr_headroom_recomputed_from_the_header_integers(d):
    """|acc| <= (|c_ff| + |K0| + |K1|) 2^31 + (|K2| + |K3|)(2^31 + max|I_d|): the speed errors saturate to
    int32, the current errors I_d - I are exact (ddt_lqr.h)."""
    lq = d.firmware.fixed.lqr
    i_max = _i_d_max(lq.i_per_w, lq.i_per_w_shift)

    def worst(c_ff, k):
        return max(abs(c_ff) * 2 ** 31 + (abs(k[4 * r]) + abs(k[4 * r + 1])) * 2 ** 31
                   + (abs(k[4 * r + 2]) + abs(k[4 * r + 3])) * (2 ** 31 + i_max) for r in range(2))

    assert worst(lq.c_ff, lq.k) + 2 ** (lq.acc_shift - 1) <= INT64_MAX
    assert next(h for h in d.scaling.headroom if h.name == "lqr accumulator").worst == \
        worst(lq.c_ff, lq.k) + 2 ** (lq.acc_shift - 1)
    # ...and one more accumulator fraction bit would break it or overflow a coefficient.
    k = np.array(d.firmware.lqr.k).reshape(2, 4)
    doubled = [2 * x for x in lq.k]
    assert worst(2 * lq.c_ff, doubled) > INT64_MAX or max(abs(x) for x in [2 * lq.c_ff, *doubled]) > INT32_MAX
    assert np.allclose(d.scaling.k, k)


def _lqr_law(lq, w_r, w_l, m_r, m_l, i_r, i_l):
    """The fixed LQR written out from ddt_lqr.h: (the two accumulators, the two clamped outputs)."""
    e = [_sat32(w_r - m_r), _sat32(w_l - m_l), _sat32(_rnd(lq.i_per_w * w_r, lq.i_per_w_shift)) - i_r,
         _sat32(_rnd(lq.i_per_w * w_l, lq.i_per_w_shift)) - i_l]
    acc = [lq.c_ff * w + sum(lq.k[4 * row + c] * e[c] for c in range(4)) for row, w in ((0, w_r), (1, w_l))]
    return acc, [max(-lq.u_max, min(lq.u_max, _rnd(a, lq.acc_shift))) for a in acc]


def _lqr_step(ctl, w_r, w_l, m_r, m_l, i_r, i_l):
    from ddtrack.firmware.signals import MeasurementQ, WheelRefQ

    m, r = MeasurementQ(), WheelRefQ()
    m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l = m_r, m_l, i_r, i_l, w_r, w_l
    out = ctl.step_q(m, r)
    return [out.v_r, out.v_l], out.status


def test_lqr_accumulator_at_the_int32_corners_is_within_the_headroom(d):
    """The accumulator of each row, evaluated exactly from the law of ddt_lqr.h at every corner of the int32
    input box (64 of them), stays within the stated headroom, and the fixed controller's outputs there are
    the law's."""
    import itertools

    from ddtrack.firmware.lqr_fixed import LqrControllerQ

    lq = d.firmware.fixed.lqr
    bound = next(h for h in d.scaling.headroom if h.name == "lqr accumulator").worst
    ctl = LqrControllerQ(lq)
    for x in itertools.product((-(1 << 31), INT32_MAX), repeat=6):
        acc, u = _lqr_law(lq, *x)
        assert all(abs(a) + 2 ** (lq.acc_shift - 1) <= bound <= INT64_MAX for a in acc)
        assert _lqr_step(ctl, *x)[0] == u


_int32 = st.integers(-(1 << 31), INT32_MAX)
_near = st.integers(-(1 << 23), 1 << 23)  # +-2 rad/s, +-2 A: about 60 % of the draws leave the outputs unclamped


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=st.tuples(*[st.one_of(_int32, _near)] * 6))
def test_lqr_law_over_the_int32_range(d, x):
    """Anywhere in the int32 input box, not only its corners: the fixed LQR's outputs and status are the law's,
    and the accumulator is within the headroom."""
    from ddtrack.firmware.lqr_fixed import LqrControllerQ
    from ddtrack.firmware.signals import STATUS_OK, STATUS_SATURATED

    lq = d.firmware.fixed.lqr
    bound = next(h for h in d.scaling.headroom if h.name == "lqr accumulator").worst
    acc, u = _lqr_law(lq, *x)
    assert all(abs(a) + 2 ** (lq.acc_shift - 1) <= bound for a in acc)
    clamped = any(abs(_rnd(a, lq.acc_shift)) > lq.u_max for a in acc)
    assert _lqr_step(LqrControllerQ(lq), *x) == (u, STATUS_SATURATED if clamped else STATUS_OK)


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
