"""Cortex-M cross-build (Debian's gcc-arm-none-eabi) and what the fixed-point build links.

`make cm4f cm0 size check-symbols` builds the firmware with -Os -ffunction-sections
-fdata-sections and links one small program per controller with --gc-sections and no C
library at all (-nostdlib, libgcc only): a reference to malloc, printf or memset would not
link. check-symbols then refuses any soft-float helper (M0, -mfloat-abi=soft), any FPU
instruction (M4F, -mfloat-abi=hard) and any .data/.bss in the firmware objects. A probe
build with one float operation shows that it would catch one. The sources of the fixed
build contain no float type and include only <stdint.h> and <stdbool.h>.
"""
from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from ddtrack.codegen import cgen
from ddtrack.codegen.cbuild import build as cbuild
from ddtrack.codegen.cbuild.bindings import (
    CLib,
    FlcS,
    LqiS,
    LqrS,
    PidS,
    PoseEstS,
    PoseLawS,
    RefGenS,
    TrackerS,
)

C = cbuild.C_EXPORT
FIXED_HEADERS = ("ddtrack_fixed_params.h", "ddtrack_flc_tables.h", "ddtrack_sin_table.h")
needs_arm = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                               reason="arm-none-eabi-gcc not installed (Debian: apt-get install gcc-arm-none-eabi "
                                      "libnewlib-arm-none-eabi); the Cortex-M cross-build is not checked")


@pytest.fixture(scope="module")
def gen_dir(cal_design, tmp_path_factory):
    d = tmp_path_factory.mktemp("generated")
    cgen.write_outputs(cgen.generate(cal_design.firmware), d)
    return d


def _make(targets, gen, build, **vars_):
    cmd = ["make", "-s", "-C", str(C), "-j2", f"GEN={gen}", f"BUILD={build}", *(f"{k}={v}" for k, v in vars_.items()),
           *targets]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def arm_build(gen_dir, tmp_path_factory):
    build = tmp_path_factory.mktemp("arm")
    res = _make(["cm4f", "cm0", "size", "check-symbols"], gen_dir, build)
    assert res.returncode == 0, res.stdout + res.stderr
    return build, res.stdout


def _size_table(out: str) -> dict[str, dict[str, tuple[int, int, str]]]:
    tables, core = {}, None
    for line in out.splitlines():
        m = re.match(r"== (\w+):", line)
        if m:
            core = m.group(1)
            tables[core] = {}
            continue
        m = re.match(r"(\w+)\s+(\d+)\s+(\d+)\s+(\d+\+?)$", line)
        if m and core:
            tables[core][m.group(1)] = (int(m.group(2)), int(m.group(3)), m.group(4))
    return tables


@needs_arm
def test_cortex_m_libraries_and_no_forbidden_symbols(arm_build):
    build, out = arm_build
    for core in ("cm4f", "cm0"):
        assert (build / core / "libddtrack.a").stat().st_size > 0
    assert "check-symbols: OK (20 programs" in out


@needs_arm
def test_size_table(arm_build, cal_design):
    tables = _size_table(arm_build[1])
    fq, rg = cal_design.firmware.fixed.flc, cal_design.firmware.fixed.refgen
    state = {"refgen": ctypes.sizeof(RefGenS), "lqr": ctypes.sizeof(LqrS), "pid": ctypes.sizeof(PidS),
             "flc_exact": ctypes.sizeof(FlcS), "flc_lut": ctypes.sizeof(FlcS), "lqi": ctypes.sizeof(LqiS),
             "outer": ctypes.sizeof(PoseEstS) + ctypes.sizeof(PoseLawS), "tracker": ctypes.sizeof(TrackerS)}
    state["all"] = (state["refgen"] + state["lqr"] + state["pid"] + state["flc_exact"] + state["lqi"]
                    + state["outer"])
    for core in ("cm4f", "cm0"):
        t = tables[core]
        assert set(t) == set(state)
        for prog, (flash, ram, stack) in t.items():
            assert ram == state[prog], (core, prog)  # the struct sizes of the host ABI: same on Cortex-M
            assert 0 < flash and 0 < int(stack.rstrip("+")) < 512, (core, prog)
        lut_bytes = fq.lut_word // 8 * fq.lut_n_e * fq.lut_n_de
        assert lut_bytes < t["flc_lut"][0] < lut_bytes + t["flc_exact"][0]  # the LUT path carries its table, and
        # its code is smaller than the exact path's
        assert t["flc_exact"][0] < lut_bytes  # exact does not
        assert t["refgen"][0] > 4 * len(rg.sin_table)  # the sine table
        assert t["all"][0] < sum(v[0] for k, v in t.items() if k not in ("all", "tracker"))


