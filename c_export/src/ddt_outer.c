/* ddt_outer.c: fixed-point outer loop (see ddt_outer.h). */
#include "ddt_outer.h"

#include "ddt_fixed.h"
#include "ddt_refgen.h"
#include "ddtrack_fixed_params.h"

#define ONE_Q30 (INT32_C(1) << 30)
#define Q30_LO ((INT64_C(1) << 30) - 1)

static int64_t clamp_pos(int64_t x)
{
    if (x > DDT_RG_POS_LIMIT) {
        return DDT_RG_POS_LIMIT;
    }
    if (x < -DDT_RG_POS_LIMIT) {
        return -DDT_RG_POS_LIMIT;
    }
    return x;
}

/* rnd(c d >> 30) for 0 <= c <= 2^30, |d| <= 2^62, without a 128-bit product: d = hi 2^30 + lo. */
static int64_t mul_q30_pos(int32_t c, int64_t d)
{
    int64_t hi = d >> 30;
    int64_t lo = d & Q30_LO;
    return (int64_t)c * hi + ddt_rshift_round((int64_t)c * lo, 30);
}

/* The modular sum of a binary angle and a signed increment. */
static uint32_t bam_add(uint32_t a, int64_t d)
{
    return a + (uint32_t)((uint64_t)d & UINT64_C(0xFFFFFFFF));
}

void ddt_pose_est_reset(ddt_pose_est_t *s, const ddt_pose_q_t *start)
{
    if (start != 0) { /* field by field: a struct copy may become a memcpy call (no C library here) */
        s->pose.x = start->x;
        s->pose.y = start->y;
        s->pose.theta = start->theta;
    } else {
        s->pose.x = 0;
        s->pose.y = 0;
        s->pose.theta = 0;
    }
    s->w_r_prev = 0;
    s->w_l_prev = 0;
    s->primed = 0;
    s->has_fix = 0;
}

void ddt_pose_est_init(ddt_pose_est_t *s, uint8_t estimator)
{
    s->external = (uint8_t)(estimator == DDT_ESTIMATOR_EXTERNAL);
    ddt_pose_est_reset(s, 0);
}

const ddt_pose_q_t *ddt_pose_est_step(ddt_pose_est_t *s, const ddt_meas_q_t *m, const ddt_pose_q_t *fix)
{
    ddt_pose_q_t *p = &s->pose;
    if (s->primed) {
        int64_t sr = (int64_t)s->w_r_prev + m->w_r;
        int64_t sl = (int64_t)s->w_l_prev + m->w_l;
        int32_t ds = ddt_sat32(ddt_rshift_round((int64_t)DDT_OUT_K_DS * (sr + sl), DDT_OUT_K_DS_SHIFT));
        int64_t dth = ddt_rshift_round((int64_t)DDT_OUT_K_TH * (sr - sl), DDT_OUT_K_TH_SHIFT);
        int64_t g, h2, inner, t, sinc, ch;
        uint32_t c;
        int32_t sn, cs;
        if (dth > DDT_OUT_DTH_MAX) {
            dth = DDT_OUT_DTH_MAX;
        } else if (dth < -DDT_OUT_DTH_MAX) {
            dth = -DDT_OUT_DTH_MAX;
        }
        g = ddt_rshift_round(dth * dth, DDT_OUT_G_SHIFT);
        h2 = ddt_sat32(ddt_rshift_round((int64_t)DDT_OUT_K_H2 * g, DDT_OUT_K_H2_SHIFT));
        inner = ONE_Q30 - ddt_rshift_round((int64_t)DDT_OUT_C20 * h2, DDT_OUT_C20_SHIFT);
        t = ddt_rshift_round(h2 * inner, 30);
        sinc = ONE_Q30 - ddt_rshift_round((int64_t)DDT_OUT_C6 * t, DDT_OUT_C6_SHIFT);
        ch = ddt_rshift_round((int64_t)ds * sinc, 30);
        c = bam_add(p->theta, ddt_rshift_round(dth, 1));
        ddt_sincos_bam(c, &sn, &cs);
        p->x = clamp_pos(p->x + ddt_rshift_round(ch * cs, DDT_OUT_INC_SHIFT));
        p->y = clamp_pos(p->y + ddt_rshift_round(ch * sn, DDT_OUT_INC_SHIFT));
        p->theta = bam_add(p->theta, dth);
    }
    s->w_r_prev = m->w_r;
    s->w_l_prev = m->w_l;
    s->primed = 1;
    if (s->external && fix != 0) {
        if (s->has_fix) {
            p->x = clamp_pos(p->x + mul_q30_pos(DDT_OUT_L_XY, fix->x - p->x));
            p->y = clamp_pos(p->y + mul_q30_pos(DDT_OUT_L_XY, fix->y - p->y));
            p->theta = bam_add(p->theta, ddt_rshift_round((int64_t)DDT_OUT_L_TH * ddt_wrap_bam(fix->theta - p->theta),
                                                          DDT_OUT_L_FRAC));
        } else {
            p->x = fix->x;
            p->y = fix->y;
            p->theta = fix->theta;
            s->has_fix = 1;
        }
    }
    return p;
}

