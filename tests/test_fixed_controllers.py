"""Fixed-point controllers against their float twins, with the bounds the design step states.

Inputs are random admissible values (|w| <= ranges.speed, |I| <= ranges.current)
or random 1,000-step sequences of them; the bound after n steps is
`design.scaling.bounds[kind].at(n)`. Extreme inputs must saturate, never wrap.
"""
from __future__ import annotations

import math
import random

import pytest
from ddtrack.codegen import scaling
from ddtrack.firmware import Measurement, Pose, WheelRef, make_controller, make_refgen
from ddtrack.firmware.fixed import INT32_MAX, INT32_MIN, dequantize, quantize
from ddtrack.firmware.flc import FlcWheel
from ddtrack.firmware.flc_fixed import FlcWheelQ
from ddtrack.firmware.refgen_fixed import cos_bam, sin_bam
from ddtrack.firmware.signals import STATUS_SATURATED, MeasurementQ, PoseQ, WheelRefQ
from fixed_helpers import SETTINGS, input_sequence, ranges, set_inputs, unit
from hypothesis import given, settings
from hypothesis import strategies as st


@pytest.fixture(scope="module")
def d(cal_design):
    return cal_design


# ---- one step ------------------------------------------------------------------------------------

@settings(max_examples=300, **SETTINGS)
@given(kind=st.sampled_from(["lqr", "pid", "flc"]), vals=st.lists(unit, min_size=6, max_size=6),
       scale=st.sampled_from([1.0, 0.1, 1e-3]))
def test_one_step_within_bound(d, kind, vals, scale):
    W, I = ranges(d)
    cf, cq = make_controller(kind, d.firmware, "float"), make_controller(kind, d.firmware, "fixed")
    m, r = Measurement(), WheelRef()
    set_inputs(m, r, [v * scale for v in vals], W, I)
    a, b = cf.step(m, r), cq.step(m, r)
    bound = d.scaling.bounds[kind].at(1)
    assert abs(a.v_r - b.v_r) <= bound and abs(a.v_l - b.v_l) <= bound


# ---- 1,000-step sequences --------------------------------------------------------------------------

def _float_u_raw(pid_wheel, e):
    p = pid_wheel.p
    return p.kp * e + pid_wheel.integ + p.n * (p.kd * e - pid_wheel.filt)


@settings(max_examples=30, **SETTINGS)
@given(kind=st.sampled_from(["lqr", "pid", "flc"]), seed=st.integers(0, 2 ** 32 - 1),
       style=st.sampled_from(["uniform", "walk", "track"]), scale=st.sampled_from([1.0, 0.05, 0.002]))
def test_1000_steps_within_bound(d, kind, seed, style, scale):
    W, I = ranges(d)
    bound = d.scaling.bounds[kind]
    cf, cq = make_controller(kind, d.firmware, "float"), make_controller(kind, d.firmware, "fixed")
    m, r = Measurement(), WheelRef()
    since_sync = 0
    u_lim = d.firmware.pid.u_max
    for vals in input_sequence(seed, style, scale):
        set_inputs(m, r, vals, W, I)
        since_sync += 1
        tol = bound.at(since_sync)
        ambiguous = False
        if kind == "pid":
            # Anti-windup decides on u_raw > limit: within the bound of a limit the two may decide
            # differently (documented); check the step, then restart the comparison from the fixed state.
            for wf, e in ((cf.right, r.w_r - m.w_r), (cf.left, r.w_l - m.w_l)):
                if abs(abs(_float_u_raw(wf, e)) - u_lim) <= tol:
                    ambiguous = True
        a, b = cf.step(m, r), cq.step(m, r)
        assert abs(a.v_r - b.v_r) <= tol and abs(a.v_l - b.v_l) <= tol, (since_sync, a.v_r, b.v_r, a.v_l, b.v_l)
        if a.status != b.status:  # a limit decision may only differ within the bound of the limit
            lim = d.firmware.lqr.u_max
            assert max(abs(a.v_r), abs(a.v_l), abs(b.v_r), abs(b.v_l)) >= lim - tol
        if ambiguous:
            pq = d.firmware.fixed.pid
            for wf, wq in ((cf.right, cq.right), (cf.left, cq.left)):
                wf.integ = dequantize(wq.integ, pq.integ_frac)
                wf.filt = dequantize(wq.filt, pq.filt_frac)
            since_sync = 0


