"""The same closed loop written the python-control and the scipy way: the benchmark's peers and cross-checks.

Three peers, each sharing no code with `ddtrack.hil.sim.loop`, the plant or `firmware_py`, so agreement
with them is a real check:

- `nlsys_loop`: the fair python-control peer, what a user who cares about speed writes. The whole
  loop (reference generator, controller, plant with RK4, 10 sub-steps of 1 ms under ZOH) is ONE
  discrete `nlsys` whose update works on plain floats (the state vector turned into a list once per
  step, RK4 unrolled on scalars), run by `input_output_response`; exogenous inputs: the desired poses
  Z_d(k), Z_d(k+1) and the measurement noise.
- `ivp_loop`: the fair scipy peer: the same controller code per period, the plant integrated over each
  period by `solve_ivp` (RK45, rtol 1e-8, atol 1e-10) on the continuous model under ZOH.
- `closed_loop`: the block-diagram peer (the benchmark's peer before issue 16): plant and controller
  as two `nlsys` blocks joined by `interconnect`, the plant's RK4 on numpy 7-vectors, the wheel-speed
  reference an input. Kept as a labelled third row; it is slow for reasons of style (a new numpy
  array per derivative evaluation), not of the library.
"""
from __future__ import annotations

from math import cos, isfinite, sin

import control
import numpy as np
from scipy.integrate import solve_ivp
from ddtrack.codegen.design import Design
from ddtrack.hil.sim.scenarios import Scenario


def _plant(design: Design, scenario: Scenario) -> control.NonlinearIOSystem:
    r = design.config.robot
    ts, n_sub = scenario.ts, scenario.substeps
    h = ts / n_sub
    load = scenario.load
    vsat = r.v_sat

    def f(t, s, u):
        tl_r, tl_l = load(t)
        vel = r.r * (s[3] + s[4]) / 2
        return np.array([vel * np.cos(s[2]), vel * np.sin(s[2]), r.r * (s[3] - s[4]) / r.d,
                         (r.km * s[5] - r.B * s[3] - tl_r) / r.J, (r.km * s[6] - r.B * s[4] - tl_l) / r.J,
                         (u[0] - r.kb * s[3] - r.Ra * s[5]) / r.La, (u[1] - r.kb * s[4] - r.Ra * s[6]) / r.La])

    def update(t, s, u, params):
        v = np.clip(u, -vsat, vsat)
        for n in range(n_sub):
            tn = t + n * h
            k1 = f(tn, s, v)
            k2 = f(tn + h / 2, s + h / 2 * k1, v)
            k3 = f(tn + h / 2, s + h / 2 * k2, v)
            k4 = f(tn + h, s + h * k3, v)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return s

    return control.nlsys(update, lambda t, s, u, params: s, inputs=["v_r", "v_l"],
                         outputs=["x", "y", "th", "w_r", "w_l", "i_r", "i_l"],
                         states=7, dt=ts, name="plant")


def _controller(design: Design, kind: str) -> control.NonlinearIOSystem:
    fw = design.firmware
    inputs = ["wd_r", "wd_l", "w_r", "w_l", "i_r", "i_l", "n0", "n1", "n2", "n3"]
    if kind == "lqr":
        p = fw.lqr
        k = np.array(p.k).reshape(2, 4)

        def out(t, x, u, params):
            wd = u[:2]
            meas = u[2:6] + u[6:10]
            xd = np.concatenate([wd, p.i_per_w * wd])
            return np.clip(p.u_per_w * wd + k @ (xd - meas), -p.u_max, p.u_max)

        return control.nlsys(None, out, inputs=inputs, outputs=["v_r", "v_l"], dt=design.config.control.Ts,
                             name="ctl")
    if kind == "pid":
        p = fw.pid

        def parts(x, u):
            e = u[:2] - (u[2:4] + u[6:8])
            d = p.n * (p.kd * e - x[2:4])
            raw = p.kp * e + x[0:2] + d
            return e, d, raw, np.clip(raw, p.u_min, p.u_max)

        def upd(t, x, u, params):
            e, d, raw, sat = parts(x, u)
            di = p.ki * p.ts * e
            hold = (sat != raw) & (di * raw > 0)
            return np.concatenate([np.where(hold, x[0:2], x[0:2] + di), x[2:4] + p.ts * d])

        return control.nlsys(upd, lambda t, x, u, params: parts(x, u)[3], inputs=inputs, outputs=["v_r", "v_l"],
                             states=4, dt=p.ts, name="ctl")
    raise ValueError(f"peer has no {kind!r} controller (python-control has no fuzzy block)")


