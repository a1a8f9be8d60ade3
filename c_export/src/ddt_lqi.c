/* ddt_lqi.c: fixed-point LQI (see ddt_lqi.h). */
#include "ddt_lqi.h"

#include "ddt_fixed.h"
#include "ddtrack_fixed_params.h"

void ddt_lqi_reset(ddt_lqi_t *s)
{
    s->s_r = 0;
    s->s_l = 0;
    s->out.v_r = 0;
    s->out.v_l = 0;
    s->out.status = DDT_STATUS_OK;
}

void ddt_lqi_init(ddt_lqi_t *s)
{
    ddt_lqi_reset(s);
}

/* sat * k * ds > 0 by signs (sat in {-1, 0, 1}): hold the integral. */
static int holds(int sat, int32_t k, int64_t ds)
{
    if (sat == 0 || k == 0 || ds == 0) {
        return 0;
    }
    return (sat > 0) == ((k > 0) == (ds > 0));
}

static int32_t integrate(int32_t s, int64_t ds)
{
    int64_t v = (int64_t)s + ds;
    if (v > DDT_LQI_S_MAX) {
        return DDT_LQI_S_MAX;
    }
    if (v < -DDT_LQI_S_MAX) {
        return -DDT_LQI_S_MAX;
    }
    return (int32_t)v;
}

const ddt_volt_q_t *ddt_lqi_step(ddt_lqi_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    int32_t e0 = ddt_sub_sat(r->w_r, m->w_r);
    int32_t e1 = ddt_sub_sat(r->w_l, m->w_l);
    int32_t id_r = ddt_mul_shift(DDT_LQI_I_PER_W, r->w_r, DDT_LQI_I_PER_W_SHIFT);
    int32_t id_l = ddt_mul_shift(DDT_LQI_I_PER_W, r->w_l, DDT_LQI_I_PER_W_SHIFT);
    int32_t s_r = s->s_r;
    int32_t s_l = s->s_l;
    /* K e_i with the current error exact, in the form ddt_lqr.c picks for this core */
#if defined(DDT_MUL64_IS_CALL)
    int64_t ei_r = (int64_t)id_r - m->i_r, ei_l = (int64_t)id_l - m->i_l;
    int64_t acc_r = (int64_t)DDT_LQI_C_FF * r->w_r + (int64_t)DDT_LQI_K00 * e0 + (int64_t)DDT_LQI_K01 * e1
                    + DDT_LQI_K02 * ei_r + DDT_LQI_K03 * ei_l + (int64_t)DDT_LQI_K04 * s_r + (int64_t)DDT_LQI_K05 * s_l;
    int64_t acc_l = (int64_t)DDT_LQI_C_FF * r->w_l + (int64_t)DDT_LQI_K10 * e0 + (int64_t)DDT_LQI_K11 * e1
                    + DDT_LQI_K12 * ei_r + DDT_LQI_K13 * ei_l + (int64_t)DDT_LQI_K14 * s_r + (int64_t)DDT_LQI_K15 * s_l;
#else
    int64_t acc_r = (int64_t)DDT_LQI_C_FF * r->w_r + (int64_t)DDT_LQI_K00 * e0 + (int64_t)DDT_LQI_K01 * e1
                    + (int64_t)DDT_LQI_K02 * id_r - (int64_t)DDT_LQI_K02 * m->i_r
                    + (int64_t)DDT_LQI_K03 * id_l - (int64_t)DDT_LQI_K03 * m->i_l
                    + (int64_t)DDT_LQI_K04 * s_r + (int64_t)DDT_LQI_K05 * s_l;
    int64_t acc_l = (int64_t)DDT_LQI_C_FF * r->w_l + (int64_t)DDT_LQI_K10 * e0 + (int64_t)DDT_LQI_K11 * e1
                    + (int64_t)DDT_LQI_K12 * id_r - (int64_t)DDT_LQI_K12 * m->i_r
                    + (int64_t)DDT_LQI_K13 * id_l - (int64_t)DDT_LQI_K13 * m->i_l
                    + (int64_t)DDT_LQI_K14 * s_r + (int64_t)DDT_LQI_K15 * s_l;
#endif
    int64_t u_r = ddt_rshift_round(acc_r, DDT_LQI_ACC_SHIFT);
    int64_t u_l = ddt_rshift_round(acc_l, DDT_LQI_ACC_SHIFT);
    int64_t ds_r, ds_l;
    int sat_r = 0;
    int sat_l = 0;
    if (u_r > DDT_LQI_U_MAX) {
        u_r = DDT_LQI_U_MAX;
        sat_r = 1;
    } else if (u_r < -DDT_LQI_U_MAX) {
        u_r = -DDT_LQI_U_MAX;
        sat_r = -1;
    }
    if (u_l > DDT_LQI_U_MAX) {
        u_l = DDT_LQI_U_MAX;
        sat_l = 1;
    } else if (u_l < -DDT_LQI_U_MAX) {
        u_l = -DDT_LQI_U_MAX;
        sat_l = -1;
    }
    ds_r = ddt_rshift_round((int64_t)DDT_LQI_TS * e0, DDT_LQI_TS_SHIFT);
    ds_l = ddt_rshift_round((int64_t)DDT_LQI_TS * e1, DDT_LQI_TS_SHIFT);
    /* Clamping anti-windup: hold s while its output is clamped and it would push further. */
    if (!holds(sat_r, DDT_LQI_K04, ds_r)) {
        s->s_r = integrate(s_r, ds_r);
    }
    if (!holds(sat_l, DDT_LQI_K15, ds_l)) {
        s->s_l = integrate(s_l, ds_l);
    }
    s->out.v_r = (int32_t)u_r;
    s->out.v_l = (int32_t)u_l;
    s->out.status = (sat_r != 0 || sat_l != 0) ? DDT_STATUS_SATURATED : DDT_STATUS_OK;
    return &s->out;
}