def test_pid_integrator_stays_inside_its_format(d):
    """The design sizes I for admissible inputs: hammering the limits never reaches integ_max."""
    W, _ = ranges(d)
    pq = d.firmware.fixed.pid
    cq = make_controller("pid", d.firmware, "fixed")
    m, r = Measurement(), WheelRef()
    rnd = random.Random(5)
    peak = 0
    for k in range(20000):
        r.w_r = W if (k // 50) % 2 else -W
        r.w_l = rnd.choice([-W, W, 0.0])
        m.w_r, m.w_l = -r.w_r * rnd.random(), rnd.uniform(-W, W)
        cq.step(m, r)
        peak = max(peak, abs(cq.right.integ), abs(cq.left.integ))
    assert 0 < peak <= pq.integ_max < INT32_MAX


# ---- extremes: saturate, never wrap ------------------------------------------------------------------

EXTREMES = [INT32_MIN, INT32_MIN + 1, -1, 0, 1, INT32_MAX - 1, INT32_MAX]


def _q_inputs(wr, wl, mr, ml, ir=0, il=0):
    m, r = MeasurementQ(), WheelRefQ()
    r.w_r, r.w_l, m.w_r, m.w_l, m.i_r, m.i_l = wr, wl, mr, ml, ir, il
    return m, r


@settings(max_examples=300, **SETTINGS)
@given(x=st.lists(st.sampled_from(EXTREMES) | st.integers(INT32_MIN, INT32_MAX), min_size=6, max_size=6),
       bump=st.integers(1, 1 << 32))
def test_lqr_is_monotone_over_all_int32_inputs(d, x, bump):
    """u_r falls as w_r or I_r is measured higher, over the whole int32 range: a wrap would break it."""
    lq = d.firmware.fixed.lqr
    c = make_controller("lqr", d.firmware, "fixed")
    m, r = _q_inputs(*x)
    u0 = c.step_q(m, r).v_r
    assert -lq.u_max <= u0 <= lq.u_max
    m.w_r = min(INT32_MAX, m.w_r + bump)
    u1 = c.step_q(m, r).v_r
    m.i_r = min(INT32_MAX, m.i_r + bump)
    u2 = c.step_q(m, r).v_r
    assert u2 <= u1 <= u0


def test_lqr_extreme_errors_give_the_right_signed_limit(d):
    lq = d.firmware.fixed.lqr
    c = make_controller("lqr", d.firmware, "fixed")
    out = c.step_q(*_q_inputs(INT32_MAX, INT32_MIN, INT32_MIN, INT32_MAX, INT32_MIN, INT32_MAX))
    assert (out.v_r, out.v_l, out.status) == (lq.u_max, -lq.u_max, STATUS_SATURATED)


@settings(max_examples=200, **SETTINGS)
@given(e=st.integers(INT32_MIN, INT32_MAX), bump=st.integers(1, 1 << 32))
def test_pid_first_step_is_monotone_in_the_error(d, e, bump):
    pq = d.firmware.fixed.pid
    outs = []
    for ee in (e, min(INT32_MAX, e + bump)):
        c = make_controller("pid", d.firmware, "fixed")
        outs.append(c.step_q(*_q_inputs(ee, 0, 0, 0)).v_r)
    assert pq.u_min <= outs[0] <= outs[1] <= pq.u_max


def test_pid_extremes_saturate(d):
    pq = d.firmware.fixed.pid
    c = make_controller("pid", d.firmware, "fixed")
    for _ in range(100):
        out = c.step_q(*_q_inputs(INT32_MAX, INT32_MIN, INT32_MIN, INT32_MAX))
        assert (out.v_r, out.v_l) == (pq.u_max, pq.u_min)
    assert c.right.integ < INT32_MAX and c.left.integ > INT32_MIN  # anti-windup held it


@settings(max_examples=200, **SETTINGS)
@given(de=st.integers(INT32_MIN, INT32_MAX), path=st.sampled_from([False, True]))
def test_flc_beyond_the_universe_equals_its_edge(d, de, path):
    fq = d.firmware.fixed.flc
    w = FlcWheelQ(fq, lut=path)
    infer = w.infer_lut if path else w.infer_exact
    d_edge = max(-fq.de_off, min(fq.de_off, de))
    assert infer(INT32_MAX, de) == infer(fq.e_off, d_edge)
    assert infer(INT32_MIN, de) == infer(-fq.e_off, d_edge)


def test_flc_extremes_saturate(d):
    fq = d.firmware.fixed.flc
    c = make_controller("flc", d.firmware, "fixed")
    for _ in range(2000):
        out = c.step_q(*_q_inputs(INT32_MAX, INT32_MIN, INT32_MIN, INT32_MAX))
    assert (out.v_r, out.v_l, out.status) == (fq.u_max, -fq.u_max, STATUS_SATURATED)


@pytest.mark.parametrize("kind", ["lqr", "pid", "flc"])
@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan, 1e300, -1e300])
def test_float_api_garbage_is_decoded_to_a_saturated_value(d, kind, bad):
    c = make_controller(kind, d.firmware, "fixed")
    m, r = Measurement(), WheelRef()
    m.w_r = m.w_l = m.i_r = m.i_l = bad
    r.w_r = r.w_l = 1.0
    for _ in range(5):
        out = c.step(m, r)
        assert math.isfinite(out.v_r) and abs(out.v_r) <= d.firmware.lqr.u_max
        assert math.isfinite(out.v_l) and abs(out.v_l) <= d.firmware.lqr.u_max
    if bad != bad:  # NaN decodes to 0
        assert quantize(bad, 21) == 0