def closed_loop(design: Design, scenario: Scenario, kind: str, wheel_ref: np.ndarray):
    """Pose trajectory (N, 3) of the python-control closed loop for the given reference (N, 2)."""
    plant = _plant(design, scenario)
    ctl = _controller(design, kind)
    loop = control.interconnect(
        [plant, ctl],
        connections=[["plant.v_r", "ctl.v_r"], ["plant.v_l", "ctl.v_l"], ["ctl.w_r", "plant.w_r"],
                     ["ctl.w_l", "plant.w_l"], ["ctl.i_r", "plant.i_r"], ["ctl.i_l", "plant.i_l"]],
        inplist=["ctl.wd_r", "ctl.wd_l", "ctl.n0", "ctl.n1", "ctl.n2", "ctl.n3"],
        outlist=["plant.x", "plant.y", "plant.th", "plant.w_r", "plant.w_l"], dt=scenario.ts)
    n = scenario.n_steps
    t = np.arange(n) * scenario.ts
    u = np.vstack([wheel_ref.T, scenario.noise.T])
    x0 = np.concatenate([scenario.start, np.zeros(4), np.zeros(loop.nstates - 7)])
    resp = control.input_output_response(loop, t, u, x0)
    return np.asarray(resp.outputs[:3]).T


# ---- the fair peers ------------------------------------------------------------------------------

def _scalar_controller(design: Design, kind: str):
    """(n_states, law): law(ctl_state_list, wd_r, wd_l, meas(4)) -> (v_r, v_l, new ctl_state_list)."""
    fw = design.firmware
    if kind == "lqr":
        p = fw.lqr
        k0, k1, k2, k3, k4, k5, k6, k7 = p.k
        ipw, upw, lim = p.i_per_w, p.u_per_w, p.u_max

        def law(c, wd_r, wd_l, w_r, w_l, i_r, i_l):
            e0, e1, e2, e3 = wd_r - w_r, wd_l - w_l, ipw * wd_r - i_r, ipw * wd_l - i_l
            u_r = upw * wd_r + k0 * e0 + k1 * e1 + k2 * e2 + k3 * e3
            u_l = upw * wd_l + k4 * e0 + k5 * e1 + k6 * e2 + k7 * e3
            return min(max(u_r, -lim), lim), min(max(u_l, -lim), lim), c

        return 0, law
    if kind == "pid":
        p = fw.pid
        kp, kits, kd, nn, ts, lo, hi = p.kp, p.ki * p.ts, p.kd, p.n, p.ts, p.u_min, p.u_max

        def wheel(e, integ, filt):
            d = nn * (kd * e - filt)
            raw = kp * e + integ + d
            u = min(max(raw, lo), hi)
            di = kits * e
            if not (u != raw and di * raw > 0.0) and isfinite(integ + di):
                integ = integ + di
            if isfinite(filt + ts * d):
                filt = filt + ts * d
            return u, integ, filt

        def law(c, wd_r, wd_l, w_r, w_l, i_r, i_l):
            u_r, ir_, fr_ = wheel(wd_r - w_r, c[0], c[2])
            u_l, il_, fl_ = wheel(wd_l - w_l, c[1], c[3])
            return u_r, u_l, [ir_, il_, fr_, fl_]

        return 4, law
    raise ValueError(f"peer has no {kind!r} controller (python-control has no fuzzy block)")


