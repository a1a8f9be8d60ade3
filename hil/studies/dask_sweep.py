"""The robustness sweep on a Dask cluster (`ddtrack sweep --dask ADDRESS | local[:N]`).

The same chunks and the same per-run seeding as the process pool (sweep.py hands in its plan and chunk
function), so
the result equals the local sweep run for run. Each chunk is one Dask task carrying everything it
needs (the frozen design, the spec, its (controller, run) pairs): a worker needs ddtrack installed
but no design step and no shared files. Progress follows the futures as they complete. A worker that
dies takes its running chunks with it; the scheduler runs them again elsewhere (`retries` covers
chunks that raised), and the sweep keeps the first result of each run, so none is counted twice.

    ddtrack sweep --dask local:2             a LocalCluster of 2 worker processes on 127.0.0.1
    ddtrack sweep --dask tcp://host:8786     an existing `dask scheduler` with `dask worker`s
"""
from __future__ import annotations

import logging
import re
import uuid
from typing import Callable

from ddtrack.codegen.errors import ParamError

RETRIES = 3  # a chunk that raised (e.g. its worker's memory ran out) is tried again up to this often
_LOCAL = re.compile(r"^local(?::(\d+))?$")


def parse(address: str) -> tuple[str, int | None]:
    """('local', N or None) or ('remote', None); bad text -> ParamError naming --dask."""
    m = _LOCAL.match(address.strip())
    if m:
        n = int(m.group(1)) if m.group(1) else None
        if n is not None and not 1 <= n <= 256:
            raise ParamError("--dask", address, "local:N needs 1 <= N <= 256 worker processes")
        return "local", n
    if re.match(r"^(tcp|tls|inproc|ucx)://\S+$", address.strip()) or re.match(r"^[\w.\-]+:\d+$", address.strip()):
        return "remote", None
    raise ParamError("--dask", address, "must be 'local', 'local:N' or a scheduler address such as tcp://host:8786")


def client_for(address: str):
    """(client, cluster or None) for `address`; the caller closes both."""
    kind, n = parse(address)
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ParamError("--dask", address, "needs dask's 'distributed' (pip install 'ddtrack[dask]')") from None
    if kind == "local":
        import os

        cluster = LocalCluster(n_workers=n or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR)
        return Client(cluster), cluster
    try:
        return Client(address, timeout="10s"), None
    except (OSError, TimeoutError) as exc:
        raise ParamError("--dask", address, f"no Dask scheduler answers there ({exc})") from None


def run(address: str, fn: Callable, plan: Callable[[int], list], take: Callable[[int, int, object], None]) -> tuple[int, str]:
    """Run `fn(chunk)` for every chunk of `plan(worker_threads)` on the cluster; hand each result to
    `take(i, n_chunks, result)` in the order they finish; returns (worker threads, backend label)."""
    from distributed import as_completed

    client, cluster = client_for(address)
    try:
        threads = max(1, sum(client.nthreads().values()))
        work = plan(threads)  # chunking by the cluster's size, not by this machine's
        tag = uuid.uuid4().hex[:8]
        futures = [client.submit(fn, w, key=f"ddtrack-sweep-{tag}-{n}", pure=False, retries=RETRIES)
                   for n, w in enumerate(work)]
        for n, fut in enumerate(as_completed(futures), 1):
            take(n, len(work), fut.result())
        return threads, f"dask {address} ({threads} worker thread{'s' if threads != 1 else ''})"
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
