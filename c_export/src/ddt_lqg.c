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

/* sum_j a[j] x[j] in int64 (the order of exact integer sums does not change the bits). A loop, not six
 * unrolled products: the estimator rows and both output rows share it (flash, issue 12). */
static int64_t dot6(const int32_t *a, const int32_t *x)
{
    int64_t acc = 0;
    int j;
    for (j = 0; j < 6; j++) {
        acc += (int64_t)a[j] * x[j];
    }
    return acc;
}

static int32_t est_row(const lqg_coefs_t *c, int j, const int32_t *x)
{
    return ddt_sat32(ddt_rshift_round(dot6(&c->est[6 * j], x), c->est_shift[j]));
}

/* Every row reads the old state (copied to x before any is stored). */
static void estimate(const lqg_coefs_t *c, int32_t *w, int32_t *i, int32_t *t, int32_t u, int32_t yw, int32_t yi)
{
    const int32_t x[6] = {*w, *i, *t, u, yw, yi};
    *w = est_row(c, 0, x);
    *i = est_row(c, 1, x);
    *t = est_row(c, 2, x);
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

/* One wheel's current error sat32(I_d - I^), I_d = sat32(rnd((I_PER_W w_d + I_PER_TAU tau^) >> ID_SHIFT)). */
static int32_t current_error(const lqg_coefs_t *c, int32_t w_d, int32_t t, int32_t i)
{
    return ddt_sub_sat(ddt_sat32(ddt_rshift_round((int64_t)c->i_per_w * w_d + (int64_t)c->i_per_tau * t, c->id_shift)),
                       i);
}

/* One wheel's output clamp(rnd((C_FF w_d + C_TAU tau^ + K_row v) >> ACC_SHIFT)). */
static int64_t output(const lqg_coefs_t *c, const int32_t *k_row, const int32_t *v, int32_t w_d, int32_t t, int *sat)
{
    int64_t acc = (int64_t)c->c_ff * w_d + (int64_t)c->c_tau * t + dot6(k_row, v);
    return clamp_out(ddt_rshift_round(acc, c->acc_shift), c->u_max, sat);
}

/* One wheel's integral (LQI): s + rnd(TS e_w >> TS_SHIFT), held while its output is clamped and it
 * would push further (clamping anti-windup). */
static void integral(const lqg_coefs_t *c, int32_t *s, int sat, int32_t k, int32_t e)
{
    int64_t ds = ddt_rshift_round((int64_t)c->ts * e, c->ts_shift);
    if (!holds(sat, k, ds)) {
        *s = integrate(*s, ds, c->s_max);
    }
}

static const ddt_volt_q_t *step(ddt_lqg_t *s, const lqg_coefs_t *c, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    const int32_t *k = c->k;
    int64_t u_r, u_l;
    int sat_r, sat_l;
    int32_t v[6];
    estimate(c, &s->w_r, &s->i_r, &s->t_r, s->out.v_r, m->w_r, m->i_r);
    estimate(c, &s->w_l, &s->i_l, &s->t_l, s->out.v_l, m->w_l, m->i_l);
    v[0] = ddt_sub_sat(r->w_r, s->w_r);
    v[1] = ddt_sub_sat(r->w_l, s->w_l);
    v[2] = current_error(c, r->w_r, s->t_r, s->i_r);
    v[3] = current_error(c, r->w_l, s->t_l, s->i_l);
    v[4] = s->s_r;
    v[5] = s->s_l;
    u_r = output(c, &k[0], v, r->w_r, s->t_r, &sat_r);
    u_l = output(c, &k[6], v, r->w_l, s->t_l, &sat_l);
    if (c->integral) {
        integral(c, &s->s_r, sat_r, k[4], v[0]);
        integral(c, &s->s_l, sat_l, k[11], v[1]);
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
