"""`ddtrack bench`: speed, cost and footprint, measured in one run, written to out/benchmarks.md (or, with
`--update-docs`, the committed docs/benchmarks.md).

Timings are the best of `--repeat` runs (the least disturbed by other load on a shared
machine); ratios are taken between numbers of the same run.

Where firmware_py's fixed-point rows spend a step (CPU time, lqr and pid on circle / Test 2, the step
of each part replaced in turn by a constant; shared 2-core machine at load 12, December 2026): the
harness (the plant's C call, the loop) 3.9-4.2 us, the reference generator's step_q 4.9-5.2 us (its
sin/cos alone about 2 us), the LQR's step_q 2.9 us, the PID's 5.4 us; the float row's whole step
6.5 us; the nlsys peer about 100-150 us. What is left is the integer arithmetic itself: the int64
products are multi-digit Python ints, each operation an allocation (cProfile and line_profiler: no
call, conversion or attribute chain stands out any more).

Instructions a period (valgrind callgrind over one run_case, circle / Test 2, 3000 periods; load-independent,
December 2026, issue 16): lqr fixed 62.7k before, 59.0k after the plant's per-period call left ctypes
(ctypes' argument conversion and libffi: 3.3k a call, the extension entry 0.24k; the C plant itself
14.7k, a quarter of the period, most of it libm's sin and cos); pid fixed 70.6k -> 65.0k. What is
left is the interpreter on integer arithmetic: allocating and freeing the multi-digit results
(obmalloc about 6k a period) and comparisons against the int32 bounds, which are two-digit ints and
so never take the interpreter's small-int fast path.
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path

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


def _best_cpu(fn, repeat: int) -> float:
    """Best CPU time (time.process_time) of `repeat` calls: a single-threaded run's own work, which a busy
    shared machine inflates far less than wall time."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def _c_firmware(d):
    """The C firmware library for design `d` (no sanitizer), or the reason it cannot be had."""
    from ddtrack.codegen.cbuild import build

    try:
        return build.load(d.firmware, sanitize=""), ""
    except Exception as exc:  # noqa: BLE001 - no compiler / make: the row says so
        return None, str(exc).splitlines()[0]


SIM_TARGET = 10.0  # issue 16: ddtrack >= 10x the fair python-control peer


