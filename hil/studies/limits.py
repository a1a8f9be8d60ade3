"""The studies' bounds that the command line states in its help: standard library only, so `ddtrack sweep --help`
builds without numpy or the loop (ddtrack.hil.studies.sweep checks a sweep against these)."""
from __future__ import annotations

MAX_RUNS = 100_000  # sweep runs per controller: the result arrays stay small, a run of them takes hours, not forever
MAX_SEED = 2**63 - 1  # the sweep seed (--seed)