def _scalar_plant_step(design: Design, scenario: Scenario):
    """step(t, [x, y, th, wr, wl, ir, il], v_r, v_l) -> new list: RK4 on scalars, `substeps` per period,
    written out by hand for speed (no call per derivative; the load torque twice a sub-step, at its
    middle and end, the end reused as the next start)."""
    r = design.config.robot
    n_sub, h = scenario.substeps, scenario.ts / scenario.substeps
    hh, h6 = h / 2, h / 6
    load, vsat = scenario.load, r.v_sat
    rr, rd, kmj, bj, ij, kbl, ral, il_ = r.r / 2, r.r / r.d, r.km / r.J, r.B / r.J, 1 / r.J, r.kb / r.La, \
        r.Ra / r.La, 1 / r.La

    def step(t, s, vr, vl):
        ur = il_ * min(max(vr, -vsat), vsat)
        ul = il_ * min(max(vl, -vsat), vsat)
        x, y, th, wr, wl, ir, il = s
        qr2, ql2 = load(t)
        for n in range(n_sub):
            tn = t + n * h
            qr0, ql0 = qr2, ql2
            qr1, ql1 = load(tn + hh)
            qr2, ql2 = load(tn + h)
            v = rr * (wr + wl)
            a1, b1, c1 = v * cos(th), v * sin(th), rd * (wr - wl)
            d1, e1 = kmj * ir - bj * wr - ij * qr0, kmj * il - bj * wl - ij * ql0
            f1, g1 = ur - kbl * wr - ral * ir, ul - kbl * wl - ral * il
            t2, w2r, w2l, i2r, i2l = th + hh * c1, wr + hh * d1, wl + hh * e1, ir + hh * f1, il + hh * g1
            v = rr * (w2r + w2l)
            a2, b2, c2 = v * cos(t2), v * sin(t2), rd * (w2r - w2l)
            d2, e2 = kmj * i2r - bj * w2r - ij * qr1, kmj * i2l - bj * w2l - ij * ql1
            f2, g2 = ur - kbl * w2r - ral * i2r, ul - kbl * w2l - ral * i2l
            t3, w3r, w3l, i3r, i3l = th + hh * c2, wr + hh * d2, wl + hh * e2, ir + hh * f2, il + hh * g2
            v = rr * (w3r + w3l)
            a3, b3, c3 = v * cos(t3), v * sin(t3), rd * (w3r - w3l)
            d3, e3 = kmj * i3r - bj * w3r - ij * qr1, kmj * i3l - bj * w3l - ij * ql1
            f3, g3 = ur - kbl * w3r - ral * i3r, ul - kbl * w3l - ral * i3l
            t4, w4r, w4l, i4r, i4l = th + h * c3, wr + h * d3, wl + h * e3, ir + h * f3, il + h * g3
            v = rr * (w4r + w4l)
            a4, b4, c4 = v * cos(t4), v * sin(t4), rd * (w4r - w4l)
            d4, e4 = kmj * i4r - bj * w4r - ij * qr2, kmj * i4l - bj * w4l - ij * ql2
            f4, g4 = ur - kbl * w4r - ral * i4r, ul - kbl * w4l - ral * i4l
            x += h6 * (a1 + 2 * (a2 + a3) + a4)
            y += h6 * (b1 + 2 * (b2 + b3) + b4)
            th += h6 * (c1 + 2 * (c2 + c3) + c4)
            wr += h6 * (d1 + 2 * (d2 + d3) + d4)
            wl += h6 * (e1 + 2 * (e2 + e3) + e4)
            ir += h6 * (f1 + 2 * (f2 + f3) + f4)
            il += h6 * (g1 + 2 * (g2 + g3) + g4)
        return [x, y, th, wr, wl, ir, il]

    return step


