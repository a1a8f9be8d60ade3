"""Issue 12's instruction-count targets (LQR, PID, refgen), counted by `ddtrack bench`'s own tooling
(hil/studies/bench_c.py): instructions per call of the step function alone, both wheels.

- x86-64, gcc -O2: valgrind callgrind --toggle-collect=<step function> over bench_steps.c's inputs (its
  1,000 driver calls, as `ddtrack bench`);
- Cortex-M4F: the `make pil` ELF (the -Os cm4f objects) on unicorn, the worst call over the same
  driver inputs and over a closed loop (calibrated eight, Test 2, 300 periods, the LQR and the PID
  with the outer loop; the refgen's worst over both runs).
"""
from __future__ import annotations

import shutil

import pytest
from ddtrack.codegen import cgen
from ddtrack.codegen.cbuild import pil
from ddtrack.codegen.cbuild.bindings import CTracker
from ddtrack.hil.can.run import truncate
from ddtrack.hil.sim import loop, scenarios
from ddtrack.hil.studies import bench_c

needs_host = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("valgrind") is None,
                                reason="needs gcc and valgrind")
needs_arm = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None or pil.unicorn is None,
                               reason="needs arm-none-eabi-gcc and the unicorn package")


@pytest.fixture(scope="module")
def host_counts():
    return bench_c.step_counts(units=("lqr", "pid", "refgen"))  # the driver calls `ddtrack bench` counts


@needs_host
@pytest.mark.parametrize("unit", ["lqr", "pid", "refgen"])
def test_x86_step_count_meets_the_target(host_counts, unit):
    assert 0 < host_counts[unit] <= bench_c.TARGETS_X86[unit], host_counts[unit]


@pytest.fixture(scope="module")
def m4_worst(cal_design, c_build_root):
    """{unit: the worst instructions per call on the Cortex-M4F over the driver inputs and the closed loop}."""
    elf = pil.build_elfs(cal_design.firmware, c_build_root)["m4"]
    sha = cgen.provenance(cal_design.firmware)
    worst = {}
    for unit in ("LQR", "PID", "refgen"):
        fns, name, _ = bench_c.UNITS[unit]
        lib = pil.PilLib(elf, "m4", sha)
        bench_c.run_driver(lib, name, 300)
        worst[unit] = bench_c._sum_stats(lib, fns)[1]
    sc = truncate(scenarios.build(cal_design.config, *bench_c.CLOSED_LOOP), 300)
    for kind, unit in (("lqr", "LQR"), ("pid", "PID")):
        lib = pil.PilLib(elf, "m4", sha)
        loop.run_case(cal_design, sc, f"{kind}+pose", "pil-m4", tracker=CTracker(lib, cal_design.firmware, kind,
                                                                                  "exact", outer=True))
        for u in (unit, "refgen"):
            stats = bench_c._sum_stats(lib, bench_c.UNITS[u][0])
            assert stats[0] > 0
            worst[u] = max(worst[u], stats[1])
    return worst


@needs_arm
@pytest.mark.parametrize("unit", [
    "LQR",
    "PID",
    "refgen"])
def test_m4_worst_step_count_meets_the_target(m4_worst, unit):
    assert 0 < m4_worst[unit] <= bench_c.TARGETS_M4[unit], m4_worst[unit]
