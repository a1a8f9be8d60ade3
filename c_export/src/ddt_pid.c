/* ddt_pid.c: fixed-point PID (see ddt_pid.h). */
#include "ddt_pid.h"

#include "ddt_fixed.h"
#include "ddtrack_fixed_params.h"

static void wheel_reset(ddt_pid_wheel_t *w)
{
    w->integ = 0;
    w->filt = 0;
    w->saturated = false;
}

void ddt_pid_reset(ddt_pid_t *s)
{
    wheel_reset(&s->right);
    wheel_reset(&s->left);
    s->out.v_r = 0;
    s->out.v_l = 0;
    s->out.status = DDT_STATUS_OK;
}

void ddt_pid_init(ddt_pid_t *s)
{
    ddt_pid_reset(s);
}

/* sat32(rnd(N_TS dx >> N_TS_SHIFT)), which is dx when N Ts = 1 exactly (the default design): gcc -O2 on
 * x86 sees that, gcc -Os on the Cortex-M keeps the multiply and the shift (six instructions a wheel).
 * The test is on design constants, decided at compile time. */
DDT_INLINE int32_t filter_increment(int32_t dx)
{
    return (DDT_PID_N_TS == (INT32_C(1) << DDT_PID_N_TS_SHIFT)) ? dx : ddt_mul_shift(DDT_PID_N_TS, dx, DDT_PID_N_TS_SHIFT);
}

/* u_raw = rnd((KP e + I 2^INTEG_LSHIFT + N dx) >> ACC_SHIFT). When INTEG_LSHIFT >= ACC_SHIFT, I 2^INTEG_LSHIFT is a
 * multiple of 2^ACC_SHIFT and leaves the rounding alone, so each form below is that value exactly (no overflow:
 * each partial sum is bounded by the design's accumulator bound, codegen/scaling.py design_pid):
 * - a 64-bit host: rnd((KP e + N dx) >> ACC_SHIFT) + I 2^(INTEG_LSHIFT - ACC_SHIFT) (firmware_py/pid_fixed.py's
 *   form; I stays out of the product sum: about eight instructions a step less on x86-64);
 * - a 32-bit core: I 2^INTEG_LSHIFT + 2^(ACC_SHIFT - 1) written as its two words, high I >> (32 - INTEG_LSHIFT),
 *   low the OR of I's low bits shifted and the rounding bit (below INTEG_LSHIFT: no carry), the start of the
 *   two multiply-accumulates (gcc -Os forms I 2^INTEG_LSHIFT in four instructions and adds the rounding
 *   constant as an int64 add). */
#if defined(UINTPTR_MAX) && defined(UINT32_MAX) && (UINTPTR_MAX > UINT32_MAX) && DDT_PID_INTEG_LSHIFT >= DDT_PID_ACC_SHIFT
#define PID_U_RAW_FORM 1
#elif DDT_PID_INTEG_LSHIFT >= DDT_PID_ACC_SHIFT && DDT_PID_ACC_SHIFT >= 1 && DDT_PID_INTEG_LSHIFT <= 31
#define PID_U_RAW_FORM 2
#else
#define PID_U_RAW_FORM 0
#endif

DDT_INLINE int64_t u_raw_of(int32_t e, int32_t integ, int32_t dx)
{
#if PID_U_RAW_FORM == 1
    return ddt_rshift_round((int64_t)DDT_PID_KP * e + (int64_t)DDT_PID_N * dx, DDT_PID_ACC_SHIFT)
           + ddt_lshift(integ, DDT_PID_INTEG_LSHIFT - DDT_PID_ACC_SHIFT);
#elif PID_U_RAW_FORM == 2
    int64_t acc0 = (int64_t)(integ >> (32 - DDT_PID_INTEG_LSHIFT)) * INT64_C(4294967296)
                   + (int64_t)(((uint32_t)integ << DDT_PID_INTEG_LSHIFT) | (UINT32_C(1) << (DDT_PID_ACC_SHIFT - 1)));
    return (acc0 + (int64_t)DDT_PID_KP * e + (int64_t)DDT_PID_N * dx) >> DDT_PID_ACC_SHIFT;
#else
    return ddt_rshift_round((int64_t)DDT_PID_KP * e + ddt_lshift(integ, DDT_PID_INTEG_LSHIFT) + (int64_t)DDT_PID_N * dx,
                            DDT_PID_ACC_SHIFT);
#endif
}

/* Inlined into ddt_pid_step (no call per wheel: gcc -Os would call it; the attribute makes it inline there
 * too, about 10 instructions less per step on the Cortex-M4); ddt_pid_wheel_step is the exported form.
 * The state in locals: through w, every store would make gcc reload it. */
DDT_INLINE int32_t wheel_step(ddt_pid_wheel_t *w, int32_t e, uint8_t *any_sat)
{
    int32_t integ = w->integ;
    int32_t filt = w->filt;
    int32_t x = ddt_mul_shift(DDT_PID_KD, e, DDT_PID_KD_SHIFT);
    int32_t dx = ddt_sub_sat(x, filt);
    int64_t u_raw = u_raw_of(e, integ, dx);
    uint8_t sat = 0u;
    int64_t u = ddt_clamp64(u_raw, DDT_PID_U_MIN, DDT_PID_U_MAX, &sat);
    int32_t di = ddt_mul_shift(DDT_PID_KI_TS, e, DDT_PID_KI_TS_SHIFT);
    w->saturated = sat != 0u;
    *any_sat |= sat;
    /* Clamping anti-windup: hold I while clamped if di pushes further into the limit. */
    if (sat == 0u || !((di > 0 && u_raw > 0) || (di < 0 && u_raw < 0))) {
        w->integ = ddt_add_sat(integ, di);
    }
    w->filt = ddt_add_sat(filt, filter_increment(dx));
    return (int32_t)u;
}

int32_t ddt_pid_wheel_step(ddt_pid_wheel_t *w, int32_t e)
{
    uint8_t sat = 0u;
    return wheel_step(w, e, &sat);
}

const ddt_volt_q_t *ddt_pid_step(ddt_pid_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    uint8_t sat = 0u;
    int32_t v_r = wheel_step(&s->right, ddt_sub_sat(r->w_r, m->w_r), &sat);
    int32_t v_l = wheel_step(&s->left, ddt_sub_sat(r->w_l, m->w_l), &sat);
    s->out.v_r = v_r;
    s->out.v_l = v_l;
    s->out.status = sat; /* DDT_STATUS_SATURATED is 1 */
    return &s->out;
}
