"""The plant against independent solutions: solve_ivp on the full model, c2d on the motor part."""
import math

import control
import numpy as np
import pytest
from ddtrack.codegen.design import motor_matrices
from ddtrack.hil.sim.plant import Plant, no_torque, torque_test2
from scipy.integrate import solve_ivp


def rhs_from_spec(robot, v, load):
    """SPEC section 1, written independently of ddtrack.hil.sim.plant."""
    def f(t, s):
        x, y, th, wr, wl, ir, il = s
        tr, tl = load(t)
        vel = robot.r * (wr + wl) / 2
        om = robot.r * (wr - wl) / robot.d
        return [vel * math.cos(th), vel * math.sin(th), om,
                (robot.km * ir - robot.B * wr - tr) / robot.J,
                (robot.km * il - robot.B * wl - tl) / robot.J,
                (v[0] - robot.kb * wr - robot.Ra * ir) / robot.La,
                (v[1] - robot.kb * wl - robot.Ra * il) / robot.La]
    return f


def _max_error_vs_solve_ivp(robot, ts, substeps):
    rng = np.random.default_rng(3)
    plant = Plant(robot, ts, substeps, torque_test2)
    plant.reset(0.3, -0.2, 0.5, 1.0, -2.0, 0.1, 0.0)
    s = np.array(plant.state())
    t, err, scale = 0.0, 0.0, 1.0
    for _ in range(60):
        v = rng.uniform(-3, 3, size=2)
        plant.step(*v)
        sol = solve_ivp(rhs_from_spec(robot, v, torque_test2), (t, t + ts), s, method="DOP853",
                        rtol=1e-12, atol=1e-12)
        s = sol.y[:, -1]
        t += ts
        err = max(err, float(np.abs(np.array(plant.state()) - s).max()))
        scale = max(scale, float(np.abs(s).max()))
    assert plant.t == pytest.approx(t)
    return err, scale


@pytest.mark.parametrize("param_set", ["printed", "calibrated"])
def test_full_model_matches_solve_ivp(cfg, param_set):
    robot = cfg.robot_set(param_set).robot
    err10, scale = _max_error_vs_solve_ivp(robot, cfg.control.Ts, 10)
    assert err10 < 1e-8 * scale
    # The residual is RK4's own truncation error: halving the step divides it by ~2^4.
    err20, _ = _max_error_vs_solve_ivp(robot, cfg.control.Ts, 20)
    assert 10.0 < err10 / err20 < 22.0


@pytest.mark.parametrize("param_set", ["printed", "calibrated"])
def test_motor_part_matches_exact_zoh(cfg, param_set):
    robot = cfg.robot_set(param_set).robot
    ts = cfg.control.Ts
    a, b = motor_matrices(robot)
    sysd = control.c2d(control.ss(a, b, np.eye(4), np.zeros((4, 2))), ts, "zoh")
    rng = np.random.default_rng(5)
    plant = Plant(robot, ts, 10, no_torque)
    for _ in range(20):
        x0 = rng.uniform(-5, 5, size=4)
        u = rng.uniform(-6, 6, size=2)
        plant.reset(0, 0, 0, *x0)
        plant.step(*u)
        expect = sysd.A @ x0 + sysd.B @ u
        got = np.array(plant.state()[3:])
        assert np.allclose(got, expect, rtol=0, atol=1e-8 * max(1, np.abs(expect).max()))


def test_voltage_saturation_and_nan(cfg):
    plant = Plant(cfg.robot, cfg.control.Ts)
    plant.step(100.0, -100.0)
    assert (plant.v_r, plant.v_l) == (cfg.robot.v_sat, -cfg.robot.v_sat)
    plant.step(float("nan"), 1.0)
    assert plant.v_r == 0.0 and plant.v_l == 1.0
    assert all(math.isfinite(v) for v in plant.state())


def test_torque_test2s():
    assert torque_test2(0.25) == pytest.approx((0.04 * math.sin(math.pi / 2), 0.2 * math.sin(math.pi / 4)))
    assert no_torque(1.3) == (0.0, 0.0)


