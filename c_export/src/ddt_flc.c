/* ddt_flc.c: fixed-point FLC, exact and LUT paths (see ddt_flc.h). */
#include "ddt_flc.h"

#include "ddt_fixed.h"
#include "ddtrack_fixed_params.h"
#include "ddtrack_flc_tables.h"

#define N_TERMS 7
#define ONE ((int32_t)DDT_FLC_ONE)

typedef char ddt_check_flc_lut[(sizeof ddt_flc_lut / sizeof ddt_flc_lut[0] == DDT_FLC_LUT_N_E * DDT_FLC_LUT_N_DE) ? 1 : -1];
typedef char ddt_check_flc_grid[(sizeof ddt_flc_grid_lo / sizeof ddt_flc_grid_lo[0] == DDT_FLC_RESOLUTION) ? 1 : -1];

/* clamp(rnd(sat32(x + off) * scale >> shift), 0, top): position on a term (or LUT) axis, Q.MU_FRAC. */
static int64_t term_pos(int32_t x, int32_t off, int32_t scale, int shift, int64_t top)
{
    int64_t pos = ddt_rshift_round((int64_t)ddt_add_sat(x, off) * scale, shift);
    if ((uint64_t)pos > (uint64_t)top) { /* pos < 0 or pos > top: one unsigned compare (top >= 0) */
        return (pos < 0) ? 0 : top;
    }
    return pos;
}

int32_t ddt_flc_infer_exact(int32_t e, int32_t de)
{
    int32_t s[N_TERMS]; /* rule strength per output term */
    int64_t pe = term_pos(e, DDT_FLC_E_OFF, DDT_FLC_E_SCALE, DDT_FLC_E_SHIFT, 6 * (int64_t)ONE);
    int64_t pd = term_pos(de, DDT_FLC_DE_OFF, DDT_FLC_DE_SCALE, DDT_FLC_DE_SHIFT, 6 * (int64_t)ONE);
    int ie = (int)(pe >> DDT_FLC_MU_FRAC); /* integer part of a non-negative number: exact */
    int id;
    int32_t fe, fd;
    int64_t num = 0, den = 0;
    int da, db, j;
    for (j = 0; j < N_TERMS; ++j) {
        s[j] = 0; /* a loop, not an initializer: gcc turns `= {0}` into a memset call */
    }
    if (ie > 5) {
        ie = 5;
    }
    fe = (int32_t)(pe - (int64_t)ie * ONE);
    id = (int)(pd >> DDT_FLC_MU_FRAC);
    if (id > 5) {
        id = 5;
    }
    fd = (int32_t)(pd - (int64_t)id * ONE);
    for (da = 0; da < 2; ++da) {
        int32_t mu_a = da ? fe : ONE - fe;
        const uint8_t *row;
        if (mu_a <= 0) {
            continue;
        }
        row = ddt_flc_rules[ie + da];
        for (db = 0; db < 2; ++db) {
            int32_t mu_b = db ? fd : ONE - fd;
            int32_t w = mu_a < mu_b ? mu_a : mu_b;
            int t = row[id + db];
            if (w > s[t]) {
                s[t] = w;
            }
        }
    }
    for (j = 0; j < N_TERMS - 1; ++j) {
        int32_t s_lo = s[j];
        int32_t s_hi = s[j + 1];
        int32_t m;
        if (s_lo == 0 && s_hi == 0) {
            continue; /* every sample of this segment has mu = 0 */
        }
        for (m = ddt_flc_grid_seg[j]; m < ddt_flc_grid_seg[j + 1]; ++m) {
            int32_t lo = ddt_flc_grid_lo[m];
            int32_t hi = ONE - lo;
            int32_t m_lo = s_lo < lo ? s_lo : lo;
            int32_t m_hi = s_hi < hi ? s_hi : hi;
            int32_t mu = m_lo > m_hi ? m_lo : m_hi;
            num += (int64_t)mu * (1 - DDT_FLC_RESOLUTION + 2 * m); /* x_m = (2m + 1 - M) out_max / M */
            den += mu;
        }
    }
    if (den <= 0) {
        return 0;
    }
    /* The centroid lies inside the output universe, which the volt format holds. */
    return (int32_t)ddt_div_nearest(num * DDT_FLC_OUT_SCALE, ddt_lshift(den, DDT_FLC_OUT_SCALE_FRAC));
}

