"""ddtrack: tracking control of a two-wheel differential-drive robot, as MCU firmware.

Subpackages: `ddtrack.firmware` (what runs on the MCU), `ddtrack.codegen` (offline design,
fixed-point scaling, C generator and C build), `ddtrack.hil` (plant, scenarios, metrics, CAN
link, studies, command line).
"""
from __future__ import annotations


def __getattr__(name: str):
    # `ddtrack.__version__` on first use: importlib.metadata costs a tenth of a second, paid by every command.
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("ddtrack")
        except PackageNotFoundError:  # a source tree that was never installed
            return "0+unknown"
    raise AttributeError(f"module 'ddtrack' has no attribute {name!r}")
