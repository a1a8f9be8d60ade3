"""Generated C headers: deterministic, round-tripping floats, compiled, committed copy fresh."""
import re
import subprocess

import pytest

from codegen import cgen
from codegen.cmd_codegen import DEFAULT_OUT
from codegen.design import design
from hil.cli import main


def test_output_is_deterministic_and_committed_copy_is_fresh(cfg):
    files = cgen.generate(design(cfg.robot_set("calibrated")).firmware)
    again = cgen.generate(design(cfg.robot_set("calibrated")).firmware)
    assert files == again
    for name, text in files.items():
        committed = open(f"{DEFAULT_OUT}/{name}", encoding="utf-8").read()
        assert committed == text, f"{DEFAULT_OUT}/{name} is stale: run `ddtrack codegen`"


def test_floats_round_trip(cal_design):
    text = cgen.generate_params_header(cal_design.firmware)
    lqr = cal_design.firmware.lqr
    for i, k in enumerate(lqr.k):
        m = re.search(rf"#define DDT_LQR_K{i // 4}{i % 4} \(([^)]+)\)", text)
        assert float(m.group(1)) == k
    assert "Parameters SHA-256: " + cgen.provenance(cal_design.firmware) in text


def test_provenance_changes_with_parameters(cfg):
    a = cgen.provenance(design(cfg.robot_set("calibrated")).firmware)
    b = cgen.provenance(design(cfg.robot_set("printed")).firmware)
    assert a != b


def test_headers_compile_pedantic(tmp_path, cal_design):
    cgen.write_outputs(cgen.generate(cal_design.firmware), tmp_path)
    src = tmp_path / "use.c"
    src.write_text('#include "ddtrack_params.h"\n#include "ddtrack_flc_tables.h"\n'
                   "int main(void) { return (int)(ddt_flc_rules[3][3] + DDT_LQR_K00 * 0.0 + DDT_FLC_RESOLUTION * 0); }\n")
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(tmp_path),
                    "-o", str(tmp_path / "use"), str(src)], check=True)
    assert subprocess.run([str(tmp_path / "use")]).returncode == 3  # rules[Z][Z] = Z = 3


def test_bad_design_leaves_no_output(tmp_path, capsys):
    params = tmp_path / "bad.toml"
    from codegen import config
    params.write_text(config.defaults_text().replace("R = [[1.0, 0.0], [0.0, 1.0]]", "R = [[0.0, 0.0], [0.0, 1.0]]"))
    out = tmp_path / "out"
    assert main(["codegen", "--params", str(params), "--out", str(out)]) == 2
    assert "lqr.R is not positive definite" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def test_non_finite_constant_refused():
    with pytest.raises(cgen.CodegenError):
        cgen.c_double(float("nan"))
