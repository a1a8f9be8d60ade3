"""The studies' worker pool, with a clean end on SIGINT / SIGTERM.

Workers ignore SIGINT (a terminal's Ctrl-C reaches the whole process group: only the parent
acts on it) and die quietly on SIGTERM. When the parent is interrupted it cancels what is
queued, terminates the workers and reaps them, so neither a worker traceback, an orphan, nor
the executor's atexit join (which waits for a worker blocked in its queue) is left behind.
"""
from __future__ import annotations

import contextlib
import gc
import signal
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

from ddtrack.codegen.output import DEFERRED, signals_deferred

T = TypeVar("T")
R = TypeVar("R")



def _init_worker(init: Callable[..., None] | None = None, init_args: tuple = ()) -> None:
    signal.setitimer(signal.ITIMER_REAL, 0.0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, DEFERRED)
    if init is not None:
        init(*init_args)


def _stop(pool: ProcessPoolExecutor) -> None:
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(1.0)
            if p.is_alive():
                p.kill()
                p.join(1.0)


@contextlib.contextmanager
def _spawning() -> Iterator[None]:
    """A worker forked here starts with SIGINT/SIGTERM blocked until its initializer has set them, and
    with the parent's objects frozen (gc.freeze, as the gc docs advise before a fork): a worker's
    collections then neither walk the inherited heap nor, by touching it, copy its pages."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, DEFERRED)
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def pool_map(fn: Callable[[T], R], work: Iterable[T], jobs: int, ordered: bool = True,
             initializer: Callable[..., None] | None = None, initargs: tuple = ()) -> Iterator[R]:
    """`fn` over `work` on `jobs` processes: results in order (or as they complete, unordered as
    (index, result)). `initializer(*initargs)` runs once in each worker (what every task shares goes
    there once, not into every task). Interrupting the consumer stops the pool at once."""
    items = list(work)
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker, initargs=(initializer, initargs))
    try:
        with _spawning():
            futures = [pool.submit(fn, w) for w in items]
        if ordered:
            for f in futures:
                yield f.result()
        else:
            index = {f: i for i, f in enumerate(futures)}
            for f in as_completed(futures):
                yield index[f], f.result()  # type: ignore[misc]
    except BaseException:
        with signals_deferred():  # the repeated interruption must not cut the cleanup short
            _stop(pool)
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        # A consumer that stops early (GeneratorExit) still must not leave workers behind.
        if getattr(pool, "_processes", None):
            with signals_deferred():
                _stop(pool)
