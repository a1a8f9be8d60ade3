"""The per-message deadline monitor on made-up arrival times: exact jitter, misses, runs of misses."""
from __future__ import annotations

import pytest
from ddtrack.hil.can.timing import PeriodMonitor, Samples, report_text


def test_regular_frames_have_no_jitter_and_no_miss():
    m = PeriodMonitor("X", 0.01)
    for k in range(101):
        m.on_rx(1.0 + k * 0.01)
    r = m.report()
    assert r["frames"] == 101 and r["missing_frames"] == 0 and r["max_consecutive_missing"] == 0
    assert r["jitter"]["max_ms"] == pytest.approx(0.0, abs=1e-9)


def test_jitter_and_misses_exact():
    m = PeriodMonitor("X", 0.01)
    # intervals: 10, 14 (late, no miss), 16 (one window missed), 30 (two lost frames), 10, 43 (three lost, 3 ms late)
    t = 0.0
    for dt in (None, 0.010, 0.014, 0.016, 0.030, 0.010, 0.043):
        t = t if dt is None else t + dt
        m.on_rx(t)
    r = m.report()
    assert r["missing_frames"] == 0 + 0 + 1 + 2 + 0 + 3
    assert r["max_consecutive_missing"] == 3
    assert r["jitter"]["n"] == 6
    assert r["jitter"]["max_ms"] == pytest.approx(33.0)
    assert r["jitter"]["p50_ms"] == pytest.approx(5.0)  # |dt - P| = 0, 4, 6, 20, 0, 33


def test_on_change_frames_do_not_move_the_schedule():
    m = PeriodMonitor("S", 0.1)
    for t in (0.0, 0.1, 0.12, 0.2, 0.3, 0.301, 0.302, 0.4):
        m.on_rx(t)
    r = m.report()
    assert r["extra_frames"] == 3 and r["missing_frames"] == 0
    assert r["jitter"]["max_ms"] == pytest.approx(0.0, abs=1e-9)


def test_lockstep_monitor_reports_intervals_only():
    m = PeriodMonitor("X", None)
    for t in (0.0, 0.001, 0.003):
        m.on_rx(t)
    r = m.report()
    assert "missing_frames" not in r and r["interval"]["max_ms"] == pytest.approx(2.0)


def test_samples_and_text():
    s = Samples()
    assert s.stats_ms()["n"] == 0
    for v in range(1, 101):
        s.add(v / 1000.0)
    st = s.stats_ms()
    assert st["max_ms"] == pytest.approx(100.0) and st["p50_ms"] == pytest.approx(50.5)
    text = report_text("t", {"round_trip": st, "messages": [PeriodMonitor("X", 0.01).report()]})
    assert "round trip" in text and "rx X" in text
