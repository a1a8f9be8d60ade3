"""The C firmware (c_export/) equals the Python fixed-point firmware bit for bit, step by step.

The C is built with `gcc -std=c99 -Wall -Wextra -Werror -pedantic` and
`-fsanitize=undefined -fno-sanitize-recover=all` and loaded with ctypes: any undefined
behaviour aborts the run. The same vector set (codegen/cbuild/vectors.py: MF breakpoints +-2 LSB
on both FLC paths, rounding ties, saturation boundaries, extremes, random sequences) also
runs through a `-fsanitize=address,undefined` build in a subprocess with the ASan runtime
preloaded. Hypothesis adds input sequences and start states per controller, the reference
generator, the sine table, the FLC inference and the arithmetic helpers.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from ddtrack.codegen import cgen
from ddtrack.codegen.cbuild import build as cbuild
from ddtrack.codegen.cbuild import vectors as cvectors
from ddtrack.codegen.cbuild.bindings import (
    CBackend,
    CFirmwareError,
    CLib,
    PyBackend,
    make_controller,
    make_refgen,
    replay,
)
from ddtrack.firmware import Measurement, Pose, WheelRef
from ddtrack.firmware import make_controller as py_controller
from ddtrack.firmware import make_refgen as py_refgen
from ddtrack.firmware.fixed import INT32_MAX, INT32_MIN, INT64_MAX, INT64_MIN, POS_LIMIT
from fixed_helpers import SETTINGS, assert_conform, i32
from hypothesis import given, settings
from hypothesis import strategies as st

CONTROLLERS = ("lqr", "pid", "flc_exact", "flc_lut")

u32 = st.one_of(st.integers(0, 0xFFFFFFFF), st.sampled_from([0, 1, (1 << 30) - 1, 1 << 30, (1 << 31) - 1, 1 << 31,
                                                               3 << 30, 0xFFFFFFFF]))
pos = st.one_of(st.integers(-POS_LIMIT, POS_LIMIT), st.sampled_from([-POS_LIMIT, -1, 0, 1, POS_LIMIT]),
                st.integers(-(1 << 40), 1 << 40))


@pytest.fixture(scope="module")
def cal_vectors(cal_design):
    return cvectors.vector_set(cal_design.firmware)


# ---- the library ------------------------------------------------------------------------------------

def test_library_carries_the_design(c_lib, cal_design, printed_design, c_build_root):
    assert c_lib.sha256 == cgen.provenance(cal_design.firmware)
    assert c_lib.has_shim  # and CLib compared every struct layout with ctypes on loading
    other = cbuild.build_host_lib(printed_design.firmware, "undefined", c_build_root)
    with pytest.raises(CFirmwareError, match="rebuild it"):
        CLib(other, expect_sha256=c_lib.sha256)


# ---- the shared vector set: breakpoints, ties, saturation boundaries, extremes, random sequences -------

def test_vector_set_in_process(cal_vectors, py, cb):
    assert_conform(cal_vectors, py, cb)


def test_vector_set_reaches_what_it_claims(cal_design, cal_vectors, py):
    """The edge cases are real: LQR/PID outputs land on and next to their limits, FLC breakpoints
    are where the term index changes, ties exist where the coefficients allow them."""
    q = cal_design.firmware.fixed
    lqr_edge = cal_vectors[[i for i, v in enumerate(cal_vectors) if v["unit"] == "lqr"][0]]
    outs = py.run(lqr_edge)
    for lim in (q.lqr.u_max, -q.lqr.u_max):
        inner = lim - 1 if lim > 0 else lim + 1
        for wheel in (0, 1):
            assert any(o[wheel] == lim for o in outs) and any(o[wheel] == inner for o in outs)
    fq = q.flc
    one = 1 << fq.mu_frac
    from ddtrack.firmware.flc_fixed import lut_pos, term_pos

    bps = cvectors.flc_breakpoints(fq, False, "e")
    assert len(bps) == 7
    for k, b in enumerate(bps[1:], 1):
        assert term_pos(b, fq.e_off, fq.e_scale, fq.e_shift, 6 * one) >= k * one > \
            term_pos(b - 1, fq.e_off, fq.e_scale, fq.e_shift, 6 * one)
    bps = cvectors.flc_breakpoints(fq, True, "e")
    assert len(bps) == fq.lut_n_e
    levels = [k << fq.lut_e_shift for k in range(1, fq.lut_n_e - 1)] + [((fq.lut_n_e - 1) << fq.lut_e_shift) - 1]
    for b, level in zip(bps[1:], levels):
        assert lut_pos(b, fq.e_off, fq.lut_e_top, fq.lut_e_scale) >= level > \
            lut_pos(b - 1, fq.e_off, fq.lut_e_top, fq.lut_e_scale)
    assert len(cvectors.lut_ties(fq)) > 0
    assert cvectors.tie_inputs(q.lqr.c_ff, q.lqr.acc_shift) and cvectors.tie_inputs(q.pid.kd, q.pid.kd_shift)
    assert sum(1 for v in cal_vectors if v["unit"] == "pid" and v["state"]) >= 12


def test_vector_set_under_address_sanitizer(cal_design, cal_vectors, py, c_build_root, tmp_path):
    """The ASan + UBSan build, in a subprocess with the ASan runtime preloaded."""
    lib = cbuild.build_host_lib(cal_design.firmware, "address,undefined", c_build_root)
    vec, out = tmp_path / "vectors.json", tmp_path / "out.json"
    vec.write_text(json.dumps(cal_vectors))
    res = subprocess.run([sys.executable, "-m", "ddtrack.codegen.cbuild.build", "replay", str(lib), str(vec), str(out)],
                         env=cbuild.sanitizer_env("address,undefined"), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    got = json.loads(out.read_text())
    assert got["sha256"] == cgen.provenance(cal_design.firmware)
    expected = replay(py, cal_vectors)
    for v, a, b in zip(cal_vectors, expected, got["results"]):
        assert a == b, v["unit"]


@pytest.mark.parametrize("san, kind, finding", [
    ("undefined", "overflow", "runtime error: signed integer overflow"),
    ("address,undefined", "oob", "AddressSanitizer: global-buffer-overflow"),
])
def test_sanitizers_are_live(cal_design, c_build_root, san, kind, finding):
    """A deliberate fault in the test shim aborts the process with the sanitizer's report."""
    lib = cbuild.build_host_lib(cal_design.firmware, san, c_build_root)
    res = subprocess.run([sys.executable, "-m", "ddtrack.codegen.cbuild.build", "fault", str(lib), kind],
                         env=cbuild.sanitizer_env(san), capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and finding in res.stderr, res.stderr[-2000:]


# ---- hypothesis: sequences and states per controller -------------------------------------------------

@st.composite
def steps6(draw, e_scale: int, breakpoints: list[int]):
    """One controller input: free int32s, or a reference with measurements near it."""
    if draw(st.booleans()):
        return [draw(i32) for _ in range(6)]
    ref = [draw(st.integers(-(1 << 30), 1 << 30)) for _ in range(2)]
    err = [draw(st.one_of(st.integers(-e_scale, e_scale), st.integers(-64, 64), st.sampled_from(breakpoints), i32))
           for _ in range(2)]
    cur = [draw(i32) for _ in range(2)]
    return [max(INT32_MIN, min(INT32_MAX, ref[0] - err[0])), max(INT32_MIN, min(INT32_MAX, ref[1] - err[1])),
            cur[0], cur[1], ref[0], ref[1]]


def _state(draw, unit, u_max):
    if unit == "lqr" or not draw(st.booleans()):
        return None
    # The LUT path sums V(k-1) + out in int32, proven safe for the states a step can leave: |V(k-1)| <= U_MAX
    # (init zeroes it, every step clamps it). A V(k-1) beyond that is no state the firmware can reach.
    second = st.integers(-u_max, u_max) if unit == "flc_lut" else i32
    return [draw(i32), draw(second), int(draw(st.booleans())), draw(i32), draw(second), int(draw(st.booleans()))]


@settings(max_examples=250, **SETTINGS)
@given(data=st.data(), unit=st.sampled_from(CONTROLLERS))
def test_controller_sequences(cal_design, py, cb, data, unit):
    fq = cal_design.firmware.fixed.flc
    bps = cvectors.around(cvectors.flc_breakpoints(fq, unit == "flc_lut", "e"), 1)
    steps = data.draw(st.lists(steps6(4 * fq.e_off, bps), min_size=1, max_size=40))
    assert_conform([{"unit": unit, "state": _state(data.draw, unit, fq.u_max), "steps": steps}], py, cb)


@settings(max_examples=200, **SETTINGS)
@given(data=st.data(), path=st.sampled_from(["infer_exact", "infer_lut"]))
def test_flc_inference(cal_design, py, cb, data, path):
    fq = cal_design.firmware.fixed.flc
    lut = path == "infer_lut"

    def near(axis):  # anywhere, around the universe, or within 1 LSB of a breakpoint
        bps = cvectors.around(cvectors.flc_breakpoints(fq, lut, axis), 1)
        off = fq.e_off if axis == "e" else fq.de_off
        return st.one_of(st.integers(-2 * off, 2 * off), st.sampled_from(bps), i32)

    pairs = data.draw(st.lists(st.tuples(near("e"), near("de")), min_size=1, max_size=50))
    assert_conform([{"unit": path, "state": None, "steps": [list(p) for p in pairs]}], py, cb)


@settings(max_examples=200, **SETTINGS)
@given(poses=st.lists(st.tuples(pos, pos, u32, st.integers(-(1 << 44), 1 << 44), st.integers(-(1 << 44), 1 << 44),
                                st.integers(-(1 << 31), (1 << 31) - 1)), min_size=1, max_size=30))
def test_refgen_sequences(py, cb, poses):
    steps = []
    for x, y, th, dx, dy, dth in poses:
        steps.append([x, y, th, max(-POS_LIMIT, min(POS_LIMIT, x + dx)), max(-POS_LIMIT, min(POS_LIMIT, y + dy)),
                      (th + dth) & 0xFFFFFFFF])
    assert_conform([{"unit": "refgen", "state": None, "steps": steps}], py, cb)


@settings(max_examples=100, **SETTINGS)
@given(bs=st.lists(u32, min_size=1, max_size=200))
def test_sine_table(py, cb, bs):
    assert_conform([{"unit": u, "state": None, "steps": [[b] for b in bs]} for u in ("sin", "cos")], py, cb)


i64 = st.integers(INT64_MIN, INT64_MAX)


@settings(max_examples=300, **SETTINGS)
@given(x=i64, s=st.integers(0, 62), a=i32, b=i32, n=i64, d=st.integers(1, INT64_MAX), w=u32)
def test_arithmetic_helpers(py, cb, x, s, a, b, n, d, w):
    half = (1 << (s - 1)) if s else 0
    x = min(x, INT64_MAX - half)  # rshift_round's precondition: x + 2^(s-1) fits int64
    n = max(min(n, INT64_MAX - (d >> 1)), INT64_MIN)
    tie = x - (x % (1 << s)) + half  # exactly half an LSB above a multiple of 2^s
    if tie + half > INT64_MAX:
        tie -= 1 << s
    vecs = [{"unit": "sat32", "state": None, "steps": [[x]]},
            {"unit": "rshift_round", "state": None, "steps": [[x, s], [tie, s]]},
            {"unit": "mul_shift", "state": None, "steps": [[a, b, s]]},
            {"unit": "div_nearest", "state": None, "steps": [[n, d]]},
            {"unit": "wrap_bam", "state": None, "steps": [[w]]}]
    # a division tie: n = (2k + 1) d / 2 for even d
    dd = 2 * max(1, d >> 34)
    vecs.append({"unit": "div_nearest", "state": None, "steps": [[(2 * (a >> 2) + 1) * (dd // 2), dd]]})
    assert_conform(vecs, py, cb)


# ---- state, reset, and the float API --------------------------------------------------------------------

@pytest.mark.parametrize("unit", CONTROLLERS)
def test_state_carries_over_and_reset_clears_it(cal_design, c_lib, unit):
    """CMSIS-style: a run split in two halves equals the whole run, and reset restores the start."""
    vecs = cvectors.random_sequences(cal_design.firmware, seed=7, n_seq=3, length=200)
    seq = [v for v in vecs if v["unit"] == unit][2]["steps"]  # the tracked-reference style
    kind, path = (unit.split("_") + ["exact"])[:2]
    ctl = make_controller(c_lib, kind, cal_design.firmware, path)
    from ddtrack.firmware.signals import MeasurementQ, WheelRefQ

    m, r = MeasurementQ(), WheelRefQ()

    def run(steps):
        out = []
        for a in steps:
            m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l = a
            o = ctl.step_q(m, r)
            out.append((o.v_r, o.v_l, o.status))
        return out

    whole = run(seq)
    ctl.reset()
    first = run(seq[:100])
    second = run(seq[100:])
    assert first + second == whole
    assert _fields(ctl.s) != _fields(type(ctl.s)())
    ctl.reset()
    assert _fields(ctl.s) == _fields(type(ctl.s)())  # every state field zero again
    assert run(seq) == whole


def _fields(s):
    """All fields of a ctypes record, nested records flattened."""
    out = []
    for name, _ in s._fields_:
        v = getattr(s, name)
        out.extend(_fields(v) if hasattr(v, "_fields_") else [v])
    return tuple(out)


@settings(max_examples=150, **SETTINGS)
@given(kind=st.sampled_from(["lqr", "pid", "flc", "flc_lut"]),
       vals=st.lists(st.one_of(st.floats(-1e3, 1e3), st.sampled_from([float("nan"), float("inf"), -float("inf"),
                                                                        1e300, -0.0])),
                     min_size=6, max_size=6))
def test_float_api_equals_python_fixed(cal_design, c_lib, kind, vals):
    """The float `step` (quantize, C step, dequantize) equals the Python fixed controller's."""
    k, path = ("flc", "lut") if kind == "flc_lut" else (kind, "exact")
    a = py_controller(k, cal_design.firmware, "fixed", path)
    b = make_controller(c_lib, k, cal_design.firmware, path)
    m, r = Measurement(), WheelRef()
    for _ in range(3):
        m.w_r, m.w_l, m.i_r, m.i_l, r.w_r, r.w_l = vals
        oa, ob = a.step(m, r), b.step(m, r)
        assert (oa.v_r, oa.v_l, oa.status) == (ob.v_r, ob.v_l, ob.status)
        vals = vals[1:] + vals[:1]


@settings(max_examples=100, **SETTINGS)
@given(p=st.lists(st.floats(-200.0, 200.0), min_size=6, max_size=6))
def test_float_api_refgen(cal_design, c_lib, p):
    a, b = py_refgen(cal_design.firmware, "fixed"), make_refgen(c_lib, cal_design.firmware)
    z0, z1 = Pose(*p[:3]), Pose(*p[3:])
    oa, ob = a.step(z0, z1), b.step(z0, z1)
    assert (oa.w_r, oa.w_l) == (ob.w_r, ob.w_l)


# ---- other parameter sets: the printed Table II, and the absolute-form FLC ------------------------------

@pytest.fixture(scope="module")
def absolute_design(tmp_path_factory):
    from ddtrack.codegen import config
    from ddtrack.codegen.design import design

    text = config.defaults_text()
    assert 'mode = "incremental"' in text
    p = tmp_path_factory.mktemp("params") / "absolute.toml"
    p.write_text(text.replace('mode = "incremental"', 'mode = "absolute"'))
    d = design(config.load(p).robot_set("calibrated"))
    assert not d.firmware.flc.incremental
    return d


@pytest.mark.parametrize("which", ["printed", "absolute"])
def test_other_parameter_sets(request, which, c_build_root):
    d = request.getfixturevalue("printed_design" if which == "printed" else "absolute_design")
    lib = cbuild.load(d.firmware, "undefined", c_build_root)
    assert lib.sha256 == cgen.provenance(d.firmware)
    assert_conform(cvectors.vector_set(d.firmware, seed=3, with_helpers=False), PyBackend(d.firmware), CBackend(lib))


# ---- the generator's table options (`ddtrack codegen --trig-bits/--lut-sub/--lut-word`) ----------------

@pytest.mark.parametrize("opts", [dict(trig_bits=4, lut_sub=7, lut_word=16), dict(trig_bits=8, lut_sub=4, lut_word=32)])
def test_table_options_conform(cfg, opts, c_build_root):
    """Other table choices: the C built from their headers equals the Python fixed point on the
    vector set (sine nodes and node switches, LUT cells and ties, every controller)."""
    from ddtrack.codegen.design import design
    from ddtrack.codegen.scaling import FixedOptions

    d = design(cfg.robot_set("calibrated"), FixedOptions(**opts))
    fq, rg = d.firmware.fixed.flc, d.firmware.fixed.refgen
    assert rg.trig_bits == opts["trig_bits"] and len(rg.sin_table) == (1 << opts["trig_bits"]) + 1
    assert fq.lut_n_e == 6 * opts["lut_sub"] + 1 and fq.lut_word == opts["lut_word"]
    assert all(abs(v) < 1 << (opts["lut_word"] - 1) for v in fq.lut)
    lib = cbuild.load(d.firmware, "undefined", c_build_root)
    assert lib.sha256 == cgen.provenance(d.firmware)
    assert_conform(cvectors.vector_set(d.firmware, seed=5, with_helpers=False), PyBackend(d.firmware), CBackend(lib))
