"""Processor in the loop: the Cortex-M4F and Cortex-M0 builds (`make -C c_export pil`: the cm4f/cm0
library objects) on the unicorn emulator equal the Python fixed-point firmware bit for bit.

- the closed loop: `run_case(..., "pil-m4"/"pil-m0")`, one case per controller and outer-loop option
  (300 steps) and one whole 30 s case per core: same voltages, same poses as `--arith fixed`;
- `ddtrack simulate --arith pil-m0 / c`: the same CSV and JSON fields as `--arith fixed`;
- the conformance vector sets (ddtrack.codegen.cbuild.vectors: FLC breakpoints, rounding ties,
  saturation boundaries, extremes, the outer loop, the arithmetic helpers) through the emulated functions;
- the instruction count: the block hook's count is the instruction hook's plus the IT-block
  instructions whose condition failed (the instruction hook does not see those; the M0 has no IT);
- the deepest stack painted and scanned is within gcc's -fstack-usage call-graph bound.
"""
from __future__ import annotations

import json
import shutil
import subprocess
from collections import Counter

import numpy as np
import pytest
from ddtrack.c_export import ROOT as C_EXPORT
from ddtrack.codegen import cgen
from ddtrack.codegen.cbuild import SIM_ARITHMETICS, pil
from ddtrack.codegen.cbuild import vectors as cvectors
from ddtrack.codegen.cbuild.bindings import CBackend, CTopTracker
from ddtrack.codegen.errors import ParamError
from ddtrack.hil.can.run import truncate
from ddtrack.hil.cli import main as cli
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import (
    C_ARITHMETICS,
    ControllerSide,
    PlantSide,
    firmware_for,
    run_case,
    split_controller,
)
from fixed_helpers import assert_conform

pytestmark = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None or pil.unicorn is None,
                                reason="needs arm-none-eabi-gcc and the unicorn package")

CASES = [("lqr", "exact", "circle", 2), ("pid", "exact", "s", 1), ("flc", "exact", "eight", 2),
         ("flc", "lut", "circle", 1), ("lqi", "exact", "s", 2), ("lqr+pose", "exact", "eight", 1),
         ("pid+pose+ext", "exact", "circle", 2), ("flc+pose", "exact", "s", 2), ("flc+pose+ext", "lut", "s", 1),
         ("lqi+pose+ext", "exact", "eight", 2), ("lqi+pose+odo", "exact", "circle", 1),
         ("lqg", "exact", "eight", 2), ("lqgi", "exact", "s", 1), ("lqg+pose", "exact", "circle", 2),
         ("lqgi+pose+ext", "exact", "circle", 1)]


@pytest.fixture(scope="module")
def elfs(cal_design, c_build_root):
    return pil.build_elfs(cal_design.firmware, c_build_root)


def _lib(elfs, cal_design, core, count="block"):
    return pil.PilLib(elfs[core], core, expect_sha256=cgen.provenance(cal_design.firmware), count=count)


def _same(a, b):
    assert np.array_equal(a.record.volt, b.record.volt)
    assert np.array_equal(a.record.pose, b.record.pose)
    assert np.array_equal(a.record.wheel_ref, b.record.wheel_ref)
    assert a.metrics.as_dict() == b.metrics.as_dict()


# ---- the build ----------------------------------------------------------------------------------------

def test_pil_elfs_are_the_cortex_m_library_linked_whole(elfs, cal_design, printed_design, c_build_root):
    for core, target in (("m4", "cm4f"), ("m0", "cm0")):
        text = (elfs[core].parent / "pil.map").read_text()
        for obj in ("ddt_lqr.o", "ddt_tracker.o", "ddt_refgen.o"):
            assert f"{target}/libddtrack.a({obj})" in text  # the archive `make cm4f cm0` builds, not a rebuild
        head = subprocess.run(["arm-none-eabi-readelf", "-A", str(elfs[core])], capture_output=True, text=True, check=True).stdout
        assert ("v7E-M" if core == "m4" else "v6S-M") in head
    lib = _lib(elfs, cal_design, "m0")  # loading checked every struct layout on the core against ctypes
    assert lib.sha256 == cgen.provenance(cal_design.firmware)
    with pytest.raises(pil.PilError, match="built from parameters"):
        pil.PilLib(pil.build_elfs(printed_design.firmware, c_build_root)["m4"], "m4", expect_sha256=lib.sha256)


# ---- closed loop ------------------------------------------------------------------------------------

@pytest.mark.parametrize("core", pil.CORES)
@pytest.mark.parametrize("controller, path, trajectory, test", CASES)
def test_pil_closed_loop_equals_python_fixed(cal_design, elfs, core, controller, path, trajectory, test):
    sc = truncate(scenarios.build(cal_design.config, trajectory, test), 300)
    kind, outer, estimator = split_controller(controller)
    lib = _lib(elfs, cal_design, core)
    top = CTopTracker(lib, firmware_for(cal_design.firmware, estimator), kind, path, outer=outer)
    _same(run_case(cal_design, sc, controller, "fixed", flc_path=path), run_case(cal_design, sc, controller,
                                                                                   f"pil-{core}", tracker=top))
    st = lib.stats["ddt_tracker_step"]
    assert st.calls == 300 and 0 < st.best <= st.mean <= st.worst


