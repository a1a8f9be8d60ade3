"""`ddtrack bench`, the C firmware: instructions per call of each step function alone, on the host
(x86-64, gcc -O2, valgrind callgrind `--toggle-collect=<step function>`, total / calls) and on the
emulated Cortex-M4F and Cortex-M0 (ddtrack.codegen.cbuild.pil: the `make -C c_export cm4f cm0`
objects, -Os, unicorn), with flash, state and stack per unit.

Inputs, the same on every target:
- "driver": c_export/test/bench_steps.c's pseudo-random inputs (its LCG, replicated in `driver_inputs`;
  the sum of the outputs printed by the host driver is checked against the cores' sum);
- "closed loop": the calibrated eight, Test 2 (3,000 periods), each controller with the outer loop:
  per unit through the module calls (bindings.CTracker), the whole tracker through ddt_tracker_step
  (bindings.CTopTracker); mean and worst over the run.

    python -m ddtrack.hil.studies.bench_c [--portable] [--json]   # the host counts alone, a markdown table
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ddtrack.c_export import ROOT as C_EXPORT
from ddtrack.codegen import cgen
from ddtrack.codegen import config as config_mod
from ddtrack.codegen.cbuild import build as cbuild
from ddtrack.codegen.cbuild import pil
from ddtrack.codegen.cbuild.bindings import (
    TRACKER_KINDS,
    CTopTracker,
    CTracker,
    FlcS,
    LqiS,
    LqrS,
    MeasQ,
    PidS,
    PoseEstS,
    PoseLawS,
    PoseQ_,
    RefGenS,
    TrackerS,
    WheelRefQ_,
)
from ddtrack.codegen.design import design
from ddtrack.hil.can.run import truncate
from ddtrack.hil.sim import loop, scenarios

# unit: (step functions the unit is, bench_steps.c's name, size program of `make size`)
UNITS = {
    "LQR": (("ddt_lqr_step",), "lqr", "lqr"),
    "PID": (("ddt_pid_step",), "pid", "pid"),
    "FLC LUT": (("ddt_flc_step_lut",), "flc_lut", "flc_lut"),
    "FLC exact": (("ddt_flc_step_exact",), "flc_exact", "flc_exact"),
    "LQI": (("ddt_lqi_step",), "lqi", "lqi"),
    "outer loop": (("ddt_pose_est_step", "ddt_pose_law_step"), "outer", "outer"),
    "refgen": (("ddt_refgen_step",), "refgen", "refgen"),
}
KINDS = (("lqr", "exact"), ("pid", "exact"), ("flc", "exact"), ("flc", "lut"), ("lqi", "exact"))
TRACKER_UNITS = {f"tracker ({k}{'' if p == 'exact' or k != 'flc' else ' lut'}+pose)":
                 f"tracker_{k if k != 'flc' else 'flc_' + p}" for k, p in KINDS}
DRIVER_STEPS = 1000
CLOSED_LOOP = ("eight", 2)


# ---- the host: callgrind on the step alone ---------------------------------------------------------------

# unit (bench_steps.c argument) -> the functions whose instructions are counted (one call each per step)
STEP_FUNCTIONS = {name: fns for fns, name, _ in UNITS.values()}
# The issue-12 targets on x86-64 -O2 (docs/c_export.md)
TARGETS_X86 = {"lqr": 50, "pid": 90, "flc_lut": 120, "refgen": 100}
# ... and on the Cortex-M4 (emulator count, worst case), by the rows of the section's table
TARGETS_M4 = {"LQR": 60, "PID": 90, "FLC LUT": 150, "refgen": 120}
TARGET_KEYS = {"LQR": "lqr", "PID": "pid", "FLC LUT": "flc_lut", "refgen": "refgen"}
# the whole ddt_tracker with the LUT path: flash (M4F, M0) and RAM = state + deepest stack [bytes]
TARGET_FLASH = {"m4": 12 * 1024, "m0": 14 * 1024}
TARGET_RAM = 512
STEPS = DRIVER_STEPS


class BenchUnavailable(RuntimeError):
    """gcc or valgrind is missing."""


def build(tmp: Path, c_dir: Path = C_EXPORT, cflags: tuple[str, ...] = (), gen_dir: Path | None = None) -> Path:
    """bench_steps.c with the firmware, gcc -O2 (+ cflags), the headers in gen_dir (default: the committed ones)."""
    if shutil.which("gcc") is None or shutil.which("valgrind") is None:
        raise BenchUnavailable("gcc or valgrind not installed (apt-get install gcc valgrind)")
    binary = tmp / "bench_steps"
    srcs = sorted(str(p) for p in (c_dir / "src").glob("*.c"))
    subprocess.run(["gcc", "-std=c99", "-O2", *cflags, f"-I{c_dir / 'include'}", f"-I{gen_dir or c_dir / 'generated'}",
                    "-o", str(binary), str(c_dir / "test" / "bench_steps.c"), *srcs], check=True)
    return binary


def callgrind_per_call(binary: Path, name: str, functions: tuple[str, ...], n: int, tmp: Path) -> tuple[float, int]:
    """(instructions per step inside `functions` and what they call, the driver's printed output sum)."""
    out = tmp / f"cg.{name}"
    res = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                          *(f"--toggle-collect={f}" for f in functions), str(binary), name, str(n)],
                         check=True, capture_output=True, text=True)
    for line in out.read_text().splitlines():
        if line.startswith(("summary:", "totals:")):
            return int(line.split()[1]) / n, int(res.stdout.strip())
    raise RuntimeError(f"callgrind wrote no totals to {out}")


