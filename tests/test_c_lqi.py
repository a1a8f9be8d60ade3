"""The C LQI (c_export/src/ddt_lqi.c) equals the Python fixed-point LQI bit for bit; and closed loop.

The shared vector set (codegen/cbuild/vectors.py) carries the LQI's edge cases (outputs at the limits
with the wheel's own error of either sign and zero: the anti-windup sign test; integral states
at s_max with increments that reach and cross it; out-of-range and extreme start states;
rounding ties of rnd(Ts e)); tests/test_c_conformance.py replays the whole set in-process under
UBSan and under ASan in a subprocess. Here: that the LQI part reaches what it claims, hypothesis
sequences and start states, state and reset, the float API, and the closed loop (C metrics
exactly the Python fixed ones; fixed EM within 2 % of float on every case).
"""
from __future__ import annotations

import numpy as np
import pytest
from ddtrack.codegen.cbuild import vectors as cvectors
from ddtrack.codegen.cbuild.bindings import (
    CLqi,
    CTracker,
    LqiS,
    make_controller,
    replay,
)
from ddtrack.codegen.config import TESTS, TRAJECTORIES
from ddtrack.firmware import Measurement, WheelRef
from ddtrack.firmware import make_controller as py_controller
from ddtrack.firmware.fixed import INT32_MAX, INT32_MIN
from ddtrack.firmware.signals import MeasurementQ, WheelRefQ
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import run_case
from fixed_helpers import SETTINGS, assert_conform, i32
from hypothesis import given, settings
from hypothesis import strategies as st


@pytest.fixture(scope="module")
def lqi_vectors(cal_design):
    return [v for v in cvectors.vector_set(cal_design.firmware, with_helpers=False) if v["unit"] == "lqi"]


def test_lqi_vectors_conform(lqi_vectors, py, cb):
    assert len(lqi_vectors) > 100
    assert_conform(lqi_vectors, py, cb)


def test_lqi_vectors_reach_what_they_claim(cal_design, lqi_vectors, py):
    """Outputs land on and next to both limits for both wheels; at the limit the integral is held
    for an error that pushes further and moves for one that pulls back; s reaches +-s_max exactly
    from below and is clamped there; out-of-range start states come back inside."""
    q = cal_design.firmware.fixed.lqi
    lim, smax = q.u_max, q.s_max
    at_limit = {(w, v) for w in (0, 1) for v in (lim, -lim, lim - 1, -lim + 1)}
    seen, held, pulled, clamped, brought_back = set(), set(), set(), set(), 0
    for v, out in zip(lqi_vectors, replay(py, lqi_vectors)):
        s0 = v["state"] or [0, 0]
        for step, o in zip(v["steps"], out):
            for w in (0, 1):
                e = step[4 + w] - step[w]
                seen.add((w, o[w]))
                if abs(o[w]) == lim and o[2]:
                    sign = 1 if o[w] > 0 else -1
                    if e * sign > 0 and o[3 + w] == s0[w]:
                        held.add((w, sign))
                    if e * sign < 0 and (o[3 + w] - s0[w]) * sign < 0:
                        pulled.add((w, sign))
                if abs(o[3 + w]) == smax and 0 < abs(s0[w]) < smax:
                    clamped.add((w, 1 if o[3 + w] > 0 else -1))
                if abs(s0[w]) > smax and abs(o[3 + w]) == smax:
                    brought_back += 1
            s0 = o[3:5]
    assert at_limit <= seen
    both = {(w, s) for w in (0, 1) for s in (1, -1)}
    assert held == both and pulled == both and clamped == both
    assert brought_back > 0
    assert cvectors.tie_inputs(q.ts, q.ts_shift)


@st.composite
def lqi_steps(draw):
    if draw(st.booleans()):
        return [draw(i32) for _ in range(6)]
    ref = [draw(st.integers(-(1 << 30), 1 << 30)) for _ in range(2)]
    err = [draw(st.one_of(st.integers(-(1 << 24), 1 << 24), st.integers(-64, 64), i32)) for _ in range(2)]
    return [max(INT32_MIN, min(INT32_MAX, ref[0] - err[0])), max(INT32_MIN, min(INT32_MAX, ref[1] - err[1])),
            draw(i32), draw(i32), ref[0], ref[1]]


@settings(max_examples=250, **SETTINGS)
@given(data=st.data())
def test_lqi_sequences(cal_design, py, cb, data):
    smax = cal_design.firmware.fixed.lqi.s_max
    state = data.draw(st.one_of(st.none(), st.lists(st.one_of(st.integers(-smax, smax), st.sampled_from([-smax, smax]),
                                                             i32), min_size=2, max_size=2)))
    steps = data.draw(st.lists(lqi_steps(), min_size=1, max_size=40))
    assert_conform([{"unit": "lqi", "state": state, "steps": steps}], py, cb)


def _fields(s):
    return (s.s_r, s.s_l, s.out.v_r, s.out.v_l, s.out.status)


