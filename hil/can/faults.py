"""Scripted fault injection on a node's transmit path, and a babbling node.

A fault is written `KIND[:MESSAGE]@START[+COUNT][,key=value...]`:

    drop:PlantWheelSpeed@100          the 100th PlantWheelSpeed frame (0-based) is not sent
    delay:PlantMotorCurrent@50+5,ms=15  frames 50..54 go out 15 ms late
    duplicate:CtrlMotorVoltage@20     frame 20 is sent twice
    reorder:PlantWheelSpeed@30        frame 30 is sent after frame 31
    corrupt:PlantWheelSpeed@40,byte=3,mask=0x10   a payload bit flipped (the CRC no longer matches)
    freeze:PlantWheelSpeed@60+4       the alive counter stays at frame 60's value (CRC recomputed)
    burst@200+20                      every frame this node sends during samples 200..219 is lost
    babble@300+50,ids=unused,rate=2000   a third node floods the bus during samples 300..349
                                      (dlc=N: every frame N bytes long; default random 0..8)
    stall@100,ms=500                  the node stops running for 500 ms right after sending frame 100
                                      (as SIGSTOP / SIGCONT would; works where both nodes share a process)

START and COUNT count frames of MESSAGE; without a MESSAGE they count the
node's cyclic message (PlantWheelSpeed for the plant, CtrlMotorVoltage for
the controller) and the fault applies to every frame the node sends in that
window. The script is deterministic: the same script on the same run hits
the same frames. `babble` starts a separate bus node (its own socket on
socketcan, its own VirtualBus on the virtual interface) that sends random
frames at `rate` frames/s: `ids=unused` picks IDs outside the DBC, `ids=used`
the link's own IDs with random payloads, `ids=0x123` one fixed ID.
"""
from __future__ import annotations

import copy
import random
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import can
from ddtrack.codegen.errors import ParamError
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can import e2e as can_e2e

FAULT_KINDS = ("drop", "delay", "duplicate", "reorder", "corrupt", "freeze", "burst", "babble", "stall")
_PARAMS = {"delay": {"ms"}, "stall": {"ms"}, "corrupt": {"byte", "mask"}, "babble": {"ids", "rate", "seed", "dlc"}}


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    message: str | None
    start: int
    count: int = 1
    params: dict = field(default_factory=dict)
    text: str = ""

    def active(self, index: int) -> bool:
        return self.start <= index < self.start + self.count


def parse_fault(text: str, codec: cc.Codec, own_messages: tuple[str, ...]) -> FaultSpec:
    """One fault from its text; `own_messages` are the messages the faulty node sends."""
    src = text.strip()
    head, _, rest = src.partition(",")
    try:
        what, _, where = head.partition("@")
        kind, _, message = what.partition(":")
        if not where:
            raise ValueError("missing @START")
        start_s, _, count_s = where.partition("+")
        start = int(start_s, 0)
        count = int(count_s, 0) if count_s else (10 if kind == "burst" else 1)
    except ValueError as exc:
        raise ParamError("--fault", text, f"expected KIND[:MESSAGE]@START[+COUNT][,key=value...] ({exc})") from None
    if kind not in FAULT_KINDS:
        raise ParamError("--fault", text, f"kind must be one of {', '.join(FAULT_KINDS)}")
    if message and message not in own_messages:
        raise ParamError("--fault", text, f"message must be one this node sends: {', '.join(own_messages)}")
    if start < 0 or count < 1:
        raise ParamError("--fault", text, "START must be >= 0 and COUNT >= 1")
    params: dict = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, val = item.partition("=")
        if not eq or key not in _PARAMS.get(kind, set()):
            allowed = ", ".join(sorted(_PARAMS.get(kind, set()))) or "none"
            raise ParamError("--fault", text, f"unknown parameter {item!r} for {kind} (allowed: {allowed})")
        params[key] = val
    try:
        if kind in ("delay", "stall"):
            params["ms"] = float(params.get("ms", 15.0 if kind == "delay" else 500.0))
            if not params["ms"] > 0:
                raise ValueError("ms must be positive")
        if kind == "corrupt":
            params["byte"] = int(params.get("byte", "2"), 0)
            params["mask"] = int(params.get("mask", "0x01"), 0)
            if not (0 <= params["byte"] < 8 and 0 < params["mask"] < 256):
                raise ValueError("byte must be 0..7 and mask 1..255")
        if kind == "babble":
            params["rate"] = float(params.get("rate", 1000.0))
            params["seed"] = int(params.get("seed", "1"), 0)
            if "dlc" in params:
                params["dlc"] = int(params["dlc"], 0)
                if not 0 <= params["dlc"] <= 8:
                    raise ValueError("dlc must be 0..8")
            ids = params.get("ids", "unused")
            if ids not in ("unused", "used"):
                ids = int(ids, 0)
                if not 0 <= ids <= 0x7FF:
                    raise ValueError("ids must be unused, used or a standard ID 0..0x7FF")
            params["ids"] = ids
            if not 0 < params["rate"] <= 20000:
                raise ValueError("rate must be 0..20000 frames/s")
    except ValueError as exc:
        raise ParamError("--fault", text, str(exc)) from None
    return FaultSpec(kind=kind, message=message or None, start=start, count=count, params=params, text=src)


