"""Reference generator: eq. 7 least squares, equal to the eq. 21-22 closed form."""
import math

import numpy as np
from ddtrack.firmware import Pose, RefGen
from ddtrack.firmware.params import RefGenParams
from hypothesis import given, settings
from hypothesis import strategies as st

P = RefGenParams(ts=0.01, r=0.0925, d=0.37)
finite = st.floats(-10, 10, allow_nan=False)
small = st.floats(-0.05, 0.05, allow_nan=False)


def lstsq_wheels(zd0, zd1, p=P):
    th = zd0[2]
    h = np.array([[p.r / 2 * math.cos(th), p.r / 2 * math.cos(th)],
                  [p.r / 2 * math.sin(th), p.r / 2 * math.sin(th)],
                  [p.r / p.d, -p.r / p.d]])
    g = h * p.ts
    w, *_ = np.linalg.lstsq(g, np.subtract(zd1, zd0), rcond=None)
    return w


@settings(max_examples=300, deadline=None)
@given(finite, finite, st.floats(-20, 20, allow_nan=False), small, small, st.floats(-0.1, 0.1))
def test_refgen_is_the_least_squares_solution(x, y, th, dx, dy, dth):
    zd0, zd1 = (x, y, th), (x + dx, y + dy, th + dth)
    rg = RefGen(P)
    out = rg.step(Pose(*zd0), Pose(*zd1))
    w = lstsq_wheels(zd0, zd1)
    assert np.allclose([out.w_r, out.w_l], w, rtol=1e-9, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi))
def test_closed_form_eq21_22(v, om, th):
    """Motion along the heading at V with turn rate omega: w = (V +- d omega / 2) / r."""
    zd0 = Pose(0.0, 0.0, th)
    zd1 = Pose(v * P.ts * math.cos(th), v * P.ts * math.sin(th), th + om * P.ts)
    out = RefGen(P).step(zd0, zd1)
    assert math.isclose(out.w_r, (v + P.d * om / 2) / P.r, rel_tol=1e-9, abs_tol=1e-9)
    assert math.isclose(out.w_l, (v - P.d * om / 2) / P.r, rel_tol=1e-9, abs_tol=1e-9)


def test_circle_reference_converges_to_path_speeds(cfg):
    from ddtrack.hil.sim.scenarios import build
    sc = build(cfg, "circle", 1)
    rg = RefGen(RefGenParams(ts=sc.ts, r=cfg.robot.r, d=cfg.robot.d))
    vel = math.pi * cfg.scenario.circle_diameter / cfg.scenario.circle_period
    om = 2 * math.pi / cfg.scenario.circle_period
    out = rg.step(Pose(*sc.zd[10]), Pose(*sc.zd[11]))
    # Displacement projected on the tangent heading: R sin(om Ts), exactly.
    chord = math.sin(om * sc.ts) / (om * sc.ts)
    assert math.isclose(out.w_r, (vel * chord + cfg.robot.d * om / 2) / cfg.robot.r, rel_tol=1e-9)
    assert math.isclose(out.w_l, (vel * chord - cfg.robot.d * om / 2) / cfg.robot.r, rel_tol=1e-9)