/* -Os would call the LUT inference (twice a step) instead of inlining it: a call costs more than it saves. */
#if defined(__GNUC__)
#define DDT_FLC_ALWAYS_INLINE __attribute__((always_inline))
#else
#define DDT_FLC_ALWAYS_INLINE
#endif

/* G: the dE weight's fraction bits in the final product, chosen so that the result is its high word. */
#define LUT_G (32 + DDT_FLC_LUT_LSHIFT - DDT_FLC_LUT_E_SHIFT)
typedef char ddt_check_flc_lut_g[(LUT_G >= DDT_FLC_LUT_DE_SHIFT && LUT_G <= 31) ? 1 : -1];

/* (clamp(x + off, 0, top) * scale) >> 32. x + off is formed in uint32 (wraps, defined): any value
 * outside [0, top] (top < 2^31, off <= top) is above top as an unsigned number, and then x < 0 means
 * x + off < 0. The position stays below the last node (generator check), so no index clamp. */
static inline uint32_t lut_pos(int32_t x, int32_t off, int32_t top, uint32_t scale)
{
    uint32_t v = (uint32_t)x + (uint32_t)off;
    if (v > (uint32_t)top) {
        v = (x < 0) ? 0u : (uint32_t)top;
    }
    return (uint32_t)(((uint64_t)v * scale) >> 32);
}

/* The int32 bounds are proven by the generator for this table (codegen/scaling.py lut_interp_format):
 * |a0|, |a1| <= max|u| 2^F and |a1 - a0| <= (largest dE node step) 2^F, with room for 2^(31-G). */
DDT_FLC_ALWAYS_INLINE static inline int32_t infer_lut(int32_t e, int32_t de)
{
    uint32_t pe = lut_pos(e, DDT_FLC_E_OFF, DDT_FLC_LUT_E_TOP, DDT_FLC_LUT_E_SCALE);
    uint32_t pd = lut_pos(de, DDT_FLC_DE_OFF, DDT_FLC_LUT_DE_TOP, DDT_FLC_LUT_DE_SCALE);
    int32_t t = (int32_t)(pe & ((UINT32_C(1) << DDT_FLC_LUT_E_SHIFT) - 1u));
    int32_t s = (int32_t)((pd & ((UINT32_C(1) << DDT_FLC_LUT_DE_SHIFT) - 1u)) << (LUT_G - DDT_FLC_LUT_DE_SHIFT));
    /* uintptr_t: the index needs no zero extension on a 64-bit host */
    const ddt_flc_lut_entry_t *u =
        &ddt_flc_lut[(uintptr_t)(pe >> DDT_FLC_LUT_E_SHIFT) * DDT_FLC_LUT_N_DE + (uintptr_t)(pd >> DDT_FLC_LUT_DE_SHIFT)];
    int32_t u00 = u[0], u01 = u[1], u10 = u[DDT_FLC_LUT_N_DE], u11 = u[DDT_FLC_LUT_N_DE + 1];
    int32_t a0 = u00 * (INT32_C(1) << DDT_FLC_LUT_E_SHIFT) + (u10 - u00) * t;
    int32_t a1 = u01 * (INT32_C(1) << DDT_FLC_LUT_E_SHIFT) + (u11 - u01) * t;
    /* (a0 2^G + (a1 - a0) s + 2^31) >> 32, the nearest volt-format value; 2^31 = 2^(31-G) 2^G. */
    int64_t o = (int64_t)(a0 + (INT32_C(1) << (31 - LUT_G))) * (INT64_C(1) << LUT_G) + (int64_t)(a1 - a0) * s;
    return (int32_t)(o >> 32);
}

