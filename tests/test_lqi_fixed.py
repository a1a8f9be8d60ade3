"""Fixed-point LQI (firmware_py/lqi_fixed.py) against the float LQI, with the bound the design states.

Inputs are random admissible values (|w| <= ranges.speed, |I| <= ranges.current) or
1,000-step sequences of them; the bound after n steps is `design.scaling.bounds["lqi"].at(n)`.
Also: the integral format and its headroom, the quantized augmented loop, the anti-windup
sign test, the s_max clamp, extremes, reset, the float boundary and allocation.
"""
from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest
from ddtrack.codegen import scaling
from ddtrack.codegen.errors import DesignError
from ddtrack.codegen.lq import augment
from ddtrack.firmware import Measurement, WheelRef, make_controller
from ddtrack.firmware.fixed import INT32_MAX, INT32_MIN, INT64_MAX, dequantize, quantize
from ddtrack.firmware.lqi_fixed import LqiControllerQ, holds
from ddtrack.firmware.signals import (
    STATUS_OK,
    STATUS_SATURATED,
    MeasurementQ,
    WheelRefQ,
)
from ddtrack.firmware.tracker import Tracker
from fixed_helpers import (
    SETTINGS,
    alloc_inputs,
    input_sequence,
    net_allocations,
    ranges,
    set_inputs,
    unit,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st


@pytest.fixture(scope="module")
def d(cal_design):
    return cal_design


def _pair(d):
    return make_controller("lqi", d.firmware, "float"), make_controller("lqi", d.firmware, "fixed")


def _sync(cf, cq):
    """The float integral states := the fixed ones (exactly representable)."""
    f_s = cq.q.integ_frac
    cf.s_r, cf.s_l = dequantize(cq.s_r, f_s), dequantize(cq.s_l, f_s)


def _float_u_raw(cf, m, r):
    """The float LQI's unclamped outputs for this step (before it runs)."""
    p, k = cf.p, cf.p.k
    e = (r.w_r - m.w_r, r.w_l - m.w_l, p.i_per_w * r.w_r - m.i_r, p.i_per_w * r.w_l - m.i_l, cf.s_r, cf.s_l)
    return (p.u_per_w * r.w_r + sum(k[c] * e[c] for c in range(6)),
            p.u_per_w * r.w_l + sum(k[6 + c] * e[c] for c in range(6)))


def _q_inputs(wr, wl, mr, ml, ir=0, il=0):
    m, r = MeasurementQ(), WheelRefQ()
    r.w_r, r.w_l, m.w_r, m.w_l, m.i_r, m.i_l = wr, wl, mr, ml, ir, il
    return m, r


# ---- the design step ------------------------------------------------------------------------------

def test_integral_format_holds_s_max_and_resolves_a_speed_lsb(d):
    lq, rep = d.firmware.fixed.lqi, d.scaling.lqi
    p = d.firmware.lqi
    f = d.firmware.fixed.format("lqi integral")
    assert f.frac == lq.integ_frac and f.word == 32
    assert p.s_max <= f.max_real and p.s_max > INT32_MAX * 2.0 ** -(f.frac + 1)  # the finest that holds it
    assert lq.s_max == math.floor(p.s_max * 2.0 ** lq.integ_frac + 0.5) <= INT32_MAX
    # One speed LSB of error, integrated over one period, is more than 2 LSBs of the integral.
    assert rep.s_lsb * 2 < rep.speed_lsb_step == p.ts * 2.0 ** -lq.speed_frac
    assert abs(dequantize(lq.ts, lq.ts_shift + lq.integ_frac - lq.speed_frac) - p.ts) <= 2.0 ** -(lq.ts_shift + lq.integ_frac - lq.speed_frac)


def test_lqi_headroom_recomputed_from_the_header_integers(d):
    lq = d.firmware.fixed.lqi
    # The current errors I_d - I are exact (ddt_lqi.h): |e_i| <= 2^31 + max|I_d|, I_d = sat32(rnd(ipw w))
    # monotone in w, so its largest magnitude is at an end of the int32 range.
    rnd = lambda x, s: (x + (1 << (s - 1))) >> s  # noqa: E731
    i_max = max(min(abs(rnd(lq.i_per_w * w, lq.i_per_w_shift)), 2 ** 31) for w in (-2 ** 31, INT32_MAX))
    cols = [2 ** 31, 2 ** 31, 2 ** 31 + i_max, 2 ** 31 + i_max, 2 ** 31, 2 ** 31]

    def worst(c_ff, k):
        return max(abs(c_ff) * 2 ** 31 + sum(abs(k[6 * r + c]) * cols[c] for c in range(6)) for r in range(2))

    assert worst(lq.c_ff, lq.k) + 2 ** (lq.acc_shift - 1) <= INT64_MAX
    doubled = [2 * x for x in lq.k]
    assert worst(2 * lq.c_ff, doubled) > INT64_MAX or max(abs(x) for x in [2 * lq.c_ff, *doubled]) > INT32_MAX
    ts_e = abs(lq.ts) * 2 ** 31 + 2 ** (lq.ts_shift - 1)  # rnd(ts e) for any int32 e
    assert ts_e <= INT64_MAX and INT32_MAX + (ts_e >> lq.ts_shift) <= INT64_MAX  # s + ds, any int32 s
    names = {h.name for h in d.scaling.headroom}
    assert {"lqi accumulator", "lqi Ts e (+ rounding)", "lqi integral update s + ds"} <= names
    assert all(h.holds for h in d.scaling.headroom)


_int32 = st.integers(INT32_MIN, INT32_MAX)
_near = st.integers(-(1 << 23), 1 << 23)  # +-2 rad/s, +-2 A: many outputs unclamped


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=st.tuples(*[st.one_of(_int32, _near)] * 6), s=st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
def test_lqi_outputs_are_the_law_over_the_int32_range(d, x, s):
    """One step from integral states anywhere in +-s_max, inputs anywhere in int32: the outputs and status are
    the law of ddt_lqi.h written out here (current errors I_d - I exact), the accumulator within the headroom."""
    from ddtrack.firmware.lqi_fixed import LqiControllerQ
    from ddtrack.firmware.signals import STATUS_OK, STATUS_SATURATED, MeasurementQ, WheelRefQ

    lq = d.firmware.fixed.lqi
    rnd = lambda v, sh: (v + (1 << (sh - 1))) >> sh  # noqa: E731
    sat = lambda v: max(INT32_MIN, min(INT32_MAX, v))  # noqa: E731
    w_r, w_l, m_r, m_l, i_r, i_l = x
    s_r, s_l = (int(f * lq.s_max) for f in s)
    e = [sat(w_r - m_r), sat(w_l - m_l), sat(rnd(lq.i_per_w * w_r, lq.i_per_w_shift)) - i_r,
         sat(rnd(lq.i_per_w * w_l, lq.i_per_w_shift)) - i_l, s_r, s_l]
    acc = [lq.c_ff * w + sum(lq.k[6 * row + c] * e[c] for c in range(6)) for row, w in ((0, w_r), (1, w_l))]
    bound = next(h for h in d.scaling.headroom if h.name == "lqi accumulator").worst
    assert all(abs(a) + 2 ** (lq.acc_shift - 1) <= bound for a in acc)
    u = [max(-lq.u_max, min(lq.u_max, rnd(a, lq.acc_shift))) for a in acc]
    ctl = LqiControllerQ(lq)
    ctl.s_r, ctl.s_l = s_r, s_l
    m, r = MeasurementQ(), WheelRefQ()
    m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l = m_r, m_l, i_r, i_l, w_r, w_l
    out = ctl.step_q(m, r)
    clamped = any(abs(rnd(a, lq.acc_shift)) > lq.u_max for a in acc)
    assert ([out.v_r, out.v_l], out.status) == (u, STATUS_SATURATED if clamped else STATUS_OK)


def test_quantized_lqi_gain_and_its_augmented_loop(d):
    lq, rep = d.firmware.fixed.lqi, d.scaling.lqi
    fr = (lq.speed_frac,) * 2 + (lq.current_frac,) * 2 + (lq.integ_frac,) * 2
    kq = np.array([dequantize(x, lq.acc_frac - fr[i % 6]) for i, x in enumerate(lq.k)]).reshape(2, 6)
    assert np.array_equal(kq, rep.k_q)
    assert np.array_equal(rep.k, np.array(d.firmware.lqi.k).reshape(2, 6))
    for i in range(12):
        assert abs(kq.flat[i] - rep.k.flat[i]) <= 2.0 ** -(lq.acc_frac - fr[i % 6] + 1)
    aa, ba = augment(d.ad, d.bd, rep.ts_q)
    rho_q = max(abs(np.linalg.eigvals(aa - ba @ kq)))
    assert rho_q == pytest.approx(rep.rho_q, abs=1e-12) and rho_q < 1.0
    assert rep.rho_q == pytest.approx(rep.rho, abs=1e-6)


def test_lqi_design_refusals(d):
    fw = d.firmware
    with pytest.raises(DesignError, match="s_max"):
        scaling.design_lqi(replace(fw, lqi=replace(fw.lqi, s_max=0.0)), d.scaling.ranges, 21, 22, 27, d.ad, d.bd)
    # integral gains that make the quantized augmented loop unstable (here: the float one too)
    bad = list(fw.lqi.k)
    bad[4] = bad[11] = -bad[4]
    with pytest.raises(DesignError, match="quantized LQI gain gives an unstable loop"):
        scaling.design_lqi(replace(fw, lqi=replace(fw.lqi, k=tuple(bad))), d.scaling.ranges, 21, 22, 27, d.ad, d.bd)


def test_lqi_bound_is_stated_and_not_vacuous(d):
    b = d.scaling.bounds["lqi"]
    assert b.const > 0 and b.per_step > 0 and b.unit == "V"  # the integral rounding grows
    assert b.at(1) < 1e-5 and b.at(1000) < 1e-3


# ---- one step and 1,000 steps --------------------------------------------------------------------

@settings(max_examples=300, **SETTINGS)
@given(vals=st.lists(unit, min_size=6, max_size=6), state=st.lists(unit, min_size=2, max_size=2),
       scale=st.sampled_from([1.0, 0.1, 1e-3]))
def test_one_step_within_bound(d, vals, state, scale):
    W, I = ranges(d)
    cf, cq = _pair(d)
    cq.s_r, cq.s_l = (quantize(x * d.firmware.lqi.s_max, cq.q.integ_frac) for x in state)
    _sync(cf, cq)
    m, r = Measurement(), WheelRef()
    set_inputs(m, r, [v * scale for v in vals], W, I)
    a, b = cf.step(m, r), cq.step(m, r)
    bound = d.scaling.bounds["lqi"].at(1)
    assert abs(a.v_r - b.v_r) <= bound and abs(a.v_l - b.v_l) <= bound


def _compare_sequence(d, seq):
    """Run float and fixed side by side; returns (steps saturated, resyncs, largest |s|)."""
    W, I = ranges(d)
    bound = d.scaling.bounds["lqi"]
    lim = d.firmware.lqi.u_max
    cf, cq = _pair(d)
    m, r = Measurement(), WheelRef()
    since_sync = 0
    n_sat = n_sync = 0
    s_peak = 0.0
    for vals in seq:
        set_inputs(m, r, vals, W, I)
        since_sync += 1
        tol = bound.at(since_sync)
        # The anti-windup decides on the clamp: within the bound of a limit float and fixed may
        # decide differently (documented); check the step, then restart from the fixed state.
        ambiguous = any(abs(abs(u) - lim) <= tol for u in _float_u_raw(cf, m, r))
        a, b = cf.step(m, r), cq.step(m, r)
        assert abs(a.v_r - b.v_r) <= tol and abs(a.v_l - b.v_l) <= tol, (since_sync, a.v_r, b.v_r, a.v_l, b.v_l)
        if a.status != b.status:
            assert ambiguous
        n_sat += b.status == STATUS_SATURATED
        s_peak = max(s_peak, abs(cf.s_r), abs(cf.s_l))
        assert abs(cq.s_r) <= cq.q.s_max and abs(cq.s_l) <= cq.q.s_max
        if ambiguous:
            _sync(cf, cq)
            since_sync = 0
            n_sync += 1
    return n_sat, n_sync, s_peak


@settings(max_examples=30, **SETTINGS)
@given(seed=st.integers(0, 2 ** 32 - 1), style=st.sampled_from(["uniform", "walk", "track"]),
       scale=st.sampled_from([1.0, 0.05, 0.002]))
def test_1000_steps_within_bound(d, seed, style, scale):
    _compare_sequence(d, input_sequence(seed, style, scale))


def test_sequences_reach_saturation_the_integral_limit_and_long_unsaturated_runs(d):
    """The sequence comparison is not vacuous: large inputs saturate and drive s to s_max; a
    small tracked reference never saturates, so the bound is checked at n = 1000 there."""
    n_sat, n_sync, s_peak = _compare_sequence(d, input_sequence(4, "walk", 1.0))
    assert n_sat > 500 and s_peak == d.firmware.lqi.s_max
    n_sat, n_sync, s_peak = _compare_sequence(d, input_sequence(4, "track", 0.05))
    assert n_sat == 0 and n_sync == 0 and s_peak > 0.1


def test_anti_windup_decision_at_the_limit_is_the_documented_exception(d):
    """On a fresh LQI with only w_r set, u_r = (u_per_w + K00 + K02 i_per_w) w_r. Sweeping w_r across
    the limit, float and fixed may decide saturation differently within the bound of the threshold:
    the output still agrees within the bound, but then only one of them integrates Ts e."""
    p, lq = d.firmware.lqi, d.firmware.fixed.lqi
    tol = d.scaling.bounds["lqi"].at(1)
    w_star = p.u_max / (p.u_per_w + p.k[0] + p.k[2] * p.i_per_w)
    lsb = 2.0 ** -lq.speed_frac
    flips = 0
    m, r = Measurement(), WheelRef()
    for k in range(-128, 128):  # +-2 LSB of the speed format around the threshold, at 1/64 LSB
        r.w_r = w_star + k * lsb / 64
        cf, cq = _pair(d)
        a, b = cf.step(m, r), cq.step(m, r)
        assert abs(a.v_r - b.v_r) <= tol
        ds = abs(cf.s_r - dequantize(cq.s_r, lq.integ_frac))
        if a.status != b.status:
            flips += 1
            assert ds == pytest.approx(p.ts * r.w_r, rel=1e-3)  # one side integrated, the other held
        else:  # both integrated: the increment differs by the input's quantization (half a speed LSB
            # of w_r, times Ts) plus the rounding of rnd(Ts e) (half an integral LSB); Ts_q's error is 1e-17
            assert ds <= p.ts * lsb / 2 + 2.0 ** -(lq.integ_frac + 1) + 1e-15
    assert flips > 0


# ---- anti-windup and the integral limit ----------------------------------------------------------

def test_sign_test_is_the_float_product():
    for sat in (-1, 0, 1):
        for k in (-7, 0, 3):
            for ds in (-(1 << 40), -1, 0, 1, 1 << 40):
                assert holds(sat, k, ds) == (sat * k * ds > 0), (sat, k, ds)


def test_anti_windup_holds_while_pushing_further_and_moves_when_pulling_back(d):
    lq = d.firmware.fixed.lqi
    c = LqiControllerQ(lq)
    big_i = -(1 << 30)  # measured current far below the desired one: u_r saturates high
    for e in (1 << 20, 1, 0, -1, -(1 << 20)):
        c.reset()
        c.s_r = s0 = lq.s_max // 3
        out = c.step_q(*_q_inputs(e, 0, 0, 0, big_i, 0))
        assert out.v_r == lq.u_max and out.status == STATUS_SATURATED
        if e > 0:  # clamped high and the integral would push it further: held
            assert c.s_r == s0
        else:  # pulls back (or no change): integrates
            assert c.s_r == s0 + ((lq.ts * e + (1 << (lq.ts_shift - 1))) >> lq.ts_shift)
            assert (c.s_r < s0) == (e < 0)
        # the same on the low side, for the left wheel
        c.reset()
        c.s_l = s0 = -lq.s_max // 3
        out = c.step_q(*_q_inputs(0, -e, 0, 0, 0, -big_i))
        assert out.v_l == -lq.u_max and out.status == STATUS_SATURATED
        assert (c.s_l == s0) == (e >= 0)  # held for e > 0; e = 0 integrates nothing


def test_anti_windup_decision_agrees_with_float_away_from_the_limit(d):
    """Float and fixed take the same hold / integrate decisions when the float output is clamped
    by more than the bound (the sign test on integers is the float one)."""
    W, I = ranges(d)
    rnd = random.Random(2)
    bound = d.scaling.bounds["lqi"].at(1)
    agree = held = 0
    for _ in range(2000):
        cf, cq = _pair(d)
        cq.s_r, cq.s_l = (rnd.randint(-cq.q.s_max, cq.q.s_max) for _ in range(2))
        _sync(cf, cq)
        s0 = (cf.s_r, cf.s_l)
        m, r = Measurement(), WheelRef()
        set_inputs(m, r, [rnd.uniform(-0.05, 0.05) for _ in range(4)] + [rnd.uniform(-0.2, 0.2) for _ in range(2)], W, I)
        u = _float_u_raw(cf, m, r)
        if min(abs(abs(x) - d.firmware.lqi.u_max) for x in u) <= bound:
            continue
        cf.step(m, r)
        cq.step(m, r)
        for sf, sq, s_before in ((cf.s_r, cq.s_r, s0[0]), (cf.s_l, cq.s_l, s0[1])):
            assert (sf == s_before) == (dequantize(sq, cq.q.integ_frac) == s_before)
            held += sf == s_before
        agree += 1
    assert agree > 1000 and held > 100


def test_integral_saturates_at_s_max_exactly(d):
    lq = d.firmware.fixed.lqi
    c = LqiControllerQ(replace(lq, u_max=INT32_MAX))  # 16 V: the output never clamps, only the s limit acts
    e = 1 << 23  # 4 rad/s: |K_w e + K_s s| <= 2.1 V + 12 V < 16 V
    for _ in range(200):
        out = c.step_q(*_q_inputs(0, 0, -e, e))
        assert out.status == STATUS_OK
    assert (c.s_r, c.s_l) == (lq.s_max, -lq.s_max)
    # an increment larger than the gap is clamped, not wrapped or dropped
    c.s_r = lq.s_max - 1
    c.step_q(*_q_inputs(0, 0, -e, 0))
    assert c.s_r == lq.s_max
    # an arbitrary int32 start state saturates the output (K_s 4 rad > 16 V); an error that pushes
    # further holds it, the first update that pulls back brings it inside +-s_max
    c.s_r, c.s_l = INT32_MAX, INT32_MIN
    out = c.step_q(*_q_inputs(1, -1, 0, 0))
    assert out.status == STATUS_SATURATED and (c.s_r, c.s_l) == (INT32_MAX, INT32_MIN)
    c.step_q(*_q_inputs(-1, 1, 0, 0))
    assert (c.s_r, c.s_l) == (lq.s_max, -lq.s_max)


def test_integral_stays_inside_its_limit_under_hammering(d):
    W, _ = ranges(d)
    lq = d.firmware.fixed.lqi
    c = make_controller("lqi", d.firmware, "fixed")
    m, r = Measurement(), WheelRef()
    rnd = random.Random(5)
    peak = 0
    for k in range(5000):
        r.w_r = W if (k // 50) % 2 else -W
        r.w_l = rnd.choice([-W, W, 0.0])
        m.w_r, m.w_l = -r.w_r * rnd.random(), rnd.uniform(-W, W)
        m.i_r, m.i_l = rnd.uniform(-300, 300), rnd.uniform(-300, 300)
        c.step(m, r)
        peak = max(peak, abs(c.s_r), abs(c.s_l))
    assert 0 < peak <= lq.s_max


# ---- extremes: saturate, never wrap ----------------------------------------------------------------

EXTREMES = [INT32_MIN, INT32_MIN + 1, -1, 0, 1, INT32_MAX - 1, INT32_MAX]


def test_lqi_extreme_errors_give_the_right_signed_limit_and_hold_the_integral(d):
    lq = d.firmware.fixed.lqi
    c = make_controller("lqi", d.firmware, "fixed")
    for _ in range(100):
        out = c.step_q(*_q_inputs(INT32_MAX, INT32_MIN, INT32_MIN, INT32_MAX, INT32_MIN, INT32_MAX))
        assert (out.v_r, out.v_l, out.status) == (lq.u_max, -lq.u_max, STATUS_SATURATED)
    assert (c.s_r, c.s_l) == (0, 0)  # clamped and pushing further from the first step: held throughout
    out = c.step_q(*_q_inputs(INT32_MIN, INT32_MAX, INT32_MAX, INT32_MIN, INT32_MAX, INT32_MIN))
    assert (out.v_r, out.v_l, out.status) == (-lq.u_max, lq.u_max, STATUS_SATURATED)


@settings(max_examples=300, **SETTINGS)
@given(x=st.lists(st.sampled_from(EXTREMES) | st.integers(INT32_MIN, INT32_MAX), min_size=6, max_size=6),
       s=st.lists(st.integers(-(1 << 31), (1 << 31) - 1), min_size=2, max_size=2), bump=st.integers(1, 1 << 32))
def test_lqi_is_monotone_over_all_int32_inputs_and_states(d, x, s, bump):
    """u_r falls as w_r or I_r is measured higher, for any int32 inputs and integral states."""
    lq = d.firmware.fixed.lqi
    c = make_controller("lqi", d.firmware, "fixed")
    m, r = _q_inputs(*x)
    u = []
    for change in range(3):
        if change == 1:
            m.w_r = min(INT32_MAX, m.w_r + bump)
        elif change == 2:
            m.i_r = min(INT32_MAX, m.i_r + bump)
        c.s_r, c.s_l = s
        u.append(c.step_q(m, r).v_r)
        assert -lq.u_max <= u[-1] <= lq.u_max
        # held (unchanged) or integrated and clamped: never further out than it started or than s_max
        assert abs(c.s_r) <= max(abs(s[0]), lq.s_max) and abs(c.s_l) <= max(abs(s[1]), lq.s_max)
    assert u[2] <= u[1] <= u[0]


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan, 1e300, -1e300])
def test_float_api_garbage_is_decoded_to_a_saturated_value(d, bad):
    c = make_controller("lqi", d.firmware, "fixed")
    m, r = Measurement(), WheelRef()
    m.w_r = m.w_l = m.i_r = m.i_l = bad
    r.w_r = r.w_l = 1.0
    for _ in range(5):
        out = c.step(m, r)
        assert math.isfinite(out.v_r) and abs(out.v_r) <= d.firmware.lqi.u_max
        assert math.isfinite(out.v_l) and abs(out.v_l) <= d.firmware.lqi.u_max
        assert abs(c.s_r) <= c.q.s_max and abs(c.s_l) <= c.q.s_max


