/* ddt_pid.h: discrete PID per wheel (Simulink parallel form, forward-Euler integrator and
 * derivative filter, clamping anti-windup), fixed point; firmware_py/pid_fixed.py op for op.
 *
 *   x     = sat32(rnd(KD e))                  dx = sat32(x - F)                 filt format
 *   acc   = KP e + I 2^INTEG_LSHIFT + N dx    int64, frac DDT_PID_ACC_FRAC
 *   u_raw = rnd(acc >> ACC_SHIFT)             u = clamp(u_raw, U_MIN, U_MAX)    volt format
 *   di    = sat32(rnd(KI_TS e))               I = sat32(I + di), unless u was clamped and di
 *                                             pushes further into the limit (anti-windup)
 *   F     = sat32(F + sat32(rnd(N_TS dx)))
 *
 * The accumulator cannot overflow int64 for any int32 inputs (proved by the design step);
 * the states saturate at int32, which admissible inputs never reach.
 */
#ifndef DDT_PID_H
#define DDT_PID_H

#include <stdbool.h>

#include "ddt_types.h"

typedef struct {
    int32_t integ;  /* integrator I, DDT_PID_INTEG_FRAC */
    int32_t filt;   /* derivative-filter state F (tracks KD e), DDT_PID_FILT_FRAC */
    bool saturated; /* the last output was clamped */
} ddt_pid_wheel_t;

typedef struct {
    ddt_pid_wheel_t right, left;
    ddt_volt_q_t out; /* the last output (zero after reset) */
} ddt_pid_t;

void ddt_pid_init(ddt_pid_t *s);
void ddt_pid_reset(ddt_pid_t *s);
/* One control period on e = w_d - w per wheel; returns &s->out. */
const ddt_volt_q_t *ddt_pid_step(ddt_pid_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r);

/* One wheel: speed error (speed format) -> voltage (volt format). */
int32_t ddt_pid_wheel_step(ddt_pid_wheel_t *w, int32_t e);

#endif /* DDT_PID_H */
