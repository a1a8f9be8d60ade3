"""Hostile parameter files: exit 0 with output, or exit 2 with exactly one line and no output; nothing else.

The examples of issue 14 each have a regression test; a hypothesis property test draws whole files
(mutations of `ddtrack params`: extremes, zero, negatives, nan/inf, wrong types, garbage bytes) and
runs `codegen` and `simulate` on them in process.
"""
from __future__ import annotations

import math
import os
import re
import tomllib
import warnings
from dataclasses import replace

import numpy as np
import pytest
from ddtrack.codegen import config, guard
from ddtrack.codegen.errors import DesignError, ParamError
from ddtrack.hil.cli.main import main
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

BASE = config.defaults_text()
# (section, field) of every line `name = value` of the defaults, in file order.
FIELDS: list[tuple[str, str]] = []
_sec = None
for _ln in BASE.splitlines():
    if m := re.match(r"^\[(\w+)\]", _ln):
        _sec = m.group(1)
    elif m := re.match(r"^(\w+) = ", _ln):
        FIELDS.append((_sec, m.group(1)))

MATRICES = ("Q", "R", "lqi_Q", "lqi_R", "lqg_Q", "lqg_R", "lqgi_Q", "lqgi_R")  # fields whose entries are ranged


def with_values(changes: dict[tuple[str, str], str]) -> str:
    out, sec = [], None
    for ln in BASE.splitlines():
        if m := re.match(r"^\[(\w+)\]", ln):
            sec = m.group(1)
        elif (m := re.match(r"^(\w+) = ", ln)) and (sec, m.group(1)) in changes:
            ln = f"{m.group(1)} = {changes[(sec, m.group(1))]}"
        out.append(ln)
    return "\n".join(out) + "\n"


def run_cli(capfd, argv) -> tuple[int, str, str]:
    capfd.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("always")  # a warning must show up on stderr, not be hidden by a filter
        rc = main(argv)
    out, err = capfd.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err, *, must_name: str | None = None):
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("ddtrack: error: "), err
    assert "Traceback" not in err
    if must_name:
        assert must_name in err, err


# ---- the ranges are stated in the parameter file ----------------------------------------------

def test_every_scalar_field_states_its_range_in_defaults_toml():
    stated = {}
    sec = None
    for ln in BASE.splitlines():
        if m := re.match(r"^\[(\w+)\]", ln):
            sec = m.group(1)
        elif m := re.match(r"^(\w+) = [^#]*#\s*\[([^,\]]+), ([^\]]+)\]", ln):
            stated[f"{sec}.{m.group(1)}"] = (float(m.group(2)), float(m.group(3)))
    for key, (lo, hi) in config.RANGES.items():
        name = key.split(".")[1]
        if name in MATRICES:
            assert f"entries in [{lo:g}, {hi:g}]" in BASE, key
        elif name == "start":
            assert f"each in [{lo:g}, {hi:g}]" in BASE
        else:
            assert stated.get(key) == (float(lo), float(hi)), key
    # and every number of the file has a range in the code
    data = tomllib.loads(BASE)
    numeric = {f"{s}.{n}" for s, n in FIELDS if s != "calibrated" and isinstance(data[s][n], (int, float))}
    assert numeric <= set(config.RANGES), numeric - set(config.RANGES)


@pytest.mark.parametrize("key", sorted(k for k in config.RANGES if k.split(".")[1] not in MATRICES + ("start",)))
def test_range_ends_are_enforced(tmp_path, key):
    sec, name = key.split(".")
    lo, hi = config.RANGES[key]
    below = lo - 1 if isinstance(lo, int) else (lo / 10 if lo > 0 else -1.0)
    for bad in (hi * 10 + 1, below):
        p = tmp_path / "p.toml"
        p.write_text(with_values({(sec, name): str(int(bad)) if isinstance(lo, int) else repr(float(bad))}))
        with pytest.raises(ParamError) as exc:
            config.load(p)
        assert exc.value.field == key
    for good in (lo, hi):  # the ends themselves are legal
        p.write_text(with_values({(sec, name): str(good) if isinstance(lo, int) else repr(float(good))}))
        assert config.load(p) is not None