def test_straight_line_kinematics(cfg):
    """Equal wheel speeds held: the robot moves straight along its heading at r w."""
    robot = cfg.robot
    plant = Plant(robot, cfg.control.Ts)
    w = 4.0
    i_ss = robot.B * w / robot.km
    v_ss = robot.kb * w + robot.Ra * i_ss
    plant.reset(1.0, 2.0, 0.7, w, w, i_ss, i_ss)
    for _ in range(100):
        plant.step(v_ss, v_ss)
    dist = robot.r * w * 1.0
    assert plant.x == pytest.approx(1.0 + dist * math.cos(0.7), abs=1e-9)
    assert plant.y == pytest.approx(2.0 + dist * math.sin(0.7), abs=1e-9)
    assert plant.theta == pytest.approx(0.7, abs=1e-12)


# ---- the compiled plant (hil/sim/plant_c.c): the same oracle, and the Python plant to the last bit --------

def _c_plant_or_skip():
    from ddtrack.hil.sim import cplant

    if cplant.lib() is None:
        pytest.skip(f"no C plant: {cplant.why()}")
    return cplant


@pytest.mark.parametrize("param_set", ["printed", "calibrated"])
def test_c_plant_matches_solve_ivp(cfg, param_set):
    cplant = _c_plant_or_skip()
    robot = cfg.robot_set(param_set).robot
    rng = np.random.default_rng(3)
    plant = cplant.CPlant(robot, cfg.control.Ts, 10, torque_test2)
    plant.reset(0.3, -0.2, 0.5, 1.0, -2.0, 0.1, 0.0)
    s, t, err, scale = np.array(plant.state()), 0.0, 0.0, 1.0
    for _ in range(60):
        v = rng.uniform(-3, 3, size=2)
        plant.step(*v)
        sol = solve_ivp(rhs_from_spec(robot, v, torque_test2), (t, t + cfg.control.Ts), s, method="DOP853",
                        rtol=1e-12, atol=1e-12)
        s = sol.y[:, -1]
        t += cfg.control.Ts
        err = max(err, float(np.abs(np.array(plant.state()) - s).max()))
        scale = max(scale, float(np.abs(s).max()))
    assert plant.t == pytest.approx(t)
    assert err < 1e-8 * scale


@pytest.mark.parametrize("load", [torque_test2, no_torque])
def test_c_plant_is_bit_identical_to_the_python_plant(cfg, load):
    cplant = _c_plant_or_skip()
    rng = np.random.default_rng(11)
    for robot in (cfg.robot, cfg.robot_set("calibrated").robot):
        py, c = Plant(robot, cfg.control.Ts, 10, load), cplant.CPlant(robot, cfg.control.Ts, 10, load)
        start = tuple(rng.uniform(-3, 3, size=7))
        py.reset(*start)
        c.reset(*start)
        for v in [*rng.uniform(-20, 20, size=(300, 2)), (float("nan"), 1.0), (1e300, -1e300)]:
            py.step(*v)
            c.step(*v)
            assert c.state() == py.state() and (c.v_r, c.v_l, c.t) == (py.v_r, py.v_l, py.t)


def test_every_loop_path_gives_the_same_record(cal_design):
    """run_case on the Python plant, on the C plant (one C call a period; the fixed point with integers across
    the boundary, Tracker.step_q), and with the C firmware's top level on the C plant (one C call a run)
    against the Python firmware on the Python plant (Tracker.step, its float boundary): equal arrays."""
    _c_plant_or_skip()
    from ddtrack.codegen.cbuild import build as cbuild
    from ddtrack.codegen.cbuild.bindings import CTopTracker
    from ddtrack.hil.sim import loop, scenarios

    fields = ("pose", "wheel", "wheel_ref", "torque", "volt")
    lib = None
    for ctl, traj, test in [("lqr", "circle", 2), ("pid", "s", 1), ("flc", "eight", 2), ("lqi+pose+ext", "circle", 2),
                            ("lqi+pose+odo", "eight", 1)]:
        sc = scenarios.build(cal_design.config, traj, test)
        for arith in ("float", "fixed"):
            ref = loop.run_case(cal_design, sc, ctl, arith, plant="python")
            got = loop.run_case(cal_design, sc, ctl, arith, plant="c")
            assert all(np.array_equal(getattr(ref.record, f), getattr(got.record, f)) for f in fields), (ctl, arith)
            assert got.metrics == ref.metrics
        if ctl.startswith("lqi+pose+ext"):
            continue  # the external fix goes the Python way (CTopTracker.step), checked by test_c_tracker
        lib = lib or cbuild.load(cal_design.firmware, "")
        kind, outer, est = loop.split_controller(ctl)
        tr = CTopTracker(lib, loop.firmware_for(cal_design.firmware, est), kind, outer=outer)
        got = loop.run_case(cal_design, sc, ctl, "fixed", plant="c", tracker=tr)
        assert all(np.array_equal(getattr(ref.record, f), getattr(got.record, f)) for f in fields), ctl


