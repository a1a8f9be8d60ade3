/* ddt_refgen.c: fixed-point reference generator (see ddt_refgen.h). */
#include "ddt_refgen.h"

#include "ddt_fixed.h"
#include "ddtrack_fixed_params.h"
#include "ddtrack_sin_table.h"

#define QUARTER (UINT32_C(1) << 30) /* binary angle of pi/2 */
#define TABLE_N (UINT32_C(1) << DDT_RG_TRIG_BITS)
#define SUB_SHIFT (30 - DDT_RG_TRIG_BITS) /* binary-angle bits below one table interval */

typedef char ddt_check_sin_table[(sizeof ddt_sin_table / sizeof ddt_sin_table[0] == TABLE_N + 1u) ? 1 : -1];

int32_t ddt_sin_bam(uint32_t b)
{
    uint32_t quad = b >> 30;
    uint32_t r = b & (QUARTER - 1u);
    uint32_t idx;
    int32_t v;
    if (quad & 1u) {
        r = QUARTER - r;
    }
    idx = r >> SUB_SHIFT;
    if (idx >= TABLE_N) {
        v = ddt_sin_table[TABLE_N];
    } else {
        int32_t lo = ddt_sin_table[idx];
        int64_t frac = (int64_t)(r & ((UINT32_C(1) << SUB_SHIFT) - 1u));
        v = (int32_t)(lo + ddt_rshift_round(((int64_t)ddt_sin_table[idx + 1u] - lo) * frac, SUB_SHIFT));
    }
    return (quad & 2u) ? -v : v;
}

int32_t ddt_cos_bam(uint32_t b)
{
    return ddt_sin_bam(b + QUARTER); /* uint32 arithmetic: modulo 2^32 */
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
    int32_t dx = ddt_sat32(ddt_rshift_round(zd_next->x - zd_now->x, DDT_RG_D_SHIFT));
    int32_t dy = ddt_sat32(ddt_rshift_round(zd_next->y - zd_now->y, DDT_RG_D_SHIFT));
    int32_t c = ddt_cos_bam(zd_now->theta);
    int32_t sn = ddt_sin_bam(zd_now->theta);
    int32_t disp = ddt_sat32(ddt_rshift_round((int64_t)c * dx + (int64_t)sn * dy, DDT_RG_TRIG_FRAC));
    int32_t lin = ddt_sat32(ddt_rshift_round((int64_t)DDT_RG_A_LIN * disp, DDT_RG_A_LIN_SHIFT));
    int32_t dth = ddt_wrap_bam(zd_next->theta - zd_now->theta);
    int32_t rot = ddt_sat32(ddt_rshift_round((int64_t)DDT_RG_A_ROT * dth, DDT_RG_A_ROT_SHIFT));
    s->out.w_r = ddt_add_sat(lin, rot);
    s->out.w_l = ddt_sub_sat(lin, rot);
    return &s->out;
}
