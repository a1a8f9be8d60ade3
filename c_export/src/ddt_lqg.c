/* ddt_lqg.c: fixed-point LQG controllers (see ddt_lqg.h). */
#include "ddt_lqg.h"

#include "ddt_fixed.h"
#include "ddtrack_fixed_params.h"

/* One design's constants (lqg or lqgi); the gains on six columns, the integral ones 0 for lqg. */
typedef struct {
    int32_t est[18];
    int est_shift[3];
    int32_t i_per_w, i_per_tau;
    int id_shift;
    int32_t c_ff, c_tau;
    int32_t k[12];
    int acc_shift;
    int32_t u_max;
    int integral;
    int32_t ts;
    int ts_shift;
    int32_t s_max;
} lqg_coefs_t;

static const lqg_coefs_t lqg_c = {
    {DDT_LQG_E00, DDT_LQG_E01, DDT_LQG_E02, DDT_LQG_E03, DDT_LQG_E04, DDT_LQG_E05,
     DDT_LQG_E10, DDT_LQG_E11, DDT_LQG_E12, DDT_LQG_E13, DDT_LQG_E14, DDT_LQG_E15,
     DDT_LQG_E20, DDT_LQG_E21, DDT_LQG_E22, DDT_LQG_E23, DDT_LQG_E24, DDT_LQG_E25},
    {DDT_LQG_EST_SHIFT0, DDT_LQG_EST_SHIFT1, DDT_LQG_EST_SHIFT2},
    DDT_LQG_I_PER_W, DDT_LQG_I_PER_TAU, DDT_LQG_ID_SHIFT, DDT_LQG_C_FF, DDT_LQG_C_TAU,
    {DDT_LQG_K00, DDT_LQG_K01, DDT_LQG_K02, DDT_LQG_K03, 0, 0,
     DDT_LQG_K10, DDT_LQG_K11, DDT_LQG_K12, DDT_LQG_K13, 0, 0},
    DDT_LQG_ACC_SHIFT, DDT_LQG_U_MAX, 0, 0, 0, 0};

static const lqg_coefs_t lqgi_c = {
    {DDT_LQGI_E00, DDT_LQGI_E01, DDT_LQGI_E02, DDT_LQGI_E03, DDT_LQGI_E04, DDT_LQGI_E05,
     DDT_LQGI_E10, DDT_LQGI_E11, DDT_LQGI_E12, DDT_LQGI_E13, DDT_LQGI_E14, DDT_LQGI_E15,
     DDT_LQGI_E20, DDT_LQGI_E21, DDT_LQGI_E22, DDT_LQGI_E23, DDT_LQGI_E24, DDT_LQGI_E25},
    {DDT_LQGI_EST_SHIFT0, DDT_LQGI_EST_SHIFT1, DDT_LQGI_EST_SHIFT2},
    DDT_LQGI_I_PER_W, DDT_LQGI_I_PER_TAU, DDT_LQGI_ID_SHIFT, DDT_LQGI_C_FF, DDT_LQGI_C_TAU,
    {DDT_LQGI_K00, DDT_LQGI_K01, DDT_LQGI_K02, DDT_LQGI_K03, DDT_LQGI_K04, DDT_LQGI_K05,
     DDT_LQGI_K10, DDT_LQGI_K11, DDT_LQGI_K12, DDT_LQGI_K13, DDT_LQGI_K14, DDT_LQGI_K15},
    DDT_LQGI_ACC_SHIFT, DDT_LQGI_U_MAX, 1, DDT_LQGI_TS, DDT_LQGI_TS_SHIFT, DDT_LQGI_S_MAX};

void ddt_lqg_reset(ddt_lqg_t *s)
{
    s->w_r = 0;
    s->i_r = 0;
    s->t_r = 0;
    s->w_l = 0;
    s->i_l = 0;
    s->t_l = 0;
    s->s_r = 0;
    s->s_l = 0;
    s->out.v_r = 0;
    s->out.v_l = 0;
    s->out.status = DDT_STATUS_OK;
}

void ddt_lqg_init(ddt_lqg_t *s)
{
    ddt_lqg_reset(s);
}

static int32_t est_row(const lqg_coefs_t *c, int j, int32_t w, int32_t i, int32_t t, int32_t u, int32_t yw,
                       int32_t yi)
{
    const int32_t *e = &c->est[6 * j];
    int64_t acc = (int64_t)e[0] * w + (int64_t)e[1] * i + (int64_t)e[2] * t + (int64_t)e[3] * u
                  + (int64_t)e[4] * yw + (int64_t)e[5] * yi;
    return ddt_sat32(ddt_rshift_round(acc, c->est_shift[j]));
}

