"""Executors for band chunks: in-process threads, or Dask (in-process or a real cluster).

A band is cut into chunks fixed by the band (:func:`probing.nufft.band_chunks`); an executor
runs them and yields each :class:`~probing.nufft.ChunkScan` as it completes.  Results are
identical whichever executor runs them (the chunks, their anchors and their order of
assembly do not depend on it).

* :class:`ThreadExecutor` — the default: ``workers`` threads in this process (finufft and
  numpy release the GIL), one finufft plan per chunk with ``nthreads=1``.  No start-up cost.
* :class:`DaskExecutor` — ``scheduler="local"`` starts an in-process ``LocalCluster``
  (threads); ``scheduler="tcp://HOST:PORT"`` uses an existing cluster, so a user who
  outgrows one machine adds ``dask worker`` processes and changes nothing else.  The band
  (with its timestamps) is scattered once per band, not once per chunk.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait

from fluxprobe.errors import Cancelled, InputError

from .nufft import NufftSettings, scan_chunk
from .plan import Band
from .subbands import ChunkScan

__all__ = ["ThreadExecutor", "DaskExecutor", "make_executor"]

log = logging.getLogger(__name__)


def _chunk_task(band: Band, settings: NufftSettings, s0: int, s1: int) -> ChunkScan:
    return scan_chunk(band, settings, s0, s1)


class ThreadExecutor:
    """Run chunks on a thread pool in this process."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))

    def describe(self) -> dict:
        return {"executor": "threads", "workers": self.workers}

    def run_chunks(
        self,
        band: Band,
        settings: NufftSettings,
        chunks: list[tuple[int, int]],
        *,
        should_stop: Callable[[], bool] | None = None,
    ) -> Iterator[ChunkScan]:
        if self.workers == 1 or len(chunks) == 1:
            for s0, s1 in chunks:
                if should_stop is not None and should_stop():
                    raise Cancelled("scan cancelled")
                yield _chunk_task(band, settings, s0, s1)
            return
        pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="fluxprobe-scan")
        pending: set[Future[ChunkScan]] = set()
        todo = list(chunks)
        try:
            while todo or pending:
                while todo and len(pending) < 2 * self.workers:
                    s0, s1 = todo.pop(0)
                    pending.add(pool.submit(_chunk_task, band, settings, s0, s1))
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
                if should_stop is not None and should_stop():
                    raise Cancelled("scan cancelled")
        finally:
            for fut in pending:
                fut.cancel()
            pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        pass


def loopback_cluster_kwargs(*, processes: bool) -> dict:
    """Keyword arguments that keep a Dask ``LocalCluster`` on the loopback interface.

    ``dashboard_address=None`` does not switch Dask's HTTP servers off: the scheduler still
    listens on 0.0.0.0:8787 and every worker on 0.0.0.0 (status pages without any
    authentication). Here they listen on 127.0.0.1 at free ports, like the comms: in-process
    clusters use ``inproc://``, process clusters ``tcp://127.0.0.1``.
    """
    kw = {"processes": processes, "dashboard_address": "127.0.0.1:0"}
    if processes:
        kw["host"] = "127.0.0.1"  # scheduler, nannies and workers (their HTTP servers too)
    else:
        kw["worker_dashboard_address"] = "127.0.0.1:0"
    return kw


class DaskExecutor:
    """Run chunks on Dask: ``scheduler`` is ``"local"`` or a ``tcp://HOST:PORT`` address.

    ``"local"`` starts an in-process LocalCluster: one worker with ``workers`` threads, or
    with ``processes=True`` that many single-threaded worker processes."""

    def __init__(
        self,
        scheduler: str = "local",
        *,
        workers: int | None = None,
        timeout_s: float = 30.0,
        processes: bool = False,
    ) -> None:
        try:
            from distributed import Client, LocalCluster  # deferred: optional (distributed)
        except ImportError as exc:  # pragma: no cover - dependency declared in pyproject
            msg = f"Dask is not installed ({exc}); pip install 'dask[distributed]'"
            raise InputError(msg) from None
        self.scheduler = scheduler
        self._cluster = None
        try:
            if scheduler == "local":
                n = max(1, int(workers or os.cpu_count() or 1))
                if processes:  # n single-threaded worker processes (compared by the bench)
                    self._cluster = LocalCluster(
                        n_workers=n,
                        threads_per_worker=1,
                        silence_logs=logging.ERROR,
                        **loopback_cluster_kwargs(processes=True),
                    )
                else:
                    self._cluster = LocalCluster(
                        n_workers=1,
                        threads_per_worker=n,
                        silence_logs=logging.ERROR,
                        **loopback_cluster_kwargs(processes=False),
                    )
                self.client = Client(self._cluster)
            else:
                self.client = Client(scheduler, timeout=timeout_s)
        except OSError as exc:
            raise InputError(f"cannot connect to the Dask scheduler {scheduler!r}: {exc}") from None

    def describe(self) -> dict:
        info = self.client.scheduler_info()
        workers = info.get("workers", {})
        return {
            "executor": "dask",
            "scheduler": self.scheduler if self.scheduler == "local" else str(self.scheduler),
            "workers": len(workers),
            "threads": int(sum(w.get("nthreads", 0) for w in workers.values())),
        }

    def run_chunks(
        self,
        band: Band,
        settings: NufftSettings,
        chunks: list[tuple[int, int]],
        *,
        should_stop: Callable[[], bool] | None = None,
    ) -> Iterator[ChunkScan]:
        from distributed import as_completed  # deferred: heavy (Dask distributed)

        band_f = self.client.scatter(band, broadcast=True, hash=False)
        futures = [
            self.client.submit(_chunk_task, band_f, settings, s0, s1, pure=False)
            for s0, s1 in chunks
        ]
        try:
            for fut in as_completed(futures):
                if should_stop is not None and should_stop():
                    raise Cancelled("scan cancelled")
                yield fut.result()
        finally:
            self.client.cancel(futures)
            del band_f

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


#: what :func:`make_executor` gives: the engine's chunks run on either the same way
Executor = ThreadExecutor | DaskExecutor


def make_executor(scheduler: str | None = None, *, workers: int | None = None) -> Executor:
    """``None``/``"threads"`` → :class:`ThreadExecutor`; ``"local"`` or an address →
    :class:`DaskExecutor`."""
    if scheduler in (None, "", "threads"):
        return ThreadExecutor(workers)
    if scheduler != "local" and "://" not in scheduler:
        raise InputError(
            f"--scheduler must be 'threads', 'local' or an address like tcp://HOST:PORT, "
            f"got {scheduler!r}"
        )
    return DaskExecutor(scheduler, workers=workers)