def test_matrix_entry_range(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text(with_values({("lqr", "Q"): "[[1e7, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"}))
    with pytest.raises(ParamError, match=r"lqr\.Q\[0\]\[0\] = 10000000"):
        config.load(p)


# ---- issue 14's examples, one regression test each ---------------------------------------------

EXAMPLES = [  # (section, field, value, the field the message must name)
    ("robot", "J", "1e-308", "robot.J"),
    ("robot", "km", "1e300", "robot.km"),
    ("control", "Ts", "1e308", "control.Ts"),
    ("beyond", "wheel_accel_max", "1e308", "beyond.wheel_accel_max"),
    ("beyond", "ext_sigma_xy", "1e300", "beyond.ext_sigma_xy"),
    ("flc", "out_max", "1e300", "flc.out_max"),
    ("scenario", "circle_period", "1e308", "scenario.circle_period"),
    ("scenario", "s_duration", "1e-6", "scenario.s_duration"),
    ("scenario", "figure8_period", "1e-3", "scenario.figure8_period"),
    ("scenario", "substeps", "100000000", "scenario.substeps"),
    ("lqr", "Q", "[[1e308, 0.0, 0.0, 0.0], [0.0, 100.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]",
     "lqr.Q"),
    ("robot", "La", "1e308", "robot.La"),
]


@pytest.mark.parametrize("sec, name, value, field", EXAMPLES, ids=[f"{e[1]}={e[2][:12]}" for e in EXAMPLES])
def test_issue_examples_codegen_and_simulate(tmp_path, capfd, sec, name, value, field):
    p = tmp_path / "p.toml"
    p.write_text(with_values({(sec, name): value}))
    out = tmp_path / "gen"
    rc, _, err = run_cli(capfd, ["codegen", "--params", str(p), "--out", str(out)])
    assert_one_line_error(rc, err, must_name=field)
    assert not out.exists()
    rc, stdout, err = run_cli(capfd, ["simulate", "--params", str(p), "--controller", "lqr", "--trajectory", "circle",
                                      "--test", "1", "--out", str(tmp_path / "sim")])
    assert_one_line_error(rc, err, must_name=field)
    assert stdout == "" and not (tmp_path / "sim").exists()


def test_undecodable_byte_and_deep_nesting(tmp_path, capfd):
    p = tmp_path / "p.toml"
    raw = BASE.encode()
    p.write_bytes(raw[:200] + b"\xff" + raw[200:])
    rc, _, err = run_cli(capfd, ["codegen", "--params", str(p), "--out", str(tmp_path / "g")])
    assert_one_line_error(rc, err, must_name="0xFF")
    p.write_text(BASE + "[extra]\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    rc, _, err = run_cli(capfd, ["codegen", "--params", str(p), "--out", str(tmp_path / "g")])
    assert_one_line_error(rc, err, must_name="too deeply")
    assert not (tmp_path / "g").exists()


def test_derived_checks_name_the_field():
    cfg = config.load().robot_set("calibrated")
    short = replace(cfg, scenario=replace(cfg.scenario, s_duration=0.1), control=replace(cfg.control, Ts=0.1))
    with pytest.raises(ParamError, match=r"scenario\.s_duration = 0\.1: gives a run of 1 sample"):
        guard.check_derived(short)
    work = replace(cfg, scenario=replace(cfg.scenario, substeps=1000, circle_period=3600.0))
    with pytest.raises(ParamError, match=r"scenario\.substeps = 1000: x 360000 samples"):
        guard.check_derived(work)
    # RK4 step vs the electrical time constant La/Ra: with La = 1 uH, Ra = 0.08 ohm, tau = 12.5 us
    fast = replace(cfg, robot=replace(cfg.robot, La=1e-6))
    with pytest.raises(ParamError, match=r"scenario\.substeps = 10: the plant's RK4 step"):
        guard.check_derived(fast)
    # the closed-form rate against numpy's eigenvalues of the same 2x2 wheel matrix (independent oracle)
    r = cfg.robot
    a = np.array([[-r.B / r.J, r.km / r.J], [-r.kb / r.La, -r.Ra / r.La]])
    assert math.isclose(guard.motor_rate(r), max(abs(np.linalg.eigvals(a))), rel_tol=1e-9)


def test_numerical_warning_in_the_design_names_the_field():
    """The guard: a numpy overflow inside the design step is one DesignError naming the field that causes it."""
    ref = config.load().robot_set("calibrated")
    bad = replace(ref, robot=replace(ref.robot, J=5.0), pid=replace(ref.pid, kp=1.0))

    def run(c):  # overflows exactly when J is not the default's
        return np.float64(1e308) * np.float64(c.robot.J / ref.robot.J)

    with pytest.raises(DesignError, match=r"robot\.J = 5\.0: the design fails numerically \(FloatingPointError"):
        guard.guarded(run, bad, lambda c: ref)

    def warn(c):
        warnings.warn("ill-conditioned", RuntimeWarning)

    with pytest.raises(DesignError, match="RuntimeWarning: ill-conditioned"):
        guard.guarded(warn, bad, lambda c: ref)


# ---- the property test ---------------------------------------------------------------------------

EXTREMES = ["1e-308", "1e308", "0", "0.0", "-1", "-0.0", "nan", "inf", "-inf", '"nan"', '"1.0"', "true", "[]",
            "[1, 2]", "{}", '"x"', "1e-6", "1e6", "3", "100000000", "0.5", "1", "2.0", "9223372036854775807",
            "18446744073709551616", "1_000"]
GARBAGE = [b"\xff", b"\x00", b"\xc3\x28", b"[[[[", b"=", b'"', b"\n[robot]\n", b"\x1b[2J"]


@st.composite
def parameter_files(draw) -> bytes:
    n = draw(st.integers(0, 3))
    picks = draw(st.lists(st.sampled_from(FIELDS), min_size=n, max_size=n, unique=True))
    changes = {}
    for f in picks:
        kind = draw(st.integers(0, 2))
        if kind == 0:
            changes[f] = draw(st.sampled_from(EXTREMES))
        elif kind == 1:  # a legal-looking number near the field's range ends
            lo, hi = config.RANGES.get(f"{f[0]}.{f[1]}", (0.0, 1.0))
            x = draw(st.sampled_from([lo, hi, (lo + hi) / 2, lo * 1.0000001 if lo else 1e-12, hi * 0.9999]))
            changes[f] = repr(int(x)) if isinstance(lo, int) and isinstance(hi, int) else repr(float(x))
        else:
            changes[f] = repr(draw(st.floats(allow_nan=True, allow_infinity=True, width=64))).replace("inf", "inf")
    data = with_values(changes).encode()
    if draw(st.booleans()) and draw(st.integers(0, 4)) == 0:
        at = draw(st.integers(0, len(data)))
        data = data[:at] + draw(st.sampled_from(GARBAGE)) + data[at:]
    return data


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow], derandomize=os.environ.get("DDTRACK_HYPOTHESIS_RANDOM") is None)
@given(data=parameter_files())
def test_any_parameter_file_exit_0_with_output_or_exit_2_one_line(tmp_path_factory, capfd, data):
    d = tmp_path_factory.mktemp("p")
    p = d / "p.toml"
    p.write_bytes(data)
    gen = d / "gen"
    rc, _, err = run_cli(capfd, ["codegen", "-q", "--params", str(p), "--out", str(gen)])  # -q: no status line
    event(f"codegen exit {rc}")
    if rc == 0:
        assert err == "", err
        assert sorted(x.name for x in gen.iterdir()) == ["ddtrack_fixed_params.h", "ddtrack_flc_tables.h",
                                                         "ddtrack_params.h", "ddtrack_sin_table.h"]
    else:
        assert_one_line_error(rc, err)
        assert not gen.exists()
    try:
        cfg = config.load(p)
        n = round(cfg.scenario.s_duration / cfg.control.Ts) * cfg.scenario.substeps
    except ParamError:
        n = 0
    if n > 50_000:  # a legal but long run (up to guard.MAX_RUN_SUBSTEPS): its bound is tested apart
        return
    sim = d / "sim"
    rc, stdout, err = run_cli(capfd, ["simulate", "-q", "--params", str(p), "--controller", "lqi+pose", "--trajectory", "s",
                                      "--test", "2", "--out", str(sim)])
    event(f"simulate exit {rc}")
    if rc == 0:
        # at most the one-line warning of a path beyond the motor (issue 11; an error only with --strict)
        assert err == "" or (err.count("\n") == 1 and err.startswith("ddtrack: warning: ")
                             and "CANNOT FOLLOW" in err), err
        assert "EM " in stdout and len(list(sim.glob("*.csv"))) == 1
    else:
        assert_one_line_error(rc, err)
        assert stdout == "" and not sim.exists()
