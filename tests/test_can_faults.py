"""The fault injector, frame by frame, and one closed-loop run per fault with its exact consequences."""
from __future__ import annotations

import can
import pytest
from can_helpers import (
    SLACK_S,
    RunSpec,
    assert_log_complete,
    build_context,
    classes,
    events,
    virtual_run,
)
from ddtrack.codegen.errors import ParamError
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can import run as can_run
from ddtrack.hil.can.codec import Codec
from ddtrack.hil.can.e2e import Receiver, RxClass
from ddtrack.hil.can.faults import FaultInjector, parse_fault

WAIT = 0.15  # lockstep wait for a missing frame in these tests [s]


# -- the script ---------------------------------------------------------------------------------------------

def test_parse_fault_fields():
    c = Codec()
    f = parse_fault("delay:PlantMotorCurrent@50+5,ms=15", c, cc.PLANT_TX)
    assert (f.kind, f.message, f.start, f.count, f.params) == ("delay", cc.CURRENT, 50, 5, {"ms": 15.0})
    f = parse_fault("burst@200", c, cc.PLANT_TX)
    assert (f.message, f.count) == (None, 10)
    f = parse_fault("babble@3+4,ids=0x123,rate=500", c, cc.CTRL_TX)
    assert f.params == {"ids": 0x123, "rate": 500.0, "seed": 1}  # no dlc: random 0..8 per frame
    f = parse_fault("corrupt:PlantWheelSpeed@1,byte=3,mask=0x80", c, cc.PLANT_TX)
    assert f.params == {"byte": 3, "mask": 0x80}


@pytest.mark.parametrize("text", ["drop", "drop@x", "explode@3", "drop:CtrlMotorVoltage@3", "drop@-1",
                                  "drop@3+0", "delay:PlantWheelSpeed@3,ms=-2", "corrupt:PlantWheelSpeed@1,byte=9",
                                  "drop:PlantWheelSpeed@1,ms=3", "babble@1,ids=0x900", "babble@1,rate=0"])
def test_parse_fault_refuses(text):
    with pytest.raises(ParamError, match="--fault"):
        parse_fault(text, Codec(), cc.PLANT_TX)


class Frames:
    """Speed frames 0..n as the plant would send them, through an injector, into a receiver."""

    def __init__(self, *faults, message=cc.SPEED):
        self.codec = Codec()
        self.clock = 0.0
        specs = [parse_fault(f, self.codec, cc.PLANT_TX) for f in faults]
        self.inj = FaultInjector(specs, self.codec, cc.SPEED, clock=lambda: self.clock)
        self.rx = Receiver([self.codec.specs[cc.SPEED], self.codec.specs[cc.CURRENT]])
        self.got = []

    def send(self, n):
        for k in range(n):
            data = self.codec.encode(cc.SPEED, {"WheelSpeedR": 1.0, "WheelSpeedL": 1.0, "SampleTick": k}, k % 15)
            self.clock = k * 0.01
            out = self.inj.due(self.clock)  # as the port does while it waits between samples
            out += self.inj.on_tx(can.Message(arbitration_id=0x110, data=data, is_extended_id=False))
            for m in out:
                cls, _ = self.rx.classify(m)
                self.got.append((self.codec.decode(cc.SPEED, bytes(m.data))["SampleTick"], cls))
        return self.got


def test_drop_duplicate_reorder_corrupt_freeze_burst_frame_by_frame():
    assert Frames("drop:PlantWheelSpeed@3").send(6)[3] == (4, RxClass.SOME_LOST)
    assert Frames("duplicate:PlantWheelSpeed@2").send(4)[2:4] == [(2, RxClass.OK), (2, RxClass.REPEATED)]
    assert Frames("reorder:PlantWheelSpeed@2").send(5)[2:4] == [(3, RxClass.SOME_LOST), (2, RxClass.WRONG_SEQUENCE)]
    got = Frames("corrupt:PlantWheelSpeed@2+2").send(5)
    assert [c for _, c in got] == [RxClass.OK, RxClass.OK, RxClass.BAD_CRC, RxClass.BAD_CRC, RxClass.SOME_LOST]
    got = Frames("freeze:PlantWheelSpeed@2+4").send(7)
    assert [c for _, c in got] == [RxClass.OK] * 3 + [RxClass.REPEATED] * 3 + [RxClass.WRONG_SEQUENCE]
    got = Frames("burst@2+5").send(9)
    assert [t for t, _ in got] == [0, 1, 7, 8] and got[2][1] is RxClass.WRONG_SEQUENCE