@pytest.mark.parametrize("core, controller, trajectory", [("m0", "lqi+pose+ext", "circle")])
def test_pil_whole_case(cal_design, core, controller, trajectory):
    """A whole 30 s paper case, the core built and chosen by run_case itself (`--arith pil-m0`; the M4F's
    whole case is the `simulate` test below)."""
    sc = scenarios.build(cal_design.config, trajectory, 2)
    assert sc.n_steps == 3000
    _same(run_case(cal_design, sc, controller, "fixed"), run_case(cal_design, sc, controller, f"pil-{core}"))


@pytest.mark.parametrize("arith", ["pil-m4", "c"])
def test_simulate_writes_what_fixed_writes(tmp_path, arith):
    """A whole 30 s case through the command line: the same CSV bytes and JSON fields as --arith fixed."""
    args = ["simulate", "--controller", "pid+pose", "--trajectory", "circle", "--test", "1"]
    assert cli.main(args + ["--arith", "fixed", "--out", str(tmp_path / "fixed")]) == 0
    assert cli.main(args + ["--arith", arith, "--out", str(tmp_path / arith)]) == 0
    name = "pid+pose_circle_test1_calibrated"
    assert (tmp_path / "fixed" / f"{name}.csv").read_bytes() == (tmp_path / arith / f"{name}.csv").read_bytes()
    a, b = (json.loads((tmp_path / d / f"{name}.json").read_text()) for d in ("fixed", arith))
    assert b.pop("arith") == arith and a.pop("arith") == "fixed"
    assert a == b


def test_arith_choices_and_errors(capsys, monkeypatch, cal_design):
    for cmd in ("simulate", "reproduce"):
        with pytest.raises(SystemExit) as e:
            cli.main([cmd, "--arith", "pil-m9"])
        assert e.value.code == 2
        assert "pil-m4" in capsys.readouterr().err
    assert C_ARITHMETICS == ("c", "pil-m4", "pil-m0")
    import ddtrack

    assert ddtrack.ARITHMETICS == SIM_ARITHMETICS == ("float", "fixed") + C_ARITHMETICS
    # no cross compiler: a one-line error, not a traceback
    monkeypatch.setattr(pil, "_ELFS", {})
    monkeypatch.setattr(pil.shutil, "which", lambda name: None)
    with pytest.raises(ParamError, match="cannot be built or loaded here.*arm-none-eabi-gcc"):
        run_case(cal_design, truncate(scenarios.build(cal_design.config, "circle", 1), 5), "lqr", "pil-m4")


# ---- conformance vectors -------------------------------------------------------------------------------

def _edge_vectors(params):
    """The edge-case sets of cbuild.vectors (not its random sequences). The sine/cosine table walk
    (56,000 points) and the FLC inference grid (11,600) run every 8th point here; everything else whole."""
    vecs = (cvectors.flc_vectors(params) + cvectors.controller_vectors(params) + cvectors.refgen_vectors(params)
            + cvectors.outer_vectors(params) + cvectors.lqg_vectors(params) + cvectors.helper_vectors())
    out = []
    for v in vecs:
        if v["unit"] in ("sin", "cos", "infer_exact", "infer_lut"):
            v = {**v, "steps": v["steps"][::8]}
        out.append(v)
    return out


@pytest.mark.parametrize("core", pil.CORES)
def test_pil_conformance_vectors(cal_design, elfs, py, core):
    vecs = _edge_vectors(cal_design.firmware)
    assert {v["unit"] for v in vecs} >= {"lqr", "pid", "flc_exact", "flc_lut", "lqi", "lqg", "lqgi", "refgen", "sin",
                                         "infer_lut", "pose_est_odo", "pose_est_ext", "pose_law", "sat32",
                                         "div_nearest"}
    lib = _lib(elfs, cal_design, core)
    assert_conform(vecs, py, CBackend(lib))
    # the deepest stack painted and scanned, against gcc's call-graph bound (-fstack-usage, -fcallgraph-info)
    for unit, fn in (("lqr", "ddt_lqr_step"), ("pid", "ddt_pid_step"), ("flc_exact", "ddt_flc_step_exact"),
                     ("flc_lut", "ddt_flc_step_lut"), ("lqi", "ddt_lqi_step"), ("lqg", "ddt_lqg_step"),
                     ("lqgi", "ddt_lqgi_step"), ("refgen", "ddt_refgen_step")):
        static = _static_stack(elfs[core], unit)
        measured = lib.stats[fn].stack
        assert measured > 0
        if not static.endswith("+"):  # "+": a libgcc helper's frame is not in gcc's graph
            assert measured <= int(static), (unit, measured, static)


# ---- counting and stack ------------------------------------------------------------------------------

