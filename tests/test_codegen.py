"""Generated C headers: deterministic, round-tripping floats, compiled, committed copy fresh,
every integer checked against its Q format, bad input refused with nothing written."""
import dataclasses
import math
import os
import re
import subprocess

import pytest
from ddtrack.codegen import cgen
from ddtrack.codegen.design import design
from ddtrack.hil.cli.codegen import COMMITTED
from ddtrack.hil.cli.main import main

HEADERS = ("ddtrack_params.h", "ddtrack_fixed_params.h", "ddtrack_flc_tables.h", "ddtrack_sin_table.h")


def test_output_is_deterministic_and_committed_copy_is_fresh(cfg):
    files = cgen.generate(design(cfg.robot_set("calibrated")).firmware)
    again = cgen.generate(design(cfg.robot_set("calibrated")).firmware)
    assert files == again
    assert tuple(files) == HEADERS
    for name, text in files.items():
        committed = open(COMMITTED / name, encoding="utf-8").read()
        assert committed == text, f"{COMMITTED / name} is stale: run `ddtrack codegen --update-committed`"


def test_no_timestamp_and_provenance_in_every_header(cal_design):
    sha = cgen.provenance(cal_design.firmware)
    for name, text in cgen.generate(cal_design.firmware).items():
        assert f"Parameters SHA-256: {sha}" in text and cgen.GENERATOR_VERSION in text, name
        assert not re.search(r"\b20\d\d-\d\d-\d\d\b|\d\d:\d\d:\d\d", text), name


def test_floats_round_trip(cal_design):
    text = cgen.generate_params_header(cal_design.firmware)
    lqr = cal_design.firmware.lqr
    for i, k in enumerate(lqr.k):
        m = re.search(rf"#define DDT_FLOAT_LQR_K{i // 4}{i % 4} \(([^)]+)\)", text)
        assert float(m.group(1)) == k
    assert "Parameters SHA-256: " + cgen.provenance(cal_design.firmware) in text


def _int_defines(text):
    """NAME -> (integer, comment) of every `#define NAME (INT32_C(v)) /* ... */` and `#define NAME (v)`."""
    out = {}
    for m in re.finditer(r"#define (DDT_\w+) \((?:\(-INT(?:32|64)_C\((\d+)\) - 1\)|U?INT(?:32|64)_C\((-?\d+)\)|(-?\d+))\)"
                         r"(?:  /\* (.*) \*/)?", text):
        v = -int(m.group(2)) - 1 if m.group(2) else int(m.group(3) or m.group(4))
        out[m.group(1)] = (v, m.group(5) or "")
    return out


def test_fixed_header_integers_are_the_fixed_params_with_their_float_values(cal_design):
    fw = cal_design.firmware
    fx = fw.fixed
    d = _int_defines(cgen.generate_fixed_header(fw))
    assert d["DDT_LQR_C_FF"][0] == fx.lqr.c_ff and d["DDT_LQR_ACC_SHIFT"][0] == fx.lqr.acc_shift
    for i in range(8):
        v, comment = d[f"DDT_LQR_K{i // 4}{i % 4}"]
        assert v == fx.lqr.k[i]
        # the float beside it round-trips to the design value, and the integer is its Nearest
        design_value = float(re.search(r": (\S+); Q", comment).group(1))
        assert design_value == fw.lqr.k[i]
        frac = fx.lqr.acc_frac - (fx.lqr.speed_frac if i % 4 < 2 else fx.lqr.current_frac)
        assert v == math.floor(math.ldexp(design_value, frac) + 0.5)
    for name in ("kd", "n_ts", "ki_ts", "kp", "n", "u_min", "u_max"):
        assert d[f"DDT_PID_{name.upper()}"][0] == getattr(fx.pid, name)
    for name in ("e_off", "e_scale", "e_shift", "de_off", "out_scale", "u_max", "lut_n_e", "lut_e_scale",
                 "lut_e_shift", "lut_e_top", "lut_de_scale", "lut_de_shift", "lut_de_top"):
        assert d[f"DDT_FLC_{name.upper()}"][0] == getattr(fx.flc, name)
    for f in fx.formats:
        assert d["DDT_Q_" + f.name.upper().replace(" ", "_") + "_FRAC"][0] == f.frac
    assert d["DDT_RG_A_LIN"][0] == fx.refgen.a_lin and d["DDT_RG_TRIG_BITS"][0] == fx.refgen.trig_bits


