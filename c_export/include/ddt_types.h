/* ddt_types.h: the integer signal records of the fixed-point firmware (caller-owned).
 *
 * Units are the Q formats of generated/ddtrack_fixed_params.h: speeds in DDT_Q_SPEED_FRAC,
 * currents in DDT_Q_CURRENT_FRAC, volts in DDT_Q_VOLT_FRAC, positions in DDT_Q_POSITION_FRAC
 * (int64, |x| <= DDT_RG_POS_LIMIT), headings as 32-bit binary angles (2^32 = one turn).
 * Mirrors firmware_py/signals.py (MeasurementQ, WheelRefQ, PoseQ, VoltagesQ).
 */
#ifndef DDT_TYPES_H
#define DDT_TYPES_H

#include <stdint.h>

enum {
    DDT_STATUS_OK = 0,
    DDT_STATUS_SATURATED = 1, /* at least one output was clamped this step */
    DDT_STATUS_FAULT = 2      /* safe state: outputs forced to zero */
};

typedef struct {
    int32_t w_r, w_l; /* measured wheel speeds, speed format */
    int32_t i_r, i_l; /* measured motor currents, current format */
} ddt_meas_q_t;

typedef struct {
    int32_t w_r, w_l; /* desired wheel speeds, speed format */
} ddt_wheel_ref_q_t;

typedef struct {
    int64_t x, y;   /* position format, |x|, |y| <= DDT_RG_POS_LIMIT */
    uint32_t theta; /* binary angle */
} ddt_pose_q_t;

typedef struct {
    int32_t v_r, v_l; /* motor voltages, volt format */
    uint8_t status;   /* DDT_STATUS_* */
} ddt_volt_q_t;

#endif /* DDT_TYPES_H */