def sim_speed(repeat: int) -> Section:
    from ddtrack.codegen.cbuild.bindings import CTopTracker
    from ddtrack.hil.sim import cplant

    sec = Section("Simulation speed (closed loop, calibrated set, circle / Test 2, 3000 steps)")
    cfg = config_mod.load().robot_set("calibrated")
    d = design(cfg)
    sc = scenarios.build(cfg, "circle", 2)
    n = sc.n_steps
    lib, why = _c_firmware(d)
    c_plant = cplant.lib() is not None
    sec.add(f"Steps per second of CPU time (`time.process_time`; ddtrack and the nlsys peer: best of {max(3, repeat)} "
            "runs timed in turn, the slow peers one run; each run is one thread). "
            "Every row is the same loop: desired poses in, reference generator, wheel-speed controller, plant "
            "(RK4, 10 sub-steps of 1 ms, ZOH), seeded measurement noise, poses out; the peers agree with ddtrack "
            "to 1e-12 m (python-control) and 1e-9 m (solve_ivp), tests/test_peer.py.")
    sec.add("")
    sec.add("- **ddtrack**: `run_case` with the compiled plant (`plant='c'`, hil/sim/plant_c.c, bit-identical to "
            "the Python plant) and the firmware named in the column: firmware_py (float or fixed point, in Python) "
            "or the C firmware (c_export, fixed point, via ctypes; bit-identical to firmware_py fixed). "
            "`python plant`: the same with `plant='python'`, the readable reference. firmware_py fixed point on "
            "the C plant is driven as the C firmware's `ddt_tracker_step` is: integers across the boundary "
            "(`Tracker.step_q`), the desired poses quantized once a run, the measurement quantized and the volts "
            "dequantized inside the plant's C call a period (`ddp_period_q`; the conversions of firmware_py/fixed.py, "
            "bit for bit, tests/test_plant.py); the firmware's own arithmetic runs in Python. The plant's per-period "
            "call goes through the plant library's own CPython extension entry (built into the same .so where "
            "Python's headers are at hand; ctypes otherwise, the same C, tests/test_plant.py): ctypes' argument "
            "conversion and libffi set-up cost more than the firmware's LQR step." +
            ("" if c_plant else f" (C plant unavailable here: {cplant.why()}; the Python plant ran)"))
    sec.add("  Why a C plant and not numba: the project already builds host C with its toolchain and binds it with "
            "ctypes (codegen/cbuild), so it adds no dependency and no JIT warm-up to every process (numba's import "
            "and first compile cost more than a whole run); written in the Python plant's order of operations and "
            "built with -ffp-contract=off, it is bit-identical to it (tests/test_plant.py), and it can step with the "
            "C firmware with no Python in between (the `C (c_export)` rows: one C call a run).")
    sec.add("- **nlsys** (the fair python-control peer; the ratio column is against it): the whole loop as ONE "
            "discrete `control.nlsys`, its update on plain floats with RK4 written out by hand, run by "
            "`control.input_output_response` (hil/sim/peer.py `nlsys_loop`).")
    sec.add("- **solve_ivp** (the fair scipy peer): the same controller code each period, the plant by "
            "`scipy.integrate.solve_ivp` (RK45, rtol 1e-8, atol 1e-10) over the period (`ivp_loop`).")
    sec.add("- **blocks** (the peer before issue 16): plant and controller as two `nlsys` joined by `interconnect`, "
            "the plant's RK4 on numpy 7-vectors, the reference an input (`closed_loop`).")
    sec.add("")
    sec.add("| controller | firmware | ddtrack steps/s | python plant | nlsys | **ratio** | solve_ivp | ratio | "
            "blocks | ratio |")
    sec.add("|---|---|---|---|---|---|---|---|---|---|")
    fast = max(3, repeat)  # the cheap runs, repeated more: a busy machine's noise is in the minimum less
    short: list[str] = []  # rows under the target against a fair peer
    for kind in CONTROLLERS:
        rows = [(f"firmware_py {a}", a, None) for a in _available_ariths()]
        rows.append(("C (c_export) fixed", "c", "c"))  # arith "c": run_case steps it in one C call a run

        def ours(arith, fw, plant, kind=kind):
            tr = CTopTracker(lib, d.firmware, kind) if fw == "c" else None
            return loop.run_case(d, sc, kind, arith, tracker=tr, plant=plant)

        # Interleaved: ddtrack and the nlsys peer timed in turn, so both see the same load.
        best: dict = {}
        for _ in range(fast):
            for label, arith, fw in rows:
                if fw != "c" or lib is not None:
                    t = _best_cpu(lambda a=arith, f=fw: ours(a, f, "auto"), 1)
                    best[label] = min(best.get(label, t), t)
            if kind != "flc":
                t = _best_cpu(lambda k=kind: peer.nlsys_loop(d, sc, k), 1)
                best["nlsys"] = min(best.get("nlsys", t), t)
        if kind != "flc":
            ref = loop.run_case(d, sc, kind).record.wheel_ref
            best["ivp"] = _best_cpu(lambda k=kind: peer.ivp_loop(d, sc, k), 1)
            best["blocks"] = _best_cpu(lambda k=kind, r=ref: peer.closed_loop(d, sc, k, r), 1)
        for label, arith, fw in rows:
            if label not in best:
                sec.add(f"| {kind} | {label} | - ({why}) | | | | | | | |")
                continue
            t_c = best[label]
            t_py = _best_cpu(lambda a=arith, f=fw: ours(a, f, "python"), 1)
            cells = [f"{n / t_c:,.0f}", f"{n / t_py:,.0f}"]
            for key in ("nlsys", "ivp", "blocks"):
                if key in best:
                    r = best[key] / t_c
                    if key != "blocks" and r < SIM_TARGET:
                        short.append(f"{kind} {label} against {'nlsys' if key == 'nlsys' else 'solve_ivp'} ({r:.1f})")
                    cells += [f"{n / best[key]:,.0f}", f"**{r:.1f}**" if key == "nlsys" else f"{r:.1f}"]
                else:
                    cells += ["- (no fuzzy block)" if key == "nlsys" else "-", "-"]
            sec.add(f"| {kind} | {label} | " + " | ".join(cells) + " |")
    sec.add("")
    sec.add(f"Target (issue 16): ratio >= {SIM_TARGET:g} against both fair peers (nlsys, solve_ivp), float and fixed "
            "point; the FLC rows have no peer (python-control has no fuzzy block). This run: " +
            ("every row with a peer meets it." if not short else "under it: " + "; ".join(short) + ". firmware_py's "
             "fixed point mirrors the C op for op in Python integers (int64 products are multi-digit Python ints); "
             "its remaining cost is that arithmetic (the profile: hil/studies/bench.py docstring)."))
    return sec


