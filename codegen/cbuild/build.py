"""Build the C firmware for the host (through `c_export/Makefile`) and run it under sanitizers.

    build_host_lib(params, sanitize="undefined")   headers for `params` + `make host-test` -> .so
    load(params, sanitize="undefined")             ... built (cached) and loaded: a `bindings.CLib`
    sanitizer_env(sanitize)                        what a process needs to load an ASan build

The UndefinedBehaviorSanitizer build loads into any Python process (its runtime is an
ordinary shared library). The AddressSanitizer runtime must come first in the process, so
an ASan build is run in a subprocess started with LD_PRELOAD=libasan.so:

    python -m ddtrack.codegen.cbuild.build replay LIB VECTORS.json OUT.json

Builds are cached by content (sources, generated headers, flags, compiler) under
`$DDTRACK_CACHE` (default ~/.cache/ddtrack/cbuild); `-fno-sanitize-recover=all` makes any
sanitizer finding abort the process.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ddtrack.c_export import ROOT as C_EXPORT
from ddtrack.codegen import cgen
from ddtrack.codegen.errors import DdtrackError
from ddtrack.firmware.params import FirmwareParams

SANITIZERS = ("", "undefined", "address,undefined")


class CBuildError(DdtrackError):
    pass


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, **kw)
    except FileNotFoundError as exc:
        raise CBuildError(f"{cmd[0]} not found ({exc.strerror}); install it (e.g. apt-get install build-essential)") from None
    if res.returncode != 0:
        raise CBuildError(f"`{' '.join(cmd)}` failed (exit {res.returncode}):\n{res.stdout}{res.stderr}")
    return res


def compiler_id(cc: str = "gcc") -> str:
    return _run([cc, "--version"]).stdout.splitlines()[0]


def make(targets: list[str], gen_dir: Path, build_dir: Path, sanitize: str = "", jobs: int = 2,
         extra: list[str] | None = None) -> subprocess.CompletedProcess:
    """`make -C c_export TARGETS GEN=gen_dir BUILD=build_dir SANITIZE=sanitize`."""
    if sanitize not in SANITIZERS:
        raise CBuildError(f"sanitize = {sanitize!r}: must be one of {SANITIZERS}")
    cmd = ["make", "-s", "-C", str(C_EXPORT), f"-j{jobs}", f"GEN={Path(gen_dir).resolve()}",
           f"BUILD={Path(build_dir).resolve()}", f"SANITIZE={sanitize}", *(extra or []), *targets]
    return _run(cmd)


def _sources_digest() -> str:
    h = hashlib.sha256()
    for p in sorted(C_EXPORT.glob("include/*.h")) + sorted(C_EXPORT.glob("src/*.c")) + \
            sorted(C_EXPORT.glob("test/*")) + [C_EXPORT / "Makefile"]:
        h.update(p.relative_to(C_EXPORT).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def cache_root() -> Path:
    env = os.environ.get("DDTRACK_CACHE")
    if env:
        return Path(env) / "cbuild"
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ddtrack" / "cbuild"


def build_host_lib(params: FirmwareParams, sanitize: str = "undefined", root: Path | None = None) -> Path:
    """The host test library (firmware + test shim) for `params`; cached by content under `root`
    (default: the user cache, or a temporary folder where that is read-only, as inside the VM)."""
    files = cgen.generate(params)
    key = hashlib.sha256(json.dumps([_sources_digest(), files, sanitize, compiler_id()]).encode()).hexdigest()[:20]
    roots = [Path(root)] if root else [cache_root(), Path(tempfile.gettempdir()) / "ddtrack-cbuild"]
    for base in roots:
        lib = base / key / "host-test" / "libddtrack_test.so"
        if lib.exists():
            return lib
    why = None
    for base in roots:
        try:
            return _build(files, key, sanitize, base)
        except OSError as exc:  # not writable: try the next folder
            why = exc
    raise CBuildError(f"no writable folder to build the C firmware in ({why})")


def _build(files: dict[str, str], key: str, sanitize: str, base: Path) -> Path:
    out = base / key
    lib = out / "host-test" / "libddtrack_test.so"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=out.parent))
    try:
        cgen.write_outputs(files, tmp / "generated")
        make(["host-test"], tmp / "generated", tmp, sanitize)
        try:
            os.replace(tmp, out)  # atomic: a concurrent build of the same key wins or loses whole
        except OSError:
            if not lib.exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return lib


def load(params: FirmwareParams, sanitize: str = "undefined", root: Path | None = None):
    """Build (or reuse) and load the host library for `params` into this process."""
    from ddtrack.codegen.cbuild.bindings import CLib

    if "address" in sanitize:
        raise CBuildError("an AddressSanitizer build cannot be loaded into this process; "
                          "run it in a subprocess with sanitizer_env() (python -m ddtrack.codegen.cbuild.build replay)")
    return CLib(build_host_lib(params, sanitize, root), expect_sha256=cgen.provenance(params))


def sanitizer_env(sanitize: str, base: dict | None = None) -> dict:
    """Environment for a process that loads a build with `sanitize`."""
    env = dict(os.environ if base is None else base)
    env["UBSAN_OPTIONS"] = "print_stacktrace=1:halt_on_error=1"
    if "address" in sanitize:
        runtime = _run(["gcc", "-print-file-name=libasan.so"]).stdout.strip()
        if not os.path.isabs(runtime):
            raise CBuildError("gcc does not know libasan.so (install libasan / gcc's sanitizer runtime)")
        env["LD_PRELOAD"] = runtime
        # Python itself leaks by design at exit; the firmware allocates nothing to leak.
        env["ASAN_OPTIONS"] = "detect_leaks=0:halt_on_error=1:abort_on_error=1"
    return env


def _cmd_replay(args) -> int:
    from ddtrack.codegen.cbuild.bindings import CBackend, CLib, replay

    lib = CLib(args.lib)
    vectors = json.loads(Path(args.vectors).read_text())
    Path(args.out).write_text(json.dumps({"sha256": lib.sha256, "results": replay(CBackend(lib), vectors)}))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ddtrack.codegen.cbuild.build", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("replay", help="run a vector set (JSON) through a built C library")
    r.add_argument("lib")
    r.add_argument("vectors")
    r.add_argument("out")
    r.set_defaults(func=_cmd_replay)
    f = sub.add_parser("fault", help="trigger a deliberate sanitizer finding (tests)")
    f.add_argument("lib")
    f.add_argument("kind", choices=("overflow", "oob"))
    f.set_defaults(func=_cmd_fault)
    args = p.parse_args(argv)
    return args.func(args)


def _cmd_fault(args) -> int:
    from ddtrack.codegen.cbuild.bindings import CLib

    lib = CLib(args.lib)
    v = lib.test_fault_overflow(1) if args.kind == "overflow" else lib.test_fault_oob(4)
    print(f"no sanitizer finding (value {v})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
