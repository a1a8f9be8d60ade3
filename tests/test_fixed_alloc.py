"""Allocation-free steps: after warm-up, 10,000 `step()` calls leave no net allocation.

Traced with tracemalloc, restricted to allocations made by `firmware_py` code.
Both snapshots are taken right after `reset()`, so the state holds the same
(constant) values at both, and any difference is an allocation that outlived
its step: one leaked object a step would show as >= 240 kB.
"""
from __future__ import annotations

import pytest
from ddtrack.codegen import config, design
from ddtrack.firmware import make_controller, make_refgen
from ddtrack.firmware.tracker import Tracker
from fixed_helpers import alloc_inputs, net_allocations

N_STEPS = 10_000


@pytest.fixture(scope="module")
def fw():
    return design.design(config.load().robot_set("calibrated")).firmware


MS, RS, POSES = alloc_inputs()


def _net_after(obj, step, n_steps: int = N_STEPS) -> tuple[int, int]:
    return net_allocations(obj, step, n_steps)


CASES = [("float", "lqr", "exact"), ("float", "pid", "exact"), ("float", "flc", "exact"),
         ("fixed", "lqr", "exact"), ("fixed", "pid", "exact"), ("fixed", "flc", "exact"), ("fixed", "flc", "lut")]


@pytest.mark.parametrize("arith,kind,path", CASES)
def test_controller_step_is_allocation_free(fw, arith, kind, path):
    ctl = make_controller(kind, fw, arith, path)
    n = len(MS)
    assert _net_after(ctl, lambda k: ctl.step(MS[k % n], RS[k % n])) == (0, 0)


@pytest.mark.parametrize("arith", ["float", "fixed"])
def test_refgen_step_is_allocation_free(fw, arith):
    rg = make_refgen(fw, arith)
    n = len(POSES)
    assert _net_after(rg, lambda k: rg.step(POSES[k % n], POSES[(k + 1) % n])) == (0, 0)


@pytest.mark.parametrize("arith", ["float", "fixed"])
@pytest.mark.parametrize("kind", ["lqr", "pid", "flc"])
def test_tracker_step_is_allocation_free(fw, arith, kind):
    """Reference generator and controller together (fewer steps: the parts are covered above)."""
    tr = Tracker(fw, kind, arith)
    n = len(MS)
    assert _net_after(tr, lambda k: tr.step(MS[k % n], POSES[k % n], POSES[(k + 1) % n]), 2000) == (0, 0)


def test_a_leak_would_be_seen(fw):
    """The measurement can fail: keeping each step's output float (made in firmware code) shows."""
    ctl = make_controller("pid", fw, "fixed")
    hoard = []

    def step(k):
        hoard.append(ctl.step(MS[k % len(MS)], RS[k % len(RS)]).v_r)

    size, count = _net_after(ctl, step)
    assert count >= N_STEPS and size >= 24 * N_STEPS