# ---- API -----------------------------------------------------------------------------------------------

def test_reset_replays_exactly(d):
    W, I = ranges(d)
    c = make_controller("lqi", d.firmware, "fixed")
    m, r = Measurement(), WheelRef()
    runs = []
    for _ in range(2):
        c.reset()
        assert (c.s_r, c.s_l, c.out.v_r, c.out_q.v_l) == (0, 0, 0.0, 0)
        outs = []
        for vals in input_sequence(7, "walk", 0.05, 300):
            set_inputs(m, r, vals, W, I)
            o = c.step(m, r)
            outs.append((o.v_r, o.v_l, o.status, c.s_r, c.s_l))
        runs.append(outs)
    assert runs[0] == runs[1]
    assert any(o[3] != 0 for o in runs[0])


def test_make_controller_fixed_lqi(d):
    c = make_controller("lqi", d.firmware, "fixed")
    assert isinstance(c, LqiControllerQ) and c.q is d.firmware.fixed.lqi
    assert c.step_q(*_q_inputs(0, 0, 0, 0)).status == STATUS_OK
    with pytest.raises(ValueError, match="no LQI scaling"):
        make_controller("lqi", replace(d.firmware, fixed=replace(d.firmware.fixed, lqi=None)), "fixed")


# ---- allocation (the pattern of tests/test_fixed_alloc.py) ------------------------------------------