# ---- FLC: LUT against exact ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def lut_bound(d):
    return scaling.lut_bound(d.firmware, d.firmware.fixed)


@settings(max_examples=400, **SETTINGS)
@given(e=st.floats(-1.5, 1.5), de=st.floats(-1.5, 1.5))
def test_lut_agrees_with_exact_flc_within_its_bound(d, lut_bound, e, de):
    p, fq = d.firmware.flc, d.firmware.fixed.flc
    e, de = e * 2 * p.e_max, de * 2 * p.de_max
    exact_float = FlcWheel(p).infer(e, de)
    wq = FlcWheelQ(fq)
    # The fixed E and dE are within one speed LSB of the float ones (the bound allows two and four).
    eq, deq = quantize(e, fq.speed_frac), quantize(de, fq.speed_frac)
    lut = dequantize(wq.infer_lut(eq, deq), fq.volt_frac)
    exact_fixed = dequantize(wq.infer_exact(eq, deq), fq.volt_frac)
    assert abs(lut - exact_float) <= lut_bound.per_step
    assert abs(lut - exact_fixed) <= lut_bound.per_step + d.scaling.bounds["flc"].at(1)
    assert abs(exact_fixed - exact_float) <= d.scaling.bounds["flc"].at(1)


def test_lut_is_exact_at_its_nodes(d):
    p, fq = d.firmware.flc, d.firmware.fixed.flc
    wq = FlcWheelQ(fq, lut=True)
    n = fq.lut_n_e
    # Node coordinates are not dyadic: the quantized input sits up to half a speed LSB off the node,
    # which moves the result by that fraction of a cell times the steepest node step (plus rounding).
    lut = [v << fq.lut_lshift for v in fq.lut]  # the nodes in the volt format
    step = max(abs(lut[k + 1] - lut[k]) for k in range(len(lut) - 1))
    step = max(step, max(abs(lut[k + n] - lut[k]) for k in range(len(lut) - n)))
    cells_per_lsb = 3 * (n - 1) / 6 / min(p.e_max, p.de_max) * 2.0 ** -(fq.speed_frac + 1)
    # ... plus the position's own resolution (a floor to 2^-shift of a cell; the last node is reached
    # to within one such step: the clamp keeps the cell index below n - 1).
    pos_lsb = 2.0 ** -min(fq.lut_e_shift, fq.lut_de_shift)
    tol = 2 * (cells_per_lsb + pos_lsb) * step + 2
    rnd = random.Random(3)
    for _ in range(200):
        i, j = rnd.randrange(n), rnd.randrange(n)
        e = -p.e_max + 2 * p.e_max * i / (n - 1)
        de = -p.de_max + 2 * p.de_max * j / (n - 1)
        got = wq.infer_lut(quantize(e, fq.speed_frac), quantize(de, fq.speed_frac))
        assert abs(got - lut[i * n + j]) <= tol
    assert tol < step / 1000  # far below one node step: an index off by one would show


def test_lut_bound_is_stated_and_not_vacuous(d, lut_bound):
    assert 0 < lut_bound.measured <= lut_bound.interp < lut_bound.per_step
    assert lut_bound.per_step < 0.1 * d.firmware.flc.out_max


