"""The C LQG (c_export/src/ddt_lqg.c) equals the Python fixed-point LQG bit for bit; and closed loop.

The shared vector set (codegen/cbuild/vectors.py, `lqg_vectors`) carries the edge cases; the whole
set also runs under UBSan / ASan in tests/test_c_conformance.py. Here: the LQG part of it, hypothesis
sequences with arbitrary start states, the float API, and closed loops through the C top level.
"""
from __future__ import annotations

import numpy as np
import pytest
from ddtrack.codegen.cbuild import vectors as cvectors
from ddtrack.codegen.cbuild.bindings import LQG_STATE, CTopTracker, CTracker, make_controller, replay
from ddtrack.firmware import Measurement, WheelRef
from ddtrack.firmware import make_controller as py_controller
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import firmware_for, run_case, split_controller
from fixed_helpers import SETTINGS, assert_conform, i32
from hypothesis import given, settings
from hypothesis import strategies as st


@pytest.fixture(scope="module")
def lqg_vectors(cal_design):
    return [v for v in cvectors.vector_set(cal_design.firmware, with_helpers=False) if v["unit"] in ("lqg", "lqgi")]


def test_lqg_vectors_conform(lqg_vectors, py, cb):
    assert len(lqg_vectors) > 100
    assert_conform(lqg_vectors, py, cb)


def test_lqg_vectors_reach_what_they_claim(cal_design, lqg_vectors, py):
    """Both outputs at both limits, every estimator state saturated at both int32 ends somewhere,
    the integral states at +-s_max, and rounding ties in every estimator row."""
    q = cal_design.firmware.fixed.lqgi
    seen_lim, seen_sat, seen_s = set(), set(), set()
    for v, out in zip(lqg_vectors, replay(py, lqg_vectors)):
        for o in out:
            for w in (0, 1):
                if abs(o[w]) == q.u_max:
                    seen_lim.add((v["unit"], w, o[w] > 0))
            for j in range(6):
                if abs(o[3 + j]) >= (1 << 31) - 1:
                    seen_sat.add((j, o[3 + j] > 0))
            if v["unit"] == "lqgi":
                for j in (6, 7):
                    if abs(o[3 + j]) == q.s_max:
                        seen_s.add((j, o[3 + j] > 0))
    assert len(seen_lim) == 8 and len(seen_sat) == 12 and len(seen_s) == 4
    for j in range(3):
        assert cvectors.tie_inputs(q.est[6 * j + 4], q.est_shift[j])


@st.composite
def lqg_case(draw):
    kind = draw(st.sampled_from(["lqg", "lqgi"]))
    state = draw(st.one_of(st.none(), st.lists(i32, min_size=10, max_size=10)))
    steps = draw(st.lists(st.lists(i32, min_size=6, max_size=6), min_size=1, max_size=40))
    return {"unit": kind, "state": state, "steps": steps}


@settings(max_examples=300, **SETTINGS)
@given(vec=lqg_case())
def test_hypothesis_sequences_conform(py, cb, vec):
    assert_conform([vec], py, cb)


def test_float_api_and_reset(cal_design, c_lib):
    rnd = np.random.default_rng(0)
    for kind in ("lqg", "lqgi"):
        c = make_controller(c_lib, kind, cal_design.firmware)
        p = py_controller(kind, cal_design.firmware, "fixed")
        m, r = Measurement(), WheelRef()
        for k in range(300):
            m.w_r, m.w_l, m.i_r, m.i_l = rnd.normal(0, 5, 4)
            r.w_r, r.w_l = rnd.normal(0, 5, 2)
            a, b = c.step(m, r), p.step(m, r)
            assert (a.v_r, a.v_l, a.status) == (b.v_r, b.v_l, b.status)
            assert [getattr(c, f) for f in LQG_STATE] == [getattr(p, f) for f in LQG_STATE]
        c.reset()
        assert [getattr(c.s, f) for f in LQG_STATE] == [0] * 8 and c.s.out.v_r == 0


@pytest.mark.parametrize("controller", ["lqg", "lqgi", "lqg+pose", "lqgi+pose+ext"])
def test_closed_loop_c_equals_python_fixed(cal_design, c_lib, controller):
    kind, outer, est = split_controller(controller)
    fw = firmware_for(cal_design.firmware, est)
    for tr, te in (("circle", 2), ("s", 1)):
        sc = scenarios.build(cal_design.config, tr, te)
        a = run_case(cal_design, sc, controller, "fixed")
        b = run_case(cal_design, sc, controller, tracker=CTopTracker(c_lib, fw, kind, outer=outer))
        assert np.array_equal(a.record.volt, b.record.volt)
        assert a.metrics.em == b.metrics.em and a.metrics.rem == b.metrics.rem
    c = run_case(cal_design, sc, controller, tracker=CTracker(c_lib, fw, kind, outer=outer))
    assert np.array_equal(a.record.volt, c.record.volt)
