"""Timing of the HIL link: per-message deadline monitors, latency and lateness statistics.

A `PeriodMonitor` watches one received message whose expected period comes
from the DBC (`GenMsgCycleTime`). For each interval dt between two arrivals:

- jitter = |dt - P| (reported p50 / p99 / max);
- missing frames = floor((dt - P/2) / P), i.e. the number of expected
  frames whose window (expected time +- P/2) passed without one; a run of
  them is a run of consecutive missing frames. (A *missed deadline* is a
  period of the control loop that ended without its command applied; only
  the plant counts those, see `nodes.PlantNode`.)

A frame less than P/2 after the previous cyclic one is an extra, on-change
frame (a status sent at once on a state change): it is counted as `extra`
and does not move the cyclic schedule.

In lockstep mode frames come as fast as the bus allows, so a monitor is made
with `period=None`: it reports the intervals only, no jitter and no misses.
"""
from __future__ import annotations

import math
from array import array

import numpy as np


class Samples:
    """A growing series of durations [s]; statistics reported in milliseconds."""

    __slots__ = ("values",)

    def __init__(self) -> None:
        self.values = array("d")

    def add(self, v: float) -> None:
        self.values.append(v)

    def __len__(self) -> int:
        return len(self.values)

    def stats_ms(self) -> dict[str, float | int | None]:
        n = len(self.values)
        if n == 0:
            return {"n": 0, "p50_ms": None, "p99_ms": None, "p999_ms": None, "max_ms": None}
        a = np.frombuffer(self.values, dtype=np.float64) * 1e3
        p50, p99, p999 = np.percentile(a, (50, 99, 99.9))
        return {"n": n, "p50_ms": float(p50), "p99_ms": float(p99), "p999_ms": float(p999), "max_ms": float(a.max())}


class PeriodMonitor:
    __slots__ = ("name", "period", "last", "frames", "extra", "intervals", "jitter", "missing", "max_consecutive")

    def __init__(self, name: str, period: float | None) -> None:
        self.name = name
        self.period = period
        self.last: float | None = None
        self.frames = 0
        self.extra = 0
        self.intervals = Samples()
        self.jitter = Samples()
        self.missing = 0
        self.max_consecutive = 0

    def on_rx(self, t: float) -> None:
        self.frames += 1
        last = self.last
        if last is None:
            self.last = t
            return
        dt = t - last
        p = self.period
        if p is not None and dt < 0.5 * p:
            self.extra += 1
            return
        self.last = t
        self.intervals.add(dt)
        if p is None:
            return
        self.jitter.add(abs(dt - p))
        missed = max(0, math.floor((dt - 0.5 * p) / p))
        if missed:
            self.missing += missed
            if missed > self.max_consecutive:
                self.max_consecutive = missed

    def report(self) -> dict:
        d = {"message": self.name, "period_ms": None if self.period is None else self.period * 1e3,
             "frames": self.frames, "interval": self.intervals.stats_ms()}
        if self.period is not None:
            d.update({"jitter": self.jitter.stats_ms(), "extra_frames": self.extra, "missing_frames": self.missing,
                      "max_consecutive_missing": self.max_consecutive})
        return d


def fmt_stats(name: str, s: dict) -> str:
    if not s.get("n"):
        return f"  {name:34s} (no samples)"
    p999 = s.get("p999_ms")
    mid = "" if p999 is None else f"  p99.9 {p999:8.3f}"
    return f"  {name:34s} p50 {s['p50_ms']:8.3f}  p99 {s['p99_ms']:8.3f}{mid}  max {s['max_ms']:8.3f} ms  (n={s['n']})"


def report_text(title: str, timing: dict) -> str:
    """Human-readable timing report of one node (the `timing` part of its summary)."""
    lines = [title]
    for key, label in (("tick_lateness", "tick lateness (plant clock)"),
                       ("round_trip", "round trip feedback -> command"),
                       ("controller_latency", "controller latency rx -> tx"),
                       ("cycle", "cycle time (lockstep)")):
        if key in timing:
            lines.append(fmt_stats(label, timing[key]))
    fl = timing.get("floor")
    if fl:
        lines.append(fmt_stats(f"floor: {fl.get('tool', '?')} (same seconds)", fl))
        rel = timing.get("lateness_above_floor")
        if rel:
            lines.append(f"  {'tick lateness minus floor':34s} p50 {rel['p50_ms']:+8.3f}  p99 {rel['p99_ms']:+8.3f}"
                         f"  p99.9 {rel['p999_ms']:+8.3f}  max {rel['max_ms']:+8.3f} ms")
    if "missed_deadlines" in timing:
        first = timing.get("first_missed_k")
        lines.append(f"  {'missed deadlines':34s} {timing['missed_deadlines']} of {timing.get('periods', '?')} periods"
                     f" (longest run {timing.get('max_consecutive_command_misses', 0)}"
                     + ("" if first is None else f", first at step {first}") + ")")
    if "overruns" in timing:
        lines.append(f"  {'overruns (stalls >= 1 period)':34s} {timing['overruns']}, samples skipped "
                     f"{timing.get('skipped_samples', 0)}, longest stall {timing.get('longest_stall_ms', 0.0):.3f} ms")
    for mon in timing.get("messages", []):
        head = f"  rx {mon['message']}"
        if mon.get("period_ms") is None:
            lines.append(fmt_stats(head + " interval", mon["interval"]))
        else:
            lines.append(fmt_stats(head + f" jitter (P={mon['period_ms']:g} ms)", mon["jitter"]))
            lines.append(f"  {'':34s} missing frames {mon['missing_frames']}, "
                         f"max consecutive {mon['max_consecutive_missing']}, frames {mon['frames']} "
                         f"({mon['extra_frames']} on-change)")
    return "\n".join(lines)
