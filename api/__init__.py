"""ddtrack: tracking control of a two-wheel differential-drive robot, as MCU firmware.

Subpackages: `ddtrack.firmware` (what runs on the MCU), `ddtrack.codegen` (offline design,
fixed-point scaling, C generator and C build), `ddtrack.hil` (plant, scenarios, metrics, CAN
link, studies, command line).
"""
from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ddtrack")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"
