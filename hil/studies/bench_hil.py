"""Bench of the CAN HIL link (a measurement, not a test): lockstep throughput and real-time jitter.

    python -m ddtrack.hil.studies.bench_hil            # lockstep 3000 cycles, real time 60 s (6000 periods)
    python -m ddtrack.hil.studies.bench_hil --quick    # lockstep 1000 cycles, real time 10 s
    python -m ddtrack.hil.studies.bench_hil --rt-priority 0   # real time under the default scheduler only

Lockstep: cycles per second over the virtual bus (plant in a thread; both
threads on one CPU, as `hil run` does, and on two for comparison) and, where
this kernel has SocketCAN, over vcan0 with two processes; the in-process loop
(same quantization) is measured in the same run for the ratio. Real time: the
plant's tick lateness (wake-up after its 10 ms deadline) p50 / p99 / max,
command deadline misses and overruns, under the default scheduler and under
SCHED_FIFO, each beside the lateness of a bare sleep loop run in another
process over the same seconds (the machine's floor: on a shared host other
processes' load shows there first), after a busy loop has measured how long the
CPU is taken away from a process that never blocks (the CPU-availability line). Targets: lockstep >= 2000 cycles/s on the
virtual bus; real time p99 lateness < 1 ms with no missed deadline in 6000
periods. Inside the VM (`ddtrack hil vm -- python -m ddtrack.hil.studies.bench_hil`) the
figures are those of software emulation.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

from ddtrack.codegen import config as config_mod
from ddtrack.hil.can import run as can_run
from ddtrack.hil.can.bus import vcan_reason
from ddtrack.hil.can.run import RunSpec, build_context

TARGET_LOCKSTEP = 2000.0
TARGET_P99_MS = 1.0
TARGET_ABOVE_FLOOR_MS = 0.5  # the harness's p99 lateness over the floor's p99
STALL_SECONDS = 10.0


def _params_file(tmp: Path, lap_s: float) -> str:
    """The default parameters with a circle lap of `lap_s` seconds (a run of lap_s / Ts periods)."""
    text = config_mod.defaults_text()
    old = "circle_period = 30.0"
    if old not in text:
        raise SystemExit("bench: the default parameter file has no 'circle_period = 30.0' line")
    path = tmp / "bench.toml"
    path.write_text(text.replace(old, f"circle_period = {lap_s!r}"), encoding="utf-8")
    return str(path)


IN_VM = os.environ.get("DDTRACK_IN_VM") == "1"


def lockstep(controller: str, steps: int, tmp: Path, vcan: bool) -> dict:
    spec = RunSpec("circle", 1, controller, steps=steps)
    # In the VM a frame can take longer than the default wait; waiting longer keeps the run lossless.
    ctx = build_context(spec, "lockstep", lockstep_wait=2.0 if IN_VM else None)
    t0 = time.perf_counter()
    ref = can_run.inprocess_reference(ctx)
    inproc = steps / (time.perf_counter() - t0)
    out = {"controller": controller, "steps": steps, "inprocess_cycles_per_s": inproc}
    for key, pin in (("virtual", True), ("virtual_2cpu", False)):
        res = can_run.run_virtual(ctx, {"interface": "virtual", "channel": None}, tmp / f"ls-{key}-{controller}",
                                  pin_cpu=pin)
        p = res["plant"]["node"]
        out[f"{key}_cycles_per_s"] = p["cycles_per_s"]
        out[f"{key}_identical"] = p["metrics"] == ref.metrics.as_dict()
    if vcan:
        d = tmp / f"ls-vcan-{controller}"
        d.mkdir()
        r = can_run.run_processes(ctx, {"interface": "socketcan", "channel": "vcan0"},
                                  {"lockstep_wait": ctx.timing.lockstep_wait}, d, [], [], 600.0)
        if r.get("plant"):
            out["vcan_cycles_per_s"] = r["plant"]["node"]["cycles_per_s"]
            out["vcan_identical"] = r["plant"]["node"]["metrics"] == ref.metrics.as_dict()
    return out


def cpu_stalls(seconds: float, threshold_s: float = 0.001) -> dict:
    """A busy loop reading the clock for `seconds`: the gaps longer than `threshold_s` are time
    this process did not run although it never blocked. With the other CPU idle, that is time
    the virtual CPU itself was not running (the hypervisor), which no scheduling class or
    priority inside this machine can prevent."""
    gaps = []
    clock = time.perf_counter
    t = clock()
    end = t + seconds
    while t < end:
        now = clock()
        if now - t > threshold_s:
            gaps.append(now - t)
        t = now
    gaps.sort()
    return {"seconds": seconds, "threshold_ms": threshold_s * 1e3, "stalls": len(gaps),
            "stalled_ms": sum(gaps) * 1e3, "max_ms": gaps[-1] * 1e3 if gaps else 0.0,
            "over_10ms": sum(1 for g in gaps if g > 0.01)}


CYCLICTEST = "cyclictest"  # Debian rt-tests: the field's standard wake-up latency measurement
FLOOR_HIST_US = 200000  # histogram range [us]; longer wake-ups count at cyclictest's max


def _floor_main(seconds: float, interval: float, rt_priority: int | None, conn) -> None:
    """The timer loop of cyclictest in Python (where rt-tests is missing): absolute deadlines every
    `interval`, one sample per wake-up (the lateness after its deadline), deadlines that passed while it was
    not running skipped, as cyclictest does."""
    import signal as _signal

    from ddtrack.hil.can.run import die_with_parent
    from ddtrack.hil.can.timing import Samples

    die_with_parent(_signal.SIGKILL)
    if rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        except OSError:
            pass
    stop = []
    _signal.signal(_signal.SIGTERM, lambda *a: stop.append(1))
    s = Samples()
    clock = time.monotonic
    nxt = clock()
    end = nxt + seconds
    while not stop and nxt < end:
        nxt += interval
        d = nxt - clock()
        if d > 0:
            time.sleep(d)
        now = clock()
        s.add(max(0.0, now - nxt))
        while nxt + interval <= now:
            nxt += interval
    conn.send(s.stats_ms())
    conn.close()


def _histogram_stats(hist: dict, cycles: int, max_us: float) -> dict:
    """p50 / p99 / p99.9 / max [ms] of cyclictest's 1-us histogram (overflows counted at its max), computed
    as `timing.Samples` computes the harness's."""
    import numpy as np

    vals = [int(k) for k, c in hist.items() for _ in range(int(c))]
    vals += [max_us] * max(0, cycles - len(vals))
    if not vals:
        return {"n": 0, "p50_ms": None, "p99_ms": None, "p999_ms": None, "max_ms": None}
    a = np.asarray(vals, dtype=np.float64) * 1e-3
    p50, p99, p999 = np.percentile(a, (50, 99, 99.9))
    return {"n": len(vals), "p50_ms": float(p50), "p99_ms": float(p99), "p999_ms": float(p999),
            "max_ms": float(max(a.max(), max_us * 1e-3))}