def test_lut_closed_loop_controller_within_n_step_bound(d, lut_bound):
    W, I = ranges(d)
    cf = make_controller("flc", d.firmware, "float")
    cq = make_controller("flc", d.firmware, "fixed", flc_path="lut")
    m, r = Measurement(), WheelRef()
    for n, vals in enumerate(input_sequence(11, "track", 0.01, 300), 1):
        set_inputs(m, r, vals, W, I)
        a, b = cf.step(m, r), cq.step(m, r)
        assert abs(a.v_r - b.v_r) <= n * lut_bound.per_step


# ---- reference generator ---------------------------------------------------------------------------

@settings(max_examples=200, **SETTINGS)
@given(x=st.floats(-1.0, 1.0), y=st.floats(-1.0, 1.0), th=st.floats(-1e4, 1e4), length=st.floats(0.0, 1.0),
       phi=st.floats(-math.pi, math.pi), turn=st.floats(-1.0, 1.0))
def test_refgen_within_bound(d, x, y, th, length, phi, turn):
    """Admissible: both poses within +-position, a step no longer than a wheel at full speed moves."""
    p = d.firmware.refgen
    rg = d.scaling.ranges
    step = rg.speed * p.r * p.ts
    z0 = Pose(x * (rg.position - step), y * (rg.position - step), th)
    z1 = Pose(z0.x + length * step * math.cos(phi), z0.y + length * step * math.sin(phi),
              th + turn * step * 2.0 / p.d)
    a = make_refgen(d.firmware, "float").step(z0, z1)
    b = make_refgen(d.firmware, "fixed").step(z0, z1)
    bound = d.scaling.bounds["refgen"].at(1)
    assert abs(a.w_r - b.w_r) <= bound and abs(a.w_l - b.w_l) <= bound


@settings(max_examples=500, **SETTINGS)
@given(b=st.integers(0, (1 << 32) - 1))
def test_sine_table_error(d, b):
    q = d.firmware.fixed.refgen
    ang = 2 * math.pi * b / 2 ** 32
    # Taylor remainder of the third-order step from the nearest node, plus six roundings of 2^-31
    tol = (math.pi / (4 << q.trig_bits)) ** 4 / 24 + 6 * 2.0 ** -31
    assert abs(sin_bam(b, q) / 2 ** 30 - math.sin(ang)) <= tol
    assert abs(cos_bam(b, q) / 2 ** 30 - math.cos(ang)) <= tol


def test_sine_table_is_exact_at_quadrants(d):
    q = d.firmware.fixed.refgen
    vals = [sin_bam(k << 30, q) for k in range(4)]
    assert vals == [0, 1 << 30, 0, -(1 << 30)]
    assert [cos_bam(k << 30, q) for k in range(4)] == [1 << 30, 0, -(1 << 30), 0]


def test_sine_table_fits_1k_and_the_reference_bound_holds(d):
    q = d.firmware.fixed.refgen
    assert 4 * len(q.sin_table) <= 1024
    assert d.scaling.bounds["refgen"].at(1) <= 2e-5


@pytest.mark.parametrize("bits", [3, 4, 5, 6, 8])
def test_every_trig_bits_option_keeps_its_stated_error(d, bits):
    """The codegen option trig_bits: the design's error bound holds against math.sin on angles
    near every node, every node-switch point and at random."""
    import dataclasses
    import random

    from ddtrack.codegen.scaling import design_trig

    tr = design_trig(bits)
    q = dataclasses.replace(d.firmware.fixed.refgen, trig_bits=bits, sin_table=tr.table, trig_h=tr.h,
                            trig_h_shift=tr.h_shift, trig_third=tr.third, trig_third_shift=tr.third_shift)
    sub = 30 - bits
    rnd = random.Random(bits)
    pts = [((k << sub) + dd) & 0xFFFFFFFF for k in range(4 << bits) for dd in (-1, 0, 1, 1 << (sub - 1))]
    pts += [rnd.getrandbits(32) for _ in range(3000)]
    worst = max(max(abs(sin_bam(b, q) / 2 ** 30 - math.sin(2 * math.pi * b / 2 ** 32)),
                    abs(cos_bam(b, q) / 2 ** 30 - math.cos(2 * math.pi * b / 2 ** 32))) for b in pts)
    assert worst <= tr.error
    assert worst >= 0.05 * tr.truncation  # the bound is not vacuous where the truncation dominates
    assert max(abs(sin_bam(b, q)) for b in pts) <= tr.max_abs