def step_counts(units: tuple[str, ...] | None = None, n: int = STEPS, c_dir: Path = C_EXPORT,
                cflags: tuple[str, ...] = ()) -> dict[str, float]:
    """Instructions per step of each unit's step function(s) alone (x86-64 host, gcc -O2 + cflags)."""
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        binary = build(tmp, c_dir, cflags)
        return {u: callgrind_per_call(binary, u, STEP_FUNCTIONS[u], n, tmp)[0] for u in (units or tuple(STEP_FUNCTIONS))}


def markdown(counts: dict[str, float], portable: dict[str, float] | None = None) -> list[str]:
    head = "| unit | step functions counted | instructions / step |" + (" portable C (-DDDT_PORTABLE) |" if portable else "")
    lines = [head, "|---|---|---|" + ("---|" if portable else "")]
    for u, v in counts.items():
        t = TARGETS_X86.get(u)
        row = f"| {u} | {' + '.join(STEP_FUNCTIONS[u])} | {v:,.0f}{f' (target <= {t})' if t else ''} |"
        if portable:
            row += f" {portable[u]:,.0f} |"
        lines.append(row)
    return lines


# ---- the same inputs on the emulated cores ---------------------------------------------------------------

def driver_inputs(n: int):
    """bench_steps.c's inputs, step by step: (m, r, p0, p1) as integer tuples."""
    lcg = 12345

    def noise(amplitude: int) -> int:
        nonlocal lcg
        lcg = (lcg * 1664525 + 1013904223) & 0xFFFF_FFFF
        return ((lcg >> 8) * 2 * amplitude) // (1 << 24) - amplitude  # non-negative: C's / is this floor

    p0 = (0, 0, 0)
    r = (5 << 21, 4 << 21)
    for _ in range(n):
        m = (r[0] + noise(1 << 21), r[1] + noise(1 << 21), (1 << 21) + noise(1 << 22), (1 << 21) + noise(1 << 22))
        x = p0[0] + (1 << 48) + noise(1 << 20)
        y = p0[1] + noise(1 << 30)
        p1 = (x, y, (p0[2] + (1 << 22)) & 0xFFFF_FFFF)
        yield m, r, p0, p1
        p0 = p1


def _set(rec, values, names):
    for f, v in zip(names, values):
        setattr(rec, f, v)
    return rec


