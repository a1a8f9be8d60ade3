"""The two HIL nodes: the controller (firmware) and the plant simulator, talking only in frames.

`ControllerNode` wraps `loop.ControllerSide` and `PlantNode` wraps
`loop.PlantSide`: the same firmware, plant, noise, record and metrics as the
in-process run, nothing duplicated.

Controller (sans-IO: `step(frames, now)`, `on_frame(msg, now)` and `poll(now)`
return the frames to send, so `ddtrack hil replay` can drive it from its log;
`now` is the node's own receive time, its decisions use whole microseconds):

- A feedback cycle is the PlantWheelSpeed and PlantMotorCurrent frames with
  the same SampleTick, both usable (E2E OK or SOME_LOST). A complete cycle
  runs one firmware step for sample k (unwrapped from SampleTick) and sends
  one CtrlMotorVoltage answering that tick.
- With an outer loop on the external estimate, the plant also sends the pose
  fix (PlantPosition, PlantHeading) before the wheel speeds of each sample. It
  is optional: a cycle uses it only if both frames of its tick came usable
  before the cycle completed; otherwise that step dead-reckons (counted in
  the summary's `pose_fix.missing`). A lost fix is not a reason for FAULT.
- Watchdog per feedback message: a frame is missing when none came for 1.5
  watchdog periods after the last, and again every period after that
  (period: the DBC cycle time in real time, `lockstep_wait` in lockstep). An
  invalid frame counts once, as invalid; a repeated one (frozen counter) is
  no new data and so, in time, missing.
- FAULT (zero voltage, CmdStatus FAULT, CtrlState FAULT) after `fault_after`
  (3) consecutive missing or invalid (bad CRC, wrong DLC, wrong sequence)
  frames of one feedback message. In FAULT every complete cycle and every
  watchdog miss is answered with a zero command. The controller leaves FAULT
  on the `recover_after`-th (5th) consecutive good cycle: it resets the
  firmware state and that cycle's command is the first non-zero one.

Plant:

- Real time: period k starts on the plant's wall clock t0 + k P (monotonic,
  absolute deadlines, never re-anchored); the plant samples and sends the two
  feedback frames, and integrates period k as soon as the command for tick k
  arrives. A command not taken off the queue by the next tick is a missed
  deadline: the period is integrated with the last voltage held. A wake-up a
  whole period or more late is an overrun (a stall): the samples whose periods
  ended meanwhile are never sent, each is a missed deadline integrated with the
  held voltage, so the simulated world keeps wall time.
- Lockstep: the plant sends sample k and waits for its command (at most
  `lockstep_wait` of wall time, then the period counts as missed and holds).
  Deterministic: with no loss, the result equals the in-process run with the
  same CAN quantization.
- Command timeout: a period that starts `cmd_timeout` (50 ms) or more after
  the last valid command frame (plant time) is SAFE: zero voltage. The plant
  leaves SAFE on the `plant_recover_after`-th (3rd) consecutive period with a
  valid command; that one is applied. A command with CmdStatus FAULT sets the
  held voltage to zero at once.

Both sides give up (ABORT, logs and summary written) after `peer_timeout`
without any valid frame from the other.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace

from ddtrack.codegen.errors import ParamError
from ddtrack.firmware import Measurement
from ddtrack.firmware.signals import STATUS_FAULT, STATUS_SATURATED
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can.bus import LinkError, Port
from ddtrack.hil.can.choices import LOCKSTEP, MODES, REALTIME
from ddtrack.hil.can.e2e import Receiver, RxClass
from ddtrack.hil.can.timing import PeriodMonitor, Samples
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import ControllerSide, PlantSide

FEEDBACK = (cc.SPEED, cc.CURRENT)
TICK_MASK = 0xFFFF
MAX_DRAIN = 256  # frames a late plant reads before its next tick regardless
MIN_YIELD = 0.0005  # [s] a node that has to run late still sleeps this long once per cycle


@dataclass(frozen=True)
class LinkTiming:
    mode: str = REALTIME
    period: float = 0.01  # control period = DBC cycle time of the feedback frames [s]
    heartbeat: float = 0.1  # DBC cycle time of the status frames [s]
    cmd_timeout: float = 0.05  # plant: zero voltage after this long without a valid command
    lockstep_wait: float = 0.25  # lockstep: longest wait for one frame before it counts as missing
    peer_timeout: float = 2.0  # both: give up after this long without any valid frame from the peer
    start_timeout: float = 60.0  # both: wait this long for the peer to appear
    fault_after: int = 3
    recover_after: int = 5
    plant_recover_after: int = 3
    done_grace: float = 1.0  # controller: after its last step, wait this long for the plant's DONE

    @property
    def watchdog_period(self) -> float:
        return self.period if self.mode == REALTIME else self.lockstep_wait

    @property
    def fault_bound(self) -> float:
        """Latest FAULT after the last good feedback frame, before scheduling delays [s]."""
        return (self.fault_after + 0.5) * self.watchdog_period

    @property
    def safe_bound(self) -> float:
        """Latest plant SAFE after the last valid command, before scheduling delays [s] (real time)."""
        return self.cmd_timeout + self.period


def link_timing(codec: cc.Codec, ts: float, mode: str = REALTIME, **overrides) -> LinkTiming:
    """Timing for a run, checked against the DBC; keyword arguments that are None keep the default."""
    if mode not in MODES:
        raise ParamError("--mode", mode, f"must be one of {', '.join(MODES)}")
    fb = codec.specs[cc.SPEED].cycle_time
    if any(codec.specs[n].cycle_time != fb for n in (cc.CURRENT, cc.VOLTAGE)):
        raise ParamError("hil/can/ddtrack.dbc", "GenMsgCycleTime", "feedback and command frames must share one cycle time")
    if abs(ts - fb) > 1e-12:
        raise ParamError("control.Ts", ts, f"the HIL link runs at the DBC cycle time {fb * 1e3:g} ms "
                                           "(GenMsgCycleTime of PlantWheelSpeed)")
    kw = {k: v for k, v in overrides.items() if v is not None}
    t = LinkTiming(mode=mode, period=fb, heartbeat=codec.specs[cc.PLANT_STATUS].cycle_time)
    if mode == LOCKSTEP and "peer_timeout" not in kw:
        kw["peer_timeout"] = max(t.peer_timeout, 8.0 * kw.get("lockstep_wait", t.lockstep_wait))
    t = replace(t, **kw)
    for name in ("cmd_timeout", "lockstep_wait", "peer_timeout", "start_timeout", "done_grace"):
        if not getattr(t, name) > 0:
            raise ParamError(f"--{name.replace('_', '-')}", getattr(t, name), "must be positive")
    if t.peer_timeout <= t.fault_bound or t.peer_timeout <= t.cmd_timeout:
        raise ParamError("--peer-timeout", t.peer_timeout,
                         f"must exceed the FAULT bound {t.fault_bound:g} s and the command timeout")
    return t


def uses_pose_fix(tracker) -> bool:
    """The firmware runs its outer loop on the external estimate, so the link must carry the fix."""
    est = getattr(tracker, "estimator", None)
    return est is not None and bool(est.external)


def _sat8(n: int) -> int:
    return n if n < 255 else 255


def _sat16(n: int) -> int:
    return n if n < 65535 else 65535


def _us(t: float) -> int:
    """A node time [s] in whole microseconds (the log's resolution): the controller decides on integers, so its
    decisions are the same whatever offset or format its log is read back with."""
    return round(t * 1e6)


class ControllerNode:
    """The firmware as an MCU runs it, behind the CAN receive state machine.

    Time: `now` is the node's own clock when it saw the frames (the time stamp its log gives them); inside,
    times are whole microseconds. The node is driven by steps: `step(frames, now)` takes every frame that was
    queued (the backlog after a stall included: all are classified, the watchdog sees that they came) and
    then runs the timers. Every decision a timer takes sends a frame (a watchdog miss changes RxErrors, so the
    status goes out at once), so the log holds every step that changed anything: replaying it gives the same
    commands, faults and recoveries bit for bit."""

    def __init__(self, design, scenario, controller: str, arith: str, codec: cc.Codec, timing: LinkTiming,
                 tracker=None) -> None:
        # `tracker`: another firmware with Tracker's API (the C firmware, `can_run.c_tracker`)
        self.side = ControllerSide(design, scenario, controller, arith, tracker=tracker)
        self.side.reset()
        self.codec = codec
        self.t = timing
        wd = timing.watchdog_period
        self._wd, self._wd_first = _us(wd), _us(1.5 * wd)
        self._hb, self._peer = _us(timing.heartbeat), _us(timing.peer_timeout)
        self._grace, self._start_to = _us(timing.done_grace), _us(timing.start_timeout)
        self.controller, self.arith = controller, arith
        self.n = scenario.n_steps
        self.sid = cc.scenario_id(scenario)
        self.expect_pose = uses_pose_fix(self.side.tracker)
        rx_names = (cc.SPEED, cc.CURRENT, *(cc.POSE if self.expect_pose else ()), cc.PLANT_STATUS)
        self.rx = Receiver([codec.specs[n] for n in rx_names])
        self._pose_tick = {cc.POSITION: None, cc.HEADING: None}  # SampleTick of the last usable fix frames
        self._pose_vals: dict[str, dict] = {}
        self.pose_used = 0
        self.pose_missing = 0
        self.state = cc.CTRL_READY
        self.meas = Measurement()
        self._fb = [0.0, 0.0, 0.0, 0.0]  # w_r, w_l, i_r, i_l of the cycle being assembled
        self.skipped_cycles = 0
        self.cycle_tick: int | None = None
        self.have = {cc.SPEED: False, cc.CURRENT: False}
        self.last_k = -1
        self.steps = 0
        self.counter = {cc.VOLTAGE: 0, cc.CTRL_STATUS: 0}
        self.streak = {cc.SPEED: 0, cc.CURRENT: 0}
        # All in whole microseconds of the node's clock:
        self.deadline: dict[str, int | None] = {cc.SPEED: None, cc.CURRENT: None}
        self.wd_misses = {cc.SPEED: 0, cc.CURRENT: 0}
        self.last_feedback: int | None = None
        self.last_usable: dict[str, int | None] = {cc.SPEED: None, cc.CURRENT: None}
        self.good_cycles = 0
        self.last_plant: int | None = None
        self.next_hb: int | None = None
        self.started_at: int | None = None
        self.plant_state: int | None = None
        self.events: list[dict] = []
        self.episodes: list[dict] = []  # FAULT episodes: start, end, trigger, what kept recovery back
        self.stale_cycles = 0
        self.zero_commands = 0
        self.commands = 0
        self.done_since: int | None = None
        self.finished = False
        self.result = ""
        self.error: str | None = None
        self.cycle_rx_time = 0.0
        self.answered_cycle = False
        rt = timing.mode == REALTIME
        self.mon = {n: PeriodMonitor(n, codec.specs[n].cycle_time if (rt or n == cc.PLANT_STATUS) else None)
                    for n in rx_names}
        self.latency = Samples()

    # -- frames out -----------------------------------------------------------------------------------------

    def _voltage(self, v_r: float, v_l: float, status: int, tick: int) -> tuple[int, bytes]:
        c = self.counter[cc.VOLTAGE]
        self.counter[cc.VOLTAGE] = (c + 1) % 15
        self.commands += 1
        return self.codec.specs[cc.VOLTAGE].frame_id, self.codec.voltage_frame(v_r, v_l, status, tick, c)

    def _zero(self, tick: int) -> tuple[int, bytes]:
        self.zero_commands += 1
        return self._voltage(0.0, 0.0, cc.CMD_FAULT, tick & TICK_MASK)

    def rx_errors(self) -> int:
        """Invalid frames and watchdog misses so far (the heartbeat's RxErrors, saturating at 255)."""
        return self.rx.invalid_total() + self.wd_misses[cc.SPEED] + self.wd_misses[cc.CURRENT]

    def _status(self) -> tuple[int, bytes]:
        c = self.counter[cc.CTRL_STATUS]
        self.counter[cc.CTRL_STATUS] = (c + 1) % 15
        vals = {"CtrlState": self.state, "Step": _sat16(max(self.last_k, 0)), "ScenarioId": self.sid,
                "RxErrors": _sat8(self.rx_errors()), "SatCount": _sat8(self.codec.total_saturations())}
        return self.codec.specs[cc.CTRL_STATUS].frame_id, self.codec.encode(cc.CTRL_STATUS, vals, c)

    # -- events in ------------------------------------------------------------------------------------------

    def start(self, now: float) -> list[tuple[int, bytes]]:
        self.started_at = _us(now)
        return self.poll(now)

    def step(self, msgs, now: float) -> list[tuple[int, bytes]]:
        """One step of the node at `now`: the frames it found queued (possibly none), then its timers."""
        out = self.on_frames(msgs, now) if msgs else []
        if not self.finished:
            answered = self.answered_cycle
            out += self.poll(now)
            self.answered_cycle = answered
        return out

    def on_frame(self, msg, now: float) -> list[tuple[int, bytes]]:
        return self.on_frames((msg,), now)

    def on_frames(self, msgs, now: float) -> list[tuple[int, bytes]]:
        """Frames received together (all that were queued): every one is classified and counted, but only
        the newest complete feedback cycle is acted on, as an MCU whose mailbox holds the latest frame;
        older complete cycles in the batch are counted as skipped (the controller was late)."""
        out: list[tuple[int, bytes]] = []
        self.answered_cycle = False
        u = _us(now)
        pending = None
        for msg in msgs:
            if self.finished:
                break
            cyc = self._ingest(msg, now, u, out)
            if cyc is not None:
                if pending is not None:
                    self.skipped_cycles += 1
                pending = cyc
        if pending is not None and not self.finished:
            tick, (self.meas.w_r, self.meas.w_l, self.meas.i_r, self.meas.i_l) = pending
            if self.expect_pose:
                self._take_pose(tick)
            self._cycle(tick, now, u, out)
        return out

    def _take_pose(self, tick: int) -> None:
        """The fix of this cycle's tick into the measurement, if both of its frames came."""
        pt = self._pose_tick
        if pt[cc.POSITION] == tick and pt[cc.HEADING] == tick:
            self.codec.set_pose(self.meas, self._pose_vals[cc.POSITION], self._pose_vals[cc.HEADING])
            self.pose_used += 1
        else:
            self.meas.has_pose = False
            self.pose_missing += 1

    def _ingest(self, msg, now: float, u: int, out: list):
        """Classify one frame; returns (tick, measurement) when it completes a feedback cycle."""
        cls, spec = self.rx.classify(msg)
        if spec is None:
            return None
        name = spec.name
        if cls.invalid:
            if name in FEEDBACK:
                self._bad(name, now, f"{cls.name} {name}", out)
                # The frame came, but bad: it counts once, as invalid, not again as missing.
                d = self.deadline[name]
                if d is not None:
                    self.deadline[name] = max(d, u + self._wd_first)
            return None
        if cls is RxClass.REPEATED:
            return None
        self.last_plant = u
        self.mon[name].on_rx(now)
        vals = self.codec.decode(name, bytes(msg.data))
        if name == cc.PLANT_STATUS:
            self._plant_status(vals, now, out)
            return None
        if name in self._pose_tick:
            self._pose_tick[name] = int(vals["SampleTick"])
            self._pose_vals[name] = vals
            return None
        self.streak[name] = 0
        self.last_feedback = self.last_usable[name] = u
        if self.done_since is None:
            self.deadline[name] = u + self._wd_first
        tick = int(vals["SampleTick"])
        if tick != self.cycle_tick:
            self.cycle_tick = tick
            self.have[cc.SPEED] = self.have[cc.CURRENT] = False
        if name == cc.SPEED:
            self._fb[0], self._fb[1] = vals["WheelSpeedR"], vals["WheelSpeedL"]
        else:
            self._fb[2], self._fb[3] = vals["CurrentR"], vals["CurrentL"]
        self.have[name] = True
        if self.have[cc.SPEED] and self.have[cc.CURRENT]:
            self.have[cc.SPEED] = self.have[cc.CURRENT] = False
            return tick, tuple(self._fb)
        return None

    def _unwrap(self, tick: int) -> int | None:
        if self.last_k < 0:
            return tick
        d = (tick - self.last_k) & TICK_MASK
        if d == 0 or d >= 0x8000:
            return None
        return self.last_k + d

    def _cycle(self, tick: int, now: float, u: int, out: list) -> None:
        k = self._unwrap(tick)
        if k is None or k >= self.n or self.state in (cc.CTRL_DONE, cc.CTRL_ABORT):
            self.stale_cycles += 1
            return
        if self.state == cc.CTRL_READY:
            self.state = cc.CTRL_RUN
            self.events.append({"t": now, "event": "RUN", "k": k})
        self.last_k = k
        self.cycle_rx_time = now
        self.answered_cycle = True
        if k == self.n - 1:
            self.done_since = u  # last sample: stop watching, wait for the plant's DONE
            self.deadline[cc.SPEED] = self.deadline[cc.CURRENT] = None
        if self.state == cc.CTRL_FAULT:
            self.good_cycles += 1
            if self.good_cycles < self.t.recover_after:
                out.append(self._zero(tick))
                return
            self.state = cc.CTRL_RUN
            self.side.reset()  # no integrator or filter state carried across the fault
            self.events.append({"t": now, "event": "RECOVER", "k": k, "good_cycles": self.good_cycles})
            ep = self.episodes[-1]
            ep.update(end_k=k, end_t=now, duration_ms=(now - ep["start_t"]) * 1e3)
            out.append(self._status())
        v = self.side.step(k, self.meas)
        st = v.status
        status = cc.CMD_FAULT if st == STATUS_FAULT else cc.CMD_SATURATED if st == STATUS_SATURATED else cc.CMD_OK
        self.steps += 1
        out.append(self._voltage(v.v_r, v.v_l, status, tick))

    def _bad(self, name: str, now: float, reason: str, out: list) -> bool:
        self.streak[name] += 1
        self.good_cycles = 0
        if self.state == cc.CTRL_FAULT and self.episodes:
            kept = self.episodes[-1]["kept_by"]  # what kept the recovery back (a latched FAULT names it)
            kept[reason] = kept.get(reason, 0) + 1
        if self.state == cc.CTRL_RUN and self.streak[name] >= self.t.fault_after:
            self.state = cc.CTRL_FAULT
            u = _us(now)
            since = None if self.last_feedback is None else (u - self.last_feedback) / 1e3
            last = self.last_usable[name]
            self.events.append({"t": now, "event": "FAULT", "reason": reason, "k": self.last_k, "message": name,
                                "since_last_feedback_ms": since,
                                "since_last_good_frame_ms": None if last is None else (u - last) / 1e3})
            self.episodes.append({"start_k": self.last_k, "start_t": now, "trigger": reason, "end_k": None,
                                  "end_t": None, "duration_ms": None, "kept_by": {}})
            out.append(self._zero(self.last_k + 1))
            out.append(self._status())
            return True
        return False

    def _plant_status(self, vals: dict, now: float, out: list) -> None:
        self.plant_state = int(vals["PlantState"])
        sid = int(vals["ScenarioId"])
        if sid != self.sid:
            self.finish(now, cc.CTRL_ABORT, f"the plant runs another scenario (id {sid:#06x}, ours "
                                             f"{self.sid:#06x}): check --params / --trajectory / --test", out)
        elif self.plant_state == cc.PLANT_DONE and self.steps > 0:
            self.finish(now, cc.CTRL_DONE, "plant done", out)
        elif self.plant_state == cc.PLANT_ABORT and self.steps > 0:
            self.finish(now, cc.CTRL_ABORT, "the plant aborted the run", out)

    def finish(self, now: float, state: int, why: str, out: list) -> None:
        if self.state == cc.CTRL_FAULT and self.episodes and self.episodes[-1]["end_t"] is None:
            self.episodes[-1]["latched_until_end"] = True
            self.episodes[-1]["duration_ms"] = (now - self.episodes[-1]["start_t"]) * 1e3
        self.state = state
        self.finished = True
        self.result = cc.CTRL_STATES[state]
        if state == cc.CTRL_ABORT:
            self.error = why
        self.events.append({"t": now, "event": cc.CTRL_STATES[state], "reason": why, "k": self.last_k})
        out.append(self._status())

    def poll(self, now: float) -> list[tuple[int, bytes]]:
        """Timers: watchdog, heartbeat, peer and end-of-run timeouts."""
        out: list[tuple[int, bytes]] = []
        self.answered_cycle = False
        if self.finished:
            return out
        u = _us(now)
        missed = False
        for name in FEEDBACK:
            d = self.deadline[name]
            while d is not None and u >= d:
                self.wd_misses[name] += 1
                missed = True
                self._bad(name, now, f"missing {name}", out)
                d += self._wd
            self.deadline[name] = d
        vid, sid = self.codec.specs[cc.VOLTAGE].frame_id, self.codec.specs[cc.CTRL_STATUS].frame_id
        if missed and self.state == cc.CTRL_FAULT and not any(f == vid for f, _ in out):
            out.append(self._zero(self.last_k + 1))
        if self.next_hb is None or u >= self.next_hb or (missed and not any(f == sid for f, _ in out)):
            # the heartbeat, or at once: a miss changed RxErrors
            out.append(self._status())
            hb = self._hb
            if self.next_hb is None or u - self.next_hb >= hb:
                self.next_hb = u + hb
            elif u >= self.next_hb:
                self.next_hb += hb
        if self.state in (cc.CTRL_RUN, cc.CTRL_FAULT) and self.last_plant is not None \
                and u - self.last_plant > self._peer:
            self.finish(now, cc.CTRL_ABORT, f"no valid frame from the plant for {self.t.peer_timeout:g} s "
                                             f"(last step {self.last_k})", out)
        elif self.done_since is not None and u - self.done_since > self._grace:
            self.finish(now, cc.CTRL_DONE, "last step done; the plant's DONE status was not received", out)
        elif self.state == cc.CTRL_READY and self.started_at is not None \
                and u - self.started_at > self._start_to:
            self.finish(now, cc.CTRL_ABORT, f"no plant feedback within {self.t.start_timeout:g} s", out)
        return out

    def next_wakeup(self) -> float:
        """When the timers next need a step [s]."""
        cands = [d for d in self.deadline.values() if d is not None]
        if self.next_hb is not None:
            cands.append(self.next_hb)
        if self.last_plant is not None and self.state in (cc.CTRL_RUN, cc.CTRL_FAULT):
            cands.append(self.last_plant + self._peer + 1000)
        if self.done_since is not None:
            cands.append(self.done_since + self._grace + 1000)
        if self.state == cc.CTRL_READY and self.started_at is not None:
            cands.append(self.started_at + self._start_to + 1000)
        return min(cands) / 1e6 if cands else float("inf")

    def summary(self) -> dict:
        latched = next((e for e in self.episodes if e.get("latched_until_end")), None)
        if latched is None and self.state == cc.CTRL_FAULT and self.episodes:
            latched = self.episodes[-1]  # still in FAULT (the node was stopped before finishing)
        return {
            "role": "controller", "controller": self.controller, "arith": self.arith, "result": self.result,
            "error": self.error, "steps": self.steps, "last_k": self.last_k, "n_steps": self.n,
            "commands_sent": self.commands, "zero_commands": self.zero_commands, "stale_cycles": self.stale_cycles,
            "skipped_cycles": self.skipped_cycles,
            "pose_fix": {"expected": self.expect_pose, "used": self.pose_used, "missing": self.pose_missing},
            "faults": sum(1 for e in self.events if e["event"] == "FAULT"),
            "fault_episodes": self.episodes, "latched_fault": latched,
            "watchdog_misses": dict(self.wd_misses), "events": self.events,
            "rx_classes": self.rx.counts(), "rx_totals": self.rx.totals(), "saturations": dict(self.codec.saturations),
            "timing": {"controller_latency": self.latency.stats_ms(),
                       "messages": [m.report() for m in self.mon.values()]},
            "link": asdict(self.t), "scenario_id": self.sid,
        }


class PlantNode:
    """The plant simulator process: `PlantSide` behind the CAN receive state machine."""

    def __init__(self, design, scenario, codec: cc.Codec, timing: LinkTiming,
                 clock=time.monotonic, pose_fix: bool = False) -> None:
        self.side = PlantSide(design, scenario)
        self.pose_fix = pose_fix  # also send the external pose fix each sample
        self.codec = codec
        self.t = timing
        self.clock = clock
        self.n = scenario.n_steps
        self.sid = cc.scenario_id(scenario)
        self.rx = Receiver([codec.specs[cc.VOLTAGE], codec.specs[cc.CTRL_STATUS]])
        self.state = cc.PLANT_WAIT
        self.applied = True  # nothing pending before the first sample
        self.held = (0.0, 0.0)
        self.last_cmd: float | None = None  # plant clock of the last valid command (real time)
        self.last_cmd_k = 0  # period in which it arrived (lockstep)
        self.last_peer: float | None = None
        self.recover = 0
        self.counter = {cc.SPEED: 0, cc.CURRENT: 0, cc.POSITION: 0, cc.HEADING: 0, cc.PLANT_STATUS: 0}
        self.sent_time = 0.0
        self.next_hb: float | None = None
        self.ctrl_state: int | None = None
        self.ctrl_sid: int | None = None
        self.events: list[dict] = []
        self.cmd_misses = 0
        self.consec_misses = 0
        self.max_consec_misses = 0
        self.safe_periods = 0
        self.fault_commands = 0
        self.stale_commands = 0
        self.overruns = 0
        self.skipped_samples = 0
        self.longest_stall = 0.0
        self.first_miss_k: int | None = None
        self.result = ""
        self.error: str | None = None
        rt = timing.mode == REALTIME
        self.mon = {cc.VOLTAGE: PeriodMonitor(cc.VOLTAGE, codec.specs[cc.VOLTAGE].cycle_time if rt else None),
                    cc.CTRL_STATUS: PeriodMonitor(cc.CTRL_STATUS, codec.specs[cc.CTRL_STATUS].cycle_time)}
        self.lateness = Samples()
        self.round_trip = Samples()
        self.cycle = Samples()
        self.t_start: float | None = None
        self.t_end: float | None = None
        self.stop = None  # a threading.Event when the plant runs in a thread

    @property
    def k(self) -> int:
        return self.side.k

    # -- frames ---------------------------------------------------------------------------------------------

    def _status(self, port: Port) -> None:
        c = self.counter[cc.PLANT_STATUS]
        self.counter[cc.PLANT_STATUS] = (c + 1) % 15
        vals = {"PlantState": self.state, "Step": _sat16(self.k), "ScenarioId": self.sid,
                "RxErrors": _sat8(self.rx.invalid_total()), "SatCount": _sat8(self.codec.total_saturations())}
        port.send(self.codec.specs[cc.PLANT_STATUS].frame_id, self.codec.encode(cc.PLANT_STATUS, vals, c))

    def _heartbeat(self, port: Port, now: float) -> None:
        if self.next_hb is None or now >= self.next_hb:
            self._status(port)
            hb = self.t.heartbeat
            self.next_hb = now + hb if self.next_hb is None or now - self.next_hb >= hb else self.next_hb + hb

    def _send_feedback(self, port: Port) -> None:
        meas = self.side.measure()
        if self.pose_fix:  # before the wheel speeds: the controller's cycle completes on those
            c = self.counter[cc.POSITION]
            self.counter[cc.POSITION] = self.counter[cc.HEADING] = (c + 1) % 15
            pos, head = self.codec.pose_frames(meas, self.k, c)
            port.send(self.codec.specs[cc.POSITION].frame_id, pos)
            port.send(self.codec.specs[cc.HEADING].frame_id, head)
        c = self.counter[cc.SPEED]
        self.counter[cc.SPEED] = self.counter[cc.CURRENT] = (c + 1) % 15
        speed, current = self.codec.measurement_frames(meas, self.k, c)
        self.sent_time = port.send(self.codec.specs[cc.SPEED].frame_id, speed)
        port.send(self.codec.specs[cc.CURRENT].frame_id, current)
        self.applied = False

    def handle(self, msg, now: float) -> None:
        cls, spec = self.rx.classify(msg)
        if spec is None or not cls.usable:
            return
        t = now  # the time this node took it off its queue
        self.mon[spec.name].on_rx(t)
        vals = self.codec.decode(spec.name, bytes(msg.data))
        self.last_peer = now
        if spec.name == cc.CTRL_STATUS:
            self.ctrl_state = int(vals["CtrlState"])
            self.ctrl_sid = int(vals["ScenarioId"])
            return
        self.last_cmd = now
        self.last_cmd_k = self.k
        status = int(vals["CmdStatus"])
        if status == cc.CMD_FAULT:
            self.fault_commands += 1
            self.held = (0.0, 0.0)
        if self.state not in (cc.PLANT_RUN, cc.PLANT_SAFE) or self.applied or int(vals["SampleTick"]) != \
                (self.k & TICK_MASK):
            self.stale_commands += 1
            return
        self.round_trip.add(t - self.sent_time)
        v = (0.0, 0.0) if status == cc.CMD_FAULT else (vals["VoltageR"], vals["VoltageL"])
        if self.state == cc.PLANT_SAFE:
            self.recover += 1
            if self.recover >= self.t.plant_recover_after:
                self.state = cc.PLANT_RUN
                self.events.append({"t": now, "event": "RECOVER", "k": self.k, "good_commands": self.recover})
            else:
                v = (0.0, 0.0)
        self.held = v
        self.consec_misses = 0
        self._apply(v)

    def _apply(self, v: tuple[float, float]) -> None:
        if self.state == cc.PLANT_SAFE:
            self.safe_periods += 1
        self.side.apply(v[0], v[1])
        self.applied = True

    def _missed(self, k: int) -> None:
        """Period k ends without its command: a missed deadline; hold the last voltage (zero when SAFE)."""
        self.cmd_misses += 1
        if self.first_miss_k is None:
            self.first_miss_k = k
        self.consec_misses += 1
        self.max_consec_misses = max(self.max_consec_misses, self.consec_misses)
        self.recover = 0
        self._apply((0.0, 0.0) if self.state == cc.PLANT_SAFE else self.held)

    def _safety(self, now: float) -> None:
        """At the start of a period: SAFE if the last valid command is cmd_timeout old (plant time)."""
        if self.state != cc.PLANT_RUN:
            return
        if self.t.mode == REALTIME:
            elapsed = now - self.last_cmd
            late = elapsed >= self.t.cmd_timeout
        else:
            periods = self.k - self.last_cmd_k
            elapsed = periods * self.t.period
            late = periods > self.t.cmd_timeout / self.t.period + 1e-9
        if late:
            self.state = cc.PLANT_SAFE
            self.recover = 0
            self.events.append({"t": now, "event": "SAFE", "k": self.k, "since_last_command_ms": elapsed * 1e3,
                                "wall_since_last_command_ms": (now - self.last_cmd) * 1e3})

    def _peer_lost(self, now: float) -> bool:
        return self.last_peer is not None and now - self.last_peer > self.t.peer_timeout

    # -- the run --------------------------------------------------------------------------------------------

    def wait_for_controller(self, port: Port) -> None:
        start = self.clock()
        while True:
            now = self.clock()
            self._heartbeat(port, now)
            if self.ctrl_sid is not None and self.ctrl_state == cc.CTRL_READY:
                if self.ctrl_sid != self.sid:
                    self.result = "ABORT"
                    self.error = (f"the controller runs another scenario (id {self.ctrl_sid:#06x}, ours "
                                  f"{self.sid:#06x}): check --params / --trajectory / --test")
                    raise LinkError(self.error)
                break
            if now - start > self.t.start_timeout or self._stopped():
                self.result = "ABORT"
                self.error = f"no controller heartbeat within {self.t.start_timeout:g} s"
                raise LinkError(self.error)
            msg = port.recv(min(self.next_hb, start + self.t.start_timeout) - now)
            if msg is not None:
                self.handle(msg, self.clock())
        now = self.clock()
        self.state = cc.PLANT_RUN
        self.last_cmd = self.last_peer = now
        self.last_cmd_k = 0
        self.events.append({"t": now, "event": "RUN", "k": 0})
        self._status(port)

    def run(self, port: Port) -> None:
        try:
            self.wait_for_controller(port)
            self.t_start = time.perf_counter()
            (self._run_realtime if self.t.mode == REALTIME else self._run_lockstep)(port)
        finally:
            self.t_end = time.perf_counter()
        if self.error:
            raise LinkError(self.error)

    def _stopped(self) -> bool:
        return self.stop is not None and self.stop.is_set()

    def _abort(self, port: Port, now: float, why: str | None = None) -> None:
        self.state = cc.PLANT_ABORT
        self.result = "ABORT"
        self.error = why or f"no valid frame from the controller for {self.t.peer_timeout:g} s (at step {self.k})"
        self.events.append({"t": now, "event": "ABORT", "k": self.k})
        for _ in range(3):
            self._status(port)

    def _done(self, port: Port, now: float) -> None:
        self.state = cc.PLANT_DONE
        self.result = "DONE"
        self.events.append({"t": now, "event": "DONE", "k": self.k})
        for _ in range(3):
            self._status(port)

    def _drain(self, port: Port) -> None:
        """Everything already queued, before acting (the backlog after a stall is read, classified by E2E and,
        being late, counted stale; its FAULT commands zero the held voltage)."""
        for _ in range(MAX_DRAIN):
            msg = port.recv(0.0)
            if msg is None:
                return
            self.handle(msg, msg.timestamp)

    def _run_realtime(self, port: Port) -> None:
        """Period k has the absolute deadline t0 + (k+1) P: its sample goes out at t0 + k P, its command must be
        applied before t0 + (k+1) P, else the period is a missed deadline (voltage held). The clock is never
        re-anchored: a wake-up a whole period or more late (an overrun, i.e. a stall) skips the samples whose
        periods have ended, each a missed deadline integrated with the held voltage, so the simulated world
        keeps wall time."""
        p = self.t.period
        clock = self.clock
        next_tick = clock()
        while True:
            now = clock()
            late = now - next_tick
            if not self.applied:
                self._missed(self.k)  # the period that just ended had no command in time
            self._drain(port)
            # One lateness sample per wake-up, the whole of it (as cyclictest counts its own).
            self.lateness.add(late if late > 0.0 else 0.0)
            if late > self.longest_stall:
                self.longest_stall = late
            if late >= p:
                skipped = 0
                while late >= p and self.k < self.n:
                    self._safety(next_tick)
                    self.side.measure()  # the record keeps the true state; the sample is never sent
                    self._missed(self.k)  # sample never sent: its period ended while the plant was stalled
                    skipped += 1
                    next_tick += p
                    late -= p
                self.overruns += 1
                self.skipped_samples += skipped
                self.events.append({"t": now, "event": "OVERRUN", "k": self.k - skipped,
                                    "late_ms": (late + skipped * p) * 1e3, "skipped_samples": skipped})
            if self.k >= self.n:
                self._done(port, now)
                return
            if self._peer_lost(now) or self._stopped():
                self._abort(port, now, "stop requested" if self._stopped() else None)
                return
            self._safety(now)
            self._send_feedback(port)
            self._heartbeat(port, now)
            next_tick += p
            if clock() >= next_tick:
                # Late already: give the CPU away once (under SCHED_FIFO a plant that never blocks would
                # starve everything else, its controller included).
                time.sleep(MIN_YIELD)
            # Receive until the next tick; a command taken off the queue after it is late (the tick handles it).
            while True:
                wait = next_tick - clock()
                if wait <= 0.0:
                    break
                msg = port.recv(wait)
                if msg is not None:
                    self.handle(msg, msg.timestamp)

    def _run_lockstep(self, port: Port) -> None:
        clock = self.clock
        wait = self.t.lockstep_wait
        while True:
            now = clock()
            start = now
            if self.k >= self.n:
                self._done(port, now)
                return
            if self._peer_lost(now) or self._stopped():
                self._abort(port, now, "stop requested" if self._stopped() else None)
                return
            self._safety(now)
            self._send_feedback(port)
            deadline = now + wait
            while not self.applied:
                now = clock()
                if now >= deadline:
                    break
                msg = port.recv(deadline - now)
                if msg is not None:
                    self.handle(msg, clock())
            if not self.applied:
                self._missed(self.k)
            now = clock()
            self._heartbeat(port, now)
            self.cycle.add(now - start)

    def _verdict(self) -> dict | None:
        """The run's verdict; the plant does not see the firmware's wheel-speed reference, so it judges
        against the path's feedforward (the reference itself without the outer loop's corrections)."""
        if self.k == 0:
            return None
        sc, robot = self.side.scenario, self.side.plant.robot
        return self.side.verdict(scenarios.feedforward(sc.zd, sc.ts, robot.r, robot.d)).as_dict()

    def summary(self) -> dict:
        m = self.side.metrics() if self.k > 0 else None
        dur = (self.t_end or time.perf_counter()) - self.t_start if self.t_start else None
        timing = {"messages": [mon.report() for mon in self.mon.values()], "round_trip": self.round_trip.stats_ms(),
                  "missed_deadlines": self.cmd_misses, "command_deadline_misses": self.cmd_misses,
                  "max_consecutive_command_misses": self.max_consec_misses, "first_missed_k": self.first_miss_k,
                  "periods": self.k}
        if self.t.mode == REALTIME:
            timing["tick_lateness"] = self.lateness.stats_ms()
            timing["overruns"] = self.overruns
            timing["skipped_samples"] = self.skipped_samples
            timing["longest_stall_ms"] = self.longest_stall * 1e3
        else:
            timing["cycle"] = self.cycle.stats_ms()
        return {
            "role": "plant", "result": self.result, "error": self.error, "steps": self.k, "n_steps": self.n,
            "metrics": None if m is None else m.as_dict(), "verdict": self._verdict(), "duration_s": dur,
            "cycles_per_s": (self.k / dur) if dur else None,
            "safe_periods": self.safe_periods, "fault_commands": self.fault_commands,
            "stale_commands": self.stale_commands,
            "safe_entries": sum(1 for e in self.events if e["event"] == "SAFE"), "events": self.events,
            "rx_classes": self.rx.counts(), "rx_totals": self.rx.totals(), "saturations": dict(self.codec.saturations),
            "timing": timing, "link": asdict(self.t), "scenario_id": self.sid,
        }
