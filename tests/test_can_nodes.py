"""The two nodes' state machines, driven frame by frame with a made-up clock (no bus, no waiting)."""
from __future__ import annotations

from collections import deque

import can
import pytest
from ddtrack.firmware import Measurement
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can.codec import Codec
from ddtrack.hil.can.e2e import E2EChannel, RxClass
from ddtrack.hil.can.nodes import (
    LOCKSTEP,
    REALTIME,
    ControllerNode,
    PlantNode,
    link_timing,
)
from ddtrack.hil.can.run import RunSpec, build_context
from ddtrack.hil.sim.loop import ControllerSide
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

P = 0.01


@pytest.fixture(scope="module")
def ctx():
    return build_context(RunSpec("circle", 1, "pid", steps=200))


def node(ctx, mode=REALTIME, **kw):
    return ControllerNode(ctx.design, ctx.scenario, ctx.spec.controller, "float", Codec(),
                          link_timing(ctx.codec, P, mode, **kw))


class FakePlant:
    """Frames as the plant sends them, with the sample's noisy measurement."""

    def __init__(self, ctx):
        self.codec = Codec()
        self.ctx = ctx
        self.counter = 0

    def meas(self, k):
        m = Measurement()
        m.w_r, m.w_l, m.i_r, m.i_l = 1.0 + 0.01 * k, 0.9, 0.2, 0.1
        return m

    def cycle(self, k, t, counter=None):
        c = self.counter if counter is None else counter
        self.counter = (c + 1) % 15
        s, i = self.codec.measurement_frames(self.meas(k), k, c)
        return [msg(cc.SPEED, s, t), msg(cc.CURRENT, i, t + 1e-4)]

    def status(self, state, t, sid=None):
        data = self.codec.encode(cc.PLANT_STATUS, {"PlantState": state, "Step": 0, "ScenarioId":
                                                   cc.scenario_id(self.ctx.scenario) if sid is None else sid,
                                                   "RxErrors": 0, "SatCount": 0}, 0)
        return msg(cc.PLANT_STATUS, data, t)


_CODEC = Codec()


def msg(name, data, t):
    return can.Message(timestamp=t, arbitration_id=_CODEC.specs[name].frame_id, data=data, is_extended_id=False)


def feed(n, frames, now=None):
    out = []
    for f in frames:
        out += n.on_frame(f, f.timestamp if now is None else now)
    return out


def commands(codec, out):
    vid = codec.specs[cc.VOLTAGE].frame_id
    return [codec.decode(cc.VOLTAGE, d) for fid, d in out if fid == vid]


def test_each_cycle_is_one_firmware_step(ctx):
    n = node(ctx)
    plant = FakePlant(ctx)
    ref = ControllerSide(ctx.design, ctx.scenario, "pid")
    ref.reset()
    q = Codec()
    n.start(0.0)
    for k in range(10):
        out = feed(n, plant.cycle(k, k * P))
        cmds = commands(q, out)
        assert len(cmds) == 1 and cmds[0]["SampleTick"] == k and cmds[0]["CmdStatus"] == cc.CMD_OK
        m = plant.meas(k)
        q.quantize_measurement(m)
        v = ref.step(k, m)
        q.quantize_voltages(v)
        assert (cmds[0]["VoltageR"], cmds[0]["VoltageL"]) == (v.v_r, v.v_l)
    assert n.state == cc.CTRL_RUN and n.steps == 10 and n.rx.totals()["OK"] == 20