void ddt_pose_law_reset(ddt_pose_law_t *s)
{
    s->out.w_r = 0;
    s->out.w_l = 0;
    s->e_x = 0;
    s->e_y = 0;
    s->e_th = 0;
    s->limited = 0;
}

void ddt_pose_law_init(ddt_pose_law_t *s)
{
    ddt_pose_law_reset(s);
}

const ddt_wheel_ref_q_t *ddt_pose_law_step(ddt_pose_law_t *s, const ddt_wheel_ref_q_t *ff, const ddt_pose_q_t *zd,
                                           const ddt_pose_q_t *est)
{
    int64_t su = (int64_t)ff->w_r + ff->w_l;
    int64_t u_d = ddt_rshift_round(su, 1); /* int32 range: |su| <= 2^32 */
    int32_t q_d = ddt_sat32(ddt_rshift_round((int64_t)ff->w_r - ff->w_l, 1));
    int32_t c = ddt_cos_bam(est->theta);
    int32_t sn = ddt_sin_bam(est->theta);
    int32_t dx = ddt_sat32(ddt_rshift_round(zd->x - est->x, DDT_OUT_E_SHIFT));
    int32_t dy = ddt_sat32(ddt_rshift_round(zd->y - est->y, DDT_OUT_E_SHIFT));
    int32_t e_x = ddt_sat32(ddt_rshift_round((int64_t)c * dx + (int64_t)sn * dy, DDT_RG_TRIG_FRAC));
    int32_t e_y = ddt_sat32(ddt_rshift_round((int64_t)c * dy - (int64_t)sn * dx, DDT_RG_TRIG_FRAC));
    uint32_t th_err = zd->theta - est->theta; /* modulo 2^32 */
    int32_t cos_e = ddt_cos_bam(th_err);
    int32_t sin_e = ddt_sin_bam(th_err);
    int64_t du = ddt_rshift_round((int64_t)DDT_OUT_KX * e_x, DDT_OUT_KX_SHIFT);
    int32_t pr = ddt_sat32(ddt_rshift_round(u_d * e_y, DDT_OUT_P_SHIFT));
    int64_t dq = ddt_rshift_round((int64_t)DDT_OUT_KY * pr, DDT_OUT_KY_SHIFT)
                 + ddt_rshift_round((int64_t)DDT_OUT_KTH * sin_e, DDT_OUT_KTH_SHIFT);
    int64_t u, d_r, d_l, a_r, a_l, big;
    uint8_t limited = 0;
    s->e_x = e_x;
    s->e_y = e_y;
    s->e_th = ddt_wrap_bam(th_err);
    if (du > DDT_OUT_DU_MAX) {
        du = DDT_OUT_DU_MAX;
        limited = 1;
    } else if (du < -DDT_OUT_DU_MAX) {
        du = -DDT_OUT_DU_MAX;
        limited = 1;
    }
    if (dq > DDT_OUT_DQ_MAX) {
        dq = DDT_OUT_DQ_MAX;
        limited = 1;
    } else if (dq < -DDT_OUT_DQ_MAX) {
        dq = -DDT_OUT_DQ_MAX;
        limited = 1;
    }
    u = ddt_rshift_round(su * cos_e, DDT_RG_TRIG_FRAC + 1) + du;
    d_r = (int64_t)ddt_sat32(u + q_d + dq) - s->out.w_r;
    d_l = (int64_t)ddt_sat32(u - q_d - dq) - s->out.w_l;
    a_r = d_r >= 0 ? d_r : -d_r;
    a_l = d_l >= 0 ? d_l : -d_l;
    big = a_r > a_l ? a_r : a_l;
    if (big > DDT_OUT_DW_MAX) {
        int64_t sc = ddt_div_nearest(ddt_lshift(DDT_OUT_DW_MAX, DDT_OUT_SCALE_FRAC), big);
        d_r = ddt_rshift_round(d_r * sc, DDT_OUT_SCALE_FRAC);
        d_l = ddt_rshift_round(d_l * sc, DDT_OUT_SCALE_FRAC);
        limited = 1;
    }
    s->limited = limited;
    s->out.w_r = ddt_sat32(s->out.w_r + d_r);
    s->out.w_l = ddt_sat32(s->out.w_l + d_l);
    return &s->out;
}