def _width(flash: bytes, a: int) -> int:
    hw = flash[a] | (flash[a + 1] << 8)
    return 4 if (hw >> 11) in (0b11101, 0b11110, 0b11111) else 2


def _it_covered_stream(flash: bytes, stream: list[int]) -> Counter:
    """The executed instructions (in order, across translation blocks) that an IT instruction executed
    just before them covers. Followed through the stream, not within one block: unicorn (QEMU) ends a
    translation block at a 1 KiB target page, so a block can begin inside an IT block whose IT
    instruction ended the previous block (the CPU carries the IT state over)."""
    covered: Counter = Counter()
    pending: list[int] = []  # the addresses the last IT still covers, in order
    for a in stream:
        if pending and pending[0] == a:
            covered[a] += 1
            pending.pop(0)
        else:
            pending = []
        hw = flash[a] | (flash[a + 1] << 8)
        if hw & 0xFF00 == 0xBF00 and hw & 0x000F:  # IT{x{y{z}}} <cond>: mask != 0 (0 is a hint: NOP, ...)
            mask = hw & 0xF
            length = 4 - (mask & -mask).bit_length() + 1  # instructions the IT covers: 1..4
            b = a + 2
            for _ in range(length):
                pending.append(b)
                b += _width(flash, b)
    return covered


@pytest.mark.parametrize("core", pil.CORES)
def test_block_count_is_the_instruction_count(cal_design, elfs, core):
    """Both hooks on one engine, over 30 closed-loop steps of every controller with the outer loop:
    the instructions the code hook saw are the blocks' instructions; the only ones it missed are
    IT-block instructions whose condition failed (executed as NOPs; there are none on the M0)."""
    lib = _lib(elfs, cal_design, core)
    engine = lib.core
    code, blocks = [], []
    engine.uc.hook_add(pil.unicorn.UC_HOOK_CODE, lambda uc, a, s, _: code.append(a))
    engine.uc.hook_add(pil.unicorn.UC_HOOK_BLOCK, lambda uc, a, s, _: blocks.append((a, s)))
    missed = 0
    sc = truncate(scenarios.build(cal_design.config, "eight", 2), 30)
    for kind, path in (("lqr", "exact"), ("pid", "exact"), ("flc", "exact"), ("flc", "lut"), ("lqi", "exact"),
                       ("lqg", "exact"), ("lqgi", "exact")):
        top = CTopTracker(lib, cal_design.firmware, kind, path, outer=True)
        ctl = ControllerSide(cal_design, sc, kind + "+pose", tracker=top)
        sim = PlantSide(cal_design, sc)
        for k in range(sc.n_steps):
            code.clear()
            blocks.clear()
            before = sum(s.instructions for s in lib.stats.values())
            out = ctl.step(k, sim.measure())  # ddt_tracker_step, then ddt_tracker_ref
            sim.apply(out.v_r, out.v_l)
            counted = sum(s.instructions for s in lib.stats.values()) - before
            expanded = []
            for b in blocks:
                a = b[0]
                while a < b[0] + b[1]:
                    expanded.append(a)
                    a += _width(engine._flash, a)
            ran, hooked = Counter(expanded), Counter(code)
            assert not hooked - ran  # the code hook saw nothing the blocks do not hold
            skipped = ran - hooked
            assert not skipped - _it_covered_stream(engine._flash, expanded)  # only IT-covered ones missed
            assert counted == len(expanded) == len(code) + sum(skipped.values())
            missed += sum(skipped.values())
    st = lib.stats["ddt_tracker_step"]
    assert st.calls == 210
    if core == "m0":
        assert missed == 0
    else:
        assert missed > 0  # the M4 build has IT blocks whose condition fails on these inputs


@pytest.mark.parametrize("core", pil.CORES)
def test_code_hook_counts_as_block_hook_minus_it_skips_on_whole_calls(cal_design, elfs, core):
    """The two counting modes of PilLib on the same calls."""
    vec = [v for v in cvectors.controller_vectors(cal_design.firmware) if v["unit"] == "pid"][:20]
    a, b = _lib(elfs, cal_design, core, "block"), _lib(elfs, cal_design, core, "code")
    assert replay_both(a, b, vec)
    sa, sb = a.stats["ddt_pid_step"], b.stats["ddt_pid_step"]
    assert sa.calls == sb.calls > 0
    assert sa.instructions >= sb.instructions
    if core == "m0":
        assert (sa.instructions, sa.worst, sa.stack) == (sb.instructions, sb.worst, sb.stack)


def replay_both(a, b, vec) -> bool:
    from ddtrack.codegen.cbuild.bindings import replay

    return replay(CBackend(a), vec) == replay(CBackend(b), vec)


def _static_stack(elf, unit: str) -> str:
    objs = sorted(str(p) for p in (elf.parent / "obj").glob("*.ci"))
    return subprocess.run(["awk", "-v", f"p={unit}", "-f", str(C_EXPORT / "test" / "stack.awk"), *objs],
                          capture_output=True, text=True, check=True).stdout.strip()