def run_driver(lib, name: str, n: int) -> int:
    """bench_steps.c's loop for unit `name` through `lib` (a CLib or PilLib): the output sum (uint32)."""
    from ctypes import byref

    M, R, P0, P1 = MeasQ(), WheelRefQ_(), PoseQ_(), PoseQ_()
    sink = 0
    st = {"lqr": LqrS(), "pid": PidS(), "flc": FlcS(), "lqi": LqiS(), "rg": RefGenS(), "est": PoseEstS(),
          "law": PoseLawS(), "tr": TrackerS()}
    lib.refgen_init(byref(st["rg"]))
    lib.lqr_init(byref(st["lqr"]))
    lib.pid_init(byref(st["pid"]))
    lib.flc_init(byref(st["flc"]))
    lib.lqi_init(byref(st["lqi"]))
    lib.pose_est_init(byref(st["est"]), 0)
    lib.pose_law_init(byref(st["law"]))
    if name.startswith("tracker_"):
        kind = name[len("tracker_"):]
        code = TRACKER_KINDS[("flc", kind[4:]) if kind.startswith("flc_") else (kind, "exact")]
        lib.tracker_init(byref(st["tr"]), code, 1, 0)
    step = {"lqr": lambda: lib.lqr_step(byref(st["lqr"]), byref(M), byref(R)).contents.v_r,
            "pid": lambda: lib.pid_step(byref(st["pid"]), byref(M), byref(R)).contents.v_r,
            "flc_exact": lambda: lib.flc_step_exact(byref(st["flc"]), byref(M), byref(R)).contents.v_r,
            "flc_lut": lambda: lib.flc_step_lut(byref(st["flc"]), byref(M), byref(R)).contents.v_r,
            "lqi": lambda: lib.lqi_step(byref(st["lqi"]), byref(M), byref(R)).contents.v_r,
            "refgen": lambda: lib.refgen_step(byref(st["rg"]), byref(P0), byref(P1)).contents.w_r,
            "outer": lambda: lib.pose_law_step(byref(st["law"]), byref(R), byref(P0),
                                               lib.pose_est_step(byref(st["est"]), byref(M), None)).contents.w_r,
            }.get(name, lambda: lib.tracker_step(byref(st["tr"]), byref(M), None, byref(P0), byref(P1)).contents.v_r)
    for m, r, p0, p1 in driver_inputs(n):
        _set(M, m, ("w_r", "w_l", "i_r", "i_l"))
        _set(R, r, ("w_r", "w_l"))
        _set(P0, p0, ("x", "y", "theta"))
        _set(P1, p1, ("x", "y", "theta"))
        sink = (sink + step()) & 0xFFFF_FFFF
    return sink


def _sum_stats(lib, functions) -> tuple[float, int, int]:
    """(mean, worst, deepest stack) of a unit: its functions' counts added per step (one call each a step)."""
    ss = [lib.stats[f] for f in functions]
    return sum(s.mean for s in ss), sum(s.worst for s in ss), max(s.stack for s in ss)


def pil_costs(d, core: str, n_driver: int, steps: int | None) -> dict:
    """Per unit on one core: driver mean/worst/stack and output sum; closed-loop mean/worst/stack."""
    out: dict[str, dict] = {}
    elf = pil.build_elfs(d.firmware)[core]
    sha = cgen.provenance(d.firmware)
    for unit, (fns, name, _) in list(UNITS.items()):
        lib = pil.PilLib(elf, core, sha)
        s = run_driver(lib, name, n_driver)
        out[unit] = {"driver": (*_sum_stats(lib, fns), s)}
    for unit, name in TRACKER_UNITS.items():
        lib = pil.PilLib(elf, core, sha)
        s = run_driver(lib, name, n_driver)
        out[unit] = {"driver": (*_sum_stats(lib, ("ddt_tracker_step",)), s)}
    sc = truncate(scenarios.build(d.config, *CLOSED_LOOP), steps)
    t0 = time.perf_counter()
    periods = 0
    ctl_unit = {("lqr", "exact"): "LQR", ("pid", "exact"): "PID", ("flc", "exact"): "FLC exact",
                ("flc", "lut"): "FLC LUT", ("lqi", "exact"): "LQI"}
    for kind, path in KINDS:
        lib = pil.PilLib(elf, core, sha)
        loop.run_case(d, sc, f"{kind}+pose", f"pil-{core}", flc_path=path,
                      tracker=CTracker(lib, d.firmware, kind, path, outer=True))
        unit = ctl_unit[(kind, path)]
        out[unit]["loop"] = _sum_stats(lib, UNITS[unit][0])
        for unit in ("refgen", "outer loop"):  # under every controller: the worst of the five runs
            new = _sum_stats(lib, UNITS[unit][0])
            prev = out[unit].get("loop", new)
            out[unit]["loop"] = tuple(max(a, b) for a, b in zip(prev, new))
        lib = pil.PilLib(elf, core, sha)
        loop.run_case(d, sc, f"{kind}+pose", f"pil-{core}", flc_path=path,
                      tracker=CTopTracker(lib, d.firmware, kind, path, outer=True))
        name = f"tracker_{kind if kind != 'flc' else 'flc_' + path}"
        unit = next(u for u, nm in TRACKER_UNITS.items() if nm == name)
        out[unit]["loop"] = _sum_stats(lib, ("ddt_tracker_step",))
        periods += 2 * sc.n_steps
    out["_time_per_period"] = (time.perf_counter() - t0) / periods
    out["_periods"] = sc.n_steps
    return out