def test_fault_after_exactly_three_invalid_frames_and_recovery_after_five(ctx):
    n = node(ctx)
    plant = FakePlant(ctx)
    n.start(0.0)
    q = Codec()
    feed(n, plant.cycle(0, 0.0))
    bad = bytearray(plant.cycle(1, P)[0].data)
    bad[4] ^= 0x01
    sid = q.specs[cc.SPEED].frame_id
    for i in range(2):
        assert n.on_frame(can.Message(timestamp=P, arbitration_id=sid, data=bad, is_extended_id=False), P) == []
    assert n.state == cc.CTRL_RUN
    feed(n, plant.cycle(1, P))  # a good frame resets the streak
    for i in range(3):
        out = n.on_frame(can.Message(timestamp=2 * P, arbitration_id=sid, data=bad, is_extended_id=False), 2 * P)
    assert n.state == cc.CTRL_FAULT
    cmds = commands(q, out)
    assert cmds and cmds[0]["CmdStatus"] == cc.CMD_FAULT and cmds[0]["VoltageR"] == 0.0
    assert [e["event"] for e in n.events] == ["RUN", "FAULT"] and "BAD_CRC" in n.events[-1]["reason"]
    # Four good cycles: zero commands, still FAULT; the fifth leaves FAULT with a real command.
    for k in range(2, 6):
        cmds = commands(q, feed(n, plant.cycle(k, k * P)))
        assert n.state == cc.CTRL_FAULT and cmds[0]["CmdStatus"] == cc.CMD_FAULT and cmds[0]["VoltageL"] == 0.0
    cmds = commands(q, feed(n, plant.cycle(6, 6 * P)))
    assert n.state == cc.CTRL_RUN and cmds[0]["CmdStatus"] != cc.CMD_FAULT and cmds[0]["VoltageR"] != 0.0
    assert n.events[-1]["event"] == "RECOVER" and n.events[-1]["k"] == 6
    # The firmware was reset on recovery: its output equals a fresh controller's at the same sample.
    fresh = ControllerSide(ctx.design, ctx.scenario, "pid")
    fresh.reset()
    m = plant.meas(6)
    q.quantize_measurement(m)
    v = fresh.step(6, m)
    q.quantize_voltages(v)
    assert (cmds[0]["VoltageR"], cmds[0]["VoltageL"]) == (v.v_r, v.v_l)


def test_watchdog_fault_at_three_and_a_half_periods(ctx):
    n = node(ctx)
    plant = FakePlant(ctx)
    n.start(0.0)
    feed(n, plant.cycle(0, 0.0))
    t_last = 0.0  # the speed frame's time stamp (the current frame's is 0.1 ms later)
    for t, misses, state in ((t_last + 0.0149, 0, cc.CTRL_RUN), (t_last + 0.0151, 1, cc.CTRL_RUN),
                             (t_last + 0.0251, 2, cc.CTRL_RUN), (t_last + 0.0349, 2, cc.CTRL_RUN)):
        n.poll(t)
        assert n.wd_misses[cc.SPEED] == misses and n.state == state, t
    out = n.poll(t_last + 0.0351)
    assert n.state == cc.CTRL_FAULT
    fault = [e for e in n.events if e["event"] == "FAULT"][0]
    assert fault["since_last_feedback_ms"] == pytest.approx(35.0, abs=0.01)  # last feedback: the current frame
    assert fault["since_last_good_frame_ms"] == pytest.approx(35.1, abs=0.01)  # last speed frame
    assert "missing PlantWheelSpeed" in fault["reason"]
    assert n.t.fault_bound == pytest.approx(0.035)
    assert any(c["CmdStatus"] == cc.CMD_FAULT for c in commands(Codec(), out))
    # In FAULT every further missed period is answered with a zero command.
    assert len(commands(Codec(), n.poll(t_last + 0.0451))) == 1


def test_lockstep_watchdog_uses_the_lockstep_wait(ctx):
    n = node(ctx, LOCKSTEP, lockstep_wait=0.2)
    plant = FakePlant(ctx)
    n.start(0.0)
    feed(n, plant.cycle(0, 0.0))
    n.poll(0.29)
    assert n.wd_misses[cc.SPEED] == 0
    n.poll(0.301 + 0.4)
    assert n.state == cc.CTRL_FAULT and n.wd_misses[cc.SPEED] == 3


def test_repeated_unknown_and_garbage_frames_do_nothing(ctx):
    n = node(ctx)
    plant = FakePlant(ctx)
    n.start(0.0)
    frames = plant.cycle(0, 0.0)
    assert len(commands(Codec(), feed(n, frames))) == 1
    assert commands(Codec(), feed(n, frames)) == []  # duplicates: REPEATED, ignored
    junk = [can.Message(timestamp=0.001, arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False),
            can.Message(timestamp=0.001, arbitration_id=0x110, data=b"\x01", is_extended_id=False),
            can.Message(timestamp=0.001, arbitration_id=0x110, data=frames[0].data, is_extended_id=True),
            can.Message(timestamp=0.001, is_error_frame=True)]
    assert feed(n, junk) == []
    t = n.rx.totals()
    assert t["REPEATED"] == 2 and t["UNKNOWN_ID"] == 3 and t["WRONG_DLC"] == 1 and n.state == cc.CTRL_RUN