@needs_arm
def test_check_symbols_catches_floating_point(gen_dir, tmp_path):
    res = _make(["check-symbols"], gen_dir, tmp_path, PROBE="float")
    assert res.returncode != 0
    assert re.search(r"cm0/size_lqr\.elf links forbidden symbols: .*__aeabi_fmul", res.stdout)
    assert re.search(r"cm4f/size_lqr\.elf uses the FPU", res.stdout)


def test_host_library_builds_from_the_committed_headers(cal_design, tmp_path):
    """`make host`: the plain -O2 shared library from c_export/generated, loadable, right parameters."""
    res = _make(["host"], C / "generated", tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    lib = CLib(tmp_path / "host" / "libddtrack.so", expect_sha256=cgen.provenance(cal_design.firmware))
    assert not lib.has_shim


def _code(path: Path) -> str:
    """C source without comments and string literals."""
    text = path.read_text()
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    text = re.sub(r"//[^\n]*", " ", text)
    return re.sub(r'"(\\.|[^"\\])*"', '""', text)


def _fixed_build_sources():
    files = sorted(C.glob("include/*.h")) + sorted(C.glob("src/*.c")) + [C / "generated" / h for h in FIXED_HEADERS]
    assert len(files) >= 12
    return files


def test_fixed_build_sources_have_no_floating_point(tmp_path):
    for f in _fixed_build_sources():
        code = re.sub(r"\b0[xX][0-9a-fA-F]+[uUlL]*", "0", _code(f))  # a hex integer (the header-set hash) has 'e's
        assert not re.search(r"\b(float|double|long\s+double)\b|\d\.\d|\d[eE][-+]?\d", code), f
    # ... and the check would see one
    probe = tmp_path / "p.c"
    probe.write_text("/* float in a comment is fine */ static double x = 1.5;\n")
    assert re.search(r"\b(float|double)\b", _code(probe))


def test_fixed_build_includes_only_stdint_and_stdbool():
    own = {p.name for p in C.glob("include/*.h")} | set(FIXED_HEADERS)
    for f in _fixed_build_sources():
        for m in re.finditer(r'#\s*include\s*(<[^>]+>|"[^"]+")', f.read_text()):
            name = m.group(1)
            # <arm_acle.h>: the compiler's intrinsics (no library code), in ddt_fixed.h on DSP cores only
            acle = name == "<arm_acle.h>" and f.name == "ddt_fixed.h"
            assert name in ("<stdint.h>", "<stdbool.h>") or acle or name.strip('"') in own, (f, name)


def test_firmware_has_no_malloc_or_io_and_no_recursion(tmp_path):
    banned = r"\b(malloc|calloc|realloc|free|printf|fprintf|puts|memset|memcpy|abort|exit|setjmp|longjmp)\s*\("
    for f in _fixed_build_sources():
        assert not re.search(banned, _code(f)), f
    # No recursion: the call graph gcc reports (-fcallgraph-info) has no cycle.
    for src in C.glob("src/*.c"):
        subprocess.run(["gcc", "-std=c99", "-O2", "-fcallgraph-info", "-I", str(C / "include"), "-I",
                        str(C / "generated"), "-c", str(src), "-o", str(tmp_path / (src.stem + ".o"))],
                       check=True, cwd=tmp_path)
    edges: dict[str, set[str]] = {}
    for ci in tmp_path.glob("*.ci"):
        for m in re.finditer(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', ci.read_text()):
            edges.setdefault(m.group(1), set()).add(m.group(2))
    assert "ddt_flc_step_exact" in edges

    def reaches(a, b, seen):
        return any(c == b or (c not in seen and reaches(c, b, seen | {c})) for c in edges.get(a, ()))

    for f in edges:
        assert not reaches(f, f, {f}), f"{f} is recursive"


def test_host_build_falls_back_to_a_temporary_folder_when_the_cache_is_read_only(cal_design, tmp_path, monkeypatch):
    """Inside the VM the host file system is read-only: the build goes to the temp folder instead."""
    import tempfile

    monkeypatch.setattr(cbuild, "cache_root", lambda: Path("/dev/null/cbuild"))  # not a directory: OSError
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    lib = cbuild.build_host_lib(cal_design.firmware, sanitize="")
    assert lib.is_file() and lib.is_relative_to(tmp_path / "ddtrack-cbuild")
    assert cbuild.build_host_lib(cal_design.firmware, sanitize="") == lib  # and is found there next time
