"""All-or-nothing output: every command's files go to a temporary folder beside the target first.

`check_dir` / `check_file` refuse an `--out` that cannot be written (a file where a folder is
wanted, a read-only or missing parent that cannot be created) before any work starts.
`OutputDir` is the staging folder: the command writes into it, and on success it is moved into
place with a manifest (`MANIFEST.sha256`, `sha256sum -c` format) written last; on an exception,
SIGINT or SIGTERM it is removed, so no partial set is left looking complete. `verify` is the
readers' check of a folder against its manifest.

Here (not in hil/) because `codegen --out` needs it too; only the standard library is used.
"""
from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import shutil
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from ddtrack.codegen.errors import ParamError

MANIFEST = "MANIFEST.sha256"
_UMASK = os.umask(0o022)
os.umask(_UMASK)
STAGE_PREFIX = ".ddtrack-partial-"  # staging folders: .ddtrack-partial-<pid>-<name>-<random>


def _first_existing(p: Path) -> Path:
    while not p.exists():
        if p.parent == p:
            break
        p = p.parent
    return p


def _check_parent(option: str, typed, target: Path) -> None:
    """`typed`: the path as the user gave it (the message names it); `target`: its absolute form."""
    anc = _first_existing(target.parent)
    if not anc.is_dir():
        raise ParamError(option, str(typed), f"cannot be created: {anc} is not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ParamError(option, str(typed), f"cannot be created: {anc} is not writable")
    try:
        name_max = os.pathconf(anc, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    # The folders still to make: a name the file system cannot hold fails only at mkdir, after the work.
    for part in target.relative_to(anc).parts:
        if len(os.fsencode(part)) > name_max:
            raise ParamError(option, str(typed), f"cannot be created: a name of {len(os.fsencode(part))} bytes "
                                                  f"(at most {name_max})")


def _checked(option: str, path, check) -> Path:
    try:
        return check(option, path)
    except OSError as exc:  # a path the system refuses to look up (too long, a loop of links)
        raise ParamError(option, str(path), f"cannot be used ({exc.strerror or exc})") from None


def _check_dir(option: str, path) -> Path:
    p = Path(path)
    if str(path) == "":
        raise ParamError(option, str(path), "must name a folder")
    if p.exists():
        if not p.is_dir():
            raise ParamError(option, str(p), "is a file, not a folder")
        if not os.access(p, os.W_OK | os.X_OK):
            raise ParamError(option, str(p), "is not writable")
    _check_parent(option, path, p.resolve() if p.exists() else p.absolute())
    return p


def _check_file(option: str, path) -> Path:
    p = Path(path)
    if str(path) == "" or p.is_dir() or str(path).endswith(os.sep):
        raise ParamError(option, str(path), "is a folder, not a file")
    if p.exists() and not os.access(p, os.W_OK):
        raise ParamError(option, str(p), "is not writable")
    _check_parent(option, path, p.absolute())
    return p


def check_dir(option: str, path: str | os.PathLike) -> Path:
    """`path` is, or can be made, a writable folder. Creates nothing."""
    return _checked(option, path, _check_dir)


def check_file(option: str, path: str | os.PathLike) -> Path:
    """`path` is, or can be made, a writable regular file. Creates nothing."""
    return _checked(option, path, _check_file)


def read_input(path: str | os.PathLike, limit: int) -> bytes:
    """A file the user names as input, read so that no kind of file can hang or flood the command: a folder
    is refused, a FIFO without a writer reads as empty (opened without waiting for one; a shell's <(...) has its
    writer), and at most `limit` bytes are read (/dev/zero). OSError with a readable strerror otherwise."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        if stat.S_ISDIR(os.fstat(fd).st_mode):
            raise IsADirectoryError(errno.EISDIR, "Is a directory")
        os.set_blocking(fd, True)
        chunks, n = [], 0
        while True:
            b = os.read(fd, min(1 << 20, limit + 1 - n))
            if not b:
                return b"".join(chunks)
            chunks.append(b)
            n += len(b)
            if n > limit:
                raise OSError(errno.EFBIG, f"larger than {limit} bytes")
    finally:
        os.close(fd)


class Terminated(BaseException):
    """SIGTERM, raised like KeyboardInterrupt so that every `finally` (staging folders, worker pools) runs."""


# Interruption that cannot be swallowed: some libraries import optional parts under a bare `except:`,
# which would eat the KeyboardInterrupt of a Ctrl-C. The signal is remembered and raised again every
# REPEAT_S until the command's top level has caught it (`clear_pending`).
REPEAT_S = 0.25
RETRY_S = 0.01  # a signal that arrived inside importlib's own frames: raised again this soon
_PENDING: list[int] = []


def _raise_for(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated


def _in_importlib(frame) -> bool:
    # importlib's own lock bookkeeping cannot take an exception cleanly (CPython prints it and carries on):
    # the signal waits a moment and is raised in the importing module's code or after the import instead.
    return frame is not None and frame.f_code.co_filename.startswith("<frozen importlib")


def _on_signal(signum, frame) -> None:
    in_import = _in_importlib(frame)
    first = not _PENDING
    if first:
        _PENDING.append(signum)
    if first or in_import:  # one timer setting; inside importlib the raise waits only RETRY_S
        signal.setitimer(signal.ITIMER_REAL, RETRY_S if in_import else REPEAT_S, REPEAT_S)
    if in_import:
        return
    _raise_for(_PENDING[0])


def _on_alarm(signum, frame) -> None:
    if _PENDING:
        if _in_importlib(frame):
            signal.setitimer(signal.ITIMER_REAL, RETRY_S, REPEAT_S)
            return
        _raise_for(_PENDING[0])


def _quiet_unraisable(unraisable) -> None:
    # A signal raised inside a weakref callback or __del__ (importlib's module-lock cleanup) cannot
    # propagate: Python would print "Exception ignored in ..." with a traceback. The signal is pending
    # and the REPEAT_S timer raises it again where it can propagate, so nothing is lost by silence.
    if _PENDING and isinstance(unraisable.exc_value, (KeyboardInterrupt, Terminated)):
        return
    _PREVIOUS_UNRAISABLE[0](unraisable)


_PREVIOUS_UNRAISABLE: list = [sys.unraisablehook]


def raise_pending() -> None:
    if _PENDING:
        _raise_for(_PENDING[0])


def clear_pending() -> None:
    signal.setitimer(signal.ITIMER_REAL, 0.0)
    _PENDING.clear()


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """SIGINT -> KeyboardInterrupt, SIGTERM -> Terminated, raised again until handled (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGALRM)
    old = {s: signal.getsignal(s) for s in sigs}
    _PREVIOUS_UNRAISABLE[0] = sys.unraisablehook
    sys.unraisablehook = _quiet_unraisable
    signal.signal(signal.SIGALRM, _on_alarm)
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    try:
        yield
    finally:
        clear_pending()
        for s, h in old.items():
            signal.signal(s, h)
        sys.unraisablehook = _PREVIOUS_UNRAISABLE[0]


DEFERRED = {signal.SIGINT, signal.SIGTERM, signal.SIGALRM}


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM wait until the block is done (a few renames, a cleanup): a set is moved in whole or
    not at all, and a staging folder is removed whole."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sigs = DEFERRED
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file() and p.name != MANIFEST)


def manifest_text(root: Path) -> str:
    return "".join(f"{sha256_file(p)}  {p.relative_to(root).as_posix()}\n" for p in _files(root))


def verify(root: str | os.PathLike) -> list[str]:
    """Problems of folder `root` against its manifest ([] = complete and unchanged)."""
    root = Path(root)
    man = root / MANIFEST
    if not man.is_file():
        return [f"{root}: no {MANIFEST} (an incomplete or interrupted output)"]
    problems = []
    for line in man.read_text(encoding="utf-8").splitlines():
        digest, _, name = line.partition("  ")
        p = root / name
        if not p.is_file():
            problems.append(f"{name}: missing")
        elif sha256_file(p) != digest:
            problems.append(f"{name}: changed since it was written")
    return problems


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale(parent: Path) -> None:
    """Staging folders left by a process that no longer runs (killed with SIGKILL)."""
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for e in entries:
        if e.name.startswith(STAGE_PREFIX) and e.is_dir():
            pid = e.name[len(STAGE_PREFIX):].split("-", 1)[0]
            if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
                shutil.rmtree(e, ignore_errors=True)


class OutputDir:
    """`with OutputDir(target, "--out") as d:` write into folder `d`; it becomes `target` at the end.

    A target that does not exist, is empty, or holds an earlier set (it has a manifest) is replaced
    whole: two renames with SIGINT/SIGTERM deferred. A folder with other files in it (no manifest)
    keeps them; the files and sub-folders this command writes replace theirs, and the manifest is
    written last. On an exception, SIGINT or SIGTERM the staging folder is removed.
    `manifest=False` for folders that collect several commands' files (`simulate --out`).
    """

    def __init__(self, target: str | os.PathLike, option: str = "--out", manifest: bool = True) -> None:
        self.option = option
        self.target = check_dir(option, target)
        self.manifest = manifest
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        parent = self.target.absolute().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            remove_stale(parent)
            # A signal between mkdtemp and the end of __enter__ would leave the folder behind (the `with`
            # calls __exit__ only once __enter__ has returned): it waits until self.tmp is known.
            with signals_deferred():
                self.tmp = Path(tempfile.mkdtemp(prefix=f"{STAGE_PREFIX}{os.getpid()}-{self.target.name}-",
                                                 dir=parent))
                stage = self.tmp / "set"
            stage.mkdir(mode=0o777)  # the umask's mode, not mkdtemp's 0700
            return stage
        except BaseException as exc:
            if self.tmp is not None:
                with signals_deferred():
                    shutil.rmtree(self.tmp, ignore_errors=True)
            if isinstance(exc, OSError):
                raise ParamError(self.option, str(self.target), f"cannot be written ({exc.strerror or exc})") from None
            raise

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self.tmp is not None
        try:
            if exc_type is None:
                if _PENDING:  # an interruption some library swallowed: nothing is committed
                    _raise_for(_PENDING[0])
                self._commit()
        finally:
            with signals_deferred():
                shutil.rmtree(self.tmp, ignore_errors=True)

    def _commit(self) -> None:
        tmp, target = self.tmp, self.target
        stage = tmp / "set"
        text = manifest_text(stage) if self.manifest else None
        if text is not None:
            (stage / MANIFEST).write_text(text, encoding="utf-8")
        try:
            with signals_deferred():
                if target.is_dir() and ((self.manifest and (target / MANIFEST).is_file()) or not any(target.iterdir())):
                    os.rename(target, tmp / "old")
                if not target.exists():
                    os.rename(stage, target)
                    return
                (target / MANIFEST).unlink(missing_ok=True)
                old = tmp / "old"
                old.mkdir()
                for src in sorted(stage.iterdir()):
                    if src.name == MANIFEST:
                        continue
                    dst = target / src.name
                    if dst.is_dir() and not dst.is_symlink():
                        os.rename(dst, old / src.name)
                    os.replace(src, dst)
                if text is not None:
                    os.replace(stage / MANIFEST, target / MANIFEST)
        except OSError as exc:
            raise ParamError(self.option, str(target), f"cannot be written ({exc.strerror or exc})") from None


def write_file(path: str | os.PathLike, text: str, option: str = "--out") -> Path:
    """One file, atomically: a temporary file beside it, then one rename."""
    p = check_file(option, path)
    try:
        p.absolute().parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f"{STAGE_PREFIX}{os.getpid()}-", dir=p.absolute().parent)
    except OSError as exc:
        raise ParamError(option, str(p), f"cannot be written ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp's 0600 would stick to the target
        with signals_deferred():
            os.replace(tmp, p)
    except OSError as exc:
        raise ParamError(option, str(p), f"cannot be written ({exc.strerror or exc})") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return p