class Floor:
    """This machine's own wake-up latency, measured beside a real-time run over the same seconds: cyclictest
    (one thread, the run's period, SCHED_OTHER or the run's SCHED_FIFO priority) where rt-tests is installed,
    else the same timer loop in a Python process. `stop()` ends it and returns its statistics."""

    def __init__(self, seconds: float, interval: float = 0.01, rt_priority: int | None = None,
                 tool: str | None = None) -> None:
        import shutil
        import subprocess

        self.interval = interval
        self.t_start = time.monotonic()
        exe = shutil.which(CYCLICTEST) if tool in (None, CYCLICTEST) else None
        self.proc = self.py = None
        if exe:
            import tempfile as _tf

            from ddtrack.hil.can.run import die_with_parent
            fd, self.json = _tf.mkstemp(prefix="ddtrack-cyclictest-", suffix=".json")
            os.close(fd)
            cmd = [exe, "-q", "-t", "1", "-i", str(round(interval * 1e6)), "-h", str(FLOOR_HIST_US),
                   "--default-system", f"--json={self.json}", "-D", f"{max(1, math.ceil(seconds))}s"]
            if rt_priority:
                cmd += ["-p", str(rt_priority)]
            self.tool = "cyclictest " + " ".join(cmd[1:-3])
            self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                         preexec_fn=lambda: die_with_parent(signal.SIGKILL))
        else:
            import multiprocessing

            ctx = multiprocessing.get_context("fork")
            self.rx, tx = ctx.Pipe(duplex=False)
            self.py = ctx.Process(target=_floor_main, args=(seconds, interval, rt_priority, tx), daemon=True)
            self.py.start()
            self.tool = f"python timer loop ({interval * 1e3:g} ms" + (", cyclictest not installed)" if tool is None else ")")

    def stop(self) -> dict:
        dur = time.monotonic() - self.t_start
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGINT)  # cyclictest writes its results on SIGINT
            try:
                _, err = self.proc.communicate(timeout=10.0)
            except Exception:
                self.proc.kill()
                err = b""
            try:
                d = json.loads(Path(self.json).read_text())
                th = d["thread"]["0"]
                st = _histogram_stats(th["histogram"], int(th["cycles"]), float(th["max"]))
            except (OSError, ValueError, KeyError) as exc:
                st = {"n": 0, "p50_ms": None, "p99_ms": None, "p999_ms": None, "max_ms": None,
                      "error": f"cyclictest: {exc} {err.decode(errors='replace')[-200:]}"}
            finally:
                Path(self.json).unlink(missing_ok=True)
        else:
            self.py.terminate()
            st = self.rx.recv() if self.rx.poll(10.0) else {"n": 0, "p50_ms": None, "p99_ms": None,
                                                           "p999_ms": None, "max_ms": None}
            self.py.join(5.0)
            if self.py.is_alive():
                self.py.kill()
        return {"tool": self.tool, "seconds": dur, **st}


