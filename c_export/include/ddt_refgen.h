/* ddt_refgen.h: wheel-speed reference from consecutive desired poses (paper eq. 5-7),
 * fixed point; firmware_py/refgen_fixed.py op for op.
 *
 *   dx  = sat32(rnd((x(k+1) - x(k)) >> D_SHIFT)), dy likewise    (int64 positions)
 *   s   = sat32(rnd((cos th dx + sin th dy) >> TRIG_FRAC))      int64 accumulator
 *   lin = sat32(rnd(A_LIN s)),  rot = sat32(rnd(A_ROT dth))     dth: modular angle difference
 *   w_r = sat32(lin + rot),     w_l = sat32(lin - rot)
 *
 * sin/cos: the nearest node of a quarter-wave table (generated/ddtrack_sin_table.h), then a
 * third-order Taylor step from it (the table gives the node's sin and cos both).
 * Contract: |x|, |y| <= DDT_RG_POS_LIMIT (quantize_pos saturates there); outputs saturate.
 */
#ifndef DDT_REFGEN_H
#define DDT_REFGEN_H

#include "ddt_types.h"

typedef struct {
    ddt_wheel_ref_q_t out; /* the last reference (zero after reset) */
} ddt_refgen_t;

void ddt_refgen_init(ddt_refgen_t *s);
void ddt_refgen_reset(ddt_refgen_t *s);
/* Desired poses Z_d(k), Z_d(k+1) -> desired wheel speeds; returns &s->out. */
const ddt_wheel_ref_q_t *ddt_refgen_step(ddt_refgen_t *s, const ddt_pose_q_t *zd_now, const ddt_pose_q_t *zd_next);

/* sin / cos of a binary angle, Q1.30 (DDT_RG_TRIG_FRAC); ddt_sincos_bam gives both (same bits). */
int32_t ddt_sin_bam(uint32_t b);
int32_t ddt_cos_bam(uint32_t b);
void ddt_sincos_bam(uint32_t b, int32_t *s, int32_t *c);

#endif /* DDT_REFGEN_H */