def _wheel_ref(design: Design):
    """The least-squares wheel-speed reference from Z_d(k), Z_d(k+1) (paper eq. 7), closed form."""
    r, d, ts = design.config.robot.r, design.config.robot.d, design.config.control.Ts
    a_lin, a_rot = 1.0 / (r * ts), d / (2.0 * r * ts)

    def ref(x0, y0, th0, x1, y1, th1):
        lin = a_lin * (cos(th0) * (x1 - x0) + sin(th0) * (y1 - y0))
        rot = a_rot * (th1 - th0)
        return lin + rot, lin - rot

    return ref


def _exogenous(scenario: Scenario) -> np.ndarray:
    """(10, N): Z_d(k), Z_d(k+1), noise(k)."""
    zd = scenario.zd
    return np.hstack([zd[:-1], zd[1:], scenario.noise]).T


def nlsys_loop(design: Design, scenario: Scenario, kind: str) -> np.ndarray:
    """Pose trajectory (N, 3) of the whole loop as one python-control `nlsys` (the fair peer)."""
    n_ctl, law = _scalar_controller(design, kind)
    plant = _scalar_plant_step(design, scenario)
    ref = _wheel_ref(design)

    def update(t, s, u, params):
        s = s.tolist()
        x0, y0, th0, x1, y1, th1, n0, n1, n2, n3 = u.tolist()
        wd_r, wd_l = ref(x0, y0, th0, x1, y1, th1)
        v_r, v_l, c = law(s[7:], wd_r, wd_l, s[3] + n0, s[4] + n1, s[5] + n2, s[6] + n3)
        return plant(t, s[:7], v_r, v_l) + c

    sys = control.nlsys(update, lambda t, s, u, params: s[:3], inputs=10, outputs=3, states=7 + n_ctl, dt=scenario.ts, name="loop")
    n = scenario.n_steps
    x0 = np.concatenate([scenario.start, np.zeros(4 + n_ctl)])
    resp = control.input_output_response(sys, np.arange(n) * scenario.ts, _exogenous(scenario), x0)
    return np.asarray(resp.outputs).T


IVP_RTOL, IVP_ATOL = 1e-8, 1e-10


def ivp_loop(design: Design, scenario: Scenario, kind: str) -> np.ndarray:
    """Pose trajectory (N, 3): the controller per period, the plant by `solve_ivp` over each period."""
    n_ctl, law = _scalar_controller(design, kind)
    ref = _wheel_ref(design)
    r = design.config.robot
    load, vsat, ts = scenario.load, r.v_sat, scenario.ts
    rr, rd = r.r / 2, r.r / r.d

    def f(t, s, vr, vl):
        _, _, th, wr, wl, ir, il = s
        tl_r, tl_l = load(t)
        vel = rr * (wr + wl)
        return [vel * cos(th), vel * sin(th), rd * (wr - wl), (r.km * ir - r.B * wr - tl_r) / r.J,
                (r.km * il - r.B * wl - tl_l) / r.J, (vr - r.kb * wr - r.Ra * ir) / r.La,
                (vl - r.kb * wl - r.Ra * il) / r.La]

    n = scenario.n_steps
    u = _exogenous(scenario).T.tolist()
    s = [*scenario.start, 0.0, 0.0, 0.0, 0.0]
    c = [0.0] * n_ctl
    pose = np.empty((n, 3))
    for k in range(n):
        pose[k] = s[:3]
        x0, y0, th0, x1, y1, th1, n0, n1, n2, n3 = u[k]
        wd_r, wd_l = ref(x0, y0, th0, x1, y1, th1)
        v_r, v_l, c = law(c, wd_r, wd_l, s[3] + n0, s[4] + n1, s[5] + n2, s[6] + n3)
        v = (min(max(v_r, -vsat), vsat), min(max(v_l, -vsat), vsat))
        sol = solve_ivp(f, (k * ts, (k + 1) * ts), s, method="RK45", args=v, rtol=IVP_RTOL, atol=IVP_ATOL)
        s = sol.y[:, -1].tolist()
    return pose
