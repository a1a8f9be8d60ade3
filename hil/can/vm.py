"""Run a command inside a small VM that has a real SocketCAN ``vcan0``.

Why: the CAN hardware-in-the-loop tests need SocketCAN (``socket.AF_CAN``,
``ip link add ... type vcan``), but the kernel of the development/CI machine
has no CAN support at all.  So we boot the stock Debian 12 kernel
(``linux-image-6.1.0-*-amd64``, which ships ``can``/``can-raw``/``vcan`` as
modules) with virtme-ng (``vng``) on top of the *host's own filesystem*
(read-only, except the working directory and any ``--rwdir``), load ``vcan``,
bring ``vcan0`` up and run the command there.  The host's Python, its
site-packages and the work tree are therefore the same inside the VM.

Timing: KVM is unusable here (nested virtualisation hangs), so QEMU runs in
TCG (pure emulation).  Booting to a ready ``vcan0`` takes about 16 s (10-25 s
depending on host load); code in the guest runs much slower than on the host
(the root fs is 9p without caching): ``python -c pass`` ~4 s, ``import can``
~10 s, so run only the tests that need vcan0 in here.

    python -m ddtrack.hil.can.vm --setup-only          # install qemu, vng, kernel (idempotent)
    python -m ddtrack.hil.can.vm -- python3 -m pytest -q -m vcan

Exit status: the command's own status is passed through exactly.  Statuses
produced by this module itself: 2 setup/usage error, 124 timeout, 125 vcan0
could not be brought up, 126 the working directory is missing in the guest,
255 the VM died without reporting a status (boot failure, kernel panic).

Pure standard library on purpose: it must work before the project's
dependencies are importable and never imports the rest of the project.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import sysconfig
import tempfile
import threading
import time
from typing import Iterable, Mapping, Sequence

PROG = "ddtrack hil vm"
DEFAULT_CACHE_DIR = "/var/cache/ddtrack-vm"
CACHE_ENV = "DDTRACK_VM_CACHE"
KERNEL_PKG_ENV = "DDTRACK_VM_KERNEL_PKG"
KERNEL_METAPACKAGE = "linux-image-amd64"
APT_PACKAGES = ("qemu-system-x86", "busybox-static", "kmod", "iproute2")
MODULES_ROOT = "/lib/modules"

EXIT_ERROR = 2
EXIT_TIMEOUT = 124
EXIT_VCAN_SETUP = 125
EXIT_GUEST_CWD = 126
EXIT_NO_STATUS = 255

# Host environment variables copied into the guest (when set on the host).
PASS_ENV = (
    "PATH", "PYTHONPATH", "HOME", "CI", "USER", "LOGNAME",
    "LANG", "LC_ALL", "LC_CTYPE", "TZ", "TERM",
    "VIRTUAL_ENV", "PYENV_ROOT", "PYENV_VERSION",
    "PYTHONHASHSEED", "PYTHONDONTWRITEBYTECODE", "PYTHONWARNINGS",
    "PYTEST_ADDOPTS", "HYPOTHESIS_PROFILE",
)
PASS_ENV_PREFIXES = ("DDTRACK_",)
# Defaults inside the guest unless the host or ``env`` says otherwise.  The
# guest's / (host fs) is read-only and its /tmp is a fresh tmpfs.
GUEST_ENV_DEFAULTS = {
    "PYTHONUNBUFFERED": "1",       # live output through the virtio console
    "MPLBACKEND": "Agg",
    "MPLCONFIGDIR": "/tmp/ddtrack-mplconfig",
}
IN_VM_ENV = "DDTRACK_IN_VM"


class VmError(Exception):
    """Expected failure (missing tool, download failure, no root, ...)."""


@dataclasses.dataclass(frozen=True)
class VmAssets:
    vmlinuz: str
    kernel_version: str
    vng: str
    cache_dir: str


@dataclasses.dataclass
class RunResult:
    status: int
    message: str | None = None     # one-line explanation for our own statuses
    ready_s: float | None = None   # host time from launch until vcan0 was up
    total_s: float = 0.0
    vng_returncode: int | None = None


def _log(msg: str, quiet: bool = False) -> None:
    if not quiet:
        print(f"{PROG}: {msg}", file=sys.stderr, flush=True)


def cache_dir_default(cache_dir: str | None = None) -> str:
    return os.path.abspath(cache_dir or os.environ.get(CACHE_ENV) or DEFAULT_CACHE_DIR)


# --------------------------------------------------------------------- setup
def _sh(argv: Sequence[str], *, quiet: bool, cwd: str | None = None,
        what: str | None = None) -> subprocess.CompletedProcess:
    """Run a setup helper; stdout goes to our stderr (or is captured if quiet)."""
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    try:
        if quiet:
            return subprocess.run(argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True)
        return subprocess.run(argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                              stdout=sys.stderr.fileno(), text=True)
    except FileNotFoundError as exc:
        raise VmError(f"{what or argv[0]}: command not found ({argv[0]})") from exc


def _fail(proc: subprocess.CompletedProcess, what: str) -> VmError:
    tail = ""
    if proc.stdout:
        lines = [ln.strip() for ln in proc.stdout.strip().splitlines() if ln.strip()]
        if lines:
            tail = f": {lines[-1]}"
    return VmError(f"{what} failed (exit {proc.returncode}){tail}")


def _dpkg_installed(pkg: str) -> bool:
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Status}", pkg],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                             text=True)
    except FileNotFoundError as exc:
        raise VmError("dpkg-query not found: this needs a Debian-based host") from exc
    return out.returncode == 0 and out.stdout.strip().endswith(" installed")


def _apt_lists_present() -> bool:
    return bool(glob.glob("/var/lib/apt/lists/*_Packages*"))


class _Apt:
    """apt-get with `update` run at most once, and only when needed."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.updated = False

    def update(self) -> None:
        if self.updated:
            return
        _log("apt-get update", self.quiet)
        proc = _sh(["apt-get", "update"], quiet=self.quiet)
        if proc.returncode != 0:
            raise _fail(proc, "apt-get update")
        self.updated = True

    def ensure_lists(self) -> None:
        if not _apt_lists_present():
            self.update()

    def run(self, argv: list[str], what: str, cwd: str | None = None,
            ok=lambda p: p.returncode == 0,
            capture: bool = False) -> subprocess.CompletedProcess:
        self.ensure_lists()
        quiet = self.quiet or capture
        proc = _sh(argv, quiet=quiet, cwd=cwd, what=what)
        if not ok(proc) and not self.updated:
            self.update()      # stale lists: refresh once and retry
            proc = _sh(argv, quiet=quiet, cwd=cwd, what=what)
        if not ok(proc):
            raise _fail(proc, what)
        return proc