def test_tables_carry_the_fixed_params(cal_design):
    fq = cal_design.firmware.fixed.flc
    text = cgen.generate_flc_tables_header(cal_design.firmware)

    def table(name):
        body = re.search(rf"{name}\[\d+\] = {{(.*?)}};", text, re.S).group(1)
        return [int(x) for x in re.sub(r"/\*.*?\*/", "", body, flags=re.S).replace("\n", " ").split(",") if x.strip()]

    assert table("ddt_flc_lut") == list(fq.lut)
    assert table("ddt_flc_grid_lo") == list(fq.grid_lo)
    assert table("ddt_flc_grid_j") == list(fq.grid_j)
    sin = cgen.generate_sin_table_header(cal_design.firmware)
    body = re.search(r"ddt_sin_table\[\d+\] = {(.*?)};", sin, re.S).group(1)
    assert [int(x) for x in body.replace("\n", " ").split(",") if x.strip()] == list(cal_design.firmware.fixed.refgen.sin_table)


def test_provenance_changes_with_parameters(cfg):
    a = cgen.provenance(design(cfg.robot_set("calibrated")).firmware)
    b = cgen.provenance(design(cfg.robot_set("printed")).firmware)
    assert a != b


def test_headers_compile_pedantic(tmp_path, cal_design):
    cgen.write_outputs(cgen.generate(cal_design.firmware), tmp_path)
    src = tmp_path / "use.c"
    src.write_text('#include "ddtrack_params.h"\n#include "ddtrack_fixed_params.h"\n'
                   '#include "ddtrack_flc_tables.h"\n#include "ddtrack_sin_table.h"\n'
                   "static const double centres[7] = DDT_FLOAT_FLC_E_CENTRES_INIT;\n"
                   "static const int32_t bps[7] = DDT_FLC_E_BREAKPOINTS_INIT;\n"
                   "int main(void) { return (int)(ddt_flc_rules[3][3] + DDT_LQR_K00 * 0 + DDT_FLOAT_LQR_K00 * 0.0"
                   " + ddt_flc_lut[0] * 0 + ddt_sin_table[0] + centres[3] + bps[3] + (DDT_FLC_ONE >> 31)); }\n")
    for std in ("c99", "c11"):
        subprocess.run(["gcc", f"-std={std}", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(tmp_path),
                        "-o", str(tmp_path / "use"), str(src)], check=True)
        assert subprocess.run([str(tmp_path / "use")]).returncode == 3  # rules[Z][Z] = Z = 3


# ---- bad input: a clear error, nothing written ---------------------------------------------------------

def _bad_params(tmp_path, old, new):
    """The defaults with `old` replaced: a literal, or `key=` for the value of that key."""
    from ddtrack.codegen import config

    text = config.defaults_text()
    if old.endswith("="):
        text, n = re.subn(rf"^{old[:-1]} = [^#\n]*?(?=\s*(#|$))", f"{old[:-1]} = {new}", text, count=1, flags=re.M)
    else:
        n = text.count(old)
        text = text.replace(old, new)
    assert n == 1
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def _snapshot(d):
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())} if d.exists() else None