def test_plant_choice_and_fallback(cal_design, monkeypatch):
    from ddtrack.hil.sim import cplant, loop, scenarios

    sc = scenarios.build(cal_design.config, "circle", 1)
    assert type(loop.PlantSide(cal_design, sc, plant="python").plant) is Plant
    with pytest.raises(ValueError):
        cplant.choose("fortran", no_torque)
    # An unknown load torque has no C version: 'auto' falls back, 'c' says why.
    assert cplant.choose("auto", lambda t: (0.0, 0.0)) == "python"
    with pytest.raises(RuntimeError):
        cplant.choose("c", lambda t: (0.0, 0.0))
    # No compiler: 'auto' is the Python plant.
    monkeypatch.setattr(cplant, "_TRIED", False)
    monkeypatch.setattr(cplant, "_LIB", None)
    monkeypatch.setenv("CC", "no-such-compiler-ddtrack")
    assert cplant.lib() is None and "no C compiler" in cplant.why()
    assert type(loop.PlantSide(cal_design, sc).plant) is Plant


def test_pose_quantization_columns_equal_quantize_pose():
    """The vectorized quantization of the desired poses (and its row-by-row fallback, for poses outside the
    exact range) against fixed.quantize_pose row by row."""
    from ddtrack.firmware import fixed as fx
    from ddtrack.firmware.signals import PoseQ
    from ddtrack.hil.sim import loop

    rng = np.random.default_rng(3)
    frac = 40
    zd = np.column_stack([rng.uniform(-50, 50, 500), rng.uniform(-50, 50, 500), rng.uniform(-40, 40, 500)])
    zd[:4, :2] = [[0.5 * 2.0**-frac, 0.0], [-0.5 * 2.0**-frac, 1.5 * 2.0**-frac], [0.0, -2.5 * 2.0**-frac], [0, 0]]
    zd[:4, 2] = [0.5 / fx.BAM_PER_RAD, -0.5 / fx.BAM_PER_RAD, -2.5 / fx.BAM_PER_RAD, -np.pi]  # ties
    for rows in (zd, np.vstack([zd, [[np.nan, 1e300, 2.0**30]]])):  # the second takes the fallback
        want = [fx.quantize_pose(PoseQ(), *z, frac) for z in rows.tolist()]
        cols = loop._quantize_pose_columns(rows, frac, fx)
        assert [c.tolist() for c in cols] == [[getattr(p, f) for p in want] for f in ("x", "y", "theta")]


def test_the_plant_extension_and_ctypes_calls_give_the_same_record(cal_design, monkeypatch):
    """The per-period calls through the extension module (where this Python has headers, it must be built)
    and through ctypes (its fallback): equal records, float and fixed point."""
    cplant = _c_plant_or_skip()
    from ddtrack.hil.sim import loop, scenarios

    dll = cplant.lib()
    assert (dll.ext is not None) == bool(cplant._py_flags())
    sc = scenarios.build(cal_design.config, "circle", 2)
    fields = ("pose", "wheel", "wheel_ref", "torque", "volt")
    runs = {}
    for ext in (dll.ext, None):
        monkeypatch.setattr(dll, "ext", ext)
        runs[ext is None] = [loop.run_case(cal_design, sc, c, a, plant="c").record
                             for c, a in (("lqr", "float"), ("lqr", "fixed"), ("pid", "fixed"))]
    for a, b in zip(runs[False], runs[True]):
        assert all(np.array_equal(getattr(a, f), getattr(b, f)) for f in fields)
