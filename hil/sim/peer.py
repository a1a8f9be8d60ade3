"""The same closed loop built the python-control way: the benchmark's peer and a cross-check.

Plant: a discrete `nlsys` whose update is the SPEC's RK4 (10 sub-steps of 1 ms under ZOH) on a
numpy state vector; controller: a discrete `nlsys` (LQR static gain; PID with its integrator and
filter states). Exogenous inputs: the wheel-speed reference and the measurement noise of the
scenario. `input_output_response` runs the interconnection. It shares no code with `ddtrack.hil.sim.loop`
or `firmware_py`, so agreement between the two is a real check.
"""
from __future__ import annotations

import control
import numpy as np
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
