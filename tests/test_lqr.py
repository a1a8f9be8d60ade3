"""LQR law: exact per-step values, feedforward holds the steady state, saturation."""
import numpy as np
import pytest
from ddtrack.firmware.lqr import LqrController
from ddtrack.firmware.params import LqrParams
from ddtrack.firmware.signals import STATUS_OK, STATUS_SATURATED, Measurement, WheelRef
from ddtrack.hil.sim.plant import Plant


def test_exact_values_and_sign(cal_design):
    p = cal_design.firmware.lqr
    c = LqrController(p)
    m, r = Measurement(), WheelRef()
    r.w_r, r.w_l = 5.0, 4.0
    m.w_r, m.w_l, m.i_r, m.i_l = 4.5, 4.2, 0.3, 0.1
    out = c.step(m, r)
    xd = np.array([5.0, 4.0, p.i_per_w * 5.0, p.i_per_w * 4.0])
    x = np.array([4.5, 4.2, 0.3, 0.1])
    expect = p.u_per_w * np.array([5.0, 4.0]) + cal_design.k @ (xd - x)
    assert (out.v_r, out.v_l) == pytest.approx(tuple(expect), rel=1e-12)
    # Below the reference, the voltage rises: the sign regulates (SPEC: U = U_d + K (X_d - X)).
    assert out.v_r > p.u_per_w * 5.0 and out.status == STATUS_OK


def test_feedforward_holds_the_steady_state(cfg, cal_design):
    """At X = X_d the law gives U_d, and U_d holds the true plant at w_d."""
    robot = cal_design.config.robot
    p = cal_design.firmware.lqr
    c = LqrController(p)
    w = 4.0
    m, r = Measurement(), WheelRef()
    r.w_r = r.w_l = w
    plant = Plant(robot, cfg.control.Ts)
    plant.reset(0, 0, 0, w, w, p.i_per_w * w, p.i_per_w * w)
    for _ in range(300):
        m.w_r, m.w_l, m.i_r, m.i_l = plant.w_r, plant.w_l, plant.i_r, plant.i_l
        out = c.step(m, r)
        plant.step(out.v_r, out.v_l)
    assert out.v_r == pytest.approx(robot.kb * w + robot.Ra * robot.B * w / robot.km, rel=1e-9)
    assert plant.w_r == pytest.approx(w, rel=1e-9) and plant.i_r == pytest.approx(robot.B * w / robot.km, rel=1e-9)


def test_saturation_and_reset():
    p = LqrParams(k=(10.0, 0, 0, 0, 0, 10.0, 0, 0), i_per_w=0.0, u_per_w=0.0, u_max=2.0)
    c = LqrController(p)
    m, r = Measurement(), WheelRef()
    r.w_r, r.w_l = 1.0, -1.0
    out = c.step(m, r)
    assert (out.v_r, out.v_l, out.status) == (2.0, -2.0, STATUS_SATURATED)
    c.reset()
    assert (out.v_r, out.v_l, out.status) == (0.0, 0.0, STATUS_OK)