def test_delay_releases_the_frame_later():
    f = Frames("delay:PlantWheelSpeed@1,ms=25")
    got = f.send(6)
    assert [t for t, _ in got] == [0, 2, 3, 1, 4, 5]  # frame 1 left 25 ms late, after frame 3
    assert got[3][1] is RxClass.WRONG_SEQUENCE


# -- one run per fault (lockstep on the virtual bus: deterministic, the same frames are hit every time) -----

SPEC = RunSpec("circle", 1, "pid", steps=200)


def run(tmp_path, mode="lockstep", plant=(), controller=(), spec=SPEC, **kw):
    kw.setdefault("lockstep_wait", WAIT)
    tmp_path.mkdir(parents=True, exist_ok=True)
    res = virtual_run(tmp_path, spec, mode, plant, controller, **kw)
    assert_log_complete(tmp_path / "plant.log", res["plant"])
    assert_log_complete(tmp_path / "controller.log", res["controller"])
    return res["plant"], res["controller"]


def reference(spec=SPEC):
    return can_run.inprocess_reference(build_context(spec, "lockstep")).metrics.as_dict()


def test_drop_one_feedback_frame(tmp_path):
    p, c = run(tmp_path, plant=["drop:PlantWheelSpeed@100"])
    assert classes(c, cc.SPEED)["SOME_LOST"] == 1 and classes(c, cc.SPEED)["lost"] == 1
    assert c["node"]["steps"] == 199 and c["node"]["faults"] == 0
    assert p["node"]["timing"]["command_deadline_misses"] == 1 and p["node"]["safe_entries"] == 0
    assert p["faults"]["faults"][0]["frames_hit"] == 1
    assert p["node"]["result"] == c["node"]["result"] == "DONE"


def test_drop_one_command_frame(tmp_path):
    p, c = run(tmp_path, controller=["drop:CtrlMotorVoltage@50"])
    assert classes(p, cc.VOLTAGE)["SOME_LOST"] == 1
    assert p["node"]["timing"]["command_deadline_misses"] == 1 and c["node"]["faults"] == 0
    assert c["node"]["steps"] == 200


def test_delayed_and_duplicated_frames_change_nothing_in_lockstep(tmp_path):
    p, c = run(tmp_path, plant=["delay:PlantWheelSpeed@100+3,ms=20", "duplicate:PlantMotorCurrent@50+5"])
    assert classes(c, cc.CURRENT)["REPEATED"] == 5
    assert p["node"]["metrics"] == reference()  # the plant waited; repeated data was ignored
    assert p["node"]["timing"]["command_deadline_misses"] == 0


def test_reordered_feedback(tmp_path):
    p, c = run(tmp_path, plant=["reorder:PlantWheelSpeed@100"])
    s = classes(c, cc.SPEED)
    # 101 arrives (gap 2: SOME_LOST), then 100 (backwards: WRONG_SEQUENCE, and the receiver resynchronises
    # on it), so 102 is again two ahead: SOME_LOST.
    assert s["SOME_LOST"] == 2 and s["WRONG_SEQUENCE"] == 1 and c["node"]["faults"] == 0
    assert p["node"]["timing"]["command_deadline_misses"] == 1  # sample 100 had no complete feedback


def test_two_corrupt_frames_are_tolerated_three_are_a_fault(tmp_path):
    p, c = run(tmp_path / "a", plant=["corrupt:PlantWheelSpeed@100+2"])
    assert classes(c, cc.SPEED)["BAD_CRC"] == 2 and c["node"]["faults"] == 0
    p, c = run(tmp_path / "b", plant=["corrupt:PlantWheelSpeed@100+3,byte=4,mask=0x40"])
    assert classes(c, cc.SPEED)["BAD_CRC"] == 3
    fault = events(c, "FAULT")
    assert len(fault) == 1 and "BAD_CRC" in fault[0]["reason"]
    rec = events(c, "RECOVER")
    assert len(rec) == 1 and rec[0]["good_cycles"] == 5 and rec[0]["k"] > fault[0]["k"]
    assert p["node"]["fault_commands"] >= 4  # the zero commands sent while in FAULT
    assert p["node"]["result"] == c["node"]["result"] == "DONE"


def test_frozen_counter(tmp_path):
    p, c = run(tmp_path, plant=["freeze:PlantWheelSpeed@100+6"])
    assert classes(c, cc.SPEED)["REPEATED"] == 5
    # No new speed data for 5 waits (0.75 s): the watchdog faults at 3.5 waits and recovers after 5 good
    # cycles. The plant is never without commands for 5 periods: the FAULT zero commands keep it at zero.
    assert len(events(c, "FAULT")) == 1 and "missing PlantWheelSpeed" in events(c, "FAULT")[0]["reason"]
    assert len(events(c, "RECOVER")) == 1
    assert p["node"]["safe_entries"] == 0 and p["node"]["fault_commands"] >= 5
    assert p["node"]["timing"]["command_deadline_misses"] >= 5


