"""Shared helpers of the fixed-point and C conformance tests (not a test module)."""
from __future__ import annotations

import math
import random
import tracemalloc

import pytest
from ddtrack.codegen.cbuild import vectors as cvectors
from ddtrack.codegen.cbuild.bindings import replay
from ddtrack.firmware import Measurement, Pose, WheelRef
from ddtrack.firmware.fixed import INT32_MAX, INT32_MIN
from hypothesis import HealthCheck
from hypothesis import strategies as st

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
unit = st.floats(-1.0, 1.0, allow_nan=False)  # a signal as a fraction of its design range
i32 = st.one_of(st.integers(INT32_MIN, INT32_MAX), st.sampled_from(cvectors.EXTREMES32),
                st.integers(-(1 << 22), 1 << 22), st.integers(-(1 << 28), 1 << 28))

ONLY_FIRMWARE = [tracemalloc.Filter(True, "*/firmware_py/*")]


def ranges(d) -> tuple[float, float]:
    """The design's speed and current ranges (the scaling's admissible inputs)."""
    r = d.scaling.ranges
    return r.speed, r.current


def set_inputs(m, r, vals, W, I) -> None:
    """Reference and measurement from six fractions: w_rd, w_ld, w_r, w_l (of W), i_r, i_l (of I)."""
    r.w_r, r.w_l = vals[0] * W, vals[1] * W
    m.w_r, m.w_l = vals[2] * W, vals[3] * W
    m.i_r, m.i_l = vals[4] * I, vals[5] * I


def input_sequence(seed: int, style: str, scale: float, n: int = 1000) -> list[list[float]]:
    """Admissible input sequences (six fractions, as `set_inputs` takes them): independent draws
    ('uniform'), random walks ('walk'), or a noisy tracked reference ('track')."""
    rnd = random.Random(seed)
    out = []
    w = [0.0] * 6
    for k in range(n):
        if style == "uniform":
            w = [rnd.uniform(-1.0, 1.0) * scale for _ in range(6)]
        elif style == "walk":
            w = [max(-1.0, min(1.0, x + rnd.gauss(0.0, 0.02) * scale)) for x in w]
        else:  # a reference and measurements near it, as in a closed loop
            ref = scale * math.sin(2 * math.pi * k / 300.0)
            w = [ref, -ref, ref + rnd.gauss(0, 0.002), -ref + rnd.gauss(0, 0.002),
                 rnd.gauss(0, 0.01) * scale, rnd.gauss(0, 0.01) * scale]
            w = [max(-1.0, min(1.0, x)) for x in w]
        out.append(w)
    return out


def alloc_inputs(n: int = 257) -> tuple[list[Measurement], list[WheelRef], list[Pose]]:
    """Fixed pseudo-random measurements, references and poses for the allocation tests."""
    rnd = random.Random(0)
    ms, rs, poses = [], [], []
    for _ in range(n):
        m = Measurement()
        m.w_r, m.w_l, m.i_r, m.i_l = (rnd.uniform(-30.0, 30.0) for _ in range(4))
        r = WheelRef()
        r.w_r, r.w_l = rnd.uniform(-30.0, 30.0), rnd.uniform(-30.0, 30.0)
        ms.append(m)
        rs.append(r)
        poses.append(Pose(rnd.uniform(-3, 3), rnd.uniform(-3, 3), rnd.uniform(-50, 50)))
    return ms, rs, poses


def assert_conform(vectors, py, c) -> None:
    """Every step of every vector equal; on a mismatch, name the unit, the step and both outputs."""
    for v, a, b in zip(vectors, replay(py, vectors), replay(c, vectors)):
        if a != b:
            k = next(i for i, (x, y) in enumerate(zip(a, b)) if x != y)
            pytest.fail(f"{v['unit']} (start state {v.get('state')}): step {k} input {v['steps'][k]}: "
                        f"Python {a[k]} != C {b[k]}")


def net_allocations(obj, step, n_steps: int, warmup: int = 1000) -> tuple[int, int]:
    """(bytes, blocks) allocated by firmware code that survive `n_steps` calls of step(k) and a reset."""
    for k in range(warmup):
        step(k)
    obj.reset()
    tracemalloc.start()
    try:
        s0 = tracemalloc.take_snapshot().filter_traces(ONLY_FIRMWARE)
        for k in range(n_steps):
            step(k)
        obj.reset()
        s1 = tracemalloc.take_snapshot().filter_traces(ONLY_FIRMWARE)
    finally:
        tracemalloc.stop()
    diff = s1.compare_to(s0, "lineno")
    return sum(x.size_diff for x in diff), sum(x.count_diff for x in diff)


__all__ = ["ONLY_FIRMWARE", "SETTINGS", "alloc_inputs", "assert_conform", "i32", "input_sequence", "net_allocations",
           "ranges", "set_inputs", "unit"]
