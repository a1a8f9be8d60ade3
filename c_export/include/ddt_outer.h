/* ddt_outer.h: pose-tracking outer loop, fixed point; firmware_py/outer_fixed.py op for op.
 *
 * Pose estimator (odometry from the measured wheel speeds, optionally fused with an external
 * pose fix), per period, on the sums of the last two samples (int64):
 *   ds  = sat32(rnd(K_DS sum4)),  dth = clamp(rnd(K_TH diff4), +-DTH_MAX)      (binary angle)
 *   sinc(h) = 1 - h^2/6 (1 - h^2/20), h = dth/2: the series only (|h| <= 0.1 by the clamp)
 *   x += rnd(ds sinc cos(th + h)), y += ... sin(...)   int64, clamped to +-DDT_RG_POS_LIMIT
 *   th += dth (modulo 2^32)
 *   external fix: the first is adopted, later ones blend: x += rnd(L_XY (x_f - x)),
 *   th += rnd(L_TH wrap(th_f - th))
 * Law (Kanayama type), in wheel-speed units u = v / r, q = (d / 2r) omega:
 *   e_x, e_y: robot-frame errors (four multiply-accumulates), e_th = wrap(th_d - th)
 *   du = clamp(KX e_x, +-DU_MAX),  dq = clamp(KY sat32(u_d e_y) + KTH sin e_th, +-DQ_MAX)
 *   t_r,l = sat32(u_d cos e_th + du +- (q_d + dq))
 *   slew: both wheel changes scaled by one factor DW_MAX / max|d| (one division) if above DW_MAX
 * No floating point; the state structs are created once by the caller.
 */
#ifndef DDT_OUTER_H
#define DDT_OUTER_H

#include "ddt_types.h"

enum {
    DDT_ESTIMATOR_ODOMETRY = 0, /* dead reckoning from the measured wheel speeds */
    DDT_ESTIMATOR_EXTERNAL = 1  /* odometry corrected by an external pose fix */
};

typedef struct {
    ddt_pose_q_t pose;        /* the estimate */
    int32_t w_r_prev, w_l_prev; /* the last wheel-speed sample */
    uint8_t primed;           /* a sample has been seen since reset */
    uint8_t has_fix;          /* an external fix has been adopted since reset */
    uint8_t external;         /* DDT_ESTIMATOR_EXTERNAL: use the fixes passed to step */
} ddt_pose_est_t;

typedef struct {
    ddt_wheel_ref_q_t out; /* the last corrected wheel-speed reference (zero after reset) */
    int32_t e_x, e_y;      /* robot-frame position errors of the last step, DDT_OUT_E_FRAC */
    int32_t e_th;          /* heading error of the last step, binary angle (signed) */
    uint8_t limited;       /* a clamp or the slew limit acted in the last step */
} ddt_pose_law_t;

/* estimator: DDT_ESTIMATOR_ODOMETRY or DDT_ESTIMATOR_EXTERNAL (the design's is DDT_OUT_ESTIMATOR_DEFAULT). */
void ddt_pose_est_init(ddt_pose_est_t *s, uint8_t estimator);
/* Start from `start` (NULL: the origin, heading 0); forgets the last sample and any fix. */
void ddt_pose_est_reset(ddt_pose_est_t *s, const ddt_pose_q_t *start);
/* One period: the measured wheel speeds of m (currents unused), `fix` an external pose fix or
 * NULL (none this period; ignored by the odometry estimator). Returns &s->pose. */
const ddt_pose_q_t *ddt_pose_est_step(ddt_pose_est_t *s, const ddt_meas_q_t *m, const ddt_pose_q_t *fix);

void ddt_pose_law_init(ddt_pose_law_t *s);
void ddt_pose_law_reset(ddt_pose_law_t *s);
/* Feedforward wheel speeds (the reference generator's), desired pose Z_d(k) and the estimate ->
 * corrected wheel-speed reference; returns &s->out. */
const ddt_wheel_ref_q_t *ddt_pose_law_step(ddt_pose_law_t *s, const ddt_wheel_ref_q_t *ff, const ddt_pose_q_t *zd,
                                           const ddt_pose_q_t *est);

#endif /* DDT_OUTER_H */
