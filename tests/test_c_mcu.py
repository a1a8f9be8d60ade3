"""What an embedded reviewer checks on the C firmware (issue 12, parts 2, 3 and 5).

- the warning set (-Wall -Wextra -Wconversion -Wsign-conversion -Wshadow -Wcast-qual -Werror and more)
  on the host, Cortex-M0 and Cortex-M4F builds;
- the Makefile rebuilds when the flags change (flags stamps), PROBE=float included;
- flash and RAM of the whole ddt_tracker within the targets, tables within 1 KB (sine) and 4 KB (LUT);
- the saturating helpers: the Cortex-M4 ACLE path (QADD / QSUB) and the portable C give the same bits,
  run in the unicorn Cortex-M4 emulator; the host fast path (overflow builtins) and the portable C too,
  against the Python fixed point;
- the Cortex-M4 example application (c_export/examples/cortex_m4) builds and links no float helper;
- cppcheck's MISRA C:2012 addon reports exactly the deviations docs/c_export.md lists.
"""
from __future__ import annotations

import ctypes
import random
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from ddtrack.codegen import cgen
from ddtrack.codegen.cbuild import build as cbuild
from ddtrack.firmware.fixed import INT32_MAX, INT32_MIN, add_sat, sat32, sub_sat

C = cbuild.C_EXPORT
ROOT = Path(__file__).resolve().parent.parent
REQUIRED_WARNINGS = ("-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Wshadow", "-Wcast-qual", "-Werror")
M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
M0 = ("-mcpu=cortex-m0", "-mthumb", "-mfloat-abi=soft")
needs_arm = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                               reason="arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi)")

I32_EDGES = (INT32_MIN, INT32_MIN + 1, -(1 << 30), -2, -1, 0, 1, 2, 1 << 30, INT32_MAX - 1, INT32_MAX)


@pytest.fixture(scope="module")
def gen_dir(cal_design, tmp_path_factory):
    d = tmp_path_factory.mktemp("generated")
    cgen.write_outputs(cgen.generate(cal_design.firmware), d)
    return d


def _make(targets, gen, build, **vars_):
    cmd = ["make", "-s", "-C", str(C), f"GEN={gen}", f"BUILD={build}", *(f"{k}={v}" for k, v in vars_.items()),
           *targets]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def _pairs(seed: int, n: int = 400):
    rnd = random.Random(seed)
    pts = [(a, b) for a in I32_EDGES for b in I32_EDGES]
    pts += [(rnd.randint(INT32_MIN, INT32_MAX), rnd.randint(INT32_MIN, INT32_MAX)) for _ in range(n)]
    return pts


# ---- warnings --------------------------------------------------------------------------------------------

def test_firmware_warning_flags_are_the_required_set(gen_dir, tmp_path):
    flags = _make(["print-FW_WARN"], gen_dir, tmp_path).stdout.split()
    assert set(REQUIRED_WARNINGS) <= set(flags)


