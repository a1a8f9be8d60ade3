"""Shared helpers of the CAN HIL tests (not a test module)."""
from __future__ import annotations

import os
from pathlib import Path

import can
from ddtrack.hil.can import codec as cc
from ddtrack.hil.can.run import RunSpec, build_context, read_log, run_virtual

IN_VM = os.environ.get("DDTRACK_IN_VM") == "1"
# Scheduling slack allowed on top of a stated bound: this host, and the TCG VM (software emulation,
# sharing two host cores; see docs/hil.md).
HOST_SLACK_S = 0.03
SLACK_S = 0.25 if IN_VM else HOST_SLACK_S


def virtual_run(tmp_path: Path, spec: RunSpec, mode: str = "lockstep", plant_faults=(), controller_faults=(),
                **timing) -> dict:
    ctx = build_context(spec, mode, **timing)
    return run_virtual(ctx, {"interface": "virtual", "channel": None}, tmp_path, list(plant_faults),
                       list(controller_faults))


def classes(summary: dict, message: str) -> dict:
    return summary["node"]["rx_classes"][message]


def events(summary: dict, kind: str) -> list[dict]:
    return [e for e in summary["node"]["events"] if e["event"] == kind]


def assert_log_complete(path: Path, summary: dict | None = None) -> list[can.Message]:
    """Every line of a candump log parses; if the node wrote a summary, the log has exactly its frames."""
    msgs, bad = read_log(path)
    assert bad == [], f"{path}: lines {bad} do not parse"
    assert path.read_text(encoding="ascii").endswith("\n") or not msgs
    if summary is not None and summary.get("port"):
        tx = sum(1 for m in msgs if not m.is_rx)
        rx = sum(1 for m in msgs if m.is_rx)
        assert (tx, rx) == (summary["port"]["tx"], summary["port"]["rx"]), path
    return msgs


def frame_ids(names) -> set[int]:
    codec = cc.Codec()
    return {codec.specs[n].frame_id for n in names}


__all__ = ["HOST_SLACK_S", "IN_VM", "SLACK_S", "RunSpec", "assert_log_complete", "build_context", "classes", "events",
           "frame_ids", "virtual_run"]
