"""ddtrack: tracking control of a two-wheel differential-drive robot, as MCU firmware.

Subpackages: `ddtrack.firmware` (what runs on the MCU), `ddtrack.codegen` (offline design,
fixed-point scaling, C generator and C build), `ddtrack.hil` (plant, scenarios, metrics, CAN
link, studies, command line).
"""
from __future__ import annotations



def __getattr__(name: str):
    # Looked up on first use: importing `ddtrack` (the first thing every command does) stays cheap.
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            v = version("ddtrack")
        except PackageNotFoundError:  # a source tree that was never installed
            v = "0+unknown"
        globals()["__version__"] = v
        return v
    raise AttributeError(f"module 'ddtrack' has no attribute {name!r}")