/* Every row reads the old state: the three new values are computed before any is stored. */
static void estimate(const lqg_coefs_t *c, int32_t *w, int32_t *i, int32_t *t, int32_t u, int32_t yw, int32_t yi)
{
    int32_t nw = est_row(c, 0, *w, *i, *t, u, yw, yi);
    int32_t ni = est_row(c, 1, *w, *i, *t, u, yw, yi);
    int32_t nt = est_row(c, 2, *w, *i, *t, u, yw, yi);
    *w = nw;
    *i = ni;
    *t = nt;
}

/* sat * k * ds > 0 by signs (sat in {-1, 0, 1}): hold the integral. */
static int holds(int sat, int32_t k, int64_t ds)
{
    if (sat == 0 || k == 0 || ds == 0) {
        return 0;
    }
    return (sat > 0) == ((k > 0) == (ds > 0));
}

static int32_t integrate(int32_t s, int64_t ds, int32_t lim)
{
    int64_t v = (int64_t)s + ds;
    if (v > lim) {
        return lim;
    }
    if (v < -lim) {
        return -lim;
    }
    return (int32_t)v;
}

static int64_t clamp_out(int64_t u, int32_t lim, int *sat)
{
    *sat = 0;
    if (u > lim) {
        *sat = 1;
        return lim;
    }
    if (u < -lim) {
        *sat = -1;
        return -lim;
    }
    return u;
}

static const ddt_volt_q_t *step(ddt_lqg_t *s, const lqg_coefs_t *c, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    const int32_t *k = c->k;
    int32_t e0, e1, e2, e3;
    int64_t ff_r, ff_l, acc_r, acc_l, u_r, u_l;
    int sat_r, sat_l;
    estimate(c, &s->w_r, &s->i_r, &s->t_r, s->out.v_r, m->w_r, m->i_r);
    estimate(c, &s->w_l, &s->i_l, &s->t_l, s->out.v_l, m->w_l, m->i_l);
    e0 = ddt_sub_sat(r->w_r, s->w_r);
    e1 = ddt_sub_sat(r->w_l, s->w_l);
    e2 = ddt_sub_sat(ddt_sat32(ddt_rshift_round((int64_t)c->i_per_w * r->w_r + (int64_t)c->i_per_tau * s->t_r,
                                                c->id_shift)), s->i_r);
    e3 = ddt_sub_sat(ddt_sat32(ddt_rshift_round((int64_t)c->i_per_w * r->w_l + (int64_t)c->i_per_tau * s->t_l,
                                                c->id_shift)), s->i_l);
    ff_r = (int64_t)c->c_ff * r->w_r + (int64_t)c->c_tau * s->t_r;
    ff_l = (int64_t)c->c_ff * r->w_l + (int64_t)c->c_tau * s->t_l;
    acc_r = ff_r + (int64_t)k[0] * e0 + (int64_t)k[1] * e1 + (int64_t)k[2] * e2 + (int64_t)k[3] * e3
            + (int64_t)k[4] * s->s_r + (int64_t)k[5] * s->s_l;
    acc_l = ff_l + (int64_t)k[6] * e0 + (int64_t)k[7] * e1 + (int64_t)k[8] * e2 + (int64_t)k[9] * e3
            + (int64_t)k[10] * s->s_r + (int64_t)k[11] * s->s_l;
    u_r = clamp_out(ddt_rshift_round(acc_r, c->acc_shift), c->u_max, &sat_r);
    u_l = clamp_out(ddt_rshift_round(acc_l, c->acc_shift), c->u_max, &sat_l);
    if (c->integral) {
        int64_t ds_r = ddt_rshift_round((int64_t)c->ts * e0, c->ts_shift);
        int64_t ds_l = ddt_rshift_round((int64_t)c->ts * e1, c->ts_shift);
        /* Clamping anti-windup: hold s while its output is clamped and it would push further. */
        if (!holds(sat_r, k[4], ds_r)) {
            s->s_r = integrate(s->s_r, ds_r, c->s_max);
        }
        if (!holds(sat_l, k[11], ds_l)) {
            s->s_l = integrate(s->s_l, ds_l, c->s_max);
        }
    }
    s->out.v_r = (int32_t)u_r;
    s->out.v_l = (int32_t)u_l;
    s->out.status = (sat_r != 0 || sat_l != 0) ? DDT_STATUS_SATURATED : DDT_STATUS_OK;
    return &s->out;
}

const ddt_volt_q_t *ddt_lqg_step(ddt_lqg_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    return step(s, &lqg_c, m, r);
}

const ddt_volt_q_t *ddt_lqgi_step(ddt_lqg_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    return step(s, &lqgi_c, m, r);
}
