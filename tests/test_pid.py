"""PID: python-control oracle, exact per-step values through saturation, anti-windup and reset."""
import control
import numpy as np
import pytest
from ddtrack.codegen.design import pid_transfer
from ddtrack.firmware.params import PidParams
from ddtrack.firmware.pid import PidController, PidWheel
from ddtrack.firmware.signals import Measurement, WheelRef

PAPER = PidParams(kp=0.07425, ki=1.06889, kd=0.00125, n=100.0, ts=0.01, u_min=-1e9, u_max=1e9)


@pytest.mark.parametrize("n", [100.0, 37.0, 150.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_python_control_transfer_function(n, seed):
    p = PidParams(kp=0.07425, ki=1.06889, kd=0.00125, n=n, ts=0.01, u_min=-1e9, u_max=1e9)
    e = np.random.default_rng(seed).normal(0, 2, size=2000)
    pid = PidWheel(p)
    u = np.array([pid.step(float(x)) for x in e])
    resp = control.forced_response(pid_transfer(p), T=np.arange(len(e)) * p.ts, U=e)
    assert np.allclose(u, resp.outputs, rtol=0, atol=1e-9 * max(1, np.abs(u).max()))


def test_zero_error_gives_zero_output():
    pid = PidWheel(PAPER)
    assert all(pid.step(0.0) == 0.0 for _ in range(100))
    assert pid.integ == 0.0 and pid.filt == 0.0


def test_exact_steps_through_saturation_and_clamping():
    # kp = 1, ki = 10, no D: u = e + I, I += 0.1 e unless clamped, limits +-1.
    p = PidParams(kp=1.0, ki=10.0, kd=0.0, n=100.0, ts=0.01, u_min=-1.0, u_max=1.0)
    pid = PidWheel(p)
    assert pid.step(0.5) == 0.5 and pid.integ == pytest.approx(0.05)
    assert pid.step(0.5) == pytest.approx(0.55) and pid.integ == pytest.approx(0.10)
    # Saturated high with a positive error: the integrator holds.
    assert pid.step(2.0) == 1.0 and pid.saturated and pid.integ == pytest.approx(0.10)
    assert pid.step(2.0) == 1.0 and pid.integ == pytest.approx(0.10)
    # Saturated low, error pushing further low: still held.
    assert pid.step(-3.0) == -1.0 and pid.saturated and pid.integ == pytest.approx(0.10)
    # Out of saturation: integrates again.
    assert pid.step(0.1) == pytest.approx(0.20) and not pid.saturated and pid.integ == pytest.approx(0.11)
    # Saturated high while the error pulls back: the clamp releases and the integrator unwinds.
    pid.integ = 1.5
    assert pid.step(-0.2) == 1.0 and pid.saturated and pid.integ == pytest.approx(1.48)
    pid.reset()
    assert (pid.integ, pid.filt, pid.saturated) == (0.0, 0.0, False)
    assert pid.step(0.5) == 0.5


def test_derivative_filter_first_steps():
    # N Ts = 1: D(k) = N (kd e(k) - F(k)), F(k+1) = F(k) + Ts D(k) = kd e(k).
    p = PidParams(kp=0.0, ki=0.0, kd=0.5, n=100.0, ts=0.01, u_min=-1e9, u_max=1e9)
    pid = PidWheel(p)
    assert pid.step(1.0) == pytest.approx(50.0)
    assert pid.step(1.0) == pytest.approx(0.0)
    assert pid.step(3.0) == pytest.approx(100.0)


def test_no_windup_against_a_saturating_plant():
    """Closed loop on a one-line plant with an unreachable then reachable set point."""
    p = PidParams(kp=0.5, ki=5.0, kd=0.0, n=100.0, ts=0.01, u_min=-1.0, u_max=1.0)
    pid = PidWheel(p)
    y = 0.0
    for _ in range(500):  # set point 5 needs u = 5: unreachable, the integrator must stay bounded
        u = pid.step(5.0 - y)
        y += 0.01 * (u - y) / 0.05
    assert pid.integ <= 1.0 + 5.0 * 0.01 * 5.0
    for _ in range(400):  # reachable set point: settles without a windup overshoot
        u = pid.step(0.5 - y)
        y += 0.01 * (u - y) / 0.05
    assert abs(y - 0.5) < 1e-3


def test_controller_uses_both_wheels_and_reports_saturation():
    p = PidParams(kp=1.0, ki=0.0, kd=0.0, n=100.0, ts=0.01, u_min=-2.0, u_max=2.0)
    c = PidController(p)
    m, r = Measurement(), WheelRef()
    r.w_r, r.w_l, m.w_r, m.w_l = 1.0, 5.0, 0.5, 1.0
    out = c.step(m, r)
    assert (out.v_r, out.v_l, out.status) == (0.5, 2.0, 1)
    assert c.step(m, r) is out
