/* ddt_lqg.h: LQG wheel-speed controllers, fixed point; firmware_py/lqg_fixed.py op for op.
 *
 * Per wheel a steady-state Kalman filter on the motor, x = [w^, I^, tau^] (speed, current and
 * torque formats), driven by the voltage this controller applied last period (its own clamped
 * output) and corrected by the measured speed and current, one int64 accumulator per state row:
 *
 *   x_j = sat32(rnd((E_j0 w^ + E_j1 I^ + E_j2 tau^ + E_j3 u + E_j4 w_meas + E_j5 I_meas) >> EST_SHIFT_j))
 *
 * then the LQR (ddt_lqg_step) or the LQI (ddt_lqgi_step) on the estimate:
 *
 *   e_w = sat32(w_d - w^)      I_d = sat32(rnd((I_PER_W w_d + I_PER_TAU tau^) >> ID_SHIFT))   e_i = sat32(I_d - I^)
 *   acc = C_FF w_d + C_TAU tau^ + K [e_w,r, e_w,l, e_i,r, e_i,l (, s_r, s_l)]     int64
 *   u   = clamp(rnd(acc >> ACC_SHIFT), -U_MAX, U_MAX)
 *   LQI: s = clamp(s + rnd(TS e_w >> TS_SHIFT), +-S_MAX) unless the clamping anti-windup holds it
 *
 * No accumulator can overflow int64 for any int32 inputs and any int32 state (codegen/scaling.py).
 */
#ifndef DDT_LQG_H
#define DDT_LQG_H

#include "ddt_types.h"

typedef struct {
    int32_t w_r, i_r, t_r; /* right wheel's estimate: speed, current, load-torque formats */
    int32_t w_l, i_l, t_l;
    int32_t s_r, s_l;      /* integral states (ddt_lqgi_step only; DDT_LQGI_INTEG_FRAC) */
    ddt_volt_q_t out;      /* the last output: the voltage the estimator's next step assumes applied */
} ddt_lqg_t;

void ddt_lqg_init(ddt_lqg_t *s);
void ddt_lqg_reset(ddt_lqg_t *s);
/* One control period of the LQR on the estimate; returns &s->out. */
const ddt_volt_q_t *ddt_lqg_step(ddt_lqg_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r);
/* One control period of the LQI on the estimate; returns &s->out. */
const ddt_volt_q_t *ddt_lqgi_step(ddt_lqg_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r);

#endif /* DDT_LQG_H */
