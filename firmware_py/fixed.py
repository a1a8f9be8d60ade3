"""Fixed-point arithmetic with C integer semantics, for the FPU-less firmware.

Every quantity is a signed integer q standing for q * 2**-frac (its Q format,
`params.QFormat`). Python ints are unbounded, so the C behaviour is spelled out:

- Storage is int32 (positions alone are int64: a 32-bit position over a
  workspace of metres cannot resolve one 10 ms step finely enough). Every narrowing to int32 goes through `sat32` (saturate,
  never wrap; MATLAB fi: OverflowAction = 'Saturate').
- Products and accumulations are int64. The design step (`codegen.scaling`)
  proves for every accumulator that no int64 overflow can occur for any int32
  inputs, so int64 values are never checked at run time.
- One rounding rule, MATLAB's 'Nearest': round to nearest, ties toward +inf.
  A rounding right shift is ``(x + (1 << (s-1))) >> s`` on int64, which is what
  C computes for two's complement with an arithmetic right shift. Python's
  ``>>`` on negative ints is arithmetic (floor); in C99/C11 the right shift of a
  negative value is implementation-defined, arithmetic on gcc, clang and
  arm-none-eabi; the C export uses it and a static check for it (or the
  portable form ``x >= 0 ? x >> s : ~(~x >> s)``, which is equal).
- Division appears once in the firmware, in the FLC's centroid, as
  `div_nearest` (Nearest, positive divisor), specified below.

Nothing here allocates anything that outlives a call.
"""
from __future__ import annotations

from math import floor, isnan, ldexp

INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1
INT64_MIN = -(1 << 63)
INT64_MAX = (1 << 63) - 1


def sat32(x: int) -> int:
    """Narrow an int64 value to int32, saturating."""
    if x > INT32_MAX:
        return INT32_MAX
    if x < INT32_MIN:
        return INT32_MIN
    return x


def clamp(x: int, lo: int, hi: int) -> int:
    if x > hi:
        return hi
    if x < lo:
        return lo
    return x


def rshift_round(x: int, s: int) -> int:
    """x * 2**-s rounded 'Nearest' (ties toward +inf); s >= 0. int64 in, int64 out."""
    if s == 0:
        return x
    return (x + (1 << (s - 1))) >> s


def rnd_const(s: int) -> int:
    """The rounding constant of rshift_round by s: rshift_round(x, s) == (x + rnd_const(s)) >> s for every
    s >= 0. The controllers precompute it with their shifts, so a step spells the rounding shift inline."""
    return (1 << s) >> 1


def mul_shift(a: int, b: int, s: int) -> int:
    """sat32(round(a * b * 2**-s)): int32 x int32 -> int64 product -> rounded -> int32."""
    return sat32(rshift_round(a * b, s))


def add_sat(a: int, b: int) -> int:
    """int32 + int32 in int64, saturated to int32."""
    return sat32(a + b)


def sub_sat(a: int, b: int) -> int:
    return sat32(a - b)


def div_nearest(n: int, d: int) -> int:
    """floor(n / d + 1/2) for int64 n and d > 0: 'Nearest', ties toward +inf.

    Equal to floor((n + floor(d/2)) / d) (for odd d no tie exists, and the two
    agree). In C, with `/` truncating toward zero: t = n + (d >> 1);
    q = t / d; if (t % d < 0) q -= 1. The design step proves n + d/2 fits int64.
    """
    return (n + (d >> 1)) // d


def sat64(x: int) -> int:
    """Narrow to int64, saturating (only positions are int64)."""
    if x > INT64_MAX:
        return INT64_MAX
    if x < INT64_MIN:
        return INT64_MIN
    return x


POS_LIMIT = 1 << 61  # |position| as int64: a difference plus a rounding term still fits int64


def quantize_pos(x: float, frac: int) -> int:
    """`quantize` onto the int64 position grid, saturated to +-POS_LIMIT; NaN -> 0."""
    if isnan(x):
        return 0
    if x >= ldexp(POS_LIMIT, -frac):
        return POS_LIMIT
    if x <= ldexp(-POS_LIMIT, -frac):
        return -POS_LIMIT
    y = ldexp(x, frac)
    n = floor(y)
    if y - n >= 0.5:
        n += 1
    return n


