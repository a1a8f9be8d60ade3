"""`ddtrack bench`: speed, cost and footprint, measured in one run, written to out/benchmarks.md (or, with
`--update-docs`, the committed docs/benchmarks.md).

Timings are the best of `--repeat` runs (the least disturbed by other load on a shared
machine); ratios are taken between numbers of the same run.
"""
from __future__ import annotations

import os
import platform
import resource
import subprocess
import sys
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path

from ddtrack.c_export import ROOT as C_EXPORT
from ddtrack.codegen import config as config_mod
from ddtrack.codegen.design import design
from ddtrack.firmware import ARITHMETICS, Measurement, Pose, make_controller
from ddtrack.firmware.tracker import Tracker
from ddtrack.hil.sim import loop, peer, scenarios

CONTROLLERS = ("lqr", "pid", "flc")


@dataclass
class Section:
    title: str
    lines: list[str] = field(default_factory=list)

    def add(self, line: str) -> None:
        print(line, flush=True)
        self.lines.append(line)


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _available_ariths() -> list[str]:
    out = []
    d = design(config_mod.load().robot_set("calibrated"))
    for a in ARITHMETICS:
        try:
            make_controller("lqr", d.firmware, a)
            out.append(a)
        except NotImplementedError:
            pass
    return out


def sim_speed(repeat: int) -> Section:
    sec = Section("Simulation speed (closed loop, calibrated set, circle / Test 2, 3000 steps)")
    cfg = config_mod.load().robot_set("calibrated")
    d = design(cfg)
    sc = scenarios.build(cfg, "circle", 2)
    n = sc.n_steps
    sec.add("| controller | arithmetic | ddtrack steps/s | python-control steps/s | ratio |")
    sec.add("|---|---|---|---|---|")
    for kind in CONTROLLERS:
        ref = loop.run_case(d, sc, kind).record.wheel_ref
        t_peer = _best(lambda: peer.closed_loop(d, sc, kind, ref), repeat) if kind != "flc" else None
        for arith in _available_ariths():
            t_ours = _best(lambda: loop.run_case(d, sc, kind, arith), repeat)
            peer_txt = f"{n / t_peer:,.0f}" if t_peer else "- (no fuzzy block)"
            ratio = f"{t_peer / t_ours:.1f}" if t_peer else "-"
            sec.add(f"| {kind} | {arith} | {n / t_ours:,.0f} | {peer_txt} | {ratio} |")
    return sec


def alloc_per_step(steps: int = 10_000) -> Section:
    sec = Section(f"Memory: net bytes allocated by {steps:,} `step()` calls after warm-up (tracemalloc)")
    d = design(config_mod.load().robot_set("calibrated"))
    sec.add("| controller | arithmetic | net bytes | bytes/step |")
    sec.add("|---|---|---|---|")
    for kind in CONTROLLERS:
        for arith in _available_ariths():
            tr = Tracker(d.firmware, kind, arith)
            m, z0, z1 = Measurement(), Pose(0.0, 0.0, 0.1), Pose(0.004, 0.0005, 0.102)
            m.w_r, m.w_l, m.i_r, m.i_l = 4.0, 3.5, 0.5, 0.4
            # Warm up under tracing, so the state's own floats are traced objects on both sides.
            tracemalloc.start()
            for _ in range(100):
                tr.step(m, z0, z1)
            before = tracemalloc.take_snapshot()
            for _ in range(steps):
                tr.step(m, z0, z1)
            after = tracemalloc.take_snapshot()
            tracemalloc.stop()
            # Count what the firmware's own lines hold on to (the snapshots and this loop are not it).
            net = sum(s.size_diff for s in after.compare_to(before, "filename")
                      if f"{os.sep}firmware_py{os.sep}" in s.traceback[0].filename)
            sec.add(f"| {kind} | {arith} | {net} | {net / steps:.4f} |")
    return sec


def peak_rss_reproduce() -> Section:
    sec = Section("Memory: peak RSS of `ddtrack reproduce --no-figures --jobs 1`")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "ddtrack.hil.cli", "reproduce", "--no-figures", "--jobs", "1", "--out", tmp],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
    kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    sec.add(f"peak RSS {kib / 1024:.1f} MiB, wall {wall:.1f} s (one process, all runs including studies)")
    return sec


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{platform.system()} {platform.release()}, {os.cpu_count()} cores ({cpu}), "
            f"Python {platform.python_version()}")


C_DIR = C_EXPORT
C_UNITS = ("refgen", "lqr", "pid", "flc_exact", "flc_lut", "lqi", "outer")  # outer: pose estimator + law


def _callgrind_total(binary: Path, unit: str, n: int, tmp: Path) -> int:
    out = tmp / f"cg.{unit}.{n}"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(binary), unit, str(n)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for line in out.read_text().splitlines():
        if line.startswith(("summary:", "totals:")):
            return int(line.split()[1])
    raise RuntimeError(f"no totals in {out}")


