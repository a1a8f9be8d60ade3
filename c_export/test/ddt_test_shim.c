/* ddt_test_shim.c: test-only exports for the host library the Python tests load (ctypes).
 * Not part of the firmware: the inline helpers of ddt_fixed.h as functions, the struct
 * layouts, and two deliberate faults that prove the sanitizers are active. */
#include <stddef.h>

#include "ddt_fixed.h"
#include "ddtrack.h"

int32_t ddt_test_sat32(int64_t x) { return ddt_sat32(x); }
int64_t ddt_test_rshift_round(int64_t x, int s) { return ddt_rshift_round(x, s); }
int32_t ddt_test_mul_shift(int32_t a, int32_t b, int s) { return ddt_mul_shift(a, b, s); }
int64_t ddt_test_div_nearest(int64_t n, int64_t d) { return ddt_div_nearest(n, d); }
int32_t ddt_test_wrap_bam(uint32_t b) { return ddt_wrap_bam(b); }
int64_t ddt_test_lshift(int64_t x, int s) { return ddt_lshift(x, s); }
int32_t ddt_test_add_sat(int32_t a, int32_t b) { return ddt_add_sat(a, b); }
int32_t ddt_test_sub_sat(int32_t a, int32_t b) { return ddt_sub_sat(a, b); }
int64_t ddt_test_clamp64(int64_t x, int64_t lo, int64_t hi, uint8_t *clamped) { return ddt_clamp64(x, lo, hi, clamped); }

/* sizeof and offsetof of every record, in one table the bindings compare with ctypes. */
size_t ddt_test_layout(int i)
{
    static const size_t table[] = {
        sizeof(ddt_meas_q_t), sizeof(ddt_wheel_ref_q_t), sizeof(ddt_pose_q_t), offsetof(ddt_pose_q_t, theta),
        sizeof(ddt_volt_q_t), offsetof(ddt_volt_q_t, status),
        sizeof(ddt_refgen_t), sizeof(ddt_lqr_t),
        sizeof(ddt_pid_wheel_t), sizeof(ddt_pid_t), offsetof(ddt_pid_t, left), offsetof(ddt_pid_t, out),
        sizeof(ddt_flc_wheel_t), sizeof(ddt_flc_t), offsetof(ddt_flc_t, left), offsetof(ddt_flc_t, out),
        sizeof(ddt_lqi_t), offsetof(ddt_lqi_t, s_l), offsetof(ddt_lqi_t, out),
        sizeof(ddt_pose_est_t), offsetof(ddt_pose_est_t, w_r_prev), offsetof(ddt_pose_est_t, primed),
        offsetof(ddt_pose_est_t, external), sizeof(ddt_pose_law_t), offsetof(ddt_pose_law_t, e_x),
        offsetof(ddt_pose_law_t, limited),
        sizeof(ddt_tracker_t), offsetof(ddt_tracker_t, refgen), offsetof(ddt_tracker_t, ctl),
        offsetof(ddt_tracker_t, est), offsetof(ddt_tracker_t, law), offsetof(ddt_tracker_t, fault_out),
    };
    return (i >= 0 && (size_t)i < sizeof table / sizeof table[0]) ? table[i] : 0;
}

/* Deliberate faults (called in a subprocess by the tests): signed overflow for UBSan,
 * an out-of-bounds read for ASan. `volatile` keeps the compiler from folding them. */
int32_t ddt_test_fault_overflow(int32_t a)
{
    volatile int32_t b = a;
    return b + INT32_MAX;
}

static int32_t fault_buf[4] = {1, 2, 3, 4};
int32_t *volatile ddt_test_fault_ptr = fault_buf; /* loaded through volatile: UBSan cannot size it, ASan can */

int32_t ddt_test_fault_oob(int i)
{
    int32_t *p = ddt_test_fault_ptr;
    return p[i];
}
