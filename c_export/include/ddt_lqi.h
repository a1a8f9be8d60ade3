/* ddt_lqi.h: LQR with an integral state per wheel (LQI), clamping anti-windup, fixed point;
 * firmware_py/lqi_fixed.py op for op.
 *
 *   e_w = sat32(w_d - w)                   e_i = sat32(rnd(I_PER_W w_d)) - I    (exact, not narrowed)
 *   acc = C_FF w_d + K0 e_w,r + K1 e_w,l + K2 e_i,r + K3 e_i,l + K4 s_r + K5 s_l   int64, frac DDT_LQI_ACC_FRAC
 *   u   = clamp(rnd(acc >> ACC_SHIFT), -U_MAX, U_MAX)                           volt format
 *   ds  = rnd(TS e_w >> TS_SHIFT)                                               int64, DDT_LQI_INTEG_FRAC
 *   s   = clamp(s + ds, -S_MAX, S_MAX), held while output i is clamped (sat = +-1) and
 *         sat * K_s * ds > 0 (a sign test: the integral would push further into the limit)
 *
 * The accumulator and the integral update cannot overflow int64 for any int32 inputs and any
 * int32 state, with |e_i| <= 2^31 + max|I_d| (proved by the design step); the state never leaves +-S_MAX after a reset.
 */
#ifndef DDT_LQI_H
#define DDT_LQI_H

#include "ddt_types.h"

typedef struct {
    int32_t s_r, s_l; /* integral states, DDT_LQI_INTEG_FRAC, |s| <= DDT_LQI_S_MAX */
    ddt_volt_q_t out; /* the last output (zero after reset) */
} ddt_lqi_t;

void ddt_lqi_init(ddt_lqi_t *s);
void ddt_lqi_reset(ddt_lqi_t *s);
/* One control period; returns &s->out (status DDT_STATUS_SATURATED if an output was clamped). */
const ddt_volt_q_t *ddt_lqi_step(ddt_lqi_t *s, const ddt_meas_q_t *m, const ddt_wheel_ref_q_t *r);

#endif /* DDT_LQI_H */
