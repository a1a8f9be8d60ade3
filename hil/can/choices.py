"""The link's choices that `ddtrack hil` offers as options: standard library and firmware names only, so the
command's `--help` builds without python-can, cantools or numpy (ddtrack.hil.can.nodes and .run use these)."""
from __future__ import annotations

from ddtrack.firmware import ARITHMETICS

REALTIME, LOCKSTEP = "realtime", "lockstep"
MODES = (REALTIME, LOCKSTEP)
# The firmware a controller node runs: Python float, Python fixed point, or the C firmware (fixed point,
# bit-exact with the Python fixed point: its in-process reference is the Python fixed-point run).
HIL_ARITHMETICS = ARITHMETICS + ("c",)
