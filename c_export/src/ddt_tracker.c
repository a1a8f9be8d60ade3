/* ddt_tracker.c: the firmware's top level (see ddt_tracker.h). */
#include "ddt_tracker.h"

void ddt_tracker_init(ddt_tracker_t *s, uint8_t kind, uint8_t outer, uint8_t estimator)
{
    s->kind = kind <= DDT_CTL_LQGI ? kind : (uint8_t)DDT_CTL_INVALID;
    s->outer = outer ? 1u : 0u;
    ddt_pose_est_init(&s->est, estimator);
    ddt_tracker_reset(s);
}

void ddt_tracker_reset(ddt_tracker_t *s)
{
    ddt_refgen_reset(&s->refgen);
    switch (s->kind) {
    case DDT_CTL_LQR:
        ddt_lqr_reset(&s->ctl.lqr);
        break;
    case DDT_CTL_PID:
        ddt_pid_reset(&s->ctl.pid);
        break;
    case DDT_CTL_FLC_EXACT:
    case DDT_CTL_FLC_LUT:
        ddt_flc_reset(&s->ctl.flc);
        break;
    case DDT_CTL_LQI:
        ddt_lqi_reset(&s->ctl.lqi);
        break;
    case DDT_CTL_LQG:
    case DDT_CTL_LQGI:
        ddt_lqg_reset(&s->ctl.lqg);
        break;
    default:
        break;
    }
    ddt_pose_est_reset(&s->est, 0);
    ddt_pose_law_reset(&s->law);
    s->fault_out.v_r = 0;
    s->fault_out.v_l = 0;
    s->fault_out.status = DDT_STATUS_FAULT;
}

void ddt_tracker_set_pose(ddt_tracker_t *s, const ddt_pose_q_t *start)
{
    if (s->outer)
        ddt_pose_est_reset(&s->est, start);
}

const ddt_volt_q_t *ddt_tracker_step(ddt_tracker_t *s, const ddt_meas_q_t *m, const ddt_pose_q_t *fix,
                                     const ddt_pose_q_t *zd_now, const ddt_pose_q_t *zd_next)
{
    const ddt_wheel_ref_q_t *r = ddt_refgen_step(&s->refgen, zd_now, zd_next);
    if (s->outer)
        r = ddt_pose_law_step(&s->law, r, zd_now, ddt_pose_est_step(&s->est, m, fix));
    switch (s->kind) {
    case DDT_CTL_LQR:
        return ddt_lqr_step(&s->ctl.lqr, m, r);
    case DDT_CTL_PID:
        return ddt_pid_step(&s->ctl.pid, m, r);
    case DDT_CTL_FLC_EXACT:
        return ddt_flc_step_exact(&s->ctl.flc, m, r);
    case DDT_CTL_FLC_LUT:
        return ddt_flc_step_lut(&s->ctl.flc, m, r);
    case DDT_CTL_LQI:
        return ddt_lqi_step(&s->ctl.lqi, m, r);
    case DDT_CTL_LQG:
        return ddt_lqg_step(&s->ctl.lqg, m, r);
    case DDT_CTL_LQGI:
        return ddt_lqgi_step(&s->ctl.lqg, m, r);
    default:
        return &s->fault_out;
    }
}

const ddt_wheel_ref_q_t *ddt_tracker_ref(const ddt_tracker_t *s)
{
    return s->outer ? &s->law.out : &s->refgen.out;
}
