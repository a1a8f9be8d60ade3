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
import os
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


def _floor_main(seconds: float, rt_priority: int | None, conn) -> None:
    from ddtrack.hil.can.timing import Samples

    if rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        except OSError:
            pass
    s = Samples()
    nxt = time.monotonic()
    for _ in range(int(seconds / 0.01)):
        nxt += 0.01
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
        s.add(max(0.0, time.monotonic() - nxt))
    conn.send(s.stats_ms())
    conn.close()


def start_floor(seconds: float, rt_priority: int | None = None):
    """A bare 10 ms sleep loop in its own process, running beside the HIL run: what this machine's
    scheduler gives any process over the same seconds. `.result()` waits for its statistics."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    rx, tx = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_floor_main, args=(seconds, rt_priority, tx), daemon=True)
    p.start()

    class Floor:
        @staticmethod
        def result() -> dict:
            st = rx.recv() if rx.poll(seconds + 30.0) else {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
            p.join(5.0)
            if p.is_alive():
                p.kill()
            return st

    return Floor


def realtime(seconds: float, tmp: Path, interface: str, rt_priority: int | None = None) -> dict:
    """One real-time run of `seconds`, with the sleep-loop floor measured beside it (key 'floor')."""
    params = _params_file(tmp, max(seconds, 1.0))
    spec = RunSpec("circle", 1, "lqr", params=params)
    ctx = build_context(spec, "realtime", rt_priority=rt_priority)
    d = tmp / f"rt-{interface}{'' if rt_priority is None else '-fifo'}"
    d.mkdir()
    floor = start_floor(seconds, rt_priority)
    if interface == "virtual":
        res = can_run.run_virtual(ctx, {"interface": "virtual", "channel": None}, d)
    else:
        res = can_run.run_processes(ctx, {"interface": "socketcan", "channel": "vcan0"},
                                    {"rt_priority": rt_priority}, d, [], [], seconds * 2 + 120.0)
    p, c = res["plant"]["node"], res["controller"]["node"]
    t = p["timing"]
    return {"interface": interface, "periods": p["steps"], "lateness": t["tick_lateness"], "floor": floor.result(),
            "round_trip": t["round_trip"], "misses": t["command_deadline_misses"], "overruns": t["overruns"],
            "controller_latency": c["timing"]["controller_latency"], "faults": c["faults"],
            "safe_entries": p["safe_entries"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ddtrack.hil.studies.bench_hil", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (lockstep 1000 cycles, real time 10 s)")
    ap.add_argument("--seconds", type=float, help="real-time run length (default 60, --quick 10)")
    ap.add_argument("--controllers", default="lqr,pid,flc", help="lockstep controllers (default lqr,pid,flc)")
    ap.add_argument("--no-realtime", action="store_true", help="skip the real-time runs")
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
        for ctl in args.controllers.split(","):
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
            print(f"\nreal time, {seconds:g} s ({seconds / 0.01:.0f} periods of 10 ms), lqr; 'floor' = a bare 10 ms "
                  f"sleep loop in another process during the same seconds (what the scheduler gives any process):")
            for prio in prios:
                sched = "default scheduler" if prio is None else f"SCHED_FIFO {prio}"
                for iface in ["virtual"] + (["socketcan"] if vcan else []):
                    r = realtime(seconds, tmp, iface, prio)
                    la, rt, fl = r["lateness"], r["round_trip"], r["floor"]
                    ok = la["p99_ms"] is not None and la["p99_ms"] < TARGET_P99_MS and r["misses"] == 0
                    print(f"  {sched}, {iface}: tick lateness p50 {la['p50_ms']:.3f} p99 {la['p99_ms']:.3f} max "
                          f"{la['max_ms']:.3f} ms (floor p50 {fl['p50_ms']:.3f} p99 {fl['p99_ms']:.3f} max "
                          f"{fl['max_ms']:.3f}); round trip p50 {rt['p50_ms']:.3f} p99 {rt['p99_ms']:.3f} ms; "
                          f"{r['misses']} missed deadlines, {r['overruns']} overruns in {r['periods']} periods; "
                          f"faults {r['faults']}, SAFE {r['safe_entries']}; target (p99 < {TARGET_P99_MS:g} ms, "
                          f"0 misses): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
