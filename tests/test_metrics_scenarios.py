"""Metrics (eq. 25-26) on constructed cases; scenarios against SPEC section 3."""
import math

import numpy as np
import pytest
from ddtrack.hil.sim import metrics, scenarios


def test_em_constant_offset_and_wrapping():
    n, ts = 500, 0.01
    zd = np.zeros((n, 3))
    pose = np.zeros((n, 3))
    pose[:, 0] = 0.3
    pose[:, 1] = -0.4
    assert metrics.error_measure(pose, zd, ts) == pytest.approx(0.5 * n * ts)
    pose[:] = 0.0
    pose[:, 2] = 2 * math.pi - 0.1  # heading error wraps to 0.1, not 2 pi - 0.1
    assert metrics.error_measure(pose, zd, ts) == pytest.approx(0.1 * n * ts)


def test_wrap_angle_range():
    a = np.array([-math.pi, math.pi, 3 * math.pi, -3 * math.pi + 1e-3, 0.0])
    w = metrics.wrap_angle(a)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    assert w[0] == pytest.approx(math.pi) and w[1] == pytest.approx(math.pi)


def test_effort_measures():
    ts = 0.01
    tau = np.column_stack([np.full(100, 0.2), np.full(100, -0.1)])
    m = metrics.compute(np.zeros((100, 3)), np.zeros((100, 3)), tau, ts)
    assert (m.rem, m.lem) == (pytest.approx(0.04), pytest.approx(0.01))


def test_paths_start_where_spec_says(cfg):
    c = scenarios.build(cfg, "circle", 1)
    assert c.zd[0] == pytest.approx([2.0, 0.0, math.pi / 2])
    assert c.n_steps == 3000 and c.start == pytest.approx(tuple(c.zd[0]))
    s = scenarios.build(cfg, "s", 1)
    assert s.n_steps == 1000
    assert s.zd[500, :2] == pytest.approx([0.0, 0.5])  # logistic midpoint at t = 5
    e = scenarios.build(cfg, "eight", 2)
    assert e.zd[0, :2] == pytest.approx([1.4, 0.6]) and e.zd[0, 2] == pytest.approx(math.atan2(2, 1))
    assert e.zd[-1, :2] == pytest.approx([1.4, 0.6], abs=1e-12)  # one period
    for sc in (c, s, e):
        assert np.max(np.abs(np.diff(sc.zd[:, 2]))) < 0.1  # unwrapped heading
    assert scenarios.build(cfg, "eight", 1, start="origin").start == (0.0, 0.0, 0.0)


def test_noise_is_seeded_shared_and_scaled(cfg):
    a = scenarios.build(cfg, "circle", 1)
    b = scenarios.build(cfg, "circle", 1)
    assert np.array_equal(a.noise, b.noise)
    assert not np.array_equal(a.noise, scenarios.build(cfg, "circle", 2).noise)
    assert not np.array_equal(a.noise, scenarios.build(cfg, "circle", 1, seed=7).noise)
    sigma = math.sqrt(0.0015 / 0.01)
    assert np.std(a.noise) == pytest.approx(sigma, rel=0.03)
    assert abs(np.mean(a.noise)) < 4 * sigma / math.sqrt(a.noise.size)


def test_bad_trajectory_and_test(cfg):
    from ddtrack.codegen.errors import ParamError
    with pytest.raises(ParamError, match="trajectory"):
        scenarios.build(cfg, "square", 1)
    with pytest.raises(ParamError, match="test"):
        scenarios.build(cfg, "circle", 3)
