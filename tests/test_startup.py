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
    # (-X importtime lists what `import` statements load: the command modules themselves come by import_module)
    assert "ddtrack.hil.studies.limits" in mods and "ddtrack.hil.can.choices" not in mods  # sweep's, not hil's


def _help_lines():
    """Every `ddtrack CMD [SUB] --help`: the commands of COMMAND_MODULES and their subcommands (hil run, ...)."""
    import argparse

    from ddtrack.hil.cli.main import build_parser

    def subs(parser):
        return next((a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction)), {})

    lines = []
    for name, cmd in subs(build_parser()).items():
        lines.append([name])
        lines.extend([name, sub] for sub in subs(cmd))
    return lines


def test_the_help_lines_cover_every_command():
    from ddtrack.hil.cli.main import COMMAND_MODULES

    tops = {line[0] for line in _help_lines()}
    assert len(tops) == len(COMMAND_MODULES) and {"simulate", "sweep", "hil"} <= tops
    assert ["hil", "run"] in _help_lines() and ["trajectory", "export"] in _help_lines()


@pytest.mark.parametrize("line", _help_lines(), ids=" ".join)
def test_every_command_help_imports_no_heavy_module(env, line):
    # numpy, scipy, python-control, matplotlib (and python-can, cantools) load in the command, not its parser.
    res, mods = _imported([*line, "--help"], env)
    assert res.returncode == 0 and "usage: ddtrack " + " ".join(line) in " ".join(res.stdout.split())
    assert not mods & set(HEAVY), mods & set(HEAVY)


LAZY_PACKAGES = ("ddtrack", "ddtrack.firmware")


@pytest.mark.parametrize("package", LAZY_PACKAGES)
def test_lazy_names_are_listed_and_agree_with_all(package):
    # Before any lazy name is used: dir() already lists them, __all__ names only what dir() lists, and every
    # name of _LAZY is public; then each one resolves to the object of the module the table names.
    code = f"""
import importlib, sys
pkg = importlib.import_module({package!r})
lazy = dict(pkg._LAZY)
assert not [m for m in set(lazy.values()) if m in sys.modules and m != "ddtrack.firmware.params"], "loaded early"
assert set(lazy) <= set(dir(pkg)) and set(pkg.__all__) <= set(dir(pkg)) and set(lazy) <= set(pkg.__all__)
for name, module in lazy.items():
    assert getattr(pkg, name) is getattr(sys.modules[module] if module in sys.modules else
                                         importlib.import_module(module), name), name
assert all(getattr(pkg, n) is not None for n in pkg.__all__)
try:
    pkg.no_such_name
except AttributeError as exc:
    assert {package!r} in str(exc)
else:
    raise AssertionError("no AttributeError")
print("ok")
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr


@pytest.mark.parametrize("kind, arith, cls, module", [
    ("lqr", "fixed", "LqrControllerQ", "lqr_fixed"), ("pid", "float", "PidController", "pid"),
    ("flc", "fixed", "FlcControllerQ", "flc_fixed"), ("lqgi", "float", "LqgController", "lqg")])
def test_make_controller_loads_only_the_module_of_its_kind(cal_design, tmp_path, kind, arith, cls, module):
    import pickle

    frozen = tmp_path / "firmware.pickle"
    frozen.write_bytes(pickle.dumps(cal_design.firmware))
    code = f"""
import pickle, sys
from ddtrack.firmware import _LAZY, make_controller, make_refgen
params = pickle.loads(open({str(frozen)!r}, "rb").read())
before = set(sys.modules)
ctrl = make_controller({kind!r}, params, {arith!r})
ref = make_refgen(params, {arith!r})
controllers = {{m for n, m in _LAZY.items() if n.endswith(("Controller", "ControllerQ"))}}
print(type(ctrl).__name__, type(ref).__name__, ",".join(sorted(controllers & (set(sys.modules) - before))))
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    q = "Q" if arith == "fixed" else ""
    assert res.stdout.split() == [cls, "RefGen" + q, "ddtrack.firmware." + module]
