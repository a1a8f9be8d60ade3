"""The DBC and the cantools codec: layout, scaling, saturation (never wrap), quantization links."""
from __future__ import annotations

import math

import cantools
import pytest
from ddtrack.firmware import Measurement, Voltages
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can import e2e as can_e2e
from ddtrack.hil.can.codec import Codec
from hypothesis import given, settings
from hypothesis import strategies as st

p11 = pytest.importorskip("e2e.p11", reason="autosar-e2e (the test oracle) is a test extra: pip install autosar-e2e")


@pytest.fixture(scope="module")
def codec():
    return Codec()


def test_dbc_loads_strictly_and_describes_the_link(codec):
    db = cantools.database.load_file(str(cc.DBC_PATH), strict=True)
    names = {m.name for m in db.messages}
    assert names == {cc.VOLTAGE, cc.SPEED, cc.CURRENT, cc.POSITION, cc.HEADING, cc.PLANT_STATUS, cc.CTRL_STATUS}
    assert set(cc.PLANT_TX) | set(cc.CTRL_TX) == names
    ids = [s.data_id for s in codec.specs.values()]
    assert len(set(ids)) == len(ids) and all(0 < i <= 0xFFFF for i in ids)
    for s in codec.specs.values():
        assert s.length == 8 and s.max_delta == 3
    assert codec.specs[cc.SPEED].cycle_time == codec.specs[cc.CURRENT].cycle_time == 0.01
    assert codec.specs[cc.POSITION].cycle_time == codec.specs[cc.HEADING].cycle_time == 0.01
    assert codec.specs[cc.VOLTAGE].cycle_time == 0.01
    assert codec.specs[cc.PLANT_STATUS].cycle_time == codec.specs[cc.CTRL_STATUS].cycle_time == 0.1
    senders = {m.name: m.senders for m in db.messages}
    assert senders[cc.VOLTAGE] == ["CONTROLLER"] and senders[cc.SPEED] == ["PLANT"]
    rng = {r.name: (r.minimum, r.maximum) for r in codec.specs[cc.VOLTAGE].ranges}
    assert rng["VoltageR"] == (-24.0, 24.0)


def test_a_dbc_without_e2e_attributes_is_refused(tmp_path):
    text = cc.DBC_PATH.read_text().replace('BA_ "E2EDataID" BO_ 272 4624;\n', "")
    bad = tmp_path / "bad.dbc"
    bad.write_text(text)
    with pytest.raises(cc.CodecError, match="PlantWheelSpeed: E2EDataID"):
        Codec(bad)


@settings(max_examples=200)
@given(st.floats(-300, 300), st.floats(-300, 300), st.integers(0, 0xFFFF), st.integers(0, 14))
def test_speed_round_trip_within_half_lsb_and_e2e_valid(codec, wr, wl, tick, counter):
    data = codec.encode(cc.SPEED, {"WheelSpeedR": wr, "WheelSpeedL": wl, "SampleTick": tick}, counter)
    d = codec.decode(cc.SPEED, data)
    assert abs(d["WheelSpeedR"] - wr) <= 0.005 + 1e-12 and abs(d["WheelSpeedL"] - wl) <= 0.005 + 1e-12
    assert d["SampleTick"] == tick and d["AliveCounter"] == counter
    assert p11.e2e_p11_check(bytearray(data), codec.specs[cc.SPEED].data_id)
    assert can_e2e.E2EChannel(codec.specs[cc.SPEED].data_id).check(data) is can_e2e.RxClass.OK


@pytest.mark.parametrize("value, expected", [(1e6, 24.0), (24.0004, 24.0), (-1e9, -24.0), (float("inf"), 24.0),
                                             (float("-inf"), -24.0), (float("nan"), 0.0), (-23.9996, -24.0)])
def test_voltage_saturates_never_wraps(value, expected):
    codec = Codec()
    data = codec.voltage_frame(value, 1.0, cc.CMD_OK, 7, 2)
    assert codec.decode(cc.VOLTAGE, data)["VoltageR"] == expected
    raw = codec.raw(cc.VOLTAGE, data)["VoltageR"]
    assert raw == round(expected * 1000)
    clamped = not (-24.0 <= value <= 24.0) or math.isnan(value)
    assert codec.saturations.get("CtrlMotorVoltage.VoltageR", 0) == (1 if clamped else 0)
    assert "CtrlMotorVoltage.VoltageL" not in codec.saturations


def test_integer_signals_saturate_too():
    codec = Codec()
    data = codec.encode(cc.PLANT_STATUS, {"PlantState": 9, "Step": -5, "ScenarioId": 70000, "RxErrors": 300,
                                          "SatCount": 3}, 1)
    d = codec.decode(cc.PLANT_STATUS, data)
    assert (d["PlantState"], d["Step"], d["ScenarioId"], d["RxErrors"], d["SatCount"]) == (4, 0, 65535, 255, 3)
    assert codec.total_saturations() == 4


def test_round_half_to_even_like_python():
    codec = Codec()
    for v, raw in ((0.0025, 2), (0.0035, 4), (-0.0005, 0), (0.0015, 2)):
        assert codec.raw(cc.VOLTAGE, codec.voltage_frame(v, 0.0, 0, 0, 0))["VoltageR"] == raw


def test_quantization_links_equal_the_frame_path(codec):
    m = Measurement()
    m.w_r, m.w_l, m.i_r, m.i_l = 4.56789, -400.0, 1.2345, float("nan")
    speed, current = codec.measurement_frames(m, 3, 0)
    ds, dc = codec.decode(cc.SPEED, speed), codec.decode(cc.CURRENT, current)
    codec.quantize_measurement(m)
    assert (m.w_r, m.w_l, m.i_r, m.i_l) == (ds["WheelSpeedR"], ds["WheelSpeedL"], dc["CurrentR"], dc["CurrentL"])
    assert (m.w_r, m.w_l, m.i_l) == (4.57, -300.0, 0.0)
    v = Voltages()
    v.v_r, v.v_l = 3.14159, -30.0
    codec.quantize_voltages(v)
    assert (v.v_r, v.v_l) == (3.142, -24.0)


def test_enumerations_match_the_dbc(codec):
    assert cc.PLANT_STATES[cc.PLANT_SAFE] == "SAFE" and cc.CTRL_STATES[cc.CTRL_FAULT] == "FAULT"
    msg = codec.db.get_message_by_name(cc.VOLTAGE)
    assert str(msg.get_signal_by_name("CmdStatus").choices[cc.CMD_FAULT]) == "FAULT"


def test_scenario_id_separates_scenarios(cfg, cal_design):
    from ddtrack.hil.can.run import truncate
    from ddtrack.hil.sim import scenarios
    a = scenarios.build(cal_design.config, "circle", 1)
    ids = {cc.scenario_id(a), cc.scenario_id(scenarios.build(cal_design.config, "circle", 2)),
           cc.scenario_id(scenarios.build(cal_design.config, "s", 1)), cc.scenario_id(truncate(a, 100)),
           cc.scenario_id(scenarios.build(cal_design.config, "circle", 1, seed=5))}
    assert len(ids) == 5
    assert cc.scenario_id(a) == cc.scenario_id(scenarios.build(cal_design.config, "circle", 1))
