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
    int32_t w_r = r->w_r, w_l = r->w_l;
    int32_t e0 = ddt_sub_sat(w_r, m->w_r);
    int32_t e1 = ddt_sub_sat(w_l, m->w_l);
    int32_t id_r = ddt_mul_shift(DDT_LQR_I_PER_W, w_r, DDT_LQR_I_PER_W_SHIFT);
    int32_t id_l = ddt_mul_shift(DDT_LQR_I_PER_W, w_l, DDT_LQR_I_PER_W_SHIFT);
    int32_t i_r = m->i_r, i_l = m->i_l;
    /* The current error is exact (not narrowed to int32); the design step proves the sums fit int64. Its
     * term K e_i as K I_d - K I, two int32 x int32 multiply-accumulates (one SMLAL each on the M4), or,
     * where a 64-bit product is a call, as K (I_d - I), one. */
#if defined(DDT_MUL64_IS_CALL)
    int64_t ei_r = (int64_t)id_r - i_r, ei_l = (int64_t)id_l - i_l;
    int64_t acc_r = (int64_t)DDT_LQR_C_FF * w_r + (int64_t)DDT_LQR_K00 * e0 + (int64_t)DDT_LQR_K01 * e1
                    + DDT_LQR_K02 * ei_r + DDT_LQR_K03 * ei_l;
    int64_t acc_l = (int64_t)DDT_LQR_C_FF * w_l + (int64_t)DDT_LQR_K10 * e0 + (int64_t)DDT_LQR_K11 * e1
                    + DDT_LQR_K12 * ei_r + DDT_LQR_K13 * ei_l;
#else
    int64_t acc_r = (int64_t)DDT_LQR_C_FF * w_r + (int64_t)DDT_LQR_K00 * e0 + (int64_t)DDT_LQR_K01 * e1
                    + (int64_t)DDT_LQR_K02 * id_r - (int64_t)DDT_LQR_K02 * i_r
                    + (int64_t)DDT_LQR_K03 * id_l - (int64_t)DDT_LQR_K03 * i_l;
    int64_t acc_l = (int64_t)DDT_LQR_C_FF * w_l + (int64_t)DDT_LQR_K10 * e0 + (int64_t)DDT_LQR_K11 * e1
                    + (int64_t)DDT_LQR_K12 * id_r - (int64_t)DDT_LQR_K12 * i_r
                    + (int64_t)DDT_LQR_K13 * id_l - (int64_t)DDT_LQR_K13 * i_l;
#endif
    int64_t u_r = ddt_rshift_round(acc_r, DDT_LQR_ACC_SHIFT);
    int64_t u_l = ddt_rshift_round(acc_l, DDT_LQR_ACC_SHIFT);
    /* Both inside [-U_MAX, U_MAX] (the common case, one unsigned compare each): stored as they are, status OK */
    if ((((uint64_t)u_r + (uint64_t)DDT_LQR_U_MAX) <= 2u * (uint64_t)DDT_LQR_U_MAX)
        && (((uint64_t)u_l + (uint64_t)DDT_LQR_U_MAX) <= 2u * (uint64_t)DDT_LQR_U_MAX)) {
        s->out.v_r = (int32_t)u_r;
        s->out.v_l = (int32_t)u_l;
        s->out.status = DDT_STATUS_OK;
    } else {
        uint8_t sat = 0u;
        s->out.v_r = (int32_t)ddt_clamp64(u_r, -DDT_LQR_U_MAX, DDT_LQR_U_MAX, &sat);
        s->out.v_l = (int32_t)ddt_clamp64(u_l, -DDT_LQR_U_MAX, DDT_LQR_U_MAX, &sat);
        s->out.status = sat; /* DDT_STATUS_SATURATED is 1 */
    }
    return &s->out;
}
