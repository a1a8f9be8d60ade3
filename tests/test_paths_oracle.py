"""Each built-in path against SPEC section 3's formulas, written again in sympy (the oracle).

Checked over the whole run, at every sample: positions, velocities, tangent heading, and the
bounding box and arc length the SPEC states. The production code is numpy; nothing of it is used
to build the expected values.
"""
import math

import numpy as np
import pytest
import sympy as sp
from ddtrack.hil.sim import scenarios
from scipy.integrate import quad

t = sp.symbols("t", real=True)
# SPEC section 3, as printed there (circle: diameter 4 m, one lap in 30 s from (2, 0)).
SPEC_PATHS = {
    "circle": (2 * sp.cos(2 * sp.pi * t / 30), 2 * sp.sin(2 * sp.pi * t / 30), 30.0),
    "s": (t - 5, 1 / (1 + sp.exp(-3 * (t - 5))), 10.0),
    "eight": (sp.Rational(14, 10) + sp.Rational(7, 10) * sp.sin(sp.pi * t / 15),
              sp.Rational(6, 10) + sp.Rational(7, 10) * sp.sin(2 * sp.pi * t / 15), 30.0),
}


def _oracle(name):
    x, y, dur = SPEC_PATHS[name]
    dx, dy = sp.diff(x, t), sp.diff(y, t)
    f = sp.lambdify(t, [x, y, dx, dy, sp.atan2(dy, dx)], "math")
    speed = sp.lambdify(t, sp.sqrt(dx ** 2 + dy ** 2), "math")
    return f, speed, dur


@pytest.mark.parametrize("name", ["circle", "s", "eight"])
def test_path_matches_spec_at_every_sample(cfg, name):
    f, _, dur = _oracle(name)
    sc = scenarios.build(cfg, name, 1)
    assert sc.n_steps * sc.ts == pytest.approx(dur)
    tt = np.arange(sc.n_steps + 1) * sc.ts
    want = np.array([f(float(tk)) for tk in tt])
    x, y, dx, dy = scenarios.path_xy(cfg, name, tt)
    np.testing.assert_allclose(np.column_stack([x, y]), want[:, :2], atol=1e-12)
    np.testing.assert_allclose(np.column_stack([dx, dy]), want[:, 2:4], atol=1e-12)
    np.testing.assert_allclose(sc.zd[:, :2], want[:, :2], atol=1e-12)
    # heading: the tangent's, equal modulo 2 pi, and continuous (unwrapped)
    dth = np.angle(np.exp(1j * (sc.zd[:, 2] - want[:, 4])))
    np.testing.assert_allclose(dth, 0.0, atol=1e-12)
    assert np.max(np.abs(np.diff(sc.zd[:, 2]))) < 0.1


def test_eight_is_the_whole_figure(cfg):
    """SPEC: in 30 s X completes one period and Y two; x in [0.7, 2.1], y in [-0.1, 1.3], ~6.6 m."""
    f, speed, dur = _oracle("eight")
    sc = scenarios.build(cfg, "eight", 1)
    x, y = sc.zd[:, 0], sc.zd[:, 1]
    assert (x.min(), x.max()) == (pytest.approx(0.7, abs=1e-6), pytest.approx(2.1, abs=1e-6))
    assert (y.min(), y.max()) == (pytest.approx(-0.1, abs=1e-6), pytest.approx(1.3, abs=1e-6))
    k75 = int(round(7.5 / sc.ts))
    assert x[k75] == pytest.approx(2.1, abs=1e-12)
    # both lobes: the path crosses itself at (1.4, 0.6) at t = 15 s, heading the other way
    k15 = int(round(15.0 / sc.ts))
    assert sc.zd[k15, :2] == pytest.approx([1.4, 0.6], abs=1e-12)
    assert math.cos(sc.zd[k15, 2] - f(15.0)[4]) == pytest.approx(1.0)
    assert math.cos(sc.zd[0, 2]) > 0 > math.cos(sc.zd[k15, 2])  # left to right at 0 s, right to left at 15 s
    # arc length: the oracle's integral against the sampled polyline
    arc_oracle, _ = quad(speed, 0.0, dur, limit=200)
    arc_path = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
    assert arc_oracle == pytest.approx(6.6, abs=0.1)
    assert arc_path == pytest.approx(arc_oracle, rel=1e-4)


@pytest.mark.parametrize("name, arc", [("circle", 4 * math.pi), ("s", None)])
def test_arc_length_of_the_other_paths(cfg, name, arc):
    _, speed, dur = _oracle(name)
    sc = scenarios.build(cfg, name, 1)
    arc_oracle, _ = quad(speed, 0.0, dur, limit=200)
    if arc is not None:
        assert arc_oracle == pytest.approx(arc, rel=1e-9)
    assert float(np.sum(np.hypot(*np.diff(sc.zd[:, :2], axis=0).T))) == pytest.approx(arc_oracle, rel=1e-4)