def test_state_carries_over_and_reset_clears_it(cal_design, c_lib):
    vecs = cvectors.random_sequences(cal_design.firmware, seed=7, n_seq=3, length=200)
    seq = [v for v in vecs if v["unit"] == "lqi"][2]["steps"]  # the tracked-reference style
    ctl = make_controller(c_lib, "lqi", cal_design.firmware)
    assert isinstance(ctl, CLqi)
    m, r = MeasurementQ(), WheelRefQ()

    def run(steps):
        out = []
        for a in steps:
            m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l = a
            o = ctl.step_q(m, r)
            out.append((o.v_r, o.v_l, o.status, ctl.s_r, ctl.s_l))
        return out

    whole = run(seq)
    ctl.reset()
    assert run(seq[:100]) + run(seq[100:]) == whole
    assert _fields(ctl.s) != _fields(LqiS()) and (ctl.s_r, ctl.s_l) == (ctl.s.s_r, ctl.s.s_l) != (0, 0)
    ctl.reset()
    assert _fields(ctl.s) == _fields(LqiS()) and (ctl.s_r, ctl.s_l) == (0, 0)
    assert run(seq) == whole


@settings(max_examples=150, **SETTINGS)
@given(vals=st.lists(st.one_of(st.floats(-1e3, 1e3), st.sampled_from([float("nan"), float("inf"), -float("inf"),
                                                                        1e300, -0.0])), min_size=6, max_size=6))
def test_float_api_equals_python_fixed(cal_design, c_lib, vals):
    a = py_controller("lqi", cal_design.firmware, "fixed")
    b = make_controller(c_lib, "lqi", cal_design.firmware)
    m, r = Measurement(), WheelRef()
    for _ in range(4):
        m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l = vals
        oa, ob = a.step(m, r), b.step(m, r)
        assert (oa.v_r, oa.v_l, oa.status, a.s_r, a.s_l) == (ob.v_r, ob.v_l, ob.status, b.s_r, b.s_l)
        vals = vals[1:] + vals[:1]


# ---- closed loop -----------------------------------------------------------------------------------

TOL = 0.02


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
@pytest.mark.parametrize("test", TESTS)
def test_lqi_closed_loop_fixed_vs_float_and_c(cal_design, c_lib, trajectory, test):
    """Fixed EM within 2 % of float (the issue's criterion; measured: within 2e-6), and the C
    firmware reproduces the Python fixed run exactly: the same voltages at every step."""
    sc = scenarios.build(cal_design.config, trajectory, test)
    fl = run_case(cal_design, sc, "lqi", "float")
    fx = run_case(cal_design, sc, "lqi", "fixed")
    c = run_case(cal_design, sc, "lqi", "fixed", tracker=CTracker(c_lib, cal_design.firmware, "lqi"))
    rel = fx.metrics.em / fl.metrics.em - 1.0
    assert abs(rel) <= TOL, f"EM float {fl.metrics.em:.6g} fixed {fx.metrics.em:.6g} ({rel:+.2%})"
    assert abs(rel) < 1e-4  # a linear loop: far closer than 2 % (as the LQR and PID)
    assert not np.array_equal(fl.record.volt, fx.record.volt)  # the fixed run really is another run
    assert np.array_equal(fx.record.volt, c.record.volt)
    assert (c.metrics.em, c.metrics.rem, c.metrics.lem) == (fx.metrics.em, fx.metrics.rem, fx.metrics.lem)


def test_c_lqi_tracker_is_not_trivially_the_python_one(cal_design, c_lib):
    """Perturbing the C integral state once makes the C run diverge from the Python one."""
    sc = scenarios.build(cal_design.config, "s", 1)
    py_run = run_case(cal_design, sc, "lqi", "fixed")
    tr = CTracker(c_lib, cal_design.firmware, "lqi")
    k = [0]

    def poke(meas):
        k[0] += 1
        if k[0] == 200:
            tr.ctl.s.s_r += 1 << 20  # 0.002 rad in the C integral state

    c = run_case(cal_design, sc, "lqi", "fixed", meas_link=poke, tracker=tr)
    assert not np.array_equal(py_run.record.volt, c.record.volt)
    assert c.metrics.em != py_run.metrics.em


def test_c_lqi_saturating_run_equals_python_fixed(cal_design, c_lib, tmp_path):
    """A circle in 2 s instead of 30: the LQI output sits at its limit for tens of samples, so the
    anti-windup sign test decides the integral there; C and Python still agree at every step."""
    from ddtrack.codegen import config
    from ddtrack.codegen.design import design

    f = tmp_path / "fast.toml"
    f.write_text(config.defaults_text().replace("circle_period = 30.0", "circle_period = 2.0"))
    d = design(config.load(str(f)).robot_set("calibrated"))
    assert d.firmware == cal_design.firmware  # the scenario is not part of the design: the same C library
    sc = scenarios.build(d.config, "circle", 2)
    fx = run_case(d, sc, "lqi", "fixed")
    c = run_case(d, sc, "lqi", "fixed", tracker=CTracker(c_lib, d.firmware, "lqi"))
    saturated = np.abs(fx.record.volt) >= d.firmware.lqi.u_max - 1e-9
    assert saturated.sum() >= 10
    assert np.array_equal(fx.record.volt, c.record.volt)
    assert (c.metrics.em, c.metrics.rem, c.metrics.lem) == (fx.metrics.em, fx.metrics.rem, fx.metrics.lem)
