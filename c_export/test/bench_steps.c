/* bench_steps.c: N steps of one controller on pseudo-random admissible inputs, for
 * instruction counts under valgrind --tool=callgrind --toggle-collect=<step function>
 * (`ddtrack bench`: the step alone, not this driver). Not firmware. Prints the sum of the
 * outputs (uint32, wrapping): hil/studies/bench_c.py feeds the same inputs to the emulated cores
 * and checks that sum. usage: bench_steps refgen|lqr|pid|flc_exact|flc_lut|lqi|outer|tracker_<kind> N
 * (tracker_<kind>: ddt_tracker_step with the outer loop on, kind lqr|pid|flc_exact|flc_lut|lqi) */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ddtrack.h"
#include "ddtrack_fixed_params.h"

static uint32_t lcg = 12345u;

static int32_t noise(int32_t amplitude) /* uniform in [-amplitude, amplitude) */
{
    lcg = lcg * 1664525u + 1013904223u;
    return (int32_t)((int64_t)(lcg >> 8) * 2 * amplitude / (1 << 24)) - amplitude;
}

int main(int argc, char **argv)
{
    static ddt_refgen_t rg;
    static ddt_lqr_t lqr;
    static ddt_pid_t pid;
    static ddt_flc_t flc;
    static ddt_lqi_t lqi;
    static ddt_pose_est_t est;
    static ddt_pose_law_t law;
    static ddt_tracker_t tr;
    static const char *const kinds[] = {"tracker_lqr", "tracker_pid", "tracker_flc_exact", "tracker_flc_lut",
                                        "tracker_lqi"};
    ddt_meas_q_t m;
    ddt_wheel_ref_q_t r;
    ddt_pose_q_t p0, p1;
    volatile uint32_t sink = 0;
    long n, k;
    int kind = -1;
    const char *unit;
    if (argc != 3)
        return 2;
    unit = argv[1];
    n = atol(argv[2]);
    ddt_refgen_init(&rg);
    ddt_lqr_init(&lqr);
    ddt_pid_init(&pid);
    ddt_flc_init(&flc);
    ddt_lqi_init(&lqi);
    ddt_pose_est_init(&est, DDT_OUT_ESTIMATOR_DEFAULT);
    ddt_pose_law_init(&law);
    for (k = 0; k < 5; k++)
        if (strcmp(unit, kinds[k]) == 0)
            kind = (int)k;
    if (kind >= 0)
        ddt_tracker_init(&tr, (uint8_t)kind, 1, DDT_OUT_ESTIMATOR_DEFAULT);
    p0.x = p0.y = 0;
    p0.theta = 0;
    for (k = 0; k < n; k++) {
        /* wheel speeds near 5 rad/s with 1 rad/s of noise, currents near 0.5 A */
        r.w_r = (int32_t)(5 << 21);
        r.w_l = (int32_t)(4 << 21);
        m.w_r = r.w_r + noise(1 << 21);
        m.w_l = r.w_l + noise(1 << 21);
        m.i_r = (1 << 21) + noise(1 << 22);
        m.i_l = (1 << 21) + noise(1 << 22);
        p1.x = p0.x + ((int64_t)1 << 48) + noise(1 << 20);
        p1.y = p0.y + noise(1 << 30);
        p1.theta = p0.theta + (uint32_t)(1 << 22);
        if (strcmp(unit, "refgen") == 0)
            sink += (uint32_t)ddt_refgen_step(&rg, &p0, &p1)->w_r;
        else if (strcmp(unit, "lqr") == 0)
            sink += (uint32_t)ddt_lqr_step(&lqr, &m, &r)->v_r;
        else if (strcmp(unit, "pid") == 0)
            sink += (uint32_t)ddt_pid_step(&pid, &m, &r)->v_r;
        else if (strcmp(unit, "flc_exact") == 0)
            sink += (uint32_t)ddt_flc_step_exact(&flc, &m, &r)->v_r;
        else if (strcmp(unit, "flc_lut") == 0)
            sink += (uint32_t)ddt_flc_step_lut(&flc, &m, &r)->v_r;
        else if (strcmp(unit, "lqi") == 0)
            sink += (uint32_t)ddt_lqi_step(&lqi, &m, &r)->v_r;
        else if (strcmp(unit, "outer") == 0)
            sink += (uint32_t)ddt_pose_law_step(&law, &r, &p0, ddt_pose_est_step(&est, &m, 0))->w_r;
        else if (kind >= 0)
            sink += (uint32_t)ddt_tracker_step(&tr, &m, 0, &p0, &p1)->v_r;
        else
            return 2;
        p0 = p1;
    }
    printf("%lu\n", (unsigned long)sink);
    return 0;
}