int32_t ddt_flc_infer_lut(int32_t e, int32_t de)
{
    return infer_lut(e, de);
}

static void wheel_reset(ddt_flc_wheel_t *w)
{
    w->e_prev = 0;
    w->u_prev = 0;
    w->saturated = false;
}

void ddt_flc_reset(ddt_flc_t *s)
{
    wheel_reset(&s->right);
    wheel_reset(&s->left);
    s->out.v_r = 0;
    s->out.v_l = 0;
    s->out.status = DDT_STATUS_OK;
}

void ddt_flc_init(ddt_flc_t *s)
{
    ddt_flc_reset(s);
}

/* After inference: remember e, form V(k), clamp it. */
static int32_t wheel_output(ddt_flc_wheel_t *w, int32_t e, int32_t out)
{
    int64_t u_raw;
    int64_t u;
    uint8_t sat = 0u;
    w->e_prev = e;
#if DDT_FLC_INCREMENTAL
    u_raw = (int64_t)w->u_prev + out;
#else
    u_raw = out;
#endif
    u = ddt_clamp64(u_raw, -DDT_FLC_U_MAX, DDT_FLC_U_MAX, &sat);
    w->saturated = sat != 0u;
    w->u_prev = (int32_t)u;
    return (int32_t)u;
}

/* The LUT path's V(k) in int32: |V(k-1)| <= U_MAX and |out| <= max|u| 2^LSHIFT + 1, whose sum the
 * generator proves below 2^31 (codegen/scaling.py design_flc). */
static int32_t wheel_output_lut(ddt_flc_wheel_t *w, int32_t e, int32_t out)
{
#if DDT_FLC_INCREMENTAL
    int32_t u = w->u_prev + out;
#else
    int32_t u = out;
#endif
    bool sat = (uint32_t)u + (uint32_t)DDT_FLC_U_MAX > 2u * (uint32_t)DDT_FLC_U_MAX; /* |u| > U_MAX: one compare */
    w->e_prev = e;
    if (sat) {
        u = (u < 0) ? -DDT_FLC_U_MAX : DDT_FLC_U_MAX;
    }
    w->saturated = sat;
    w->u_prev = u;
    return u;
}

static void finish(ddt_flc_t *s)
{
    s->out.status = (uint8_t)((s->right.saturated || s->left.saturated) ? DDT_STATUS_SATURATED : DDT_STATUS_OK);
}

const ddt_volt_q_t *ddt_flc_step_exact(ddt_flc_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    int32_t e_r = ddt_sub_sat(r->w_r, m->w_r);
    int32_t e_l = ddt_sub_sat(r->w_l, m->w_l);
    s->out.v_r = wheel_output(&s->right, e_r, ddt_flc_infer_exact(e_r, ddt_sub_sat(e_r, s->right.e_prev)));
    s->out.v_l = wheel_output(&s->left, e_l, ddt_flc_infer_exact(e_l, ddt_sub_sat(e_l, s->left.e_prev)));
    finish(s);
    return &s->out;
}

const ddt_volt_q_t *ddt_flc_step_lut(ddt_flc_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r)
{
    int32_t e_r = ddt_sub_sat(r->w_r, m->w_r);
    int32_t e_l = ddt_sub_sat(r->w_l, m->w_l);
    s->out.v_r = wheel_output_lut(&s->right, e_r, infer_lut(e_r, ddt_sub_sat(e_r, s->right.e_prev)));
    s->out.v_l = wheel_output_lut(&s->left, e_l, infer_lut(e_l, ddt_sub_sat(e_l, s->left.e_prev)));
    s->out.status = (uint8_t)((s->right.saturated | s->left.saturated) ? DDT_STATUS_SATURATED : DDT_STATUS_OK);
    return &s->out;
}
