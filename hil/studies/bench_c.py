"""Instructions per call of the C firmware's step functions alone, on the host build.

`step_counts()` builds `c_export/test/bench_steps.c` with the firmware (gcc -O2, the committed
generated headers) and runs each unit under valgrind's callgrind with `--toggle-collect` on the
unit's step function: only instructions executed inside that function (and what it calls) are
counted, none of the driver loop that makes the inputs. Each step covers both wheels.

    python -m ddtrack.hil.studies.bench_c            # a markdown table
    python -m ddtrack.hil.studies.bench_c --json
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ddtrack.c_export import ROOT as C_DIR

# unit (bench_steps.c argument) -> the functions whose instructions are counted (one call each per step)
STEP_FUNCTIONS = {
    "refgen": ("ddt_refgen_step",),
    "lqr": ("ddt_lqr_step",),
    "pid": ("ddt_pid_step",),
    "flc_exact": ("ddt_flc_step_exact",),
    "flc_lut": ("ddt_flc_step_lut",),
    "lqi": ("ddt_lqi_step",),
    "outer": ("ddt_pose_est_step", "ddt_pose_law_step"),  # pose estimator + law
}
# The issue-12 targets on x86-64 -O2 (docs/c_export.md)
TARGETS_X86 = {"lqr": 50, "pid": 90, "flc_lut": 120, "refgen": 100}
STEPS = 1000


class BenchUnavailable(RuntimeError):
    """gcc or valgrind is missing."""


def build(tmp: Path, c_dir: Path = C_DIR, cflags: tuple[str, ...] = ()) -> Path:
    if shutil.which("gcc") is None or shutil.which("valgrind") is None:
        raise BenchUnavailable("gcc or valgrind not installed (apt-get install gcc valgrind)")
    binary = tmp / "bench_steps"
    srcs = sorted(str(p) for p in (c_dir / "src").glob("*.c"))
    subprocess.run(["gcc", "-std=c99", "-O2", *cflags, f"-I{c_dir / 'include'}", f"-I{c_dir / 'generated'}", "-o",
                    str(binary), str(c_dir / "test" / "bench_steps.c"), *srcs], check=True)
    return binary


def _collected(binary: Path, unit: str, functions: tuple[str, ...], n: int, tmp: Path) -> int:
    out = tmp / f"cg.{unit}"
    toggles = [f"--toggle-collect={f}" for f in functions]
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", *toggles, str(binary), unit,
                    str(n)], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for line in out.read_text().splitlines():
        if line.startswith(("summary:", "totals:")):
            return int(line.split()[1])
    raise RuntimeError(f"callgrind wrote no totals to {out}")


def step_counts(units: tuple[str, ...] | None = None, n: int = STEPS, c_dir: Path = C_DIR,
                cflags: tuple[str, ...] = ()) -> dict[str, float]:
    """Instructions per step of each unit's step function(s) alone (x86-64 host, gcc -O2 + cflags)."""
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        binary = build(tmp, c_dir, cflags)
        return {u: _collected(binary, u, STEP_FUNCTIONS[u], n, tmp) / n for u in (units or tuple(STEP_FUNCTIONS))}


def markdown(counts: dict[str, float], portable: dict[str, float] | None = None) -> list[str]:
    head = "| unit | step functions counted | instructions / step |" + (" portable C (-DDDT_PORTABLE) |" if portable else "")
    lines = [head, "|---|---|---|" + ("---|" if portable else "")]
    for u, v in counts.items():
        t = TARGETS_X86.get(u)
        row = f"| {u} | {' + '.join(STEP_FUNCTIONS[u])} | {v:,.0f}{f' (target <= {t})' if t else ''} |"
        if portable:
            row += f" {portable[u]:,.0f} |"
        lines.append(row)
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ddtrack.hil.studies.bench_c", description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--steps", type=int, default=STEPS)
    p.add_argument("--portable", action="store_true", help="also count the portable C path (-DDDT_PORTABLE)")
    args = p.parse_args(argv)
    try:
        counts = step_counts(n=args.steps)
        port = step_counts(n=args.steps, cflags=("-DDDT_PORTABLE",)) if args.portable else None
    except BenchUnavailable as e:
        print(f"ddtrack: error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"x86_64_O2": counts, **({"portable": port} if port else {})}, indent=2))
    else:
        print("\n".join(markdown(counts, port)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