def test_batch_acts_on_the_newest_cycle_only(ctx):
    n = node(ctx)
    plant = FakePlant(ctx)
    n.start(0.0)
    out = n.on_frames(plant.cycle(0, 0.0) + plant.cycle(1, P) + plant.cycle(2, 2 * P), 0.03)
    cmds = commands(Codec(), out)
    assert [c["SampleTick"] for c in cmds] == [2] and n.skipped_cycles == 2 and n.last_k == 2


def test_end_of_run_and_aborts(ctx):
    plant = FakePlant(ctx)
    n = node(ctx)
    n.start(0.0)
    feed(n, plant.cycle(0, 0.0))
    n.on_frame(plant.status(cc.PLANT_DONE, 0.02), 0.02)
    assert n.finished and n.result == "DONE"

    n = node(ctx)
    n.start(0.0)
    n.on_frame(plant.status(cc.PLANT_WAIT, 0.01, sid=1234), 0.01)
    assert n.finished and n.result == "ABORT" and "another scenario" in n.error

    n = node(ctx, peer_timeout=0.5)
    n.start(0.0)
    feed(n, plant.cycle(0, 0.0))
    while not n.finished:
        n.poll(n.next_wakeup())
    assert n.result == "ABORT" and "no valid frame from the plant" in n.error
    assert n.events[-1]["t"] == pytest.approx(0.5 + 1e-4, abs=2e-3)


def test_last_step_without_done_status_ends_after_grace(ctx):
    n = node(ctx)
    plant = FakePlant(ctx)
    n.start(0.0)
    for k in range(ctx.scenario.n_steps):
        feed(n, plant.cycle(k, k * P))
    assert n.steps == ctx.scenario.n_steps and n.state == cc.CTRL_RUN
    last = (ctx.scenario.n_steps - 1) * P
    n.poll(last + 0.5)
    assert n.state == cc.CTRL_RUN  # no watchdog after the last sample
    n.poll(last + 1.01)
    assert n.result == "DONE" and "not received" in n.events[-1]["reason"]


_frame_ids = st.sampled_from([0x110, 0x111, 0x710, 0x100, 0x720, 0x7FF, 0x000])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(_frame_ids, st.binary(max_size=8), st.floats(0, 0.05), st.booleans()), max_size=60))
def test_controller_never_raises_and_always_sends_valid_frames(ctx, events):
    n = node(ctx)
    plant = FakePlant(ctx)
    codec = Codec()
    t = 0.0
    out = n.start(t)
    k = 0
    for fid, data, dt, good in events:
        t += dt
        if good:
            frames = plant.cycle(k, t)
            k += 1
        else:
            frames = [can.Message(timestamp=t, arbitration_id=fid, data=data, is_extended_id=False)]
        out += feed(n, frames, t) + n.poll(t)
    checkers = {codec.specs[m].frame_id: E2EChannel(codec.specs[m].data_id) for m in cc.CTRL_TX}
    for fid, data in out:
        assert checkers[fid].check(data) in (RxClass.OK, RxClass.SOME_LOST, RxClass.REPEATED)
        codec.decode(codec.by_id[fid].name, data)
    assert checkers[codec.specs[cc.VOLTAGE].frame_id].counts[RxClass.REPEATED] == 0


