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

/* Inlined into ddt_pid_step (no call per wheel: gcc -Os would call it; the attribute makes it inline there
 * too, about 10 instructions less per step on the Cortex-M4); ddt_pid_wheel_step is the exported form. */
DDT_INLINE int32_t wheel_step(ddt_pid_wheel_t *w, int32_t e)
{
    int32_t x = ddt_mul_shift(DDT_PID_KD, e, DDT_PID_KD_SHIFT);
    int32_t dx = ddt_sub_sat(x, w->filt);
    int64_t acc = (int64_t)DDT_PID_KP * e + ddt_lshift(w->integ, DDT_PID_INTEG_LSHIFT) + (int64_t)DDT_PID_N * dx;
    int64_t u_raw = ddt_rshift_round(acc, DDT_PID_ACC_SHIFT);
    uint8_t sat = 0u;
    int64_t u = ddt_clamp64(u_raw, DDT_PID_U_MIN, DDT_PID_U_MAX, &sat);
    int32_t di;
    w->saturated = sat != 0u;
    di = ddt_mul_shift(DDT_PID_KI_TS, e, DDT_PID_KI_TS_SHIFT);
    /* Clamping anti-windup: hold I while clamped if di pushes further into the limit. */
    if (sat == 0u || !((di > 0 && u_raw > 0) || (di < 0 && u_raw < 0))) {
        w->integ = ddt_add_sat(w->integ, di);
    }
    w->filt = ddt_add_sat(w->filt, filter_increment(dx));
    return (int32_t)u;
}

int32_t ddt_pid_wheel_step(ddt_pid_wheel_t *w, int32_t e)
{
    return wheel_step(w, e);
}

const ddt_volt_q_t *ddt_pid_step(ddt_pid_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    s->out.v_r = wheel_step(&s->right, ddt_sub_sat(r->w_r, m->w_r));
    s->out.v_l = wheel_step(&s->left, ddt_sub_sat(r->w_l, m->w_l));
    s->out.status = (s->right.saturated || s->left.saturated) ? DDT_STATUS_SATURATED : DDT_STATUS_OK;
    return &s->out;
}
