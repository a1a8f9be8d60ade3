/* size_main.c: a minimal bare-metal program per controller, linked with --gc-sections and
 * no C library (-nostdlib, libgcc only) to measure what each controller costs and to prove
 * what it needs. Select with -DDDT_SIZE_<WHAT>: NONE (the baseline), REFGEN, LQR, PID,
 * FLC_EXACT, FLC_LUT, LQI, OUTER (pose estimator + law), TRACKER (ddt_tracker: all of them behind
 * one call, the controller chosen at run time), ALL. Inputs and outputs are volatile so nothing is folded away.
 * DDT_SIZE_FLOAT_PROBE adds one float operation: the test that proves `make check-symbols`
 * catches floating point (it must then fail). */
#include "ddtrack.h"
#include "ddtrack_fixed_params.h"

volatile ddt_meas_q_t g_meas;
volatile ddt_wheel_ref_q_t g_ref;
volatile ddt_pose_q_t g_pose[2];
volatile uint32_t g_sink;
#if defined(DDT_SIZE_FLOAT_PROBE)
volatile float g_gain;
#endif

#if defined(DDT_SIZE_REFGEN) || defined(DDT_SIZE_ALL)
static ddt_refgen_t refgen;
#endif
#if defined(DDT_SIZE_LQR) || defined(DDT_SIZE_ALL)
static ddt_lqr_t lqr;
#endif
#if defined(DDT_SIZE_PID) || defined(DDT_SIZE_ALL)
static ddt_pid_t pid;
#endif
#if defined(DDT_SIZE_FLC_EXACT) || defined(DDT_SIZE_FLC_LUT) || defined(DDT_SIZE_ALL)
static ddt_flc_t flc;
#endif
#if defined(DDT_SIZE_LQI) || defined(DDT_SIZE_ALL)
static ddt_lqi_t lqi;
#endif
#if defined(DDT_SIZE_OUTER) || defined(DDT_SIZE_ALL)
static ddt_pose_est_t pose_est;
static ddt_pose_law_t pose_law;
#endif
#if defined(DDT_SIZE_TRACKER)
static ddt_tracker_t tracker;
#endif

void _start(void);

void _start(void)
{
#if defined(DDT_SIZE_REFGEN) || defined(DDT_SIZE_ALL)
    ddt_refgen_init(&refgen);
#endif
#if defined(DDT_SIZE_LQR) || defined(DDT_SIZE_ALL)
    ddt_lqr_init(&lqr);
#endif
#if defined(DDT_SIZE_PID) || defined(DDT_SIZE_ALL)
    ddt_pid_init(&pid);
#endif
#if defined(DDT_SIZE_FLC_EXACT) || defined(DDT_SIZE_FLC_LUT) || defined(DDT_SIZE_ALL)
    ddt_flc_init(&flc);
#endif
#if defined(DDT_SIZE_LQI) || defined(DDT_SIZE_ALL)
    ddt_lqi_init(&lqi);
#endif
#if defined(DDT_SIZE_OUTER) || defined(DDT_SIZE_ALL)
    ddt_pose_est_init(&pose_est, DDT_OUT_ESTIMATOR_DEFAULT);
    ddt_pose_law_init(&pose_law);
#endif
#if defined(DDT_SIZE_TRACKER)
    ddt_tracker_init(&tracker, (uint8_t)(g_sink & 7u), (uint8_t)(g_sink >> 3 & 1u), DDT_OUT_ESTIMATOR_DEFAULT);
#endif
    for (;;) {
        ddt_meas_q_t m;
        ddt_wheel_ref_q_t r;
        ddt_pose_q_t p0, p1;
        uint32_t acc = 0;
        m.w_r = g_meas.w_r;
        m.w_l = g_meas.w_l;
        m.i_r = g_meas.i_r;
        m.i_l = g_meas.i_l;
        r.w_r = g_ref.w_r;
        r.w_l = g_ref.w_l;
        p0.x = g_pose[0].x;
        p0.y = g_pose[0].y;
        p0.theta = g_pose[0].theta;
        p1.x = g_pose[1].x;
        p1.y = g_pose[1].y;
        p1.theta = g_pose[1].theta;
#if defined(DDT_SIZE_REFGEN) || defined(DDT_SIZE_ALL)
        acc += (uint32_t)ddt_refgen_step(&refgen, &p0, &p1)->w_r;
#endif
#if defined(DDT_SIZE_LQR) || defined(DDT_SIZE_ALL)
        acc += (uint32_t)ddt_lqr_step(&lqr, &m, &r)->v_r;
#endif
#if defined(DDT_SIZE_PID) || defined(DDT_SIZE_ALL)
        acc += (uint32_t)ddt_pid_step(&pid, &m, &r)->v_r;
#endif
#if defined(DDT_SIZE_FLC_EXACT) || defined(DDT_SIZE_ALL)
        acc += (uint32_t)ddt_flc_step_exact(&flc, &m, &r)->v_r;
#endif
#if defined(DDT_SIZE_FLC_LUT) || defined(DDT_SIZE_ALL)
        acc += (uint32_t)ddt_flc_step_lut(&flc, &m, &r)->v_r;
#endif
#if defined(DDT_SIZE_LQI) || defined(DDT_SIZE_ALL)
        acc += (uint32_t)ddt_lqi_step(&lqi, &m, &r)->v_r;
#endif
#if defined(DDT_SIZE_OUTER) || defined(DDT_SIZE_ALL)
        acc += (uint32_t)ddt_pose_law_step(&pose_law, &r, &p0, ddt_pose_est_step(&pose_est, &m, (g_sink & 1u) ? &p1 : 0))->w_r;
#endif
#if defined(DDT_SIZE_TRACKER)
        acc += (uint32_t)ddt_tracker_step(&tracker, &m, (g_sink & 1u) ? &p1 : 0, &p0, &p1)->v_r;
#endif
#if defined(DDT_SIZE_FLOAT_PROBE)
        acc += (uint32_t)(g_gain * (float)m.w_l);
#endif
        g_sink = acc + p0.theta + (uint32_t)m.w_r + (uint32_t)r.w_l + (uint32_t)p1.y; /* keeps the inputs alive */
    }
}
