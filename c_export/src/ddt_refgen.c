/* ddt_refgen.c: fixed-point reference generator (see ddt_refgen.h). */
#include "ddt_refgen.h"

#include "ddt_fixed.h"
#include "ddtrack_fixed_params.h"
#include "ddtrack_sin_table.h"

#define QUARTER (UINT32_C(1) << 30) /* binary angle of pi/2 */
#define TABLE_N (UINT32_C(1) << DDT_RG_TRIG_BITS)
#define SUB_SHIFT (30 - DDT_RG_TRIG_BITS) /* binary-angle bits below one table interval */
#define HALF_SUB (UINT32_C(1) << (SUB_SHIFT - 1))

typedef char ddt_check_sin_table[(sizeof ddt_sin_table / sizeof ddt_sin_table[0] == TABLE_N + 1u) ? 1 : -1];

/* sin and cos of b (refgen_fixed.sincos_fn op for op): the nearest node of b on the whole circle, its
 * sin s0 and cos c0 from the quarter-wave table, h = the offset from it in rad (Q1.30,
 * |h| <= pi / 2^(TRIG_BITS + 2)), then the third-order Taylor step
 *   sin = s0 + h (c0 - h/2 (s0 + h/3 c0)),  cos = c0 - h (s0 + h/2 (c0 - h/3 s0)),
 * the halving of h/2 done by the product's shift (rnd(h t >> (TRIG_FRAC + 1)), one rounding).
 * |sin|, |cos| <= 2^30 + 4 (codegen/scaling.py design_trig). */
/* Every intermediate of the Taylor step fits int32 (codegen/scaling.py design_trig proves |h| < 2^30 and
 * |t| < 2^31), so it is held in the register width: int32 on a 32-bit core, int64 on a 64-bit host (no
 * sign extensions, and the refgen step multiplies sin and cos as they come). TRIG_MUL(a, b, f) =
 * rnd(a b >> f), a one of r, h, h/3: on a 32-bit core written rnd((a 2^(32 - f)) b >> 32), the same value
 * (design_trig proves |a| 2^(32 - f) < 2^31), which is one SMMULR on a core with the DSP extension
 * (ddt_mulhi_round) instead of SMULL and a four-instruction int64 shift. */
#if defined(UINTPTR_MAX) && defined(UINT32_MAX) && (UINTPTR_MAX > UINT32_MAX)
typedef int64_t trig_t;
#define TRIG_MUL(a, b, f) ((trig_t)ddt_rshift_round((int64_t)(a) * (b), (f)))
#define TRIG_R_SCALE 0
#else
typedef int32_t trig_t;
#define TRIG_MUL(a, b, f) ddt_mulhi_round((a) * ((trig_t)1 << (32 - (f))), (b))
/* r is formed scaled by 2^(32 - H_SHIFT) from its unsigned bits (|r| 2^(32 - H_SHIFT) <= 2^(31 - TRIG_BITS)),
 * so h = rnd(r H >> H_SHIFT) is one TRIG_MUL at f = 32 (gcc would fold a scaling of r into H) */
#define TRIG_R_SCALE (32 - DDT_RG_TRIG_H_SHIFT)
#endif
typedef char ddt_check_trig_shifts[(DDT_RG_TRIG_FRAC + 1 <= 32 && DDT_RG_TRIG_H_SHIFT <= 32) ? 1 : -1];

/* Inlined into ddt_refgen_step at -Os too (DDT_INLINE: the call and the results through memory cost
 * about ten instructions of the step); the other callers share sincos_shared. */