def test_burst_loss(tmp_path):
    p, c = run(tmp_path, plant=["burst@100+5"])
    assert classes(c, cc.SPEED)["WRONG_SEQUENCE"] == 1 and classes(c, cc.CURRENT)["WRONG_SEQUENCE"] == 1
    assert len(events(c, "FAULT")) == 1 and len(events(c, "RECOVER")) == 1
    assert p["node"]["safe_entries"] == 0 and p["node"]["fault_commands"] >= 5
    assert p["node"]["timing"]["command_deadline_misses"] >= 5


def test_babbling_node_with_unknown_ids_changes_nothing(tmp_path):
    p, c = run(tmp_path, plant=["babble@20+150,ids=unused,rate=2000"])
    assert c["node"]["rx_totals"]["UNKNOWN_ID"] > 20 and p["node"]["rx_totals"]["UNKNOWN_ID"] > 20
    assert c["node"]["faults"] == 0 and p["node"]["metrics"] == reference()
    assert p["faults"]["babble_frames"]


def test_babbling_node_on_the_link_ids(tmp_path):
    # The babbler keeps wall time, lockstep does not: at ~4000 cycles/s a 100-sample window lasts ~25 ms,
    # and of the 7 link IDs the plant receives only 2, so give it 500 samples to fall into.
    p, c = run(tmp_path, plant=["babble@20+500,ids=used,rate=3000"], spec=RunSpec("circle", 1, "pid", steps=600))
    bad_c = sum(c["node"]["rx_totals"][k] for k in ("BAD_CRC", "WRONG_DLC"))
    bad_p = sum(p["node"]["rx_totals"][k] for k in ("BAD_CRC", "WRONG_DLC"))
    assert bad_c > 10 and bad_p > 10
    assert p["node"]["result"] == "DONE" and c["node"]["result"] == "DONE"
    # Every FAULT names invalid frames or a missing one, and each is followed by a recovery or the end.
    for e in events(c, "FAULT"):
        assert any(w in e["reason"] for w in ("BAD_CRC", "WRONG_DLC", "WRONG_SEQUENCE", "missing"))


def first_after(summary, kinds, k0):
    return next((e for e in summary["node"]["events"] if e["event"] in kinds and e["k"] >= k0), None)


def last_before(summary, kinds, k0):
    return [e for e in summary["node"]["events"] if e["event"] in kinds and e["k"] < k0][-1]


# -- a dead peer, in real time --------------------------------------------------------------------------------

def test_controller_faults_within_the_bound_when_the_plant_goes_silent(tmp_path):
    spec = RunSpec("circle", 1, "lqr", steps=300)
    p, c = run(tmp_path, "realtime", plant=["burst@100+100000"], spec=spec, peer_timeout=0.5)
    bound = build_context(spec).timing.fault_bound
    fault = first_after(c, ("FAULT",), 99)
    if fault is not None:
        # The bound holds per message: 3.5 periods after that message's last good frame (plus scheduling).
        assert bound * 1e3 <= fault["since_last_good_frame_ms"] <= (bound + SLACK_S) * 1e3, fault
    else:  # a loaded host stalled the plant thread earlier: the controller was in FAULT already
        assert last_before(c, ("FAULT", "RECOVER"), 99)["event"] == "FAULT"
    assert c["node"]["result"] == "ABORT" and "no valid frame from the plant" in c["node"]["error"]
    assert p["node"]["result"] in ("DONE", "ABORT")


def test_plant_goes_safe_within_the_bound_when_the_controller_goes_silent(tmp_path):
    spec = RunSpec("circle", 1, "lqr", steps=300)
    p, c = run(tmp_path, "realtime", controller=["burst@100+100000"], spec=spec, peer_timeout=0.5)
    t = build_context(spec).timing
    safe = first_after(p, ("SAFE",), 100)
    if safe is not None:
        assert t.cmd_timeout * 1e3 <= safe["since_last_command_ms"] <= (t.safe_bound + SLACK_S) * 1e3, safe
    else:  # already SAFE when the commands stopped (a stall on a loaded host)
        assert last_before(p, ("SAFE", "RECOVER"), 100)["event"] == "SAFE"
    assert p["node"]["result"] == "ABORT" and "no valid frame from the controller" in p["node"]["error"]
    assert c["node"]["result"] == "ABORT"  # told by the plant's ABORT status