class Babbler:
    """A third bus node that floods the bus with random frames until stopped."""

    def __init__(self, bus_factory: Callable[[], can.BusABC], codec: cc.Codec, ids, rate: float, seed: int,
                 dlc: int | None = None) -> None:
        self.bus_factory = bus_factory
        self.dlc = dlc  # every frame this long (None: random 0..8)
        self.rate = rate
        self.rng = random.Random(seed)
        used = sorted(codec.by_id)
        if ids == "unused":
            self.ids = [i for i in range(0x000, 0x800) if i not in codec.by_id]
        elif ids == "used":
            self.ids = used
        else:
            self.ids = [int(ids)]
        self.sent = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="ddtrack-babbler", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        bus = self.bus_factory()
        try:
            period = 1.0 / self.rate
            nxt = time.monotonic()
            while not self._stop.is_set():
                dlc = self.rng.randint(0, 8) if self.dlc is None else self.dlc
                msg = can.Message(arbitration_id=self.rng.choice(self.ids), is_extended_id=False,
                                  data=bytes(self.rng.getrandbits(8) for _ in range(dlc)))
                try:
                    bus.send(msg)
                    self.sent += 1
                except (can.CanError, OSError):
                    self.errors += 1
                nxt += period
                delay = nxt - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                elif delay < -0.1:
                    nxt = time.monotonic()
        finally:
            bus.shutdown()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


class FaultInjector:
    """Applies a fault script to the frames one node sends (see the module doc)."""

    def __init__(self, specs: list[FaultSpec], codec: cc.Codec, cyclic_message: str,
                 bus_factory: Callable[[], can.BusABC] | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.specs = specs
        self.codec = codec
        self.cyclic = cyclic_message
        self.bus_factory = bus_factory
        self.clock = clock
        self.index: dict[str, int] = {}
        self.sample = -1  # index of the last cyclic frame
        self.applied = {s.text: 0 for s in specs}
        self.delayed: list[tuple[float, int, can.Message]] = []
        self._seq = 0
        self.held: dict[str | None, can.Message] = {}  # reorder: frame waiting for the next one
        self.frozen: dict[str, int] = {}
        self.babblers: dict[str, Babbler] = {}
        self.stall = 0.0  # [s] the node is to stop for this long once it has sent the current frame

    def take_stall(self) -> float:
        s, self.stall = self.stall, 0.0
        return s

    def _name(self, msg: can.Message) -> str:
        spec = self.codec.by_id.get(msg.arbitration_id)
        return spec.name if spec is not None else f"0x{msg.arbitration_id:03X}"

    def on_tx(self, msg: can.Message) -> list[can.Message]:
        """Frames to put on the bus now, in place of `msg`."""
        name = self._name(msg)
        idx = self.index.get(name, 0)
        self.index[name] = idx + 1
        if name == self.cyclic:
            self.sample = idx
        for s in self.specs:
            if s.kind == "babble":
                self._babble(s, s.active(self.sample if s.message is None else idx if s.message == name else -1))
        out: list[can.Message] | None = None
        for s in self.specs:
            if s.kind == "babble":
                continue
            if s.message is None:
                hit = s.active(self.sample)
            else:
                hit = s.message == name and s.active(idx)
            if hit:
                out = self._apply(s, msg, name)
                break
        if out is None:
            out = [msg]
        # A reordered frame goes out right after the next frame of its message (any frame if none named).
        for key in list(self.held):
            held = self.held[key]
            if held is not msg and (key is None or key == name):
                del self.held[key]
                out.append(held)
        return out

    def _apply(self, s: FaultSpec, msg: can.Message, name: str) -> list[can.Message]:
        self.applied[s.text] += 1
        if s.kind in ("drop", "burst"):
            return []
        if s.kind == "delay":
            self._seq += 1
            self.delayed.append((self.clock() + s.params["ms"] / 1000.0, self._seq, msg))
            return []
        if s.kind == "duplicate":
            return [msg, copy.deepcopy(msg)]
        if s.kind == "stall":
            self.stall += s.params["ms"] / 1000.0
            return [msg]
        if s.kind == "reorder":
            self.held[s.message] = msg
            return []
        data = bytearray(msg.data)
        if s.kind == "corrupt":
            data[s.params["byte"]] ^= s.params["mask"]
        elif s.kind == "freeze":
            spec = self.codec.by_id.get(msg.arbitration_id)
            c = self.frozen.setdefault(s.text, data[1] & 0x0F)
            if spec is not None:
                can_e2e.protect(data, spec.data_id, c)
        m2 = copy.deepcopy(msg)
        m2.data = data
        return [m2]

    def _babble(self, s: FaultSpec, active: bool) -> None:
        b = self.babblers.get(s.text)
        if active and b is None and self.bus_factory is not None:
            p = s.params
            b = self.babblers[s.text] = Babbler(self.bus_factory, self.codec, p["ids"], p["rate"], p["seed"],
                                                p.get("dlc"))
            self.applied[s.text] += 1
            b.start()
        elif not active and b is not None and b._thread is not None and not b._stop.is_set():
            b.stop()

    def due(self, now: float) -> list[can.Message]:
        if not self.delayed:
            return []
        ready = sorted((d for d in self.delayed if d[0] <= now), key=lambda d: (d[0], d[1]))
        if ready:
            self.delayed = [d for d in self.delayed if d[0] > now]
        return [m for _, _, m in ready]

    def next_due(self) -> float | None:
        return min(d[0] for d in self.delayed) if self.delayed else None

    def flush(self) -> list[can.Message]:
        """At close: delayed and held frames still go out (a late frame is late, not lost)."""
        out = [m for _, _, m in sorted(self.delayed, key=lambda d: (d[0], d[1]))] + list(self.held.values())
        self.delayed = []
        self.held = {}
        return out

    def stop(self) -> None:
        for b in self.babblers.values():
            b.stop()

    def report(self) -> dict:
        return {"faults": [{"fault": s.text, "frames_hit": self.applied[s.text]} for s in self.specs],
                "babble_frames": {k: b.sent for k, b in self.babblers.items()}}