def _require_root(what: str) -> None:
    if os.geteuid() != 0:
        raise VmError(f"{what} needs root (run `python -m ddtrack.hil.can.vm --setup-only` as root)")


def _find_vng() -> str | None:
    found = shutil.which("vng")
    if found:
        return found
    for d in {os.path.dirname(sys.executable), sysconfig.get_path("scripts")}:
        cand = os.path.join(d, "vng")
        if os.access(cand, os.X_OK):
            return cand
    return None


def _ensure_vng(quiet: bool) -> str:
    vng = _find_vng()
    if vng:
        return vng
    _log("pip install virtme-ng", quiet)
    proc = _sh([sys.executable, "-m", "pip", "install", "-q", "virtme-ng"],
               quiet=quiet, what="pip install virtme-ng")
    if proc.returncode != 0:
        raise _fail(proc, "pip install virtme-ng")
    if shutil.which("pyenv"):      # refresh pyenv shims for the new script
        subprocess.run(["pyenv", "rehash"], stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
    vng = _find_vng()
    if not vng:
        raise VmError("virtme-ng installed but `vng` is not on PATH")
    return vng


def parse_apt_depends(text: str, prefix: str = "linux-image-") -> str | None:
    """Return the kernel image package from `apt-cache depends` output."""
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("Depends:"):
            name = line.split(":", 1)[1].strip()
            if name.startswith(prefix) and not name.startswith("<"):
                return name
    return None


def _modules_ok(version: str) -> bool:
    d = os.path.join(MODULES_ROOT, version)
    return (os.path.isfile(os.path.join(d, "modules.dep"))
            and bool(glob.glob(os.path.join(d, "kernel/drivers/net/can/vcan.ko*"))))


def _ensure_kernel(cache: str, apt: _Apt, quiet: bool) -> tuple[str, str]:
    meta_path = os.path.join(cache, "kernel.json")
    try:
        with open(meta_path, encoding="utf-8") as fh:
            meta = json.load(fh)
        version, vmlinuz = meta["version"], meta["vmlinuz"]
        if os.path.isfile(vmlinuz) and _modules_ok(version):
            return vmlinuz, version
    except (OSError, ValueError, KeyError, TypeError):
        pass

    _require_root("installing the VM kernel")
    pkg = os.environ.get(KERNEL_PKG_ENV)
    if not pkg:
        proc = apt.run(["apt-cache", "depends", KERNEL_METAPACKAGE],
                       f"apt-cache depends {KERNEL_METAPACKAGE}",
                       ok=lambda p: (p.returncode == 0
                                     and parse_apt_depends(p.stdout or "") is not None),
                       capture=True)
        pkg = parse_apt_depends(proc.stdout)
    if "cloud" in pkg:
        raise VmError(f"{pkg}: the cloud kernel flavour has no CAN support")
    version = pkg[len("linux-image-"):]

    debs = sorted(glob.glob(os.path.join(cache, f"{pkg}_*.deb")))
    if not debs:
        _log(f"apt-get download {pkg}", quiet)
        apt.run(["apt-get", "-o", "APT::Sandbox::User=root", "download", pkg],
                f"apt-get download {pkg}", cwd=cache)
        debs = sorted(glob.glob(os.path.join(cache, f"{pkg}_*.deb")))
        if not debs:
            raise VmError(f"apt-get download {pkg} left no .deb in {cache}")
    deb = debs[-1]

    staging = tempfile.mkdtemp(prefix="unpack-", dir=cache)
    try:
        _log(f"unpacking {os.path.basename(deb)}", quiet)
        proc = _sh(["dpkg", "-x", deb, staging], quiet=True, what="dpkg -x")
        if proc.returncode != 0:
            raise _fail(proc, f"dpkg -x {os.path.basename(deb)}")
        src_vmlinuz = os.path.join(staging, "boot", f"vmlinuz-{version}")
        src_mods = os.path.join(staging, "lib", "modules", version)
        if not os.path.isfile(src_vmlinuz) or not os.path.isdir(src_mods):
            raise VmError(f"{os.path.basename(deb)} has no vmlinuz/modules for {version}")
        vmlinuz = os.path.join(cache, f"vmlinuz-{version}")
        shutil.copyfile(src_vmlinuz, vmlinuz + ".part")
        os.replace(vmlinuz + ".part", vmlinuz)
        dst_mods = os.path.join(MODULES_ROOT, version)
        os.makedirs(MODULES_ROOT, exist_ok=True)
        if os.path.lexists(dst_mods):
            shutil.rmtree(dst_mods)      # incomplete earlier install
        _log(f"installing modules into {dst_mods}", quiet)
        shutil.move(src_mods, dst_mods)
    finally:
        shutil.rmtree(staging, ignore_errors=True)

    proc = _sh(["depmod", version], quiet=True, what="depmod (package kmod)")
    if proc.returncode != 0:
        raise _fail(proc, f"depmod {version}")
    if not _modules_ok(version):
        raise VmError(f"{pkg}: no vcan module after install (wrong kernel flavour?)")
    with open(meta_path + ".part", "w", encoding="utf-8") as fh:
        json.dump({"package": pkg, "version": version, "vmlinuz": vmlinuz,
                   "deb": os.path.basename(deb)}, fh)
    os.replace(meta_path + ".part", meta_path)
    return vmlinuz, version


def setup(cache_dir: str | None = None, quiet: bool = False) -> VmAssets:
    """Install everything the VM needs; fast no-op when all is present."""
    cache = cache_dir_default(cache_dir)
    apt = _Apt(quiet)
    missing = [p for p in APT_PACKAGES if not _dpkg_installed(p)]
    if missing:
        _require_root(f"installing {' '.join(missing)}")
        _log(f"apt-get install {' '.join(missing)}", quiet)
        apt.run(["apt-get", "install", "-y", "--no-install-recommends", *missing],
                f"apt-get install {' '.join(missing)}")
    vng = _ensure_vng(quiet)
    try:
        os.makedirs(cache, exist_ok=True)
    except OSError as exc:
        raise VmError(f"cannot create cache dir {cache}: {exc.strerror}") from exc
    vmlinuz, version = _ensure_kernel(cache, apt, quiet)
    return VmAssets(vmlinuz=vmlinuz, kernel_version=version, vng=vng, cache_dir=cache)


# ----------------------------------------------------------------------- run
def guest_env(env: Mapping[str, str | None] | None = None,
              host_env: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for the command inside the guest (None in ``env`` unsets)."""
    host_env = os.environ if host_env is None else host_env
    out = dict(GUEST_ENV_DEFAULTS)
    for k, v in host_env.items():
        if k in PASS_ENV or k.startswith(PASS_ENV_PREFIXES):
            out[k] = v
    out[IN_VM_ENV] = "1"
    path = out.get("PATH", "")
    if "/.pyenv/shims" in path:
        # pyenv's bash shims cost ~13 s per call under TCG: put this
        # interpreter's own bin dir (what the shim would pick) first.
        bindir = os.path.dirname(sys.executable)
        if bindir and path.split(os.pathsep)[0] != bindir:
            out["PATH"] = bindir + os.pathsep + path
    for k, v in (env or {}).items():
        if v is None:
            out.pop(k, None)
        else:
            out[k] = str(v)
    return out


def command_line(cmd: Sequence[str] | str) -> str:
    """Shell text for ``cmd``: an argv list is quoted word by word, a string
    is a shell command run by ``sh -c`` (so ``exit`` in it cannot skip the
    status bookkeeping)."""
    if isinstance(cmd, str):
        if not cmd.strip():
            raise VmError("empty command")
        return "sh -c " + shlex.quote(cmd)
    cmd = [str(c) for c in cmd]
    if not cmd:
        raise VmError("no command given (usage: python -m ddtrack.hil.can.vm [options] -- CMD ARGS...)")
    return shlex.join(cmd)


def build_guest_script(cmd: Sequence[str] | str, *, cwd: str, ctl: str,
                       env: Mapping[str, str]) -> str:
    """The sh script run as the VM's init payload.

    It records progress in the host-visible control dir ``ctl`` (an rwdir):
    ``failed`` (vcan/cwd), ``ready`` (vcan0 up), ``rc`` (command status)."""
    q = shlex.quote
    lines = [
        "#!/bin/sh",
        "# generated by hil/can/vm.py",
        f"ctl={q(ctl)}",
        # Without udev in the guest there are no /dev/virtio-ports/* links,
        # so virtme's init runs us on the serial console (host sees it only
        # with --verbose) and cannot report our status.  Find vng's script
        # ports through sysfs ourselves and use them.
        "vport() { for f in /sys/class/virtio-ports/*/name; do "
        '[ "$(cat "$f" 2>/dev/null)" = "$1" ] && { d=${f%/name}; echo "/dev/${d##*/}"; return 0; }; '
        "done; return 1; }",
        "ret_port=",
        "if [ ! -e /dev/virtio-ports/virtme.stdout ] && [ -t 1 ]; then",
        "  o=$(vport virtme.stdout) && e=$(vport virtme.stderr) "
        '&& exec </dev/null >"$o" 2>"$e"',
        "  ret_port=$(vport virtme.ret)",
        "fi",
        "if ! { modprobe vcan && { ip link show dev vcan0 >/dev/null 2>&1 "
        "|| ip link add dev vcan0 type vcan; } && ip link set up dev vcan0; } "
        '>"$ctl/vcan.log" 2>&1; then',
        '  echo vcan >"$ctl/failed"',
        f"  exit {EXIT_VCAN_SETUP}",
        "fi",
        'cat /proc/uptime >"$ctl/ready"',
    ]
    for k in sorted(env):
        if k.isidentifier():
            lines.append(f"export {k}={q(env[k])}")
    lines += [
        f"cd -- {q(cwd)} || {{ echo cwd >\"$ctl/failed\"; exit {EXIT_GUEST_CWD}; }}",
        command_line(cmd),
        "rc=$?",
        'echo "$rc" >"$ctl/rc.part" && mv "$ctl/rc.part" "$ctl/rc"',
        '[ -n "$ret_port" ] && echo "$rc" >"$ret_port"',
        'exit "$rc"',
        "",
    ]
    return "\n".join(lines)


def build_vng_argv(assets: VmAssets, *, script: str, rwdirs: Iterable[str],
                   memory: str = "1G", cpus: int = 2, verbose: bool = False) -> list[str]:
    # --disable-kvm: KVM hangs here (nested virt), use TCG.  --force-9p:
    # Debian 12's virtiofsd is the old C one that vng cannot drive; trying it
    # first only costs ~3 s before vng falls back to 9p anyway.
    argv = [assets.vng, "-r", assets.vmlinuz, "--disable-kvm", "--force-9p",
            "--memory", str(memory), "--cpus", str(int(cpus))]
    seen: list[str] = []
    for d in rwdirs:
        d = os.path.abspath(d)
        if d not in seen:
            seen.append(d)
            argv += ["--rwdir", d]
    if verbose:
        argv.append("--verbose")
    argv += ["--exec", "sh " + shlex.quote(script)]
    return argv


def read_status(ctl: str, vng_returncode: int | None) -> tuple[int, str | None]:
    """Exit status of the guest command from the control dir.

    The ``rc`` file written by the guest script is authoritative; vng's own
    exit code (which it takes from a virtio port) is only a fallback."""
    def _read(name: str) -> str | None:
        try:
            with open(os.path.join(ctl, name), encoding="utf-8") as fh:
                return fh.read().strip()
        except OSError:
            return None

    rc = _read("rc")
    if rc is not None and rc.isdigit():
        return int(rc), None
    failed = _read("failed")
    if failed == "vcan":
        log = (_read("vcan.log") or "").splitlines()
        detail = f": {log[-1].strip()}" if log else ""
        return EXIT_VCAN_SETUP, f"could not bring up vcan0 in the VM{detail}"
    if failed == "cwd":
        return EXIT_GUEST_CWD, "working directory does not exist inside the VM"
    if _read("ready") is not None:
        return EXIT_NO_STATUS, ("VM stopped before the command finished "
                                f"(vng exit {vng_returncode}; out of memory or kernel panic?)")
    return EXIT_NO_STATUS, (f"VM did not boot (vng exit {vng_returncode}); "
                            "rerun with --verbose to see the boot console")


def _relay(src, dst) -> None:
    """Copy a pipe to a host stream chunk by chunk (live output)."""
    fd = src.fileno()
    try:
        while True:
            try:
                chunk = os.read(fd, 65536)
            except OSError:
                break
            if not chunk:
                break
            try:
                buf = getattr(dst, "buffer", None)
                if buf is not None:
                    dst.flush()
                    buf.write(chunk)
                    buf.flush()
                else:
                    dst.write(chunk.decode("utf-8", "replace"))
                    dst.flush()
            except (OSError, ValueError):
                pass
    finally:
        src.close()


def _descendants(pid: int) -> tuple[list[int], set[int]]:
    """(all descendants of pid, those of them that have children)."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat", encoding="ascii", errors="replace") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        kids.setdefault(ppid, []).append(int(d))
    out, todo = [], [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            out.append(k)
            todo.append(k)
    return out, {p for p in out if kids.get(p)}


def _exited_unreaped(pid: int, timeout: float) -> bool:
    """Wait until pid has exited, leaving it a zombie (its pid, and so its
    process group id, stays reserved)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            if os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT):
                return True
        except ChildProcessError:
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.1)


def _kill_vm(proc: subprocess.Popen) -> None:
    """Stop the VM we started (vng -> sh -> virtme-run -> qemu, all in the
    process group of vng, which we made a session leader): SIGTERM QEMU
    first so vng winds down and cleans up, then kill whatever is left of
    that process group."""
    desc, parents = _descendants(proc.pid)
    leaves = [p for p in desc if p not in parents] or [proc.pid]
    for p in leaves:
        try:
            os.kill(p, signal.SIGTERM)
        except ProcessLookupError:
            pass
    if not _exited_unreaped(proc.pid, 10):
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        _exited_unreaped(proc.pid, 5)
    try:
        os.killpg(proc.pid, signal.SIGKILL)   # stragglers of our own group
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait()


def run_detailed(cmd: Sequence[str] | str, *, cwd: str | None = None, timeout: float = 900,
                 rwdirs: Iterable[str] = (), env: Mapping[str, str | None] | None = None,
                 memory: str = "1G", cpus: int = 2, assets: VmAssets | None = None,
                 verbose: bool = False, quiet: bool = False) -> RunResult:
    cmdline = command_line(cmd)   # validate before booting anything
    assets = assets or setup(quiet=True)
    cwd = os.path.abspath(cwd or os.getcwd())
    if not os.path.isdir(cwd):
        raise VmError(f"working directory {cwd} does not exist")
    rwdirs = [os.path.abspath(d) for d in rwdirs]
    for d in rwdirs:
        if not os.path.isdir(d):
            raise VmError(f"--rwdir {d}: not a directory")
    runs = os.path.join(assets.cache_dir, "runs")
    os.makedirs(runs, exist_ok=True)
    ctl = tempfile.mkdtemp(prefix="run-", dir=runs)
    try:
        script = os.path.join(ctl, "run.sh")
        with open(script, "w", encoding="utf-8") as fh:
            fh.write(build_guest_script(cmd, cwd=cwd, ctl=ctl, env=guest_env(env)))
        argv = build_vng_argv(assets, script=script, rwdirs=[ctl, cwd, *rwdirs],
                              memory=memory, cpus=cpus, verbose=verbose)
        _log(f"booting {assets.kernel_version} (TCG, ~16 s to vcan0) to run: {cmdline}", quiet)
        t0 = time.monotonic()
        try:
            proc = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.DEVNULL,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    start_new_session=True)
        except OSError as exc:
            raise VmError(f"cannot start vng: {exc.strerror}") from exc
        relays = [threading.Thread(target=_relay, args=(proc.stdout, sys.stdout), daemon=True),
                  threading.Thread(target=_relay, args=(proc.stderr, sys.stderr), daemon=True)]
        for t in relays:
            t.start()
        ready_s: float | None = None
        ready_path = os.path.join(ctl, "ready")
        deadline = t0 + timeout
        timed_out = False
        try:
            while True:
                try:
                    proc.wait(timeout=0.2)
                    break
                except subprocess.TimeoutExpired:
                    pass
                now = time.monotonic()
                if ready_s is None and os.path.exists(ready_path):
                    ready_s = now - t0
                    _log(f"vcan0 up after {ready_s:.1f} s", quiet)
                if now >= deadline:
                    timed_out = True
                    _kill_vm(proc)
                    break
        except KeyboardInterrupt:
            _kill_vm(proc)
            raise
        for t in relays:
            t.join(timeout=5)
        total = time.monotonic() - t0
        if ready_s is None and os.path.exists(ready_path):
            ready_s = total
        if timed_out:
            return RunResult(EXIT_TIMEOUT, f"timed out after {timeout:g} s; VM killed",
                             ready_s, total, proc.returncode)
        status, msg = read_status(ctl, proc.returncode)
        return RunResult(status, msg, ready_s, total, proc.returncode)
    finally:
        shutil.rmtree(ctl, ignore_errors=True)


def run(cmd: Sequence[str] | str, *, cwd: str | None = None, timeout: float = 900,
        rwdirs: Iterable[str] = (), env: Mapping[str, str | None] | None = None,
        memory: str = "1G", cpus: int = 2, assets: VmAssets | None = None,
        verbose: bool = False, quiet: bool = False) -> int:
    """Boot the VM, bring vcan0 up, run ``cmd`` in ``cwd``; return its exit status.

    ``cmd`` is an argv list (quoted exactly) or a shell string.  Output is
    streamed live to this process's stdout/stderr.  ``cwd`` (default: the
    current directory) and ``rwdirs`` are writable in the guest; the rest of
    the host filesystem is visible read-only."""
    res = run_detailed(cmd, cwd=cwd, timeout=timeout, rwdirs=rwdirs, env=env,
                       memory=memory, cpus=cpus, assets=assets, verbose=verbose,
                       quiet=quiet)
    if res.message:
        print(f"{PROG}: error: {res.message}", file=sys.stderr, flush=True)
    else:
        _log(f"VM done after {res.total_s:.1f} s, exit status {res.status}", quiet)
    return res.status


# ----------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--setup-only", action="store_true",
                        help="install qemu, virtme-ng and the VM kernel, then exit")
    parser.add_argument("--timeout", type=float, default=900, metavar="S",
                        help="kill the VM after S seconds, exit 124 (0 < S <= 86400, default 900)")
    parser.add_argument("--rwdir", action="append", default=[], metavar="DIR",
                        help="extra host directory writable in the VM (repeatable)")
    parser.add_argument("--cwd", default=None, metavar="DIR",
                        help="directory to run CMD in (default: current; writable in the VM)")
    parser.add_argument("--memory", default="1G", help="guest memory, such as 512M or 2G (default 1G)")
    parser.add_argument("--cpus", type=int, default=2, help="guest CPUs, 1..64 (default 2)")
    parser.add_argument("--cache-dir", default=None, metavar="DIR",
                        help=f"kernel cache (default ${CACHE_ENV} or {DEFAULT_CACHE_DIR})")
    parser.add_argument("--verbose", action="store_true",
                        help="show the guest boot console")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress messages from this tool")
    parser.add_argument("cmd", nargs=argparse.REMAINDER, metavar="-- CMD ARGS",
                        help="command to run inside the VM")
    return parser


def _strip_dashdash(cmd: Sequence[str]) -> list[str]:
    cmd = list(cmd)
    if cmd and cmd[0] == "--":
        cmd = cmd[1:]
    return cmd


def run_from_args(args: argparse.Namespace) -> int:
    try:
        cmd = _strip_dashdash(args.cmd or [])
        if not 0 < args.timeout <= 86400:  # also refuses nan and inf
            raise VmError(f"--timeout = {args.timeout}: must lie in (0, 86400] seconds")
        if not 1 <= args.cpus <= 64:
            raise VmError(f"--cpus = {args.cpus}: must lie in 1..64")
        if not re.fullmatch(r"[1-9][0-9]{0,6}[KMG]?", args.memory):
            raise VmError(f"--memory = {args.memory!r}: must be a size such as 512M or 2G")
        if not args.setup_only and not cmd:
            raise VmError("no command given (usage: python -m ddtrack.hil.can.vm [options] -- CMD ARGS...)")
        assets = setup(cache_dir=args.cache_dir, quiet=args.quiet)
        if args.setup_only:
            if not args.quiet:
                print(f"kernel {assets.kernel_version}: {assets.vmlinuz}\n"
                      f"vng: {assets.vng}")
            return 0
        return run(cmd, cwd=args.cwd, timeout=args.timeout, rwdirs=args.rwdir,
                   memory=args.memory, cpus=args.cpus, assets=assets,
                   verbose=args.verbose, quiet=args.quiet)
    except VmError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr, flush=True)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"{PROG}: error: interrupted", file=sys.stderr, flush=True)
        return 130


def build_parser() -> argparse.ArgumentParser:
    return add_arguments(argparse.ArgumentParser(
        prog="python -m ddtrack.hil.can.vm",
        description="Run a command inside a TCG VM that has a SocketCAN vcan0 "
                    "(the host kernel has no CAN)."))


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_from_args(args)


if __name__ == "__main__":
    sys.exit(main())
