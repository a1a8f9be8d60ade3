"""LQI: design (codegen/design_beyond.py), firmware (firmware_py/lqi.py), [beyond] parameters."""
from __future__ import annotations

import tomllib
from dataclasses import replace

import control
import numpy as np
import pytest
from ddtrack.codegen import config
from ddtrack.codegen.design import design
from ddtrack.codegen.design_beyond import design_lqi, random_walk_gain
from ddtrack.codegen.errors import DesignError, ParamError
from ddtrack.codegen.lq import augment
from ddtrack.firmware import make_controller
from ddtrack.firmware.lqi import LqiController
from ddtrack.firmware.signals import STATUS_OK, STATUS_SATURATED, Measurement, WheelRef


@pytest.fixture(scope="module")
def d():
    return design(config.load().robot_set("calibrated"))


def _disturbed_model(robot, ts):
    """Exact ZOH of the motor model with the load torques as a second input (D = tauL / J)."""
    from ddtrack.codegen.design import motor_matrices

    a, b = motor_matrices(robot)
    e = np.array([[-1.0 / robot.J, 0.0], [0.0, -1.0 / robot.J], [0.0, 0.0], [0.0, 0.0]])
    sysd = control.c2d(control.ss(a, np.hstack([b, e]), np.eye(4), 0), ts, "zoh")
    bd = np.asarray(sysd.B)
    return np.asarray(sysd.A), bd[:, :2], bd[:, 2:]


def _simulate(ctl, ad, bd, ed, w_d, tau, n, x0=None):
    x = np.zeros(4) if x0 is None else np.array(x0, dtype=float)
    m, ref = Measurement(), WheelRef()
    ref.w_r, ref.w_l = w_d
    xs = []
    for _ in range(n):
        m.w_r, m.w_l, m.i_r, m.i_l = x
        out = ctl.step(m, ref)
        x = ad @ x + bd @ np.array([out.v_r, out.v_l]) + ed @ np.array(tau)
        xs.append(x.copy())
    return np.array(xs)


def test_designed_gains_stabilise_the_augmented_model(d):
    b = d.beyond
    assert b.k_lqi.shape == (2, 6)
    assert np.linalg.matrix_rank(control.ctrb(b.aa, b.ba)) == 6
    assert np.max(np.abs(np.linalg.eigvals(b.aa - b.ba @ b.k_lqi))) < 1.0
    # The frozen firmware gains are the designed ones, row-major.
    assert d.firmware.lqi.k == tuple(b.k_lqi.reshape(-1))


def test_firmware_is_the_designed_closed_loop(d):
    """From an initial error, the firmware on the linear model follows (Aa - Ba K)^k exactly."""
    ad, bd = d.ad, d.bd
    ctl = LqiController(d.firmware.lqi)
    x0 = np.array([1.5, -0.7, 2.0, -1.0])  # X - X_d with w_d = 0; integral states start at 0
    xs = _simulate(ctl, ad, bd, np.zeros((4, 2)), (0.0, 0.0), (0.0, 0.0), 200, x0)
    acl = d.beyond.aa - d.beyond.ba @ d.beyond.k_lqi
    z = np.concatenate([x0, [0.0, 0.0]])
    for k in range(200):
        z = acl @ z
        np.testing.assert_allclose(xs[k], z[:4], rtol=0, atol=1e-9)
    assert np.abs(xs[-1]).max() < 1e-3


def test_lqi_removes_the_steady_state_error_under_a_constant_load(d):
    robot = d.config.robot
    ad, bd, ed = _disturbed_model(robot, d.config.control.Ts)
    w_d, tau = (8.0, 5.0), (0.05, -0.1)
    xs = _simulate(LqiController(d.firmware.lqi), ad, bd, ed, w_d, tau, 1500)
    assert np.abs(xs[-1, :2] - w_d).max() < 1e-6
    # The LQR (no integral action) keeps an error under the same load: the test can fail.
    xs = _simulate(make_controller("lqr", d.firmware), ad, bd, ed, w_d, tau, 1500)
    assert np.abs(xs[-1, :2] - w_d).max() > 0.05