def c_step_cost(args) -> Section:
    sec = Section("C step cost: instructions per step on the host build (valgrind callgrind, gcc -O2)")
    import shutil
    import tempfile

    if shutil.which("valgrind") is None or shutil.which("gcc") is None:
        sec.add("skipped: valgrind or gcc not installed (apt-get install valgrind gcc)")
        return sec
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        binary = tmp / "bench_steps"
        srcs = sorted(str(p) for p in (C_DIR / "src").glob("*.c"))
        subprocess.run(["gcc", "-std=c99", "-O2", f"-I{C_DIR / 'include'}", f"-I{C_DIR / 'generated'}", "-o",
                        str(binary), str(C_DIR / "test" / "bench_steps.c"), *srcs], check=True)
        sec.add("Counted as (total instructions at 2,000 steps - at 1,000 steps) / 1,000, which removes start-up; "
                "it includes the driver loop that makes the inputs (six LCG draws, about 60 instructions).")
        sec.add("")
        sec.add("| unit | instructions / step |")
        sec.add("|---|---|")
        for unit in C_UNITS:
            per = (_callgrind_total(binary, unit, 2000, tmp) - _callgrind_total(binary, unit, 1000, tmp)) / 1000
            sec.add(f"| {unit} | {per:,.0f} |")
    return sec


def cortex_m_size(args) -> Section:
    sec = Section("Cortex-M4F and M0 flash / RAM (`make -C c_export size`, arm-none-eabi-gcc -Os, --gc-sections)")
    import shutil

    if shutil.which("arm-none-eabi-gcc") is None:
        sec.add("skipped: arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)")
        return sec
    proc = subprocess.run(["make", "-s", "-C", str(C_DIR), "size"], capture_output=True, text=True)
    if proc.returncode != 0:
        sec.add(f"`make size` failed: {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode}")
        return sec
    sec.add("```")
    for line in proc.stdout.strip().splitlines():
        sec.add(line)
    sec.add("```")
    return sec


def hil_section(args) -> Section:
    sec = Section("HIL: lockstep cycles per second and real-time jitter (virtual bus, this host)")
    import tempfile

    from ddtrack.hil.studies import bench_hil

    steps = 1000 if args.quick else 3000
    seconds = 10.0 if args.quick else 60.0
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        sec.add(f"Lockstep, circle / Test 1, {steps} cycles (target >= {bench_hil.TARGET_LOCKSTEP:.0f} cycles/s):")
        sec.add("")
        sec.add("| controller | in-process cycles/s | virtual bus, one CPU | ratio | virtual bus, two CPUs | EM identical |")
        sec.add("|---|---|---|---|---|---|")
        for ctl in CONTROLLERS:
            r = bench_hil.lockstep(ctl, steps, tmp, vcan=False)
            sec.add(f"| {ctl} | {r['inprocess_cycles_per_s']:,.0f} | {r['virtual_cycles_per_s']:,.0f} | "
                    f"{r['virtual_cycles_per_s'] / r['inprocess_cycles_per_s']:.2f} | "
                    f"{r['virtual_2cpu_cycles_per_s']:,.0f} | {r['virtual_identical'] and r['virtual_2cpu_identical']} |")
        st = bench_hil.cpu_stalls(bench_hil.STALL_SECONDS)
        sec.add("")
        sec.add(f"CPU availability: a loop that never blocks, {st['seconds']:g} s, did not run for {st['stalls']} "
                f"stretches > {st['threshold_ms']:g} ms (longest {st['max_ms']:.1f} ms, "
                f"{st['stalled_ms'] / (st['seconds'] * 10):.2f} % of the time): the floor under any real-time figure "
                "below (docs/hil.md, Bench).")
        r = bench_hil.realtime(seconds, tmp, "virtual")
        la, rt = r["lateness"], r["round_trip"]
        sec.add("")
        sec.add(f"Real time, {seconds:g} s ({r['periods']} periods of 10 ms), LQR: tick lateness p50 "
                f"{la['p50_ms']:.3f} ms, p99 {la['p99_ms']:.3f} ms, max {la['max_ms']:.3f} ms; round trip p50 "
                f"{rt['p50_ms']:.3f} ms, p99 {rt['p99_ms']:.3f} ms; {r['misses']} missed deadlines, "
                f"{r['overruns']} overruns (target p99 < {bench_hil.TARGET_P99_MS:g} ms and no miss). "
                "vcan figures: `ddtrack hil vm -- python -m ddtrack.hil.studies.bench_hil` (software emulation, see docs/hil.md).")
    return sec


EXTRA_SECTIONS = {"c": c_step_cost, "size": cortex_m_size, "hil": hil_section}
