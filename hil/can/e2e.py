"""AUTOSAR E2E profile 11 (profile 1 layout, both Data ID bytes) and the receiver state machine.

Frame layout (every ddtrack frame, DLC 8):

    byte 0      CRC-8 SAE J1850 (poly 0x1D) over Data ID low, Data ID high, bytes 1..7
    byte 1      bits 0..3 alive counter 0..14 (15 is never sent), bits 4..7 payload
    bytes 2..7  payload

The CRC is computed the way AUTOSAR's Crc_CalculateCRC8 chains it (start
value 0xFF, each call XORs in and out with 0xFF), so the net effect is a plain
CRC-8 with initial value 0 and no final XOR. `c_export/can/ddtrack_e2e.c` does
the same operations in the same order; the `autosar-e2e` package is the test
oracle for both.

The receiver classifies every frame into one `RxClass` (the E2E_P11Check
statuses, plus the two checks that come before the CRC: unknown ID, wrong
DLC) and counts each class.
"""
from __future__ import annotations

from enum import IntEnum

COUNTER_MODULO = 15  # alive counter runs 0..14, wraps to 0
CRC8_POLY = 0x1D


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ CRC8_POLY) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


CRC8_TABLE = _crc8_table()


def crc8_sae_j1850(data: bytes, start: int = 0xFF, first: bool = True) -> int:
    """AUTOSAR Crc_CalculateCRC8: SAE J1850, poly 0x1D, init 0xFF, final XOR 0xFF.

    `start` is the previous call's result when `first` is false (the start
    value is then XORed with 0xFF again, so calls chain).
    """
    crc = 0xFF if first else (start ^ 0xFF)
    table = CRC8_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ 0xFF


def e2e_crc(data: bytes, data_id: int) -> int:
    """CRC byte of a frame: Data ID low, Data ID high, then bytes 1..end."""
    crc = crc8_sae_j1850(bytes((data_id & 0xFF,)), 0xFF, False)
    crc = crc8_sae_j1850(bytes(((data_id >> 8) & 0xFF,)), crc, False)
    crc = crc8_sae_j1850(data[1:], crc, False)
    return crc ^ 0xFF


def protect(frame: bytearray, data_id: int, counter: int) -> None:
    """Write the alive counter (low nibble of byte 1) and the CRC (byte 0) in place."""
    frame[1] = (frame[1] & 0xF0) | (counter % COUNTER_MODULO)
    frame[0] = e2e_crc(frame, data_id)


def next_counter(counter: int) -> int:
    return (counter + 1) % COUNTER_MODULO


class RxClass(IntEnum):
    """What a received frame is. Only OK and SOME_LOST carry new, usable data."""

    OK = 0  # next counter value (or the first valid frame)
    REPEATED = 1  # same counter as the previous valid frame: no new data
    SOME_LOST = 2  # 1..max_delta-1 frames lost in between; data usable
    WRONG_SEQUENCE = 3  # counter jumped by more than max_delta, or is 15: data not used
    BAD_CRC = 4
    WRONG_DLC = 5
    UNKNOWN_ID = 6  # an ID this node does not receive, or not a classic data frame

    @property
    def usable(self) -> bool:
        return self in (RxClass.OK, RxClass.SOME_LOST)

    @property
    def invalid(self) -> bool:
        """Classes that count as an invalid frame for the safety logic."""
        return self in (RxClass.WRONG_SEQUENCE, RxClass.BAD_CRC, RxClass.WRONG_DLC)


class E2EChannel:
    """Receiver state for one Data ID (E2E_P11Check with a resync on wrong sequence)."""

    __slots__ = ("data_id", "length", "max_delta", "last_counter", "lost", "counts")

    def __init__(self, data_id: int, length: int = 8, max_delta: int = 3) -> None:
        if not 1 <= max_delta < COUNTER_MODULO:
            raise ValueError(f"max_delta = {max_delta}: must be 1..{COUNTER_MODULO - 1}")
        self.data_id = data_id
        self.length = length
        self.max_delta = max_delta
        self.last_counter: int | None = None
        self.lost = 0  # frames known lost from counter gaps
        self.counts = [0] * len(RxClass)

    def reset(self) -> None:
        self.last_counter = None
        self.lost = 0
        self.counts = [0] * len(RxClass)

    def check(self, data: bytes) -> RxClass:
        cls = self._classify(data)
        self.counts[cls] += 1
        return cls

    def _classify(self, data: bytes) -> RxClass:
        if len(data) != self.length:
            return RxClass.WRONG_DLC
        if e2e_crc(data, self.data_id) != data[0]:
            return RxClass.BAD_CRC
        counter = data[1] & 0x0F
        if counter >= COUNTER_MODULO:
            return RxClass.WRONG_SEQUENCE
        last = self.last_counter
        self.last_counter = counter  # resynchronise on every frame with a valid CRC
        if last is None:
            return RxClass.OK
        delta = (counter - last) % COUNTER_MODULO
        if delta == 0:
            return RxClass.REPEATED
        if delta == 1:
            return RxClass.OK
        if delta <= self.max_delta:
            self.lost += delta - 1
            return RxClass.SOME_LOST
        return RxClass.WRONG_SEQUENCE


class Receiver:
    """One node's receive side: unknown-ID filter, then one `E2EChannel` per expected message.

    `classify(msg)` never raises: anything that is not a classic, standard-ID
    data frame of an expected message is UNKNOWN_ID.
    """

    def __init__(self, specs) -> None:
        self.channels: dict[int, tuple[object, E2EChannel]] = {
            s.frame_id: (s, E2EChannel(s.data_id, s.length, s.max_delta)) for s in specs}
        self.unknown = 0

    def classify(self, msg):
        """(RxClass, FrameSpec or None) of a python-can Message."""
        entry = None
        if not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd):
            entry = self.channels.get(msg.arbitration_id)
        if entry is None:
            self.unknown += 1
            return RxClass.UNKNOWN_ID, None
        spec, ch = entry
        return ch.check(bytes(msg.data)), spec

    def counts(self) -> dict[str, dict[str, int]]:
        """Per message: frames in each class, and frames known lost."""
        out = {}
        for spec, ch in self.channels.values():
            d = {c.name: ch.counts[c] for c in RxClass if c is not RxClass.UNKNOWN_ID}
            d["lost"] = ch.lost
            out[spec.name] = d
        out["_unknown_id"] = {"UNKNOWN_ID": self.unknown}
        return out

    def totals(self) -> dict[str, int]:
        tot = {c.name: 0 for c in RxClass}
        for _, ch in self.channels.values():
            for c in RxClass:
                tot[c.name] += ch.counts[c]
        tot["UNKNOWN_ID"] = self.unknown
        return tot

    def invalid_total(self) -> int:
        t = self.totals()
        return sum(t[c.name] for c in RxClass if c.invalid)