class FakePort:
    """A port whose peer is a function; `recv` advances a made-up clock when nothing is queued."""

    def __init__(self, clock, answer):
        self.clock = clock
        self.answer = answer
        self.queue = deque()
        self.sent = []

    def send(self, frame_id, data):
        t = self.clock.now
        self.sent.append((frame_id, data, t))
        for m in self.answer(frame_id, data, t):
            self.queue.append(m)
        return t

    def recv(self, timeout):
        if self.queue and self.queue[0].timestamp <= self.clock.now + timeout:
            m = self.queue.popleft()
            self.clock.now = max(self.clock.now, m.timestamp)
            return m
        self.clock.now += max(timeout, 0.0)
        return None


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def fake_controller(ctx, clock, stop_after, latency=0.0005, fault_at=None):
    """Answers every feedback cycle with a command until sample `stop_after`; heartbeats READY."""
    codec = Codec()
    sid = cc.scenario_id(ctx.scenario)
    state = {"counter": 0, "hb": 0, "tick": 0}
    vid = codec.specs[cc.VOLTAGE].frame_id

    def answer(fid, data, t):
        name = codec.by_id[fid].name
        out = []
        silent = state["tick"] > stop_after and fault_at is None  # dead: no heartbeat either
        if name == cc.PLANT_STATUS and not silent:
            hb = codec.encode(cc.CTRL_STATUS, {"CtrlState": cc.CTRL_READY, "Step": 0, "ScenarioId": sid,
                                               "RxErrors": 0, "SatCount": 0}, state["hb"])
            state["hb"] = (state["hb"] + 1) % 15
            out.append(can.Message(timestamp=t + latency, arbitration_id=codec.specs[cc.CTRL_STATUS].frame_id,
                                   data=hb, is_extended_id=False))
        if name == cc.CURRENT:
            tick = state["tick"] = codec.decode(name, data)["SampleTick"]
            if tick <= stop_after or (fault_at is not None and tick >= fault_at[1]):
                status = cc.CMD_FAULT if fault_at is not None and tick >= fault_at[0] else cc.CMD_OK
                v = (0.0, 0.0) if status == cc.CMD_FAULT else (2.0 + tick * 0.001, 1.0)
                out.append(can.Message(timestamp=t + latency, arbitration_id=vid, is_extended_id=False,
                                       data=codec.voltage_frame(v[0], v[1], status, tick, state["counter"])))
                state["counter"] = (state["counter"] + 1) % 15
        return out

    return answer


@pytest.mark.parametrize("mode", [LOCKSTEP, REALTIME])
def test_plant_holds_then_applies_zero_after_the_command_timeout(ctx, mode):
    clock = Clock()
    stop_after = 40
    # lockstep: 0.2 s per missing period, abort after the default max(2 s, 8 waits) = 10 periods
    p = PlantNode(ctx.design, ctx.scenario, Codec(), link_timing(ctx.codec, P, mode, lockstep_wait=0.2,
                                                                 peer_timeout=1.0 if mode == REALTIME else None),
                  clock=clock)
    port = FakePort(clock, fake_controller(ctx, clock, stop_after))
    with pytest.raises(Exception, match="no valid frame from the controller"):
        p.run(port)
    volt = p.side.record.volt
    j = stop_after
    assert volt[j, 0] == pytest.approx(2.0 + j * 0.001, abs=1e-3)
    # Periods j+1 .. j+5 hold the last command; from j+6 (50 ms after it) the plant is SAFE: zero volts.
    assert all(volt[j + i, 0] == volt[j, 0] for i in range(1, 6))
    assert volt[j + 6, 0] == 0.0 and volt[j + 6:p.k, :].max() == 0.0 and p.k > j + 6
    safe = [e for e in p.events if e["event"] == "SAFE"]
    assert len(safe) == 1 and safe[0]["k"] == j + 6
    if mode == REALTIME:
        assert 50.0 <= safe[0]["since_last_command_ms"] <= 60.0
    assert p.cmd_misses == p.k - j - 1 and p.result == "ABORT"


def test_plant_recovers_after_three_good_commands_and_zeroes_on_fault(ctx):
    clock = Clock()
    # Commands stop after sample 20 and come back from sample 40; samples 45.. carry CmdStatus FAULT.
    answer = fake_controller(ctx, clock, stop_after=20, fault_at=(45, 40))
    p = PlantNode(ctx.design, ctx.scenario, Codec(), link_timing(ctx.codec, P, LOCKSTEP, lockstep_wait=0.05),
                  clock=clock)
    p.run(FakePort(clock, answer))
    volt = p.side.record.volt
    rec = [e for e in p.events if e["event"] == "RECOVER"]
    assert [e["event"] for e in p.events if e["event"] in ("SAFE", "RECOVER")] == ["SAFE", "RECOVER"]
    assert rec[0]["k"] == 42  # third good command: 40, 41, 42
    assert volt[40, 0] == 0.0 and volt[41, 0] == 0.0 and volt[42, 0] == pytest.approx(2.042, abs=1e-3)
    assert volt[45:, :].max() == 0.0 and p.fault_commands == ctx.scenario.n_steps - 45
    assert p.result == "DONE" and p.k == ctx.scenario.n_steps
