"""Start-up: `ddtrack --help` imports no heavy module; with the frozen design cached, `simulate` and a HIL
node do not import python-control (issue 16; the times are in `ddtrack bench`'s start-up row)."""
import os
import subprocess
import sys

import pytest

HEAVY = ("control", "matplotlib", "scipy", "numpy", "can", "cantools")


def _imported(args, env):
    res = subprocess.run([sys.executable, "-X", "importtime", "-m", "ddtrack.hil.cli", *args], capture_output=True,
                         text=True, env=env, check=False)
    mods = {line.rsplit("|", 1)[1].strip() for line in res.stderr.splitlines() if line.startswith("import time:")}
    return res, mods


@pytest.fixture()
def env(tmp_path):
    return {**os.environ, "DDTRACK_DESIGN_CACHE": str(tmp_path / "designs")}


def test_help_imports_no_heavy_module(env):
    res, mods = _imported(["--help"], env)
    assert res.returncode == 0 and "simulate" in res.stdout and "sweep" in res.stdout
    assert not mods & set(HEAVY), mods & set(HEAVY)
    # A command's own help still has its options (that command's module is imported, the others are not).
    res, mods = _imported(["sweep", "--help"], env)
    assert res.returncode == 0 and "--dask" in res.stdout and "control" not in mods
    assert "ddtrack.hil.studies.sweep" in mods and "ddtrack.hil.can.run" not in mods


def test_simulate_and_hil_node_skip_python_control_when_the_design_is_cached(env):
    args = ["simulate", "--controller", "lqr", "--trajectory", "s", "--test", "1"]
    first, mods = _imported(args, env)
    assert first.returncode == 0 and "control" in mods  # a cache miss designs (and fills the cache)
    again, mods = _imported(args, env)
    assert again.returncode == 0 and "control" not in mods and "matplotlib" not in mods
    assert again.stdout.split("(")[0] == first.stdout.split("(")[0]  # the same metrics from the cached design
    # A HIL node starts up to its bus (a single node refuses the in-process virtual bus: exit 2, one line).
    node, mods = _imported(["hil", "controller", "--interface", "virtual", "--trajectory", "s"], env)
    assert node.returncode == 2 and node.stderr.strip().splitlines()[-1].startswith("ddtrack: error: ")
    assert "control" not in mods