def start_floor(seconds: float, rt_priority: int | None = None, interval: float = 0.01) -> Floor:
    """The floor, started now for about `seconds` (stop it when the run ends)."""
    return Floor(seconds, interval, rt_priority)


def above_floor(lateness: dict, floor: dict) -> dict | None:
    """The harness's lateness minus the floor's, percentile by percentile [ms]."""
    keys = ("p50_ms", "p99_ms", "p999_ms", "max_ms")
    if not lateness.get("n") or not floor.get("n"):
        return None
    return {k: lateness[k] - floor[k] for k in keys}


def realtime(seconds: float, tmp: Path, interface: str, rt_priority: int | None = None) -> dict:
    """One real-time run of `seconds`, with the sleep-loop floor measured beside it (key 'floor')."""
    params = _params_file(tmp, max(seconds, 1.0))
    spec = RunSpec("circle", 1, "lqr", params=params)
    ctx = build_context(spec, "realtime", rt_priority=rt_priority)
    d = tmp / f"rt-{interface}{'' if rt_priority is None else '-fifo'}"
    d.mkdir()
    floor = start_floor(seconds + 5.0, rt_priority)
    try:
        if interface == "virtual":
            res = can_run.run_virtual(ctx, {"interface": "virtual", "channel": None}, d)
        else:
            res = can_run.run_processes(ctx, {"interface": "socketcan", "channel": "vcan0"},
                                        {"rt_priority": rt_priority}, d, [], [], seconds * 2 + 120.0)
    finally:
        fl = floor.stop()
    p, c = res["plant"]["node"], res["controller"]["node"]
    t = p["timing"]
    return {"interface": interface, "periods": p["steps"], "lateness": t["tick_lateness"], "floor": fl,
            "above_floor": above_floor(t["tick_lateness"], fl),
            "round_trip": t["round_trip"], "misses": t["missed_deadlines"], "overruns": t["overruns"],
            "skipped_samples": t["skipped_samples"], "longest_stall_ms": t["longest_stall_ms"],
            "controller_latency": c["timing"]["controller_latency"], "faults": c["faults"],
            "safe_entries": p["safe_entries"], "log_frames": res["plant"]["port"]["tx"] + res["plant"]["port"]["rx"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ddtrack.hil.studies.bench_hil", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (lockstep 1000 cycles, real time 10 s)")
    ap.add_argument("--seconds", type=float, help="real-time run length (default 60, --quick 10)")
    ap.add_argument("--controllers", default="lqr,pid,flc", help="lockstep controllers (default lqr,pid,flc)")
    ap.add_argument("--no-realtime", action="store_true", help="skip the real-time runs")
    ap.add_argument("--no-lockstep", action="store_true", help="skip the lockstep runs")
    ap.add_argument("--rt-priority", type=int, default=0 if IN_VM else 50, metavar="N",
                    help="also run real time under SCHED_FIFO priority N (default 50, in the VM 0: do not)")
    args = ap.parse_args(argv)
    steps = 1000 if args.quick else 3000
    seconds = args.seconds or (10.0 if args.quick else 60.0)
    why = vcan_reason("vcan0")
    vcan = why is None
    where = "inside the VM (TCG software emulation)" if IN_VM else "on this host"
    print(f"ddtrack HIL bench {where}, {os.cpu_count()} CPUs, Python {sys.version.split()[0]}")
    if not vcan:
        print(f"  vcan0: not available ({why}); vcan figures: `ddtrack hil vm -- python -m ddtrack.hil.studies.bench_hil`")
    with tempfile.TemporaryDirectory(prefix="ddtrack-bench-") as tmpd:
        tmp = Path(tmpd)
        print(f"\nlockstep, circle Test 1, {steps} cycles (cycles/s; in-process = same loop without CAN):")
        for ctl in ([] if args.no_lockstep else args.controllers.split(",")):
            r = lockstep(ctl.strip(), steps, tmp, vcan)
            line = (f"  {ctl:4s} in-process {r['inprocess_cycles_per_s']:7.0f}   virtual bus, one CPU "
                    f"{r['virtual_cycles_per_s']:7.0f} (x{r['virtual_cycles_per_s'] / r['inprocess_cycles_per_s']:.2f}"
                    f", {'identical' if r['virtual_identical'] else 'DIFFERENT'}), two CPUs "
                    f"{r['virtual_2cpu_cycles_per_s']:7.0f} ({'identical' if r['virtual_2cpu_identical'] else 'DIFFERENT'})")
            if "vcan_cycles_per_s" in r:
                line += (f"   vcan0 2 processes {r['vcan_cycles_per_s']:7.0f} "
                         f"({'identical' if r['vcan_identical'] else 'DIFFERENT'})")
            ok = r["virtual_cycles_per_s"] >= TARGET_LOCKSTEP
            print(line + f"   target >= {TARGET_LOCKSTEP:.0f} on virtual: {'met' if ok else 'NOT met'}")
        if not args.no_realtime:
            st = cpu_stalls(STALL_SECONDS)
            print(f"\nCPU availability: a busy loop over {st['seconds']:g} s did not run for {st['stalls']} stretches "
                  f"> {st['threshold_ms']:g} ms ({st['over_10ms']} > 10 ms, longest {st['max_ms']:.1f} ms, "
                  f"{st['stalled_ms'] / (st['seconds'] * 10):.2f} % of the time). A loop that never blocks is "
                  f"stalled only when its CPU is taken from it (other processes or, on a virtual machine, the "
                  f"hypervisor); a stall longer than 1 ms in 6000 periods already misses the real-time target.")
            prios = [None] + ([args.rt_priority] if args.rt_priority else [])
            print(f"\nreal time, {seconds:g} s ({seconds / 0.01:.0f} periods of 10 ms), lqr; floor = the machine's own "
                  f"wake-up latency over the same seconds (cyclictest, or its timer loop in Python where rt-tests is "
                  f"missing):")
            for prio in prios:
                sched = "default scheduler" if prio is None else f"SCHED_FIFO {prio}"
                for iface in ["virtual"] + (["socketcan"] if vcan else []):
                    r = realtime(seconds, tmp, iface, prio)
                    for line in realtime_lines(r, sched):
                        print("  " + line)
    return 0


def fmt_lat(s: dict) -> str:
    if not s.get("n"):
        return "(no samples)"
    return (f"p50 {s['p50_ms']:.3f} / p99 {s['p99_ms']:.3f} / p99.9 {s['p999_ms']:.3f} / max {s['max_ms']:.3f} ms "
            f"(n={s['n']})")


def realtime_lines(r: dict, sched: str = "default scheduler") -> list[str]:
    """A real-time result beside its floor, and the verdict on the target (harness p99 within 0.5 ms of the
    floor's p99; no missed deadline that the floor does not explain)."""
    la, fl, rel, rt = r["lateness"], r["floor"], r["above_floor"], r["round_trip"]
    ok = rel is not None and rel["p99_ms"] <= TARGET_ABOVE_FLOOR_MS
    lines = [f"{sched}, {r['interface']}, {r['periods']} periods:",
             f"  harness tick lateness {fmt_lat(la)}",
             f"  floor ({fl['tool']}) {fmt_lat(fl)}"]
    if rel is not None:
        lines.append(f"  harness minus floor: p50 {rel['p50_ms']:+.3f} / p99 {rel['p99_ms']:+.3f} / p99.9 "
                     f"{rel['p999_ms']:+.3f} / max {rel['max_ms']:+.3f} ms")
    lines.append(f"  round trip p50 {rt['p50_ms']:.3f} p99 {rt['p99_ms']:.3f} ms; {r['misses']} missed deadlines, "
                 f"{r['overruns']} overruns ({r['skipped_samples']} samples skipped, longest stall "
                 f"{r['longest_stall_ms']:.1f} ms); faults {r['faults']}, SAFE {r['safe_entries']}; "
                 f"log {r['log_frames']} frames")
    lines.append(f"  target (harness p99 within {TARGET_ABOVE_FLOOR_MS:g} ms of the floor's p99): "
                 f"{'met' if ok else 'NOT met'}; absolute (p99 < {TARGET_P99_MS:g} ms, no miss): "
                 f"{'met' if la['p99_ms'] is not None and la['p99_ms'] < TARGET_P99_MS and r['misses'] == 0 else 'NOT met'}")
    return lines


if __name__ == "__main__":
    sys.exit(main())
