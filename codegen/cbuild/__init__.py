"""The C firmware's build (build.py), ctypes bindings (bindings.py), conformance vectors (vectors.py)
and processor-in-the-loop runner (pil.py)."""

# The C firmware as the controller of a closed loop (ddtrack.hil.sim.loop): in process through
# ctypes ('c'), or its Cortex-M4F / Cortex-M0 build on the unicorn emulator ('pil-m4', 'pil-m0').
from ddtrack.firmware import ARITHMETICS as _PY_ARITHMETICS  # the constants only: the firmware loads lazily

C_ARITHMETICS = ("c", "pil-m4", "pil-m0")
# Every arithmetic a closed loop takes (ddtrack.hil.sim.loop, `--arith` of simulate and reproduce, ddtrack.run).
SIM_ARITHMETICS = _PY_ARITHMETICS + C_ARITHMETICS
