"""ddtrack.firmware.fixed against an exact model (fractions.Fraction): rounding, ties, saturation."""
from __future__ import annotations

import math
from fractions import Fraction

import pytest
from ddtrack.firmware import fixed
from ddtrack.firmware.fixed import (
    INT32_MAX,
    INT32_MIN,
    INT64_MAX,
    INT64_MIN,
    POS_LIMIT,
    add_sat,
    angle_to_bam,
    bam_to_angle,
    dequantize,
    div_nearest,
    mul_shift,
    quantize,
    quantize_pos,
    rshift_round,
    sat32,
    sub_sat,
    wrap_bam,
)
from ddtrack.firmware.params import QFormat
from hypothesis import example, given, settings
from hypothesis import strategies as st

int32s = st.integers(INT32_MIN, INT32_MAX)
int64s = st.integers(INT64_MIN // 2, INT64_MAX // 2)  # room for the rounding term, as the design proves
shifts = st.integers(0, 62)


def nearest(x: Fraction) -> int:
    """MATLAB 'Nearest': round to nearest, ties toward +inf."""
    return math.floor(x + Fraction(1, 2))


def clip32(n: int) -> int:
    return max(INT32_MIN, min(INT32_MAX, n))


@given(st.integers(-(1 << 70), 1 << 70))
@example(INT32_MAX)
@example(INT32_MAX + 1)
@example(INT32_MIN)
@example(INT32_MIN - 1)
def test_sat32_is_a_clip_never_a_wrap(x):
    assert sat32(x) == clip32(x)


@given(int64s, shifts)
def test_rshift_round_is_nearest(x, s):
    assert rshift_round(x, s) == nearest(Fraction(x, 1 << s))


@pytest.mark.parametrize("x,s,want", [(3, 1, 2), (-3, 1, -1), (5, 1, 3), (-5, 1, -2), (1, 1, 1), (-1, 1, 0),
                                      (6, 2, 2), (-6, 2, -1), (-2, 2, 0), (2, 2, 1), (7, 0, 7)])
def test_ties_go_toward_plus_infinity(x, s, want):
    # x / 2**s = 1.5 -> 2, -1.5 -> -1, 2.5 -> 3, -2.5 -> -2, 0.5 -> 1, -0.5 -> 0, ...
    assert rshift_round(x, s) == want


def test_nearest_does_not_drift_like_floor():
    """Over residues uniform mod 2**s, floor (a bare >>) loses (1 - 2**-s)/2 LSB a step; Nearest
    only gains 2**-(s+1) LSB from exact ties (toward +inf): 15x less at s = 4, and no drift off ties."""
    n = 1 << 12
    xs = [k * 37 % 1024 - 512 for k in range(n)]  # every residue of -512..511 four times
    exact = Fraction(sum(xs), 16)
    acc_floor = sum(x >> 4 for x in xs)
    acc_near = sum(rshift_round(x, 4) for x in xs)
    assert acc_floor - exact == -Fraction(15, 32) * n
    assert acc_near - exact == Fraction(1, 32) * n
    off_ties = [x for x in xs if x % 16 != 8]
    assert sum(rshift_round(x, 4) for x in off_ties) - Fraction(sum(off_ties), 16) == 0


@given(int32s, int32s, shifts)
@example(INT32_MIN, INT32_MIN, 0)
@example(INT32_MIN, INT32_MIN, 31)
@example(INT32_MAX, INT32_MAX, 30)
@example(INT32_MIN, INT32_MAX, 30)
def test_mul_shift_is_exact_product_rounded_then_saturated(a, b, s):
    prod = a * b
    assert abs(prod) <= 1 << 62  # fits int64
    assert mul_shift(a, b, s) == clip32(nearest(Fraction(prod, 1 << s)))


@given(int32s, int32s)
def test_add_sub_saturate(a, b):
    assert add_sat(a, b) == clip32(a + b)
    assert sub_sat(a, b) == clip32(a - b)


def test_saturation_boundaries_exactly():
    assert add_sat(INT32_MAX, 1) == INT32_MAX
    assert add_sat(INT32_MAX - 1, 1) == INT32_MAX
    assert add_sat(INT32_MIN, -1) == INT32_MIN
    assert sub_sat(INT32_MIN, 1) == INT32_MIN
    assert sub_sat(0, INT32_MIN) == INT32_MAX  # -INT32_MIN does not fit: saturates, no wrap to MIN
    assert mul_shift(INT32_MIN, INT32_MIN, 0) == INT32_MAX
    assert mul_shift(INT32_MIN, -1, 0) == INT32_MAX
    # The largest product that narrows without saturating at shift 31, and the first that saturates.
    assert mul_shift(INT32_MAX, INT32_MAX, 31) == INT32_MAX - 1
    assert mul_shift(INT32_MIN, INT32_MIN, 31) == INT32_MAX  # 2**31 saturates
    assert mul_shift(INT32_MIN, INT32_MAX, 31) == INT32_MIN + 1


@given(st.integers(INT64_MIN // 4, INT64_MAX // 4), st.integers(1, INT64_MAX // 4))
@example(3, 2)
@example(-3, 2)
@example(5, 2)
@example(-5, 2)
@example(1, 3)
@example(-2, 3)
@example(-1, 2)
def test_div_nearest_is_nearest(n, d):
    assert div_nearest(n, d) == nearest(Fraction(n, d))


@given(st.floats(allow_nan=False, allow_infinity=True, width=64), st.integers(0, 40))
@example(0.5 * 2.0 ** -21, 21)
@example(-0.5 * 2.0 ** -21, 21)
@example(1.5 * 2.0 ** -21, 21)
@example(-1.5 * 2.0 ** -21, 21)
@example((INT32_MAX + 0.5) * 2.0 ** -21, 21)
@example((INT32_MAX + 0.25) * 2.0 ** -21, 21)
@example((INT32_MIN - 0.5) * 2.0 ** -21, 21)
@example((INT32_MIN - 0.75) * 2.0 ** -21, 21)
def test_quantize_is_nearest_then_saturate(x, f):
    if math.isinf(x):
        assert quantize(x, f) == (INT32_MAX if x > 0 else INT32_MIN)
        return
    assert quantize(x, f) == clip32(nearest(Fraction(x) * (1 << f)))


def test_quantize_nan_is_zero_and_dequantize_is_exact():
    assert quantize(float("nan"), 20) == 0
    for qv in (INT32_MIN, -1, 0, 1, INT32_MAX):
        assert Fraction(dequantize(qv, 27)) == Fraction(qv, 1 << 27)
        assert quantize(dequantize(qv, 27), 27) == qv


@given(st.floats(-1e6, 1e6), st.integers(20, 55))
def test_quantize_pos(x, f):
    want = nearest(Fraction(x) * (1 << f))
    assert quantize_pos(x, f) == max(-POS_LIMIT, min(POS_LIMIT, want))


@given(st.integers(0, (1 << 32) - 1), st.integers(0, (1 << 32) - 1))
def test_binary_angle_difference_is_modular(a, b):
    d = wrap_bam(a - b)
    assert -(1 << 31) <= d < (1 << 31)
    assert (b + d) % (1 << 32) == a


@given(st.floats(-1000.0, 1000.0))
def test_angle_to_bam_round_trip(theta):
    back = bam_to_angle(angle_to_bam(theta))
    diff = (theta - back + math.pi) % (2 * math.pi) - math.pi
    assert abs(diff) <= 0.5 / fixed.BAM_PER_RAD + 1e-12


def test_qformat_facts():
    f = QFormat("speed", 21)
    assert f.q == "Q10.21" and f.numerictype == "numerictype(1, 32, 21)"
    assert f.max_int == INT32_MAX and f.lsb == 2.0 ** -21
    assert f.rounding == "Nearest" and f.overflow == "Saturate"
    assert QFormat("x", 32).q == "Q-1.32"


@settings(max_examples=200)
@given(st.integers(INT64_MIN, INT64_MAX), st.integers(1, 62))
def test_portable_c_shift_equals_arithmetic_shift(x, s):
    """The C export may use `x >= 0 ? x >> s : ~(~x >> s)` where >> of a negative is not arithmetic."""
    portable = x >> s if x >= 0 else ~((~x) >> s)
    assert portable == x >> s == math.floor(Fraction(x, 1 << s))
