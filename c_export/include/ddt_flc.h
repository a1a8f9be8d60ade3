/* ddt_flc.h: Mamdani fuzzy wheel-speed controller (paper section V, Table I), fixed point;
 * firmware_py/flc_fixed.py op for op. Two evaluations of the same rule base:
 *
 * exact: position on the term axis pos = clamp(rnd(sat32(x + OFF) SCALE >> SHIFT), 0, 6 ONE),
 *        term index = integer part, membership = fraction; MIN/MAX inference; centroid on the
 *        DDT_FLC_RESOLUTION output samples, num and den exact in int64, then the one division
 *        out = div_nearest(num OUT_SCALE, den 2^OUT_SCALE_FRAC).
 * lut:   the control surface at the LUT nodes (generated/ddtrack_flc_tables.h), bilinear
 *        interpolation with three Nearest rounding shifts.
 *
 * Then, per wheel, V(k) = clamp(V(k-1) + out) (DDT_FLC_INCREMENTAL) or clamp(out).
 * Link only the path you call: they are separate functions (with --gc-sections the
 * other path's code and tables are dropped).
 */
#ifndef DDT_FLC_H
#define DDT_FLC_H

#include <stdbool.h>

#include "ddt_types.h"

typedef struct {
    int32_t e_prev; /* last speed error, speed format */
    int32_t u_prev; /* last output V(k-1), volt format */
    bool saturated; /* the last output was clamped */
} ddt_flc_wheel_t;

typedef struct {
    ddt_flc_wheel_t right, left;
    ddt_volt_q_t out; /* the last output (zero after reset) */
} ddt_flc_t;

void ddt_flc_init(ddt_flc_t *s);
void ddt_flc_reset(ddt_flc_t *s);
/* One control period, exact Mamdani evaluation; returns &s->out. */
const ddt_volt_q_t *ddt_flc_step_exact(ddt_flc_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r);
/* One control period, control-surface LUT; returns &s->out. */
const ddt_volt_q_t *ddt_flc_step_lut(ddt_flc_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r);

/* The rule base's crisp output for (E, dE), speed format in, volt format out (stateless). */
int32_t ddt_flc_infer_exact(int32_t e, int32_t de);
int32_t ddt_flc_infer_lut(int32_t e, int32_t de);

#endif /* DDT_FLC_H */