DDT_INLINE void sincos_q(uint32_t b, trig_t *s, trig_t *c)
{
    uint32_t u = b + HALF_SUB; /* modulo 2^32 */
    uint32_t k = u >> SUB_SHIFT;
    trig_t r = (trig_t)((u & ((UINT32_C(1) << SUB_SHIFT) - 1u)) << TRIG_R_SCALE) - (trig_t)(HALF_SUB << TRIG_R_SCALE);
    uintptr_t j = (uintptr_t)(k & (TABLE_N - 1u));
    trig_t a = ddt_sin_table[j];
    trig_t bb = ddt_sin_table[(uintptr_t)TABLE_N - j];
    trig_t s0, c0, h, h3, t;
    /* The quadrant q = k >> TRIG_BITS by its two bits (q = 0: a, bb; 1: bb, -a; 2: -a, -bb; 3: -bb, a):
     * two tests on every path, where a four-way switch costs up to five compares and branches. */
    if ((k & TABLE_N) != 0u) {
        s0 = bb;
        c0 = -a;
    } else {
        s0 = a;
        c0 = bb;
    }
    if ((k & (TABLE_N << 1)) != 0u) {
        s0 = -s0;
        c0 = -c0;
    }
    h = TRIG_MUL(r, DDT_RG_TRIG_H, DDT_RG_TRIG_H_SHIFT + TRIG_R_SCALE);
    h3 = TRIG_MUL(h, DDT_RG_TRIG_THIRD, DDT_RG_TRIG_THIRD_SHIFT);
    t = s0 + TRIG_MUL(h3, c0, DDT_RG_TRIG_FRAC);
    t = c0 - TRIG_MUL(h, t, DDT_RG_TRIG_FRAC + 1);
    *s = s0 + TRIG_MUL(h, t, DDT_RG_TRIG_FRAC);
    t = c0 - TRIG_MUL(h3, s0, DDT_RG_TRIG_FRAC);
    t = s0 + TRIG_MUL(h, t, DDT_RG_TRIG_FRAC + 1);
    *c = c0 - TRIG_MUL(h, t, DDT_RG_TRIG_FRAC);
}

/* sin_bam, cos_bam, sincos_bam (the outer loop's): inlined at -O2 (each keeps only what it returns), one
 * shared copy at -Os (flash). */
static inline void sincos_shared(uint32_t b, int32_t *s, int32_t *c)
{
    trig_t st, ct;
    sincos_q(b, &st, &ct);
    *s = (int32_t)st;
    *c = (int32_t)ct;
}

int32_t ddt_sin_bam(uint32_t b)
{
    int32_t s, c;
    sincos_shared(b, &s, &c);
    return s;
}

int32_t ddt_cos_bam(uint32_t b)
{
    int32_t s, c;
    sincos_shared(b, &s, &c);
    return c;
}

void ddt_sincos_bam(uint32_t b, int32_t *s, int32_t *c)
{
    sincos_shared(b, s, c);
}

void ddt_refgen_reset(ddt_refgen_t *s)
{
    s->out.w_r = 0;
    s->out.w_l = 0;
}

void ddt_refgen_init(ddt_refgen_t *s)
{
    ddt_refgen_reset(s);
}

const ddt_wheel_ref_q_t *ddt_refgen_step(ddt_refgen_t *s, const ddt_pose_q_t *zd_now, const ddt_pose_q_t *zd_next)
{
    uint32_t th = zd_now->theta;
    int32_t dth = ddt_wrap_bam(zd_next->theta - th);
    int32_t rot = ddt_sat32(ddt_rshift_round((int64_t)DDT_RG_A_ROT * dth, DDT_RG_A_ROT_SHIFT));
    int32_t dx = ddt_sat32(ddt_rshift_round(zd_next->x - zd_now->x, DDT_RG_D_SHIFT));
    int32_t dy = ddt_sat32(ddt_rshift_round(zd_next->y - zd_now->y, DDT_RG_D_SHIFT));
    trig_t c, sn;
    int32_t disp, lin;
    sincos_q(th, &sn, &c);
    disp = ddt_sat32(ddt_rshift_round((int64_t)c * dx + (int64_t)sn * dy, DDT_RG_TRIG_FRAC));
    lin = ddt_sat32(ddt_rshift_round((int64_t)DDT_RG_A_LIN * disp, DDT_RG_A_LIN_SHIFT));
    s->out.w_r = ddt_add_sat(lin, rot);
    s->out.w_l = ddt_sub_sat(lin, rot);
    return &s->out;
}