def test_lqi_step_values_and_antiwindup(d):
    p = replace(d.firmware.lqi, k=(1.0, 0.0, 0.5, 0.0, 10.0, 0.0, 0.0, 1.0, 0.0, 0.5, 0.0, 10.0), u_max=5.0)
    ctl = LqiController(p)
    m, ref = Measurement(), WheelRef()
    ref.w_r, ref.w_l = 2.0, 1.0
    m.w_r, m.w_l, m.i_r, m.i_l = 1.0, 1.5, 0.1, -0.2
    out = ctl.step(m, ref)
    u_r = p.u_per_w * 2.0 + 1.0 * 1.0 + 0.5 * (p.i_per_w * 2.0 - 0.1)
    u_l = p.u_per_w * 1.0 + 1.0 * -0.5 + 0.5 * (p.i_per_w * 1.0 + 0.2)
    assert (out.v_r, out.v_l, out.status) == pytest.approx((u_r, u_l, STATUS_OK))
    assert (ctl.s_r, ctl.s_l) == pytest.approx((0.01, -0.005))
    out = ctl.step(m, ref)  # the integral state enters the next output
    assert out.v_r == pytest.approx(u_r + 10.0 * 0.01)
    # Saturated high with a positive error: the integrator holds.
    ref.w_r = 100.0
    s_before = ctl.s_r
    out = ctl.step(m, ref)
    assert out.v_r == 5.0 and out.status == STATUS_SATURATED
    assert ctl.s_r == s_before
    # Saturated high but the error now pulls back: the integrator moves.
    ctl.s_r = 1.0
    ref.w_r = 0.5
    out = ctl.step(m, ref)
    assert out.v_r == 5.0 and ctl.s_r == pytest.approx(1.0 - 0.005)
    ctl.reset()
    assert (ctl.s_r, ctl.s_l, ctl.out.v_r) == (0.0, 0.0, 0.0)


def test_lqi_integrator_stays_finite_on_bad_input(d):
    ctl = LqiController(d.firmware.lqi)
    m, ref = Measurement(), WheelRef()
    m.w_r = float("inf")
    ctl.step(m, ref)
    assert np.isfinite(ctl.s_r) and np.isfinite(ctl.s_l)


def test_augmented_model_with_a_zero_at_one_is_refused():
    # w(k+1) = 0.9 w(k) + u(k) - u(k-1): controllable, but the input has no effect on w at DC.
    ad = np.array([[0.9, -1.0], [0.0, 0.0]])
    bd = np.array([[1.0], [1.0]])
    assert np.linalg.matrix_rank(control.ctrb(ad, bd)) == 2
    aa, ba = augment(ad, bd, 0.01)
    assert np.linalg.matrix_rank(control.ctrb(aa, ba)) < 3
    with pytest.raises(DesignError, match="augmented"):
        design_lqi(ad, bd, 0.01, np.diag([1.0, 0.0, 1.0]), np.eye(1))


def test_lqi_weights_are_checked(d):
    ad, bd = d.ad, d.bd
    q = np.diag([1.0, 1.0, 0.0, 0.0, 10.0, 10.0])
    with pytest.raises(DesignError, match="integral states carry no weight"):
        design_lqi(ad, bd, 0.01, np.diag([1.0, 1.0, 0.0, 0.0, 0.0, 0.0]), np.eye(2))
    with pytest.raises(DesignError, match="beyond.lqi_Q is not positive semidefinite"):
        design_lqi(ad, bd, 0.01, q - np.diag([0, 0, 1, 0, 0, 0]), np.eye(2))
    with pytest.raises(DesignError, match="beyond.lqi_R is not positive definite"):
        design_lqi(ad, bd, 0.01, q, np.zeros((2, 2)))
    with pytest.raises(DesignError, match="not symmetric"):
        bad = q.copy()
        bad[0, 4] = 1.0
        design_lqi(ad, bd, 0.01, bad, np.eye(2))


