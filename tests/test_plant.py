"""The plant against independent solutions: solve_ivp on the full model, c2d on the motor part."""
import math

import control
import numpy as np
import pytest
from ddtrack.codegen.design import motor_matrices
from ddtrack.hil.sim.plant import Plant, no_torque, torque_test2
from scipy.integrate import solve_ivp


def rhs_from_spec(robot, v, load):
    """SPEC section 1, written independently of ddtrack.hil.sim.plant."""
    def f(t, s):
        x, y, th, wr, wl, ir, il = s
        tr, tl = load(t)
        vel = robot.r * (wr + wl) / 2
        om = robot.r * (wr - wl) / robot.d
        return [vel * math.cos(th), vel * math.sin(th), om,
                (robot.km * ir - robot.B * wr - tr) / robot.J,
                (robot.km * il - robot.B * wl - tl) / robot.J,
                (v[0] - robot.kb * wr - robot.Ra * ir) / robot.La,
                (v[1] - robot.kb * wl - robot.Ra * il) / robot.La]
    return f


def _max_error_vs_solve_ivp(robot, ts, substeps):
    rng = np.random.default_rng(3)
    plant = Plant(robot, ts, substeps, torque_test2)
    plant.reset(0.3, -0.2, 0.5, 1.0, -2.0, 0.1, 0.0)
    s = np.array(plant.state())
    t, err, scale = 0.0, 0.0, 1.0
    for _ in range(60):
        v = rng.uniform(-3, 3, size=2)
        plant.step(*v)
        sol = solve_ivp(rhs_from_spec(robot, v, torque_test2), (t, t + ts), s, method="DOP853",
                        rtol=1e-12, atol=1e-12)
        s = sol.y[:, -1]
        t += ts
        err = max(err, float(np.abs(np.array(plant.state()) - s).max()))
        scale = max(scale, float(np.abs(s).max()))
    assert plant.t == pytest.approx(t)
    return err, scale


@pytest.mark.parametrize("param_set", ["printed", "calibrated"])
def test_full_model_matches_solve_ivp(cfg, param_set):
    robot = cfg.robot_set(param_set).robot
    err10, scale = _max_error_vs_solve_ivp(robot, cfg.control.Ts, 10)
    assert err10 < 1e-8 * scale
    # The residual is RK4's own truncation error: halving the step divides it by ~2^4.
    err20, _ = _max_error_vs_solve_ivp(robot, cfg.control.Ts, 20)
    assert 10.0 < err10 / err20 < 22.0


@pytest.mark.parametrize("param_set", ["printed", "calibrated"])
def test_motor_part_matches_exact_zoh(cfg, param_set):
    robot = cfg.robot_set(param_set).robot
    ts = cfg.control.Ts
    a, b = motor_matrices(robot)
    sysd = control.c2d(control.ss(a, b, np.eye(4), np.zeros((4, 2))), ts, "zoh")
    rng = np.random.default_rng(5)
    plant = Plant(robot, ts, 10, no_torque)
    for _ in range(20):
        x0 = rng.uniform(-5, 5, size=4)
        u = rng.uniform(-6, 6, size=2)
        plant.reset(0, 0, 0, *x0)
        plant.step(*u)
        expect = sysd.A @ x0 + sysd.B @ u
        got = np.array(plant.state()[3:])
        assert np.allclose(got, expect, rtol=0, atol=1e-8 * max(1, np.abs(expect).max()))


def test_voltage_saturation_and_nan(cfg):
    plant = Plant(cfg.robot, cfg.control.Ts)
    plant.step(100.0, -100.0)
    assert (plant.v_r, plant.v_l) == (cfg.robot.v_sat, -cfg.robot.v_sat)
    plant.step(float("nan"), 1.0)
    assert plant.v_r == 0.0 and plant.v_l == 1.0
    assert all(math.isfinite(v) for v in plant.state())


def test_torque_test2s():
    assert torque_test2(0.25) == pytest.approx((0.04 * math.sin(math.pi / 2), 0.2 * math.sin(math.pi / 4)))
    assert no_torque(1.3) == (0.0, 0.0)


def test_straight_line_kinematics(cfg):
    """Equal wheel speeds held: the robot moves straight along its heading at r w."""
    robot = cfg.robot
    plant = Plant(robot, cfg.control.Ts)
    w = 4.0
    i_ss = robot.B * w / robot.km
    v_ss = robot.kb * w + robot.Ra * i_ss
    plant.reset(1.0, 2.0, 0.7, w, w, i_ss, i_ss)
    for _ in range(100):
        plant.step(v_ss, v_ss)
    dist = robot.r * w * 1.0
    assert plant.x == pytest.approx(1.0 + dist * math.cos(0.7), abs=1e-9)
    assert plant.y == pytest.approx(2.0 + dist * math.sin(0.7), abs=1e-9)
    assert plant.theta == pytest.approx(0.7, abs=1e-12)