@pytest.mark.parametrize("core", ["host", "cm0", "cm4f"])
def test_every_core_builds_under_the_warning_set(gen_dir, tmp_path, core):
    if core != "host" and shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed")
    res = _make([core], gen_dir, tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    # the same sources, the flags straight on the command line (not only what the Makefile says)
    cc = ["gcc"] if core == "host" else ["arm-none-eabi-gcc", *(M0 if core == "cm0" else M4F)]
    srcs = sorted(str(p) for p in (C / "src").glob("*.c"))
    res = subprocess.run([*cc, "-std=c99", "-O2", *REQUIRED_WARNINGS, f"-I{C / 'include'}", f"-I{gen_dir}", "-c",
                          *srcs], cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


# ---- the Makefile rebuilds when flags change ---------------------------------------------------------------

@needs_arm
def test_flag_changes_rebuild(gen_dir, tmp_path):
    """Today's failure mode: `make PROBE=float check-symbols` after a normal build printed OK without rebuilding."""
    ok = _make(["check-symbols"], gen_dir, tmp_path)
    assert ok.returncode == 0 and "check-symbols: OK" in ok.stdout, ok.stdout + ok.stderr
    probe = _make(["check-symbols"], gen_dir, tmp_path, PROBE="float")
    assert probe.returncode != 0 and ("forbidden" in probe.stdout or "FPU" in probe.stdout), probe.stdout
    again = _make(["check-symbols"], gen_dir, tmp_path)
    assert again.returncode == 0 and "check-symbols: OK" in again.stdout
    obj = tmp_path / "cm4f" / "obj" / "ddt_lqr.o"
    t0 = obj.stat().st_mtime_ns
    assert _make(["cm4f"], gen_dir, tmp_path).returncode == 0
    assert obj.stat().st_mtime_ns == t0  # nothing changed: nothing rebuilt
    assert _make(["cm4f"], gen_dir, tmp_path, TRACKER_LUT=0).returncode == 0
    assert obj.stat().st_mtime_ns != t0  # another configuration: rebuilt


def test_sanitize_change_rebuilds_the_host_test_library(gen_dir, tmp_path):
    assert _make(["host-test"], gen_dir, tmp_path).returncode == 0
    lib = tmp_path / "host-test" / "libddtrack_test.so"
    t0 = lib.stat().st_mtime_ns
    assert _make(["host-test"], gen_dir, tmp_path, SANITIZE="undefined").returncode == 0
    assert lib.stat().st_mtime_ns != t0


# ---- flash and RAM ---------------------------------------------------------------------------------------

def _size_rows(out: str) -> dict[tuple[str, str], tuple[int, int, int, bool]]:
    rows, core = {}, None
    for line in out.splitlines():
        m = re.match(r"== (\w+):", line)
        if m:
            core = m.group(1)
            continue
        m = re.match(r"(\w+)\s+(\d+)\s+(\d+)\s+(\d+)(\+?)$", line.strip())
        if m and core:
            rows[(core, m.group(1))] = (int(m.group(2)), int(m.group(3)), int(m.group(4)), m.group(5) == "+")
    return rows


@needs_arm
@pytest.mark.parametrize("lut,limits", [
    (1, {"cm4f": 12 * 1024, "cm0": 14 * 1024}),
    (0, {"cm4f": 8 * 1024, "cm0": 10 * 1024})])
def test_tracker_fits_the_parts(gen_dir, tmp_path, lut, limits):
    res = _make(["size"], gen_dir, tmp_path, TRACKER_LUT=lut)
    assert res.returncode == 0, res.stderr
    rows = _size_rows(res.stdout)
    for core, limit in limits.items():
        flash, state, stack, _ = rows[(core, "tracker")]
        assert 0 < flash <= limit, (core, flash)
        # RAM: state + the deepest firmware stack path (+ a libgcc helper frame, at most 64 B on these cores)
        assert state + stack + 64 <= 512, (core, state, stack)


@needs_arm
def test_tables_fit_their_budgets(gen_dir, tmp_path):
    assert _make(["cm4f"], gen_dir, tmp_path).returncode == 0
    out = subprocess.run(["arm-none-eabi-nm", "-S", "-t", "d", str(tmp_path / "cm4f" / "obj" / "ddt_refgen.o"),
                          str(tmp_path / "cm4f" / "obj" / "ddt_flc.o")], capture_output=True, text=True).stdout
    sizes = {ln.split()[3]: int(ln.split()[1]) for ln in out.splitlines() if len(ln.split()) == 4}
    assert sizes["ddt_sin_table"] <= 1024
    assert sizes["ddt_flc_lut"] <= 4096


# ---- saturating helpers: fast paths equal the portable C ---------------------------------------------------

def _host_shim(gen_dir: Path, out: Path, portable: bool):
    cmd = ["gcc", "-std=c99", "-O2", "-shared", "-fPIC", f"-I{C / 'include'}", f"-I{gen_dir}", "-o", str(out),
           str(C / "test" / "ddt_test_shim.c"), *(["-DDDT_PORTABLE"] if portable else [])]
    subprocess.run(cmd, check=True)
    lib = ctypes.CDLL(str(out))
    for name, res, args in (("ddt_test_add_sat", ctypes.c_int32, [ctypes.c_int32, ctypes.c_int32]),
                            ("ddt_test_sub_sat", ctypes.c_int32, [ctypes.c_int32, ctypes.c_int32]),
                            ("ddt_test_sat32", ctypes.c_int32, [ctypes.c_int64]),
                            ("ddt_test_clamp64", ctypes.c_int64,
                             [ctypes.c_int64, ctypes.c_int64, ctypes.c_int64, ctypes.POINTER(ctypes.c_uint8)])):
        getattr(lib, name).restype = res
        getattr(lib, name).argtypes = args
    return lib


def test_host_fast_path_equals_portable_and_python(gen_dir, tmp_path):
    fast = _host_shim(gen_dir, tmp_path / "fast.so", False)
    port = _host_shim(gen_dir, tmp_path / "port.so", True)
    for a, b in _pairs(1):
        want_add, want_sub = add_sat(a, b), sub_sat(a, b)  # the Python fixed point: the reference
        assert fast.ddt_test_add_sat(a, b) == port.ddt_test_add_sat(a, b) == want_add
        assert fast.ddt_test_sub_sat(a, b) == port.ddt_test_sub_sat(a, b) == want_sub
    rnd = random.Random(2)
    for x in [-(1 << 63), -(1 << 31) - 1, -(1 << 31), 0, (1 << 31) - 1, 1 << 31, (1 << 63) - 1] + \
             [rnd.getrandbits(64) - (1 << 63) for _ in range(300)] + [rnd.randint(-(1 << 33), 1 << 33) for _ in range(300)]:
        assert fast.ddt_test_sat32(x) == port.ddt_test_sat32(x) == sat32(x)
    for x in (-(1 << 62), -101, -100, -99, 0, 99, 100, 101, 1 << 62):
        for lo, hi in ((-100, 100), (-100, -100), (0, 100), (-(1 << 40), 1 << 20)):
            f1, f2 = ctypes.c_uint8(0), ctypes.c_uint8(0)
            want = min(max(x, lo), hi)
            assert fast.ddt_test_clamp64(x, lo, hi, ctypes.byref(f1)) == want
            assert port.ddt_test_clamp64(x, lo, hi, ctypes.byref(f2)) == want
            assert f1.value == f2.value == int(want != x)


def _m4_elf(tmp: Path, portable: bool) -> Path:
    out = tmp / ("sat_portable.elf" if portable else "sat_acle.elf")
    subprocess.run(["arm-none-eabi-gcc", *M4F, "-std=c99", "-Os", *REQUIRED_WARNINGS, f"-I{C / 'include'}",
                    *(["-DDDT_PORTABLE"] if portable else []), "-nostdlib", "-Wl,-e,_start", "-o", str(out),
                    str(C / "test" / "sat_paths.c")], check=True)
    return out


def _m4_runner(elf: Path):
    from elftools.elf.elffile import ELFFile
    from unicorn import UC_ARCH_ARM, UC_MODE_MCLASS, UC_MODE_THUMB, Uc
    from unicorn.arm_const import UC_ARM_REG_LR, UC_ARM_REG_PC, UC_ARM_REG_R0, UC_ARM_REG_R1, UC_ARM_REG_SP

    with elf.open("rb") as f:
        e = ELFFile(f)
        syms = {s.name: s["st_value"] for s in e.get_section_by_name(".symtab").iter_symbols()}
        segs = [(seg["p_vaddr"], seg.data()) for seg in e.iter_segments() if seg["p_type"] == "PT_LOAD"]
    uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
    base = min(a for a, _ in segs) & ~0xFFFF
    uc.mem_map(base, 0x40000)
    for addr, data in segs:
        uc.mem_write(addr, data)
    uc.mem_map(0x20000000, 0x10000)
    stop = 0x20008000  # LR points into RAM: emulation stops when the function returns there

    def call(name: str, a: int, b: int) -> int:
        uc.reg_write(UC_ARM_REG_R0, a & 0xFFFFFFFF)
        uc.reg_write(UC_ARM_REG_R1, b & 0xFFFFFFFF)
        uc.reg_write(UC_ARM_REG_SP, 0x2000F000)
        uc.reg_write(UC_ARM_REG_LR, stop | 1)
        uc.emu_start(syms[name] | 1, stop, count=10000)
        assert uc.reg_read(UC_ARM_REG_PC) == stop
        r = uc.reg_read(UC_ARM_REG_R0)
        return r - (1 << 32) if r >= 1 << 31 else r

    return call


@needs_arm
def test_cortex_m4_acle_path_equals_portable_in_the_emulator(tmp_path):
    pytest.importorskip("unicorn")
    pytest.importorskip("elftools")
    acle_elf, port_elf = _m4_elf(tmp_path, False), _m4_elf(tmp_path, True)
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", str(acle_elf)], capture_output=True, text=True).stdout
    assert re.search(r"\tqadd\t", dis) and re.search(r"\tqsub\t", dis)  # the intrinsics are in the code
    dis_p = subprocess.run(["arm-none-eabi-objdump", "-d", str(port_elf)], capture_output=True, text=True).stdout
    assert not re.search(r"\tq(add|sub)\t", dis_p)
    acle, port = _m4_runner(acle_elf), _m4_runner(port_elf)
    for a, b in _pairs(3, 300):
        assert acle("sat_add", a, b) == port("sat_add", a, b) == add_sat(a, b)
        assert acle("sat_sub", a, b) == port("sat_sub", a, b) == sub_sat(a, b)
        x = (b << 32) | (a & 0xFFFFFFFF)
        assert acle("sat_narrow", a, b) == port("sat_narrow", a, b) == sat32(x)


# ---- the Cortex-M4 example -------------------------------------------------------------------------------

@needs_arm
def test_cortex_m4_example_builds(tmp_path):
    ex = C / "examples" / "cortex_m4"
    out = tmp_path / "app.elf"
    res = subprocess.run(["arm-none-eabi-gcc", *M4F, "-std=c99", "-Os", *REQUIRED_WARNINGS,
                          f"-I{C / 'include'}", f"-I{C / 'generated'}", f"-I{C / 'can'}", "-ffunction-sections",
                          "-fdata-sections", "-nostartfiles", "-Wl,--gc-sections", "-T", str(ex / "cortex_m4.ld"),
                          "--specs=nano.specs", str(ex / "main.c"), *sorted(str(p) for p in (C / "src").glob("*.c")),
                          str(C / "can" / "ddtrack_can.c"), str(C / "can" / "ddtrack_e2e.c"), "-o", str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    syms = subprocess.run(["arm-none-eabi-nm", str(out)], capture_output=True, text=True).stdout
    names = {ln.split()[-1] for ln in syms.splitlines()}
    assert {"SysTick_Handler", "Reset_Handler", "ddt_tracker_step", "ddtrack_can_plant_wheel_speed_unpack"} <= names
    assert not [n for n in names if re.match(r"__aeabi_[fd]|__aeabi_[a-z0-9]*2[fd]$", n)]


# ---- MISRA C:2012 (cppcheck addon) --------------------------------------------------------------------------

def documented_misra_deviations() -> set[str]:
    text = (ROOT / "docs" / "c_export.md").read_text(encoding="utf-8")
    sec = text.split("### MISRA C:2012 deviations", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| ([\d., ]+) \|", sec, re.M)  # "| 10.1, 10.4 | where | reason |"
    return {r.strip() for row in rows for r in row.split(",") if r.strip()}


@pytest.mark.skipif(shutil.which("cppcheck") is None, reason="cppcheck not installed (apt-get install cppcheck)")
def test_misra_findings_are_the_documented_deviations(tmp_path):
    # a copy: the addon writes .dump / .ctu-info files next to the sources it checks
    for d in ("src", "include", "generated"):
        shutil.copytree(C / d, tmp_path / d)
    res = subprocess.run(["cppcheck", "--addon=misra", "-q", "--std=c99", "-Iinclude", "-Igenerated", "src", "include"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    found = set(re.findall(r"misra-c2012-(\d+\.\d+)", res.stderr + res.stdout))
    assert found, "cppcheck's MISRA addon reported nothing: did it run?"
    doc = documented_misra_deviations()
    assert found <= doc, f"undocumented MISRA findings: {sorted(found - doc)}"
    assert doc <= found, f"documented deviations cppcheck no longer reports (remove them): {sorted(doc - found)}"