@pytest.mark.parametrize("arith", ["float", "fixed"])
def test_lqi_step_is_allocation_free(d, arith):
    ms, rs, poses = alloc_inputs()
    n = len(ms)
    ctl = make_controller("lqi", d.firmware, arith)
    assert net_allocations(ctl, lambda k: ctl.step(ms[k % n], rs[k % n]), 10_000) == (0, 0)
    tr = Tracker(d.firmware, "lqi", arith)
    assert net_allocations(tr, lambda k: tr.step(ms[k % n], poses[k % n], poses[(k + 1) % n]), 2000) == (0, 0)


def test_a_leak_in_the_lqi_would_be_seen(d):
    ms, rs, _ = alloc_inputs()
    ctl = make_controller("lqi", d.firmware, "fixed")
    hoard = []

    def step(k):
        hoard.append(ctl.step(ms[k % len(ms)], rs[k % len(rs)]).v_r)

    size, count = net_allocations(ctl, step, 2000)
    assert count >= 2000 and size >= 24 * 2000


def test_cli_simulate_fixed_lqi(capsys):
    from ddtrack.hil.cli import main as cli

    assert cli.main(["simulate", "--arith", "fixed", "--controller", "lqi", "--trajectory", "s", "--test", "1"]) == 0
    assert "lqi (fixed)" in capsys.readouterr().out
    assert cli.main(["simulate", "--arith", "fixed", "--controller", "lqi+pose", "--trajectory", "s", "--test", "1"]) == 0
    assert "lqi+pose (fixed)" in capsys.readouterr().out  # with the fixed outer loop around it
