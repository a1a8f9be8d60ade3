"""Frames of the HIL link, from `hil/can/ddtrack.dbc`: encode and decode with cantools in strict mode.

The sender saturates every signal to its DBC range (and counts it) before
cantools encodes it strictly, so a value never wraps and strict mode never
fires on good input. NaN has no range to saturate to: it is sent as 0 and
counted the same way. The E2E header (CRC, alive counter) is written by
`can_e2e.protect` after encoding.

The external pose fix (PlantPosition, PlantHeading) travels only for an outer
loop on the external estimate (`pose_frames`).

`quantize_measurement` / `quantize_voltages` send a value through exactly the
encode/decode the CAN run uses; the in-process loop uses them as its links
(`run_case(meas_link=..., volt_link=...)`) so both runs see the same numbers.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from math import pi
from pathlib import Path
from typing import Mapping

import cantools
import numpy as np
from ddtrack.firmware import Measurement, Voltages
from ddtrack.hil.can import e2e as can_e2e

DBC_PATH = Path(__file__).with_name("ddtrack.dbc")
TWO_PI = 2.0 * pi

# Message names (the DBC's) used in code.
VOLTAGE = "CtrlMotorVoltage"
SPEED = "PlantWheelSpeed"
CURRENT = "PlantMotorCurrent"
POSITION = "PlantPosition"  # the external pose fix, sent only for an outer loop on the external estimate
HEADING = "PlantHeading"
PLANT_STATUS = "PlantStatus"
CTRL_STATUS = "CtrlStatus"

PLANT_TX = (SPEED, CURRENT, POSITION, HEADING, PLANT_STATUS)
POSE = (POSITION, HEADING)
CTRL_TX = (VOLTAGE, CTRL_STATUS)
E2E_SIGNALS = ("CRC", "AliveCounter")

# Enumerations (VAL_ tables in the DBC; checked against it at load).
CMD_OK, CMD_SATURATED, CMD_FAULT = 0, 1, 2
PLANT_WAIT, PLANT_RUN, PLANT_SAFE, PLANT_DONE, PLANT_ABORT = range(5)
CTRL_READY, CTRL_RUN, CTRL_FAULT, CTRL_DONE, CTRL_ABORT = range(5)
_ENUMS = {
    (VOLTAGE, "CmdStatus"): ("OK", "SATURATED", "FAULT"),
    (PLANT_STATUS, "PlantState"): ("WAIT", "RUN", "SAFE", "DONE", "ABORT"),
    (CTRL_STATUS, "CtrlState"): ("READY", "RUN", "FAULT", "DONE", "ABORT"),
}
PLANT_STATES = _ENUMS[(PLANT_STATUS, "PlantState")]
CTRL_STATES = _ENUMS[(CTRL_STATUS, "CtrlState")]


class CodecError(Exception):
    """The DBC does not describe the link this code implements."""


@dataclass(frozen=True)
class SignalRange:
    name: str
    minimum: float
    maximum: float
    is_integer: bool  # scale 1, offset 0: values are counts/enums


@dataclass(frozen=True)
class FrameSpec:
    name: str
    frame_id: int
    length: int
    cycle_time: float  # [s], from GenMsgCycleTime
    data_id: int
    max_delta: int
    ranges: tuple[SignalRange, ...]  # payload signals (no CRC / counter)


class Codec:
    """The DBC, loaded once; one encoder per node (it owns the saturation counters)."""

    def __init__(self, dbc_path: str | Path = DBC_PATH) -> None:
        self.db = cantools.database.load_file(str(dbc_path), strict=True)
        self.specs: dict[str, FrameSpec] = {}
        self.by_id: dict[int, FrameSpec] = {}
        self._msgs = {}
        for m in self.db.messages:
            spec = self._spec(m)
            self.specs[m.name] = spec
            self.by_id[m.frame_id] = spec
            self._msgs[m.name] = m
        for name in PLANT_TX + CTRL_TX:
            if name not in self.specs:
                raise CodecError(f"{dbc_path}: message {name} missing")
        for (msg, sig), labels in _ENUMS.items():
            choices = self._msgs[msg].get_signal_by_name(sig).choices or {}
            if tuple(str(choices.get(i)) for i in range(len(labels))) != labels:
                raise CodecError(f"{dbc_path}: {msg}.{sig} value table differs from {labels}")
        self.saturations: dict[str, int] = {}
        self._heading_max = next(r.maximum for r in self.specs[HEADING].ranges if r.name == "Heading")

    def _spec(self, m) -> FrameSpec:
        attrs = m.dbc.attributes if m.dbc is not None else {}
        defs = self.db.dbc.attribute_definitions if self.db.dbc is not None else {}
        sigs = {s.name: s for s in m.signals}
        for sname, start, length in (("CRC", 0, 8), ("AliveCounter", 8, 4)):
            s = sigs.get(sname)
            if s is None or s.start != start or s.length != length or s.byte_order != "little_endian":
                raise CodecError(f"{m.name}: E2E signal {sname} must be bits {start}..{start + length - 1}")
        if "E2EDataID" not in attrs or not m.cycle_time:
            raise CodecError(f"{m.name}: E2EDataID and GenMsgCycleTime are required")
        if "E2EMaxDeltaCounter" in attrs:
            max_delta = attrs["E2EMaxDeltaCounter"].value
        elif "E2EMaxDeltaCounter" in defs:
            max_delta = defs["E2EMaxDeltaCounter"].default_value
        else:
            raise CodecError("E2EMaxDeltaCounter is not defined")
        ranges = tuple(SignalRange(s.name, float(s.minimum), float(s.maximum), s.scale == 1 and s.offset == 0)
                       for s in m.signals if s.name not in E2E_SIGNALS)
        return FrameSpec(name=m.name, frame_id=m.frame_id, length=m.length, cycle_time=m.cycle_time / 1000.0,
                         data_id=int(attrs["E2EDataID"].value), max_delta=int(max_delta), ranges=ranges)

    # -- encode / decode ---------------------------------------------------------------------------------

    def _count(self, key: str) -> None:
        self.saturations[key] = self.saturations.get(key, 0) + 1

    def saturate(self, name: str, values: Mapping[str, float]) -> dict[str, float]:
        """Values clamped to their DBC ranges (NaN -> 0); each change is counted."""
        out: dict[str, float] = {}
        for r in self.specs[name].ranges:
            v = values[r.name]
            if v != v:
                self._count(f"{name}.{r.name}")
                v = 0.0 if r.minimum <= 0.0 <= r.maximum else r.minimum
            elif v > r.maximum:
                self._count(f"{name}.{r.name}")
                v = r.maximum
            elif v < r.minimum:
                self._count(f"{name}.{r.name}")
                v = r.minimum
            out[r.name] = v  # cantools rounds half to even: round((v - offset) / scale)
        return out

    def encode(self, name: str, values: Mapping[str, float], counter: int) -> bytes:
        """Saturate, encode (cantools, strict), protect (E2E counter + CRC)."""
        sat = self.saturate(name, values)
        sat["CRC"] = 0
        sat["AliveCounter"] = counter % can_e2e.COUNTER_MODULO
        frame = bytearray(self._msgs[name].encode(sat, strict=True))
        can_e2e.protect(frame, self.specs[name].data_id, counter)
        return bytes(frame)

    def decode(self, name: str, data: bytes) -> dict[str, float]:
        """Physical values of a frame already checked by the receiver (no choices, no E2E fields)."""
        d = self._msgs[name].decode(data, decode_choices=False, scaling=True)
        return d  # type: ignore[return-value]

    def raw(self, name: str, data: bytes) -> dict[str, int]:
        return self._msgs[name].decode(data, decode_choices=False, scaling=False)  # type: ignore[return-value]

    # -- links for the in-process run ----------------------------------------------------------------------

    def measurement_frames(self, meas: Measurement, tick: int, counter: int) -> tuple[bytes, bytes]:
        t = tick & 0xFFFF
        speed = self.encode(SPEED, {"WheelSpeedR": meas.w_r, "WheelSpeedL": meas.w_l, "SampleTick": t}, counter)
        current = self.encode(CURRENT, {"CurrentR": meas.i_r, "CurrentL": meas.i_l, "SampleTick": t}, counter)
        return speed, current

    def pose_frames(self, meas: Measurement, tick: int, counter: int) -> tuple[bytes, bytes]:
        """The external fix (meas.x, y, theta) as PlantPosition and PlantHeading frames. The heading
        is an angle: values above the signal's top (pi - lsb/2 .. pi) are sent as -pi, the same angle."""
        t = tick & 0xFFFF
        th = meas.theta
        if th > self._heading_max:
            th -= TWO_PI
        pos = self.encode(POSITION, {"PositionX": meas.x, "PositionY": meas.y, "SampleTick": t}, counter)
        head = self.encode(HEADING, {"Heading": th, "SampleTick": t}, counter)
        return pos, head

    def voltage_frame(self, v_r: float, v_l: float, status: int, tick: int, counter: int) -> bytes:
        return self.encode(VOLTAGE, {"VoltageR": v_r, "VoltageL": v_l, "CmdStatus": status,
                                     "SampleTick": tick & 0xFFFF}, counter)

    def quantize_measurement(self, meas: Measurement, pose: bool = False) -> None:
        """In place: the measurement as the controller decodes it from the feedback frames; with `pose`
        the fix too (if the measurement has one), else the link carries no fix: has_pose is false."""
        speed, current = self.measurement_frames(meas, 0, 0)
        s = self.decode(SPEED, speed)
        c = self.decode(CURRENT, current)
        meas.w_r, meas.w_l = s["WheelSpeedR"], s["WheelSpeedL"]
        meas.i_r, meas.i_l = c["CurrentR"], c["CurrentL"]
        if pose and meas.has_pose:
            pos, head = self.pose_frames(meas, 0, 0)
            self.set_pose(meas, self.decode(POSITION, pos), self.decode(HEADING, head))
        else:
            meas.has_pose = False

    @staticmethod
    def set_pose(meas: Measurement, pos: Mapping[str, float], head: Mapping[str, float]) -> None:
        meas.x, meas.y, meas.theta = pos["PositionX"], pos["PositionY"], head["Heading"]
        meas.has_pose = True

    def quantize_voltages(self, out: Voltages) -> None:
        """In place: the voltages as the plant decodes them from the command frame."""
        d = self.decode(VOLTAGE, self.voltage_frame(out.v_r, out.v_l, CMD_OK, 0, 0))
        out.v_r, out.v_l = d["VoltageR"], d["VoltageL"]

    def total_saturations(self) -> int:
        return sum(self.saturations.values())


def scenario_id(scenario) -> int:
    """16-bit digest of what both sides must agree on: desired poses, start, noise, length."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(scenario.zd).tobytes())
    h.update(np.ascontiguousarray(scenario.noise).tobytes())
    h.update(repr((scenario.trajectory, scenario.test, scenario.ts, scenario.n_steps, scenario.start,
                   scenario.substeps)).encode())
    return int.from_bytes(h.digest()[:2], "little")