@pytest.mark.parametrize("old, new, message", [
    ("R=", "[[0.0, 0.0], [0.0, 1.0]]", "lqr.R is not positive definite"),
    ("Q=", "[[100.0, 0.0, 0.0, 0.0], [0.0, 100.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, -1.0]]",
     "lqr.Q is not positive semidefinite"),
    # 5000 rad/s does not fit the speed format (Q10.21 holds 1024)
    ("e_max=", "5000.0", "flc.e_max = 5000.0 does not fit its Q format Q10.21"),
    # a universe far narrower than a speed sensor resolves: outside the physical range of flc.de_max
    ("de_max=", "1e-9", "flc.de_max = 1e-09: must lie in [0.001, 10000]"),
    ("kp=", "1e12", "pid.kp = 1000000000000.0"),
])
@pytest.mark.parametrize("existing", [False, True])
def test_bad_input_is_refused_and_leaves_no_output(tmp_path, capsys, old, new, message, existing):
    params = _bad_params(tmp_path, old, new)
    out = tmp_path / "out"
    if existing:  # an earlier good run's headers stay exactly as they were
        out.mkdir()
        for name in HEADERS:
            (out / name).write_bytes(open(COMMITTED / name, "rb").read())
    before = _snapshot(out)
    assert main(["codegen", "--params", str(params), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ddtrack: error: ") and message in err and "Traceback" not in err
    assert _snapshot(out) == before
    if existing:
        assert sorted(before) == sorted(HEADERS)
    else:
        assert not out.exists()


def _with(params, **changes):
    """params with FixedParams.<module> fields replaced, e.g. lqr=dict(c_ff=...)."""
    fx = params.fixed
    for mod, fields in changes.items():
        fx = dataclasses.replace(fx, **{mod: dataclasses.replace(getattr(fx, mod), **fields)})
    return dataclasses.replace(params, fixed=fx)


@pytest.mark.parametrize("changes, message", [
    ({"lqr": {"c_ff": 1 << 31}}, "DDT_LQR_C_FF (kb + Ra B/km [V s/rad]) = 2147483648 does not fit its Q format Q2.29"),
    ({"lqr": {"c_ff": 37938879}}, "DDT_LQR_C_FF (kb + Ra B/km [V s/rad]) = 37938879 does not represent its design value"),
    ({"lqr": {"acc_shift": 70}}, "DDT_LQR_ACC_SHIFT = 70: must be an integer in [0, 62]"),
    ({"pid": {"acc_shift": 25}}, "PidQParams.acc_shift = 25: must be acc_frac - volt frac = 26"),
    ({"flc": {"lut": (0,) * 10}}, "FLC LUT has 10 values for 37 x 37 nodes"),
    ({"flc": {"grid_lo": (-1,) * 100}}, "FLC output grid membership -1 outside"),
    ({"refgen": {"sin_table": (0,) * 65}}, "sine table entry 1 = 0"),  # 2^6 + 1 entries (trig_bits 6)
    ({"pid": {"speed_frac": 20}}, "PidQParams.speed_frac = 20: the speed format is Q.21"),
])
def test_generator_refuses_integers_that_are_not_their_q_format(cal_design, tmp_path, changes, message):
    bad = _with(cal_design.firmware, **changes)
    with pytest.raises(cgen.CodegenError) as exc:
        cgen.generate(bad)
    assert message in str(exc.value)


def test_failed_write_puts_everything_back(tmp_path, cal_design, monkeypatch):
    out = tmp_path / "out"
    cgen.write_outputs(cgen.generate(cal_design.firmware), out)
    before = _snapshot(out)
    new = {name: text + "/* changed */\n" for name, text in cgen.generate(cal_design.firmware).items()}
    real = os.replace
    calls = []

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 3:  # the third file fails to move in
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(cgen.os, "replace", flaky)
    with pytest.raises(cgen.CodegenError, match="nothing was changed"):
        cgen.write_outputs(new, out)
    monkeypatch.setattr(cgen.os, "replace", real)
    assert _snapshot(out) == before  # no temporary folder left either


def test_non_finite_constant_refused():
    with pytest.raises(cgen.CodegenError):
        cgen.c_double(float("nan"))
    with pytest.raises(cgen.CodegenError):
        cgen.c_int(1 << 31)
    assert cgen.c_int(-(1 << 31)) == "(-INT32_C(2147483647) - 1)"