def quantize(x: float, frac: int) -> int:
    """A float onto the int32 grid 2**-frac: 'Nearest', saturated; NaN -> 0.

    This is the firmware's input boundary (ADC / CAN decode). ldexp is exact,
    and the tie test on y - floor(y) is exact too, so this is exactly
    floor(x * 2**frac + 1/2) clipped to int32.
    """
    if isnan(x):
        return 0
    if x >= ldexp(2147483647.5, -frac):  # also +inf; compared before scaling, which could overflow
        return INT32_MAX
    if x < ldexp(-2147483648.5, -frac):
        return INT32_MIN
    y = ldexp(x, frac)
    n = floor(y)
    if y - n >= 0.5:
        n += 1
    return sat32(n)


def dequantize(q: int, frac: int) -> float:
    """The real value of q (exact for int32 q)."""
    return ldexp(q, -frac)


def wrap_bam(b: int) -> int:
    """A binary angle modulo 2**32 as a signed int32: the modular difference of
    two angles (angles are modular by definition; this is not an overflow).
    In C: (int32_t)(uint32_t)(a - b), or portably d >= 2^31 ? d - 2^32 : d in int64."""
    b &= 0xFFFFFFFF
    return b - (1 << 32) if b >= (1 << 31) else b


def quantize_measurement(dst, m, speed_frac: int, current_frac: int):
    """Measured wheel speeds and currents into the integer record `dst` (the ADC boundary)."""
    dst.w_r = quantize(m.w_r, speed_frac)
    dst.w_l = quantize(m.w_l, speed_frac)
    dst.i_r = quantize(m.i_r, current_frac)
    dst.i_l = quantize(m.i_l, current_frac)
    return dst


def dequantize_voltages(out, oq, volt_frac: int):
    """A controller's integer output `oq` into the float record `out` (voltages and status)."""
    out.v_r = dequantize(oq.v_r, volt_frac)
    out.v_l = dequantize(oq.v_l, volt_frac)
    out.status = oq.status
    return out


def reset_outputs(out, out_q) -> None:
    """Zero a controller's float and integer output records."""
    out.v_r = 0.0
    out.v_l = 0.0
    out.status = 0
    out_q.v_r = 0
    out_q.v_l = 0
    out_q.status = 0


BAM_PER_RAD = 4294967296.0 / 6.283185307179586  # binary angle: 2**32 units = one turn


def angle_to_bam(theta: float) -> int:
    """An (unwrapped) angle in rad as a 32-bit binary angle, 'Nearest'; NaN or inf -> 0.

    The firmware's input boundary for angles. The float product loses nothing
    that matters for |theta| < 2**20 rad (relative error 2**-53)."""
    if theta != theta or theta in (float("inf"), float("-inf")):
        return 0
    y = theta * BAM_PER_RAD
    if y in (float("inf"), float("-inf")):  # |theta| near the largest float: no angle to speak of
        return 0
    n = floor(y)
    if y - n >= 0.5:
        n += 1
    return n & 0xFFFFFFFF


def quantize_pose(dst, x: float, y: float, theta: float, frac: int):
    """A float pose into the integer record `dst` (x, y on the int64 position grid, theta as a
    binary angle): the firmware's input boundary for poses. Returns `dst`."""
    dst.x = quantize_pos(x, frac)
    dst.y = quantize_pos(y, frac)
    dst.theta = angle_to_bam(theta)
    return dst


def bam_to_angle(b: int) -> float:
    """A binary angle as rad in (-pi, pi] (the half turn 2**31 is +pi, as `outer.wrap_pi` has it)."""
    w = wrap_bam(b)
    return (w if w != -(1 << 31) else 1 << 31) / BAM_PER_RAD


def reset_inputs(m_q, r_q) -> None:
    """Zero a fixed controller's quantized input records."""
    m_q.w_r = 0
    m_q.w_l = 0
    m_q.i_r = 0
    m_q.i_l = 0
    r_q.w_r = 0
    r_q.w_l = 0
