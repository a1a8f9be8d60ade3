/* ddt_lqr.h: discrete LQR wheel-speed controller with steady-state feedforward, fixed point;
 * firmware_py/lqr_fixed.py op for op.
 *
 *   e_w = sat32(w_d - w)                   e_i = sat32(rnd(I_PER_W w_d)) - I    (exact, not narrowed)
 *   acc = C_FF w_d + K0 e_w,r + K1 e_w,l + K2 e_i,r + K3 e_i,l     int64, frac DDT_LQR_ACC_FRAC
 *   u   = clamp(rnd(acc >> ACC_SHIFT), -U_MAX, U_MAX)             volt format
 *
 * The accumulator cannot overflow int64 for any int32 inputs, with |e_i| <= 2^31 + max|I_d|
 * (proved by the design step).
 * Memoryless: the state is the last output only.
 */
#ifndef DDT_LQR_H
#define DDT_LQR_H

#include "ddt_types.h"

typedef struct {
    ddt_volt_q_t out; /* the last output (zero after reset) */
} ddt_lqr_t;

void ddt_lqr_init(ddt_lqr_t *s);
void ddt_lqr_reset(ddt_lqr_t *s);
/* One control period; returns &s->out (status DDT_STATUS_SATURATED if an output was clamped). */
const ddt_volt_q_t *ddt_lqr_step(ddt_lqr_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r);

#endif /* DDT_LQR_H */
