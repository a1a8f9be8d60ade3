/* ddt_lqr.c: fixed-point LQR (see ddt_lqr.h). */
#include "ddt_lqr.h"

#include "ddt_fixed.h"
#include "ddtrack_fixed_params.h"

void ddt_lqr_reset(ddt_lqr_t *s)
{
    s->out.v_r = 0;
    s->out.v_l = 0;
    s->out.status = DDT_STATUS_OK;
}

void ddt_lqr_init(ddt_lqr_t *s)
{
    ddt_lqr_reset(s);
}

const ddt_volt_q_t *ddt_lqr_step(ddt_lqr_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    int32_t e0 = ddt_sub_sat(r->w_r, m->w_r);
    int32_t e1 = ddt_sub_sat(r->w_l, m->w_l);
    int32_t e2 = ddt_sub_sat(ddt_mul_shift(DDT_LQR_I_PER_W, r->w_r, DDT_LQR_I_PER_W_SHIFT), m->i_r);
    int32_t e3 = ddt_sub_sat(ddt_mul_shift(DDT_LQR_I_PER_W, r->w_l, DDT_LQR_I_PER_W_SHIFT), m->i_l);
    int64_t acc_r = (int64_t)DDT_LQR_C_FF * r->w_r + (int64_t)DDT_LQR_K00 * e0 + (int64_t)DDT_LQR_K01 * e1
                    + (int64_t)DDT_LQR_K02 * e2 + (int64_t)DDT_LQR_K03 * e3;
    int64_t acc_l = (int64_t)DDT_LQR_C_FF * r->w_l + (int64_t)DDT_LQR_K10 * e0 + (int64_t)DDT_LQR_K11 * e1
                    + (int64_t)DDT_LQR_K12 * e2 + (int64_t)DDT_LQR_K13 * e3;
    int64_t u_r = ddt_rshift_round(acc_r, DDT_LQR_ACC_SHIFT);
    int64_t u_l = ddt_rshift_round(acc_l, DDT_LQR_ACC_SHIFT);
    uint8_t sat = 0u;
    u_r = ddt_clamp64(u_r, -DDT_LQR_U_MAX, DDT_LQR_U_MAX, &sat);
    u_l = ddt_clamp64(u_l, -DDT_LQR_U_MAX, DDT_LQR_U_MAX, &sat);
    s->out.v_r = (int32_t)u_r;
    s->out.v_l = (int32_t)u_l;
    s->out.status = sat; /* DDT_STATUS_SATURATED is 1 */
    return &s->out;
}