SWEEP_NS = (10, 100, 1000)
SWEEP_REPEAT_MAX_N = 100  # the sweeps up to this size are repeated (--repeat) and the fastest kept
SWEEP_TARGET = 1.8  # issue 16: 2 workers >= 1.8x on N >= 100 (two idle cores)


def _spin(n: int) -> None:
    x = 0
    for i in range(n):
        x += i * i


def _spin_wall(procs: int, n: int) -> float:
    """Wall time of `procs` forked processes each running `_spin(n)` at once."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    ps = [ctx.Process(target=_spin, args=(n,)) for _ in range(procs)]
    t0 = time.perf_counter()
    for p in ps:
        p.start()
    for p in ps:
        p.join()
    return time.perf_counter() - t0


def parallel_floor(n: int = 2_000_000) -> float:
    """The speed-up this machine gives two processes of a pure CPU loop over one, now: 2 * T(1) / T(2),
    T(p) the wall time of p processes each doing the same work (2.0 on two idle cores; another
    process's load shows as less). What the sweep's wall speed-up can reach at this moment."""
    return 2 * _spin_wall(1, n) / _spin_wall(2, n)


def sweep_scaling(args) -> Section:
    """Runs per second of `ddtrack sweep` over N, on 1 and 2 workers, wall and CPU time, beside the
    machine's parallel floor measured just before each sweep."""
    from ddtrack.hil.studies import sweep

    sec = Section("Sweep: cost against runs and workers (lqr, circle / Test 2, 3000 steps a run)")
    cfg = config_mod.load()
    ns = SWEEP_NS[:2] if args.quick else SWEEP_NS
    c = cfg.robot_set("calibrated")
    d = design(c)
    reps = 1 if getattr(args, "quick", False) else max(1, getattr(args, "repeat", 1))
    sc = scenarios.build(c, "circle", 2)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(10):
        loop.run_case(d, sc, "lqr")
    one_wall, one_cpu = (time.perf_counter() - t0) / 10, (time.process_time() - c0) / 10
    sec.add(f"One scalar run (`run_case`, the reference for N = 10): {one_wall * 1e3:.1f} ms wall, "
            f"{one_cpu * 1e3:.1f} ms CPU. CPU time of a sweep = this process and its worker processes (getrusage); "
            "wall time on a shared machine includes waiting for a core, so the CPU column is the cost and the "
            "wall column what one sees. **Machine floor**: the wall speed-up two processes of a pure-Python CPU "
            "loop get over one (`parallel_floor`: 2 T(1) / T(2), about a second), measured before, between and after "
            "the two sweeps of a row and averaged: 2.0 on two idle cores, less when other processes hold a core; on a "
            "machine whose load changes within the sweep's seconds it is a rough guide (vs floor can exceed 1). "
            "**vs floor**: the sweep's speed-up divided by it, how much of the parallelism the machine offered at "
            "that moment the sweep used. " +
            (f"Each sweep of N <= {SWEEP_REPEAT_MAX_N} ran {reps} times, 1 and 2 workers in turn, and the row is "
             "its fastest run (wall time; timeit's convention: the least disturbed run), the floor the mean over "
             "all of them; N = 1000 ran once each." if reps > 1 else "Each sweep ran once."))
    sec.add("")
    sec.add("| runs N | workers | wall s | runs/s (wall) | CPU s | CPU ms / run | speed-up (wall) vs 1 worker | "
            "machine floor | vs floor |")
    sec.add("|---|---|---|---|---|---|---|---|---|")
    worst = None
    for n in ns:
        spec = sweep.SweepSpec(runs=n, seed=0, controllers=("lqr",), trajectory="circle", test=2)
        floors = [parallel_floor()]
        res: list = [None, None]
        for _ in range(reps if n <= SWEEP_REPEAT_MAX_N else 1):
            for j, jobs in enumerate((1, 2)):  # 1 and 2 workers in turn, each repeat: both see the same load
                r = sweep.run_sweep(cfg, spec, jobs)
                if res[j] is None or r.wall_time < res[j].wall_time:
                    res[j] = r
                floors.append(parallel_floor())  # between the sweeps and after them: the floor brackets both
        up, fl = res[0].wall_time / res[1].wall_time, sum(floors) / len(floors)
        if n >= 100:
            worst = up if worst is None else min(worst, up)
        for r, cells in zip(res, (["", "", ""], [f"{up:.2f}", f"{fl:.2f}", f"{up / fl:.2f}"])):
            sec.add(f"| {n} | {r.jobs} ({r.backend}) | {r.wall_time:.2f} | {n / r.wall_time:.1f} | {r.cpu_time:.2f} | "
                    f"{r.cpu_time / n * 1e3:.1f} | " + " | ".join(cells) + " |")
    sec.add("")
    sec.add(f"N = 10 against 10 scalar runs: {10 * one_wall:.2f} s wall, {10 * one_cpu:.2f} s CPU (the sweep adds the "
            "scenario builds, the metrics and, with 2 workers, starting them). Targets (issue 16): N = 10 no dearer "
            f"than 10 scalar runs plus start-up; 2 workers >= {SWEEP_TARGET:g}x on N >= 100, which needs two idle "
            "cores (a machine floor near 2.0)." + ("" if worst is None else
            f" This run: {worst:.2f}x at worst on N >= 100 "
            f"({'met' if worst >= SWEEP_TARGET else 'not met; see the machine floor beside it'})."))
    return sec


# A small interpreter forks the command and waits for it: a child of this (large) process would report
# this process's resident set as its peak, since Linux keeps the pre-exec peak in the child's maxrss.
_MEASURE = ("import os, sys, time\nt = time.perf_counter()\npid = os.fork()\nif pid == 0:\n"
            "    fd = os.open(os.devnull, os.O_WRONLY)\n    os.dup2(fd, 1)\n    os.dup2(fd, 2)\n"
            "    os.execv(sys.argv[1], sys.argv[1:])\n"
            "_, st, ru = os.wait4(pid, 0)\n"
            "print(time.perf_counter() - t, ru.ru_utime + ru.ru_stime, ru.ru_maxrss, os.waitstatus_to_exitcode(st))")


def _run_measured(cmd: list[str]) -> tuple[float, float, float, int]:
    """(wall s, CPU s, peak RSS MiB, exit status) of one command, from exec to exit."""
    out = subprocess.run([sys.executable, "-S", "-c", _MEASURE, *cmd], capture_output=True, text=True,
                         check=True).stdout.split()
    return float(out[0]), float(out[1]), int(out[2]) / 1024, int(out[3])


def _imports(args: list[str], module: str) -> bool:
    """Whether `python -m ddtrack.hil.cli ARGS` imports `module` (python -X importtime lists every import)."""
    res = subprocess.run([sys.executable, "-X", "importtime", "-m", "ddtrack.hil.cli", *args], capture_output=True,
                         text=True, check=False)
    return any(line.rstrip().endswith(f"| {module}") for line in res.stderr.splitlines())


STARTUP_TARGET_HELP = 0.3  # issue 14: `ddtrack --help` in under 0.3 s


def startup(args) -> Section:
    sec = Section("Start-up: time and peak RSS per command (best of 5 wall times)")
    # This interpreter's own `ddtrack` script (a `ddtrack` found first on PATH may be another install).
    exe = Path(sys.executable).with_name("ddtrack")
    base = [str(exe)] if exe.exists() else [sys.executable, "-m", "ddtrack.hil.cli"]
    cases = [
        ("`python -c pass` (this interpreter, the floor)", [sys.executable, "-c", "pass"], None),
        ("`ddtrack --help`", base + ["--help"], ["--help"]),
        ("`ddtrack simulate --controller lqr --trajectory circle --test 1`",
         base + ["simulate", "--controller", "lqr", "--trajectory", "circle", "--test", "1"],
         ["simulate", "--controller", "lqr", "--trajectory", "circle", "--test", "1"]),
        ("`ddtrack hil controller --interface virtual` (node start up to the bus)",
         base + ["hil", "controller", "--interface", "virtual"], ["hil", "controller", "--interface", "virtual"]),
        ("`ddtrack hil plant --interface virtual` (node start up to the bus)",
         base + ["hil", "plant", "--interface", "virtual"], ["hil", "plant", "--interface", "virtual"]),
    ]
    # Warm the design cache the way a user's first command does (simulate writes it on a miss).
    subprocess.run(cases[2][1], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    sec.add("Wall time from exec to exit; the hil node rows stop where the node opens its bus (a single node "
            "refuses the in-process virtual bus, exit 2), which is all of its start-up. python-control: whether "
            "the command imports it (`python -X importtime`), with the frozen design cached (hil/can/design.py).")
    sec.add("")
    sec.add("| command | wall s | CPU s | peak RSS MiB | exit | imports python-control | imports matplotlib |")
    sec.add("|---|---|---|---|---|---|---|")
    help_wall = help_cpu = floor = None
    for label, cmd, cli_args in cases:
        runs = [_run_measured(cmd) for _ in range(5)]
        wall = min(r[0] for r in runs)
        cpu = min(r[1] for r in runs)
        rss = max(r[2] for r in runs)
        rc = runs[-1][3]
        ctl = mpl = "-"
        if cli_args is not None:
            ctl = "yes" if _imports(cli_args, "control") else "no"
            mpl = "yes" if _imports(cli_args, "matplotlib") else "no"
        if cli_args == ["--help"]:
            help_wall, help_cpu = wall, cpu
        if cli_args is None:
            floor = wall
        sec.add(f"| {label} | {wall:.3f} | {cpu:.3f} | {rss:.1f} | {rc} | {ctl} | {mpl} |")
    if help_wall is not None:
        sec.add("")
        sec.add(f"`ddtrack --help`: {help_wall:.3f} s wall, {help_cpu:.3f} s CPU; the bare interpreter took {floor:.3f} s "
                f"wall. Target < {STARTUP_TARGET_HELP:g} s (issue 14): "
                f"{'met' if help_wall < STARTUP_TARGET_HELP else 'NOT met in wall time on this run'}"
                f"{'' if help_wall < STARTUP_TARGET_HELP else (' (met in CPU time)' if help_cpu < STARTUP_TARGET_HELP else '')}.")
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
        wall, _, mib, rc = _run_measured([sys.executable, "-m", "ddtrack.hil.cli", "reproduce", "--no-figures",
                                          "--jobs", "1", "--out", tmp])
    if rc != 0:
        sec.add(f"`ddtrack reproduce` failed (exit {rc})")
        return sec
    sec.add(f"peak RSS {mib:.1f} MiB, wall {wall:.1f} s (one process, all runs including studies)")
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


def c_firmware(args) -> Section:
    """The C step costs (the step alone, host and emulated Cortex-M), flash and RAM: hil/studies/bench_c.py."""
    from ddtrack.hil.studies import bench_c

    return bench_c.section(args, Section)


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
        sec.add("")
        sec.add(f"Real time, {seconds:g} s of 10 ms periods, LQR, the machine's own latency (the floor) measured "
                "in the same seconds:")
        sec.add("")
        sec.add("    " + "\n    ".join(bench_hil.realtime_lines(r)))
        sec.add("")
        sec.add("vcan figures: `ddtrack hil vm -- python -m ddtrack.hil.studies.bench_hil` (software emulation, "
                "see docs/hil.md).")
    return sec


EXTRA_SECTIONS = {"c": c_firmware, "hil": hil_section}