def test_refgen_huge_steps_saturate_with_the_right_sign(d):
    rgq = make_refgen(d.firmware, "fixed")
    p0, p1 = PoseQ(), PoseQ()
    w_adm = quantize(d.scaling.ranges.speed, d.firmware.fixed.refgen.speed_frac)
    p1.x = 1 << 61  # heading 0: straight ahead, absurdly far; the displacement format saturates
    out = rgq.step_q(p0, p1)
    assert out.w_r == out.w_l > w_adm
    p1.x = -(1 << 61)
    out = rgq.step_q(p0, p1)
    assert out.w_r == out.w_l < -w_adm
    p1.x, p1.theta = 0, (1 << 31) - 1  # half a turn in one step: the largest representable rotation
    out = rgq.step_q(p0, p1)
    assert out.w_r > w_adm and out.w_l < -w_adm


# ---- API ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["lqr", "pid", "flc"])
def test_reset_replays_exactly(d, kind):
    W, I = ranges(d)
    c = make_controller(kind, d.firmware, "fixed")
    m, r = Measurement(), WheelRef()
    runs = []
    for _ in range(2):
        c.reset()
        outs = []
        for vals in input_sequence(7, "walk", 0.05, 200):
            set_inputs(m, r, vals, W, I)
            o = c.step(m, r)
            outs.append((o.v_r, o.v_l, o.status))
        runs.append(outs)
    assert runs[0] == runs[1]


@pytest.mark.parametrize("kind", ["lqr", "lqi"])
def test_step_is_step_q_between_quantize_and_dequantize(d, kind):
    W, I = ranges(d)
    fq = getattr(d.firmware.fixed, kind)
    c1, c2 = make_controller(kind, d.firmware, "fixed"), make_controller(kind, d.firmware, "fixed")
    m, r = Measurement(), WheelRef()
    for vals in input_sequence(9, "uniform", 0.1, 200):
        set_inputs(m, r, vals, W, I)
        a = c1.step(m, r)
        mq, rq = _q_inputs(quantize(r.w_r, fq.speed_frac), quantize(r.w_l, fq.speed_frac),
                           quantize(m.w_r, fq.speed_frac), quantize(m.w_l, fq.speed_frac),
                           quantize(m.i_r, fq.current_frac), quantize(m.i_l, fq.current_frac))
        b = c2.step_q(mq, rq)
        assert (a.v_r, a.v_l, a.status) == (dequantize(b.v_r, fq.volt_frac), dequantize(b.v_l, fq.volt_frac), b.status)
        if kind == "lqi":
            assert (c1.s_r, c1.s_l) == (c2.s_r, c2.s_l)  # the integral states too


def test_make_controller_arguments(d):
    with pytest.raises(ValueError, match="flc_path"):
        make_controller("flc", d.firmware, "fixed", flc_path="table")
    with pytest.raises(ValueError, match="fixed-point fast path"):
        make_controller("flc", d.firmware, "float", flc_path="lut")
    with pytest.raises(ValueError, match="controller"):
        make_controller("mpc", d.firmware, "fixed")
    from dataclasses import replace
    with pytest.raises(ValueError, match="no fixed-point scaling"):
        make_controller("lqr", replace(d.firmware, fixed=None), "fixed")


def test_pid_anti_windup_decision_at_the_limit_is_the_documented_exception(d):
    """On a fresh PID, u_raw = (kp + N kd) e. Sweeping e across the limit, float and fixed
    may decide saturation differently for e within the bound of the threshold: the output of
    that step still agrees within the bound, but the integrators then differ by about ki Ts e.
    This is why the n-step bound excludes such steps (and why the sequence test resyncs)."""
    p, pq = d.firmware.pid, d.firmware.fixed.pid
    tol = d.scaling.bounds["pid"].at(1)
    e_star = p.u_max / (p.kp + p.n * p.kd)
    lsb = 2.0 ** -pq.speed_frac
    flips = 0
    m, r = Measurement(), WheelRef()
    for k in range(-400, 400):
        e = e_star + k * lsb / 4
        cf, cq = make_controller("pid", d.firmware, "float"), make_controller("pid", d.firmware, "fixed")
        r.w_r = e
        a, b = cf.step(m, r), cq.step(m, r)
        assert abs(a.v_r - b.v_r) <= tol
        di = abs(cf.right.integ - dequantize(cq.right.integ, pq.integ_frac))
        if cf.right.saturated != cq.right.saturated:
            flips += 1
            assert di == pytest.approx(p.ki * p.ts * e, rel=1e-3)  # one side integrated, the other held
        else:
            assert di <= 2.0 ** -pq.integ_frac
    assert flips > 0
