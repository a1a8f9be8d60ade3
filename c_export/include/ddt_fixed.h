/* ddt_fixed.h: fixed-point helpers, op for op those of firmware_py/fixed.py.
 *
 * Storage int32 (positions int64), products and sums in int64. One rounding rule,
 * 'Nearest' (to nearest, ties toward +inf): a rounding right shift is
 * (x + 2^(s-1)) >> s on int64. One overflow rule, 'Saturate': every narrowing to
 * int32 goes through ddt_sat32. The design step (codegen/scaling.py) proves that no
 * int64 expression of the firmware overflows for any int32 inputs, so int64 values
 * are never checked at run time.
 *
 * C notes: the right shift of a negative value is implementation-defined in C99; the
 * firmware needs it arithmetic (floor), as gcc, clang and arm-none-eabi-gcc do it, and
 * the check below refuses to compile elsewhere. Left shifts are applied to
 * non-negative values only (ddt_lshift multiplies instead): shifting a negative value
 * left is undefined behaviour.
 */
#ifndef DDT_FIXED_H
#define DDT_FIXED_H

#include <stdint.h>

/* Compile-time check: >> on negative int32/int64 is arithmetic (a negative size is an error). */
typedef char ddt_check_arithmetic_right_shift[(((int64_t)-5 >> 1) == -3 && ((int32_t)-5 >> 1) == -3) ? 1 : -1];

/* int64 -> int32, saturating. */
static inline int32_t ddt_sat32(int64_t x)
{
    if (x > INT32_MAX) {
        return INT32_MAX;
    }
    if (x < INT32_MIN) {
        return INT32_MIN;
    }
    return (int32_t)x;
}

/* x * 2^-s rounded 'Nearest' (ties toward +inf), 0 <= s <= 62; x + 2^(s-1) must fit int64. */
static inline int64_t ddt_rshift_round(int64_t x, int s)
{
    if (s == 0) {
        return x;
    }
    return (x + ((int64_t)1 << (s - 1))) >> s;
}

/* sat32(round(a * b * 2^-s)): int32 x int32 -> int64 product -> rounded -> int32. */
static inline int32_t ddt_mul_shift(int32_t a, int32_t b, int s)
{
    return ddt_sat32(ddt_rshift_round((int64_t)a * b, s));
}

static inline int32_t ddt_add_sat(int32_t a, int32_t b)
{
    return ddt_sat32((int64_t)a + b);
}

static inline int32_t ddt_sub_sat(int32_t a, int32_t b)
{
    return ddt_sat32((int64_t)a - b);
}

/* x * 2^s without shifting a negative value; the product must fit int64. */
static inline int64_t ddt_lshift(int64_t x, int s)
{
    return x * ((int64_t)1 << s);
}

/* floor(n / d + 1/2) for d > 0 ('Nearest', ties toward +inf); n + d/2 must fit int64.
 * C's / truncates toward zero, so a negative remainder means one less. */
static inline int64_t ddt_div_nearest(int64_t n, int64_t d)
{
    int64_t t = n + (d >> 1);
    int64_t q = t / d;
    if (t % d < 0) {
        q -= 1;
    }
    return q;
}

/* A binary angle (or a modular difference of two) as a signed int32, without relying on
 * the implementation-defined conversion of out-of-range unsigned values. */
static inline int32_t ddt_wrap_bam(uint32_t b)
{
    if (b >= UINT32_C(0x80000000)) {
        return (int32_t)((int64_t)b - INT64_C(4294967296));
    }
    return (int32_t)b;
}

#endif /* DDT_FIXED_H */