def test_random_walk_gain_matches_the_scalar_riccati_solution():
    for q, r in ((1e-6, 1e-4), (1.0, 1.0), (1e-3, 1e-9)):
        p = (q + np.sqrt(q * q + 4 * q * r)) / 2  # a-priori variance: p = p r / (p + r) + q
        assert random_walk_gain(q, r) == pytest.approx(p / (p + r), rel=1e-9)


def _defaults() -> dict:
    return tomllib.loads(config.defaults_text())


def test_beyond_section_is_required_and_strict():
    data = _defaults()
    del data["beyond"]
    with pytest.raises(ParamError, match="beyond"):
        config.parse(data)
    data = _defaults()
    del data["beyond"]["kth"]
    with pytest.raises(ParamError, match=r"beyond\.kth.*missing"):
        config.parse(data)
    data = _defaults()
    data["beyond"]["kq"] = 1.0
    with pytest.raises(ParamError, match=r"beyond\.kq.*unknown"):
        config.parse(data)
    data = _defaults()
    data["beyond"]["estimator"] = "gps"
    with pytest.raises(ParamError, match=r"beyond\.estimator"):
        config.parse(data)
    data = _defaults()
    data["beyond"]["ky"] = -1.0
    with pytest.raises(ParamError, match=r"beyond\.ky.*> 0"):
        config.parse(data)
    data = _defaults()
    data["beyond"]["lqi_Q"] = [[1.0, 0.0], [0.0, 1.0]]
    with pytest.raises(ParamError, match=r"beyond\.lqi_Q.*6x6"):
        config.parse(data)


def test_a_bad_lqi_weight_is_a_one_line_cli_error(tmp_path, capsys):
    from ddtrack.hil.cli.main import main

    text = config.defaults_text().replace("lqi_R = [[1.0, 0.0], [0.0, 1.0]]", "lqi_R = [[0.0, 0.0], [0.0, 1.0]]")
    f = tmp_path / "p.toml"
    f.write_text(text)
    assert main(["simulate", "--params", str(f), "--controller", "lqi", "--trajectory", "s", "--test", "1"]) == 2
    assert "ddtrack: error: beyond.lqi_R is not positive definite" in capsys.readouterr().err


def test_noise_effort_rate_of_the_design_report_matches_the_firmware(d):
    """The design report's (N m)^2 per second from measurement noise, against the firmware in a noisy run."""
    from ddtrack.codegen.config import noise_sigma
    from ddtrack.codegen.design_beyond import wheel_loop_facts

    cfg = d.config
    k = d.beyond.k_lqi
    facts = wheel_loop_facts(cfg, k[0, 0], k[0, 2], k[0, 4])
    ad, bd, _ = _disturbed_model(cfg.robot, cfg.control.Ts)
    ctl = LqiController(d.firmware.lqi)
    rng = np.random.default_rng(5)
    sigma = noise_sigma(cfg)
    x = np.zeros(4)
    m, ref = Measurement(), WheelRef()
    tau2 = []
    for _ in range(30000):
        m.w_r, m.w_l, m.i_r, m.i_l = x + sigma * rng.standard_normal(4)
        out = ctl.step(m, ref)
        x = ad @ x + bd @ np.array([out.v_r, out.v_l])
        tau2.append((cfg.robot.km * x[2]) ** 2)
    assert np.mean(tau2[1000:]) == pytest.approx(facts.noise_effort_rate, rel=0.1)


def test_integral_state_is_limited(d):
    p = d.firmware.lqi
    assert p.s_max == pytest.approx(p.u_max / abs(d.beyond.k_lqi[0, 4]))
    ctl = LqiController(replace(p, u_max=1e9))  # never saturates: only the state limit acts
    m, ref = Measurement(), WheelRef()
    ref.w_r, ref.w_l = 1e4, -1e4
    for _ in range(100):
        ctl.step(m, ref)
    assert (ctl.s_r, ctl.s_l) == (p.s_max, -p.s_max)
