"""E2E profile 11 and the receiver state machine, against the `autosar-e2e` package as oracle."""
from __future__ import annotations

import can
import pytest
from ddtrack.hil.can import e2e as can_e2e
from ddtrack.hil.can.codec import Codec
from ddtrack.hil.can.e2e import E2EChannel, Receiver, RxClass
from hypothesis import given, settings
from hypothesis import strategies as st

e2e_crc = pytest.importorskip("e2e.crc", reason="autosar-e2e (the test oracle) is a test extra: pip install autosar-e2e")
import e2e.p01 as p01  # noqa: E402
import e2e.p11 as p11  # noqa: E402


def test_crc8_check_value():
    # AUTOSAR SWS CRC Library: CRC-8 SAE J1850 of "123456789" is 0x4B.
    assert can_e2e.crc8_sae_j1850(b"123456789") == 0x4B
    assert e2e_crc.calculate_crc8(b"123456789") == 0x4B


@settings(max_examples=300)
@given(st.binary(max_size=40), st.binary(max_size=40))
def test_crc8_matches_oracle_and_chains(a, b):
    assert can_e2e.crc8_sae_j1850(a) == e2e_crc.calculate_crc8(a)
    chained = can_e2e.crc8_sae_j1850(b, can_e2e.crc8_sae_j1850(a), first=False)
    assert chained == can_e2e.crc8_sae_j1850(a + b)
    assert chained == e2e_crc.calculate_crc8(b, e2e_crc.calculate_crc8(a), first_call=False)


@settings(max_examples=300)
@given(st.binary(min_size=8, max_size=8), st.integers(0, 0xFFFF), st.integers(0, 14))
def test_protect_equals_profile_11_and_1(payload, data_id, counter):
    mine = bytearray(payload)
    can_e2e.protect(mine, data_id, counter)
    ref = bytearray(payload)
    ref[1] = (ref[1] & 0xF0) | counter
    p11.e2e_p11_protect(ref, data_id, increment_counter=False)
    assert mine == ref
    assert p11.e2e_p11_check(bytearray(mine), data_id)
    ref1 = bytearray(mine)
    p01.e2e_p01_protect(ref1, data_id, increment_counter=False)
    assert ref1 == mine  # profile 1, both Data ID bytes: the same CRC
    assert (mine[1] & 0xF0) == (payload[1] & 0xF0)  # the payload nibble is untouched


@given(st.binary(min_size=8, max_size=8), st.integers(0, 0xFFFF), st.integers(0, 7), st.integers(0, 7))
def test_single_bit_flip_is_detected(payload, data_id, byte, bit):
    f = bytearray(payload)
    can_e2e.protect(f, data_id, 3)
    f[byte] ^= 1 << bit
    assert can_e2e.e2e_crc(f, data_id) != f[0]
    assert not p11.e2e_p11_check(f, data_id)


def _frame(data_id, counter, payload=b"\x00" * 8):
    f = bytearray(payload)
    can_e2e.protect(f, data_id, counter)
    return bytes(f)


def test_channel_classes_exact():
    ch = E2EChannel(0x1234, 8, max_delta=3)
    seq = [(0, RxClass.OK), (1, RxClass.OK), (1, RxClass.REPEATED), (3, RxClass.SOME_LOST),
           (6, RxClass.SOME_LOST), (10, RxClass.WRONG_SEQUENCE), (11, RxClass.OK), (14, RxClass.SOME_LOST),
           (0, RxClass.OK), (2, RxClass.SOME_LOST), (1, RxClass.WRONG_SEQUENCE)]
    for counter, expected in seq:
        assert ch.check(_frame(0x1234, counter)) is expected, counter
    assert ch.lost == 1 + 2 + 2 + 1
    good = _frame(0x1234, 2)
    bad = bytearray(good)
    bad[5] ^= 0x80
    assert ch.check(bytes(bad)) is RxClass.BAD_CRC
    assert ch.check(good[:7]) is RxClass.WRONG_DLC
    assert ch.check(b"") is RxClass.WRONG_DLC
    assert ch.check(_frame(0x4321, 3)) is RxClass.BAD_CRC  # masquerade: another Data ID
    f15 = bytearray(good)
    f15[1] |= 0x0F
    f15[0] = can_e2e.e2e_crc(f15, 0x1234)
    assert ch.check(bytes(f15)) is RxClass.WRONG_SEQUENCE  # 15 is never a valid counter
    assert ch.check(_frame(0x1234, 2)) is RxClass.OK  # the invalid frames did not move the counter (last: 1)
    assert ch.counts[RxClass.BAD_CRC] == 2 and ch.counts[RxClass.WRONG_DLC] == 2


@settings(max_examples=200)
@given(st.lists(st.integers(0, 14), min_size=1, max_size=40), st.integers(1, 14))
def test_channel_class_follows_counter_delta(counters, max_delta):
    ch = E2EChannel(7, 8, max_delta)
    last = None
    for c in counters:
        cls = ch.check(_frame(7, c))
        if last is None:
            assert cls is RxClass.OK
        else:
            d = (c - last) % 15
            assert cls is (RxClass.REPEATED if d == 0 else RxClass.OK if d == 1 else
                           RxClass.SOME_LOST if d <= max_delta else RxClass.WRONG_SEQUENCE)
        last = c
    assert sum(ch.counts) == len(counters)


@settings(max_examples=300)
@given(st.binary(max_size=12))
def test_channel_never_raises_on_garbage(data):
    ch = E2EChannel(0x55, 8, 3)
    assert ch.check(data) in RxClass


def test_channel_refuses_bad_max_delta():
    with pytest.raises(ValueError):
        E2EChannel(1, 8, 15)
    with pytest.raises(ValueError):
        E2EChannel(1, 8, 0)


def test_receiver_unknown_and_odd_frames():
    codec = Codec()
    rx = Receiver([codec.specs["PlantWheelSpeed"]])
    sid = codec.specs["PlantWheelSpeed"]
    good = codec.encode("PlantWheelSpeed", {"WheelSpeedR": 1.0, "WheelSpeedL": 2.0, "SampleTick": 0}, 0)
    assert rx.classify(can.Message(arbitration_id=sid.frame_id, data=good, is_extended_id=False)) == \
        (RxClass.OK, sid)
    odd = [can.Message(arbitration_id=0x7FF, data=good, is_extended_id=False),  # not ours
           can.Message(arbitration_id=sid.frame_id, data=good, is_extended_id=True),  # extended ID
           can.Message(arbitration_id=sid.frame_id, is_remote_frame=True, is_extended_id=False, dlc=8),
           can.Message(is_error_frame=True),
           can.Message(arbitration_id=sid.frame_id, data=good, is_extended_id=False, is_fd=True),
           can.Message(arbitration_id=codec.specs["CtrlMotorVoltage"].frame_id, data=good, is_extended_id=False)]
    for m in odd:
        assert rx.classify(m) == (RxClass.UNKNOWN_ID, None)
    assert rx.totals()["UNKNOWN_ID"] == len(odd)
    assert rx.totals()["OK"] == 1 and rx.invalid_total() == 0