# ---- flash, state and the static stack bound -----------------------------------------------------------

def sizes(gen_dir: Path, build_dir: Path) -> dict[str, dict[str, tuple[int, int, str]]]:
    """`make size` for these headers: {core: {program: (flash, state, static stack)}}."""
    res = cbuild.make(["size"], gen_dir, build_dir)
    table: dict[str, dict[str, tuple[int, int, str]]] = {}
    core = None
    for line in res.stdout.splitlines():
        m = re.match(r"== (cm4f|cm0):", line)
        if m:
            core = {"cm4f": "m4", "cm0": "m0"}[m.group(1)]
            table[core] = {}
            continue
        parts = line.split()
        if core and len(parts) == 4 and parts[1].isdigit():
            table[core][parts[0]] = (int(parts[1]), int(parts[2]), parts[3])
    return table


# ---- the section ----------------------------------------------------------------------------------------

def section(args, Section):
    sec = Section("C firmware: instructions per call of the step alone (host callgrind, Cortex-M4F and M0 "
                  "on unicorn), flash and RAM")
    missing = [t for t in ("gcc", "valgrind", "arm-none-eabi-gcc") if shutil.which(t) is None]
    if missing or pil.unicorn is None:
        sec.add(f"skipped: {', '.join(missing) or 'the unicorn package'} not installed "
                "(apt-get install gcc valgrind gcc-arm-none-eabi libnewlib-arm-none-eabi; pip install unicorn pyelftools)")
        return sec
    quick = getattr(args, "quick", False)
    d = design(config_mod.load().robot_set("calibrated"))
    n = 300 if quick else DRIVER_STEPS
    steps = 500 if quick else None
    elfs = pil.build_elfs(d.firmware)
    build_dir = elfs["m4"].parent.parent
    gen_dir = build_dir / "generated"
    sz = sizes(gen_dir, build_dir)
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        binary = build(tmp, gen_dir=gen_dir)
        host = {u: callgrind_per_call(binary, name, fns, n, tmp) for u, (fns, name, _) in UNITS.items()}
        host.update({u: callgrind_per_call(binary, name, ("ddt_tracker_step",), n, tmp)
                     for u, name in TRACKER_UNITS.items()})
    cores = {}
    for core in pil.CORES:
        t0 = time.perf_counter()
        cores[core] = pil_costs(d, core, n, steps)
        cores[core]["_wall"] = time.perf_counter() - t0
    for u in host:
        for core in pil.CORES:
            if cores[core][u]["driver"][3] != host[u][1]:
                raise RuntimeError(f"{u} on the {pil.CORE_NAMES[core]}: output sum {cores[core][u]['driver'][3]} "
                                   f"!= the host driver's {host[u][1]}: not the same inputs or not the same code")
    periods = cores["m4"]["_periods"]
    sec.add(f"Instructions per call of the step function alone, both wheels. Host: x86-64, `gcc -O2`, "
            f"`valgrind --tool=callgrind --toggle-collect=<step function>` over {n:,} calls of "
            "c_export/test/bench_steps.c, collected instructions / calls (the driver's input draws and "
            "dispatch are outside the toggle). Cortex-M4F and M0: the `make -C c_export cm4f cm0` objects "
            "(`-Os`) linked by `make pil` and run on the unicorn engine (codegen/cbuild/pil.py), the "
            "same inputs (their output sums equal the host driver's); instructions issued, IT-block "
            "instructions whose condition fails included. \"loop\": the calibrated "
            f"{CLOSED_LOOP[0]} / Test {CLOSED_LOOP[1]}, {periods:,} periods, each controller with the outer "
            "loop (units through their own calls, the tracker through `ddt_tracker_step`); the refgen "
            "and outer-loop rows are the worst over the five runs. No cycle counts: see docs/c_export.md (PIL).")
    sec.add("")
    sec.add("| unit | x86-64 driver | M4F driver mean / worst | M4F loop mean / worst | "
            "M0 driver mean / worst | M0 loop mean / worst | target x86-64 / M4F worst |")
    sec.add("|---|---|---|---|---|---|---|")
    for u in host:
        row = [u, f"{host[u][0]:,.0f}"]
        for core in pil.CORES:
            dm, dw = cores[core][u]["driver"][:2]
            lm, lw = cores[core][u]["loop"][:2]
            row += [f"{dm:,.0f} / {dw:,}", f"{lm:,.0f} / {lw:,}"]
        if u in TARGETS_M4:
            x86_t, m4_t = TARGETS_X86[TARGET_KEYS[u]], TARGETS_M4[u]
            worst = max(cores["m4"][u]["driver"][1], cores["m4"][u]["loop"][1])
            ok = host[u][0] <= x86_t and worst <= m4_t
            row.append(f"<= {x86_t} / <= {m4_t}: {'met' if ok else 'NOT MET'}")
        else:
            row.append("-")
        sec.add("| " + " | ".join(row) + " |")
    sec.add("")
    sec.add("Flash and RAM, arm-none-eabi-gcc -Os (`make -C c_export size`: flash = text + data of the unit's "
            "size program over the empty one; state = its static records). Stack: gcc's bound (-fstack-usage "
            "call graph, c_export/test/stack.awk; \"+\": plus a libgcc helper's frame, which gcc does not "
            "see) and the deepest use measured on the emulated core over the driver and loop runs (stack "
            "painted before each call, scanned after). RAM = state + measured stack.")
    sec.add("")
    sec.add("| unit | M4F flash | M4F state | M4F stack bound / measured | M4F RAM | M0 flash | M0 state | "
            "M0 stack bound / measured | M0 RAM |")
    sec.add("|---|---|---|---|---|---|---|---|---|")
    size_prog = {u: p for u, (_, _, p) in UNITS.items()}
    size_prog.update({u: "tracker" for u in TRACKER_UNITS})
    for u in host:
        row = [u]
        for core in pil.CORES:
            flash, state, bound = sz[core][size_prog[u]]
            measured = max(cores[core][u]["driver"][2], cores[core][u]["loop"][2])
            row += [f"{flash:,}", f"{state}", f"{bound} / {measured}", f"{state + measured}"]
        sec.add("| " + " | ".join(row) + " |")
    tracker = next(iter(TRACKER_UNITS))
    verdicts = []
    for core in pil.CORES:
        flash, state, _ = sz[core]["tracker"]
        ram = state + max(max(cores[core][u]["driver"][2], cores[core][u]["loop"][2]) for u in TRACKER_UNITS)
        verdicts.append(f"{pil.CORE_NAMES[core]} flash {flash:,} B (target <= {TARGET_FLASH[core]:,}: "
                        f"{'met' if flash <= TARGET_FLASH[core] else 'NOT MET'}), RAM {ram} B (target <= {TARGET_RAM}: "
                        f"{'met' if ram <= TARGET_RAM else 'NOT MET'})")
    sec.add("")
    sec.add(f"Targets (issue 12), the whole `ddt_tracker` ({tracker.split(' ')[0]} rows, every controller and "
            "the LUT path built in): " + "; ".join(verdicts) + ".")
    sec.add("")
    sec.add("Emulation speed (this machine): " + "; ".join(
        f"{pil.CORE_NAMES[c]} {cores[c]['_time_per_period'] * 1e3:.2f} ms per closed-loop period with the Python plant, "
        f"{cores[c]['_wall']:.0f} s for this section's runs" for c in pil.CORES) + ".")
    return sec


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ddtrack.hil.studies.bench_c", description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--steps", type=int, default=STEPS)
    p.add_argument("--portable", action="store_true", help="also count the portable C path (-DDDT_PORTABLE)")
    args = p.parse_args(argv)
    try:
        counts = step_counts(n=args.steps)
        port = step_counts(n=args.steps, cflags=("-DDDT_PORTABLE",)) if args.portable else None
    except BenchUnavailable as e:
        print(f"ddtrack: error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"x86_64_O2": counts, **({"portable": port} if port else {})}, indent=2))
    else:
        print("\n".join(markdown(counts, port)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
