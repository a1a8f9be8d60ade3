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

/* Saturating int32 add / subtract: the portable C below is the reference. Selected at compile
 * time unless DDT_PORTABLE is defined: on a core with the DSP extension (Cortex-M4/M7) the ACLE
 * intrinsics __qadd / __qsub (one QADD / QSUB instruction each); on gcc / clang elsewhere the
 * overflow builtins (an add and a branch on the overflow flag). All give the same bits
 * (tests/test_c_mcu.py builds both, on the host and on the emulated Cortex-M4, and compares them). */
#if !defined(DDT_PORTABLE) && defined(__ARM_FEATURE_DSP) && __ARM_FEATURE_DSP
#include <arm_acle.h>
#define DDT_SAT_ACLE 1
#elif !defined(DDT_PORTABLE) && defined(__GNUC__) && (__GNUC__ >= 5)
#define DDT_SAT_BUILTIN 1
#endif

/* On ARMv6-M (Cortex-M0/M0+/M1) every 64-bit product is a libgcc call (__aeabi_lmul); elsewhere a
 * 32 x 32 -> 64 multiply-accumulate is one instruction (SMLAL on ARMv7-M, imul on x86-64). The LQR and
 * LQI pick the form of their current-error term by it (the same integer either way). */
#if defined(__ARM_ARCH) && (__ARM_ARCH < 7)
#define DDT_MUL64_IS_CALL 1
#endif

/* The helpers are inlined wherever they are used, at -Os too: their shifts are constants at every call,
 * so inlined each is a few instructions, and an outlined copy (gcc -Os makes one when a function
 * uses a helper often) costs a call and a generic variable shift per use. */
#if defined(__GNUC__)
#define DDT_INLINE static inline __attribute__((always_inline))
#else
#define DDT_INLINE static inline
#endif

/* Compile-time check: >> on negative int32/int64 is arithmetic (a negative size is an error). */
typedef char ddt_check_arithmetic_right_shift[(((int64_t)-5 >> 1) == -3 && ((int32_t)-5 >> 1) == -3) ? 1 : -1];

/* int64 -> int32, saturating: x is in range when its conversion to int32 gives it back (one sign extension
 * and a compare on x86-64, where a range test costs a constant and an add more). The conversion of an
 * out-of-range value is implementation-defined in C99 (modulo 2^32 on gcc, clang and arm-none-eabi-gcc);
 * only the in-range value is used, but a compiler that trapped or saturated there would break the test:
 * the check below refuses to compile unless it is modulo 2^32. */
typedef char ddt_check_modular_int32_conversion[((int32_t)INT64_C(0x100000005) == 5
                                                 && (int32_t)INT64_C(0x180000000) == INT32_MIN) ? 1 : -1];

DDT_INLINE int32_t ddt_sat32(int64_t x)
{
    int32_t r = (int32_t)x;
    if ((int64_t)r != x) {
        return (x < 0) ? INT32_MIN : INT32_MAX;
    }
    return r;
}

/* x clamped to [lo, hi] (lo <= hi); *clamped set to 1 when it was outside. One unsigned compare
 * decides "outside" (x - lo > hi - lo modulo 2^64), the rare branch which limit. */
DDT_INLINE int64_t ddt_clamp64(int64_t x, int64_t lo, int64_t hi, uint8_t *clamped)
{
    if (((uint64_t)x - (uint64_t)lo) > ((uint64_t)hi - (uint64_t)lo)) {
        *clamped = 1u;
        return (x < lo) ? lo : hi;
    }
    return x;
}

/* x * 2^-s rounded 'Nearest' (ties toward +inf), 0 <= s <= 62; x + 2^(s-1) must fit int64. */
DDT_INLINE int64_t ddt_rshift_round(int64_t x, int s)
{
    if (s == 0) {
        return x;
    }
    return (x + ((int64_t)1 << (s - 1))) >> s;
}

/* sat32(a + b), sat32(a - b). An int32 sum or difference overflows only towards the sign of a. */
DDT_INLINE int32_t ddt_add_sat(int32_t a, int32_t b)
{
#if defined(DDT_SAT_ACLE)
    return __qadd(a, b);
#elif defined(DDT_SAT_BUILTIN)
    int32_t r;
    if (__builtin_add_overflow(a, b, &r)) {
        return (a < 0) ? INT32_MIN : INT32_MAX;
    }
    return r;
#else
    return ddt_sat32((int64_t)a + b);
#endif
}

DDT_INLINE int32_t ddt_sub_sat(int32_t a, int32_t b)
{
#if defined(DDT_SAT_ACLE)
    return __qsub(a, b);
#elif defined(DDT_SAT_BUILTIN)
    int32_t r;
    if (__builtin_sub_overflow(a, b, &r)) {
        return (a < 0) ? INT32_MIN : INT32_MAX;
    }
    return r;
#else
    return ddt_sat32((int64_t)a - b);
#endif
}

/* rnd(a * b * 2^-32) ('Nearest', ties toward +inf): the high word of a * b + 2^31, always in int32. On a
 * core with the DSP extension one SMMULR (ACLE has no intrinsic for it: inline assembly, MISRA Dir 4.3:
 * encapsulated here); elsewhere, and with DDT_PORTABLE, the int64 expression (the reference; both give
 * the same bits, tests/test_c_mcu.py runs both Cortex-M4 builds). */
DDT_INLINE int32_t ddt_mulhi_round(int32_t a, int32_t b)
{
#if defined(DDT_SAT_ACLE) && defined(__GNUC__)
    int32_t r;
    __asm__("smmulr %0, %1, %2" : "=r"(r) : "r"(a), "r"(b));
    return r;
#else
    return (int32_t)ddt_rshift_round((int64_t)a * b, 32);
#endif
}

/* sat32(round(a * b * 2^-s)): int32 x int32 -> int64 product -> rounded -> int32. At s = 32 the rounded
 * product always fits int32 (|a b| <= 2^62), so the saturation is inactive: ddt_mulhi_round, one SMMULR
 * on a core with the DSP extension. */
DDT_INLINE int32_t ddt_mul_shift(int32_t a, int32_t b, int s)
{
    if (s == 32) {
        return ddt_mulhi_round(a, b);
    }
    return ddt_sat32(ddt_rshift_round((int64_t)a * b, s));
}

/* x * 2^s without shifting a negative value; the product must fit int64. */
DDT_INLINE int64_t ddt_lshift(int64_t x, int s)
{
    return x * ((int64_t)1 << s);
}

/* floor(n / d + 1/2) for d > 0 ('Nearest', ties toward +inf); n + d/2 must fit int64.
 * C's / truncates toward zero, so a negative remainder means one less. */
DDT_INLINE int64_t ddt_div_nearest(int64_t n, int64_t d)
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
DDT_INLINE int32_t ddt_wrap_bam(uint32_t b)
{
    if (b >= UINT32_C(0x80000000)) {
        return (int32_t)((int64_t)b - INT64_C(4294967296));
    }
    return (int32_t)b;
}

#endif /* DDT_FIXED_H */
