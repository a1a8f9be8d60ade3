/* ddt_tracker.h: the firmware's top level for one robot, firmware_py/tracker.py op for op.
 *
 * One call per control period: the reference generator turns Z_d(k), Z_d(k+1) into wheel speeds;
 * with the outer loop, the pose estimate (odometry, plus the external fix if the estimator uses
 * it) and the Kanayama-type law correct them towards Z_d(k); the wheel-speed controller chosen at
 * init turns them and the measurement into voltages. It links every controller: an MCU build that
 * needs one only can call the modules directly (docs/c_export.md).
 */
#ifndef DDT_TRACKER_H
#define DDT_TRACKER_H

#include "ddt_flc.h"
#include "ddt_lqg.h"
#include "ddt_lqi.h"
#include "ddt_lqr.h"
#include "ddt_outer.h"
#include "ddt_pid.h"
#include "ddt_refgen.h"
#include "ddt_types.h"

enum {
    DDT_CTL_LQR = 0,
    DDT_CTL_PID = 1,
    DDT_CTL_FLC_EXACT = 2,
    DDT_CTL_FLC_LUT = 3,
    DDT_CTL_LQI = 4,
    DDT_CTL_LQG = 5,
    DDT_CTL_LQGI = 6,
    DDT_CTL_INVALID = 255 /* init got an unknown kind: every step answers zero volts, status FAULT */
};

typedef struct {
    uint8_t kind;  /* DDT_CTL_* */
    uint8_t outer; /* 1: the pose-tracking outer loop runs between the reference generator and the controller */
    ddt_refgen_t refgen;
    union {
        ddt_lqr_t lqr;
        ddt_pid_t pid;
        ddt_flc_t flc;
        ddt_lqi_t lqi;
        ddt_lqg_t lqg; /* lqg and lqgi */
    } ctl;
    ddt_pose_est_t est;
    ddt_pose_law_t law;
    ddt_volt_q_t fault_out; /* the output of an invalid tracker */
} ddt_tracker_t;

/* kind: DDT_CTL_*; outer: 0 or 1; estimator: DDT_ESTIMATOR_ODOMETRY / _EXTERNAL (outer loop only). */
void ddt_tracker_init(ddt_tracker_t *s, uint8_t kind, uint8_t outer, uint8_t estimator);
/* Zero every state; the pose estimate starts at the origin. */
void ddt_tracker_reset(ddt_tracker_t *s);
/* The known start pose of the estimate (no effect without the outer loop). */
void ddt_tracker_set_pose(ddt_tracker_t *s, const ddt_pose_q_t *start);
/* One control period. `fix`: the external pose fix of this sample, or NULL (used only by the external
 * estimator). Returns the controller's output record. */
const ddt_volt_q_t *ddt_tracker_step(ddt_tracker_t *s, const ddt_meas_q_t *m, const ddt_pose_q_t *fix,
                                     const ddt_pose_q_t *zd_now, const ddt_pose_q_t *zd_next);
/* The wheel-speed reference the controller got in the last step (after the outer loop, if any). */
const ddt_wheel_ref_q_t *ddt_tracker_ref(const ddt_tracker_t *s);

#endif /* DDT_TRACKER_H */
