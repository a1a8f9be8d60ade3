"""The whole closed loop against the same loop built independently with python-control."""
import numpy as np
import pytest
from ddtrack.hil.sim import loop, peer, scenarios


@pytest.mark.parametrize("kind, trajectory, test", [("lqr", "eight", 2), ("pid", "s", 2), ("pid", "circle", 1)])
def test_python_control_interconnection_gives_the_same_poses(cal_design, kind, trajectory, test):
    sc = scenarios.build(cal_design.config, trajectory, test)
    res = loop.run_case(cal_design, sc, kind)
    pose = peer.closed_loop(cal_design, sc, kind, res.record.wheel_ref)
    assert np.max(np.abs(pose - res.record.pose)) < 1e-9


def test_printed_pid_divergence_is_the_same_in_the_peer(printed_design):
    sc = scenarios.build(printed_design.config, "s", 1)
    res = loop.run_case(printed_design, sc, "pid")
    pose = peer.closed_loop(printed_design, sc, "pid", res.record.wheel_ref)
    # Saturated limit cycle: chaotic-ish, so compare the first half where it is still exact.
    assert np.max(np.abs(pose[:400] - res.record.pose[:400])) < 1e-6


@pytest.mark.parametrize("kind, trajectory, test", [("lqr", "circle", 2), ("pid", "eight", 2), ("pid", "s", 1)])
def test_fair_peers_give_the_same_poses(cal_design, kind, trajectory, test):
    """The benchmark's fair peers: the whole loop as one nlsys (the same RK4: to rounding), and solve_ivp per
    period (another integrator: to its tolerance)."""
    sc = scenarios.build(cal_design.config, trajectory, test)
    res = loop.run_case(cal_design, sc, kind, plant="python")
    assert np.max(np.abs(peer.nlsys_loop(cal_design, sc, kind) - res.record.pose)) < 1e-9
    assert np.max(np.abs(peer.ivp_loop(cal_design, sc, kind) - res.record.pose)) < 1e-6


def test_peers_have_no_fuzzy_block(cal_design):
    sc = scenarios.build(cal_design.config, "circle", 1)
    with pytest.raises(ValueError, match="no fuzzy block"):
        peer.nlsys_loop(cal_design, sc, "flc")
