"""Offline design: ZOH model, controllability, LQR against scipy, weights, PID stability finding."""
import dataclasses

import numpy as np
import pytest
import scipy.linalg
from ddtrack.codegen.design import (
    check_controllable,
    design_lqr,
    discretize,
    pid_closed_loop_poles,
    table_i_rules,
)
from ddtrack.codegen.errors import DesignError


def test_discrete_model_is_controllable(cfg, cal_design):
    for d in (cal_design,):
        ctrb = np.hstack([np.linalg.matrix_power(d.ad, i) @ d.bd for i in range(4)])
        assert np.linalg.matrix_rank(ctrb) == 4
    check_controllable(*discretize(cfg.robot, cfg.control.Ts))


def test_uncontrollable_model_is_refused():
    ad = np.diag([0.9, 0.8, 0.7, 0.6])
    bd = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    with pytest.raises(DesignError, match="not controllable"):
        check_controllable(ad, bd)
    with pytest.raises(DesignError, match="not controllable"):
        design_lqr(ad, bd, np.eye(4), np.eye(2))


def test_lqr_gain_equals_scipy_riccati(cal_design, cfg):
    d = cal_design
    q, r = np.array(cfg.lqr.Q), np.array(cfg.lqr.R)
    p = scipy.linalg.solve_discrete_are(d.ad, d.bd, q, r)
    k = np.linalg.solve(r + d.bd.T @ p @ d.bd, d.bd.T @ p @ d.ad)
    assert np.allclose(d.k, k, rtol=1e-9, atol=1e-12)
    assert max(abs(np.linalg.eigvals(d.ad - d.bd @ d.k))) < 1
    assert d.firmware.lqr.k == tuple(d.k.reshape(-1))


@pytest.mark.parametrize("q, r, msg", [
    (np.array([[1.0, 2.0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), np.eye(2), "Q .* not symmetric"),
    (-np.eye(4), np.eye(2), "Q is not positive semidefinite"),
    (np.eye(4), np.diag([1.0, 0.0]), "R is not positive definite"),
    (np.eye(4), np.array([[1.0, 3.0], [3.0, 1.0]]), "R is not positive definite"),
    (np.eye(4) * np.nan, np.eye(2), "non-finite"),
])
def test_bad_weights_are_refused(cal_design, q, r, msg):
    with pytest.raises(DesignError, match=msg):
        design_lqr(cal_design.ad, cal_design.bd, q, r)


def test_printed_pid_loop_is_unstable_and_calibrated_is_stable(cfg, printed_design, cal_design):
    # SPEC 2a: |z| ~ 1.010 with La = 36 mH and N = 100.
    rho_printed = np.max(np.abs(printed_design.pid_poles))
    assert 1.005 < rho_printed < 1.02
    assert not printed_design.pid_stable
    assert cal_design.pid_stable
    # The same finding from the continuous Routh condition: ki below ~0.42 is stable at 36 mH.
    pid = dataclasses.replace(printed_design.firmware.pid, ki=0.40)
    assert np.max(np.abs(pid_closed_loop_poles(cfg.robot, pid))) < 1.0


def test_firmware_params_are_frozen(cal_design):
    with pytest.raises(dataclasses.FrozenInstanceError):
        cal_design.firmware.pid.kp = 1.0  # type: ignore[misc]


def test_table_i_reindexed():
    rules = table_i_rules()
    nb, nm, ns, z, ps, pm, pb = range(7)
    # Printed corners and a few interior cells, rows E, columns dE.
    assert rules[pb][pb] == pb and rules[pb][nb] == z
    assert rules[nb][pb] == z and rules[nb][nb] == nb
    assert rules[z][z] == z and rules[z][nb] == nm and rules[z][pb] == ps
    assert rules[ns][pm] == z and rules[nm][z] == ns and rules[ps][ns] == z
