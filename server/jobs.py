"""The shared job queue: persisted in SQLite, fair between users, executed on Dask.

Order.  The next job is chosen round-robin across users — the user served longest ago
(never served first; ties: the user whose oldest job is oldest) — and within that user by
``priority`` (higher first), then age.  So one user's hundred jobs do not starve another
user's one: :func:`fair_order` projects the whole order for ``GET /queue``.

Persistence.  Jobs are rows in ``jobs``; a job that was running when the daemon stopped
is queued again at start-up (its partial work is discarded), so a restart loses no queued
or finished job.  Results are a results store (``storage.write_results``, with
provenance) plus the RESULT.json-form answer in ``<data_dir>/results``.

Execution.  :class:`JobRunner` submits :func:`server.tasks.run_probe_job` (and the image
and render tasks) to a Dask cluster (:mod:`server.cluster`: an in-process ``LocalCluster``
by default, started with the first job, so a daemon that runs none never imports Dask; an
external scheduler or a dask-jobqueue cluster, connected and checked at start-up) and
awaits it without blocking the event loop.  Inputs and results go where
:mod:`server.jobstore` says (the data dir, or an object store the workers share).
Progress and cancel go through the scheduler: a distributed ``Variable`` the task sets,
an ``Event`` the daemon sets (:mod:`server.tasks`); the daemon stops waiting
``cancel_grace_s`` after a cancel.

Lost workers.  A worker that dies mid-job makes the scheduler run the job again on
another worker (up to ``distributed.scheduler.allowed-failures`` deaths, then the job
fails with ``KilledWorker``); with no worker left for ``dask_no_worker_timeout_s`` the job
fails (``WorkerLost``).  Only the attempt whose future returned is served.

Kinds.  Each job kind (probe, image, render) is one entry of :data:`server.jobkinds.KINDS`:
its estimate, its task and what its results serve; the queue and the runner reach a kind
through it only, with the job's typed model (:mod:`fluxprobe.contract_jobs`).

Limits.  A kind's estimate sizes a request before it is queued; more than
``max_frequencies`` or ``max_runtime_s`` is refused with 422 and the estimate.
"""

from __future__ import annotations

import asyncio
import heapq
import json
import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING

from fluxprobe import __version__
from fluxprobe.contract import JobPublic
from fluxprobe.contract_jobs import JobSpec
from fluxprobe.errors import (
    Cancelled,
    Conflict,
    NotFound,
    PermissionDenied,
)

from .auth import User
from .cluster import WorkerGate, connect
from .jobstore import JobStore

if TYPE_CHECKING:
    from distributed import Client as DaskClient
    from distributed import Event, Variable
    from distributed.deploy.cluster import Cluster

    from .cluster import WorkerGate
    from .ws import Hub
from .datasets import Datasets
from .db import Database, loads, new_id, utc_now
from .jobkinds import kind_of, stored_job
from .settings import Settings

__all__ = ["JobQueue", "JobRunner", "fair_order", "fair_next"]

log = logging.getLogger(__name__)

FINAL = ("done", "failed", "cancelled")

# a render's (first) image job, from its stored model (RenderJob, RgbRenderJob)
_SOURCE = (
    "COALESCE(json_extract(params_json, '$.image_job_id'), "
    "json_extract(params_json, '$.rgb_image_job_ids[0]')) AS source_job_id"
)
# the columns of a job that a listing shows (JobQueue.public) and orders (fair_order)
_LISTED = (
    "id, kind, state, progress, user, user_id, priority, seq, dataset_id, created_utc, "
    "started_utc, finished_utc, error, result_store, estimate_json, " + _SOURCE
)


def fair_order(queued: list[dict], last_served: dict[str, int]) -> list[dict]:
    """Project the execution order of ``queued`` jobs (rows with user_id, priority, seq).

    ``last_served`` maps a user id to the start counter of that user's latest job.  Each
    step serves the user served longest ago (never served first; ties: the user whose
    oldest remaining job is oldest), that user's job of highest priority, then oldest.
    O(n log n) for n jobs: a heap of users keyed by (last served, oldest remaining seq),
    the oldest remaining seq of each user's list precomputed as suffix minima.
    """
    per_user: dict[str, list[dict]] = {}
    for j in sorted(queued, key=lambda j: (-j["priority"], j["seq"])):
        per_user.setdefault(j["user_id"], []).append(j)
    oldest_left: dict[str, list[int]] = {}  # [i]: the smallest seq of the user's jobs i..
    for u, jobs in per_user.items():
        m, suffix = None, [0] * len(jobs)
        for i in range(len(jobs) - 1, -1, -1):
            m = jobs[i]["seq"] if m is None else min(m, jobs[i]["seq"])
            suffix[i] = m
        oldest_left[u] = suffix
    counter = max(last_served.values(), default=0)
    heap = [(last_served.get(u, -1), oldest_left[u][0], u, 0) for u in per_user]
    heapq.heapify(heap)
    order = []
    while heap:
        _, _, u, i = heapq.heappop(heap)
        order.append(per_user[u][i])
        counter += 1
        if i + 1 < len(per_user[u]):
            heapq.heappush(heap, (counter, oldest_left[u][i + 1], u, i + 1))
    return order


def fair_next(queued: list[dict], last_served: dict[str, int]) -> dict | None:
    """The first job of :func:`fair_order` (O(n)): the user served longest ago (ties: the
    oldest job), that user's job of highest priority, then oldest."""
    oldest: dict[str, int] = {}
    best: dict[str, dict] = {}
    for j in queued:
        u = j["user_id"]
        if u not in oldest or j["seq"] < oldest[u]:
            oldest[u] = j["seq"]
        b = best.get(u)
        if b is None or (-j["priority"], j["seq"]) < (-b["priority"], b["seq"]):
            best[u] = j
    if not best:
        return None
    u = min(best, key=lambda u: (last_served.get(u, -1), oldest[u]))
    return best[u]


class JobQueue:
    """Jobs in the database: create, order, cancel, describe."""

    def __init__(self, db: Database, datasets: Datasets, settings: Settings) -> None:
        self.db = db
        self.datasets = datasets
        self.settings = settings
        self.results_dir = settings.data_dir / "results"
        self.results_dir.mkdir(parents=True, exist_ok=True)

    def recover(self) -> int:
        """Queue again the jobs that were running when the daemon stopped."""
        return self.db.execute(
            "UPDATE jobs SET state = 'queued', progress = 0, "
            "started_utc = NULL WHERE state = 'running'"
        )

    def estimate(self, job: JobSpec) -> tuple[dict, str]:
        """The estimate of a job of any kind (422 when it does not fit its inputs or is
        over the limits) and the dataset it is filed under (a render's: its image job's)."""
        return kind_of(job).estimate(self, job)

    def create(self, user: User, job: JobSpec) -> dict:
        est, dataset_id = self.estimate(job)
        job_id = new_id("job")
        row = {
            "id": job_id,
            "kind": job.kind,
            "state": "queued",
            "user": user.name,
            "user_id": user.id,
            "priority": job.priority,
            "dataset_id": dataset_id,
            "params_json": job.model_dump_json(),
            "estimate_json": json.dumps(est),
            "seq": self.db.next_seq("jobs"),
            "created_utc": utc_now(),
        }
        self.db.execute(
            "INSERT INTO jobs(id, kind, state, user, user_id, priority, dataset_id, "
            "params_json, estimate_json, seq, created_utc) VALUES (:id, :kind, "
            ":state, :user, :user_id, :priority, :dataset_id, :params_json, "
            ":estimate_json, :seq, :created_utc)",
            row,
        )
        return self.row(job_id)

    def row(self, job_id: str) -> dict:
        r = self.db.one(f"SELECT *, {_SOURCE} FROM jobs WHERE id = ?", (job_id,))
        if r is None:
            raise NotFound(f"no job {job_id!r}")
        return r

    def _last_served(self) -> dict[str, int]:
        rows = self.db.all(
            "SELECT user_id, MAX(start_seq) AS s FROM jobs "
            "WHERE start_seq IS NOT NULL GROUP BY user_id"
        )
        return {r["user_id"]: int(r["s"]) for r in rows}

    def listing_json(self) -> bytes:
        """The body of ``GET /queue`` (:class:`~fluxprobe.contract.QueuePublic`) as JSON.

        Linear in the jobs, and serialized one job at a time (each a short call into
        pydantic-core), so a long queue never holds the GIL — and with it the event
        loop — for more than one job's worth.
        """

        def dump(rows: list[dict]) -> bytes:
            return b",".join(
                JobPublic.model_validate(self.public(r)).model_dump_json().encode() for r in rows
            )

        running = self.db.all(
            f"SELECT {_LISTED} FROM jobs WHERE state = 'running' ORDER BY start_seq"
        )
        queued = fair_order(
            self.db.all(f"SELECT {_LISTED} FROM jobs WHERE state = 'queued'"), self._last_served()
        )
        paused = b"true" if self.paused else b"false"
        return b'{"paused":%s,"running":[%s],"queued":[%s]}' % (paused, dump(running), dump(queued))

    def next(self) -> dict | None:
        """The job that starts next (O(n) in the queued jobs; on the event loop)."""
        head = fair_next(
            self.db.all("SELECT id, user_id, priority, seq FROM jobs WHERE state = 'queued'"),
            self._last_served(),
        )
        return None if head is None else self.row(head["id"])

    def mark_started(self, job_id: str) -> None:
        seq = int(self.db.get_meta("start_seq", 0)) + 1
        self.db.set_meta("start_seq", seq)
        self.db.execute(
            "UPDATE jobs SET state = 'running', started_utc = ?, start_seq = ?, "
            "progress = 0 WHERE id = ?",
            (utc_now(), seq, job_id),
        )

    def finish(
        self, job_id: str, state: str, *, error: str | None = None, result_store: str | None = None
    ) -> None:
        self.db.execute(
            "UPDATE jobs SET state = ?, error = ?, result_store = ?, "
            "finished_utc = ?, progress = CASE WHEN ? = 'done' THEN 1 ELSE "
            "progress END WHERE id = ?",
            (state, error, result_store, utc_now(), state, job_id),
        )

    def set_progress(self, job_id: str, progress: float) -> None:
        self.db.execute(
            "UPDATE jobs SET progress = ? WHERE id = ? AND state = 'running'",
            (float(progress), job_id),
        )

    def cancel_queued(self, r: dict, user: User) -> bool:
        if r["user_id"] != user.id and user.role != "admin":
            raise PermissionDenied(f"job {r['id']} belongs to {r['user']!r}")
        if r["state"] in FINAL:
            raise Conflict(f"job {r['id']} is already {r['state']}")
        n = self.db.execute(
            "UPDATE jobs SET state = 'cancelled', finished_utc = ? "
            "WHERE id = ? AND state = 'queued'",
            (utc_now(), r["id"]),
        )
        return n > 0

    def busy_datasets(self) -> set[str]:
        return {
            r["dataset_id"]
            for r in self.db.all("SELECT dataset_id FROM jobs WHERE state IN ('queued', 'running')")
        }

    def public(self, r: dict, *, with_result: bool = False) -> dict:
        out = {
            k: r[k]
            for k in (
                "id",
                "kind",
                "state",
                "progress",
                "user",
                "priority",
                "dataset_id",
                "created_utc",
                "started_utc",
                "finished_utc",
                "error",
                "result_store",
            )
        }
        out["estimate"] = loads(r["estimate_json"])
        out["source_job_id"] = r.get("source_job_id")  # every row query selects _SOURCE
        if r["result_store"]:
            out["result_store"] = Path(r["result_store"]).name
        if with_result and r["state"] == "done":
            js = self.results_dir / f"{r['id']}.json"
            try:
                out["result"] = json.loads(js.read_text())
            except (OSError, ValueError):
                out["result"] = None
        return out

    def history(self, limit: int) -> list[dict]:
        rows = self.db.all(
            f"SELECT *, {_SOURCE} FROM jobs WHERE state IN ('done', 'failed', 'cancelled') "
            "ORDER BY finished_utc DESC LIMIT ?",
            (int(limit),),
        )
        return [self.public(r) for r in rows]

    @property
    def paused(self) -> bool:
        return bool(self.db.get_meta("queue_paused", False))

    def set_paused(self, paused: bool) -> None:
        self.db.set_meta("queue_paused", bool(paused))


class JobRunner:
    """Takes jobs from the queue in fair order and runs them on Dask."""

    def __init__(self, queue: JobQueue, settings: Settings, hub: Hub) -> None:
        self.queue = queue
        self.settings = settings
        self.hub = hub
        self.store = JobStore(settings, queue.results_dir)
        self.client: DaskClient | None = None
        self.cluster: Cluster | None = None
        self.gate: WorkerGate | None = None
        self.running: dict[str, asyncio.Task] = {}
        self._cancel_requested: set[str] = set()
        self._wake = asyncio.Event()
        self._task: asyncio.Task | None = None
        self._no_worker_since: float | None = None
        self._connecting = asyncio.Lock()

    async def start(self) -> None:
        if self.settings.external_cluster:  # checked now: a mismatched scheduler stops it
            self.gate = gate = WorkerGate(await self._connect())
            await gate.check_scheduler()
            await gate.check()
        n = self.queue.recover()
        if n:
            log.info("%d interrupted job(s) queued again", n)
        self._task = asyncio.create_task(self._loop(), name="jobs")

    async def _connect(self) -> DaskClient:
        """The Dask client; the in-process LocalCluster starts on the first call (the first
        job), ~1.4 s of CPU time for Dask's imports that an idle daemon does not spend."""
        async with self._connecting:
            if self.client is None:
                self.client, self.cluster = await connect(self.settings)
        return self.client

    async def _connect_for(self, job_id: str) -> DaskClient | None:
        """The Dask client for a job; None when the cluster did not start (the job failed,
        saying why)."""
        try:
            return await self._connect()
        except Exception as exc:
            error = f"the Dask cluster did not start: {type(exc).__name__}: {exc}"
            log.error("job %s: %s", job_id, error)
            self.queue.finish(job_id, "failed", error=error.splitlines()[0])
            self.running.pop(job_id, None)
            self._publish(job_id)
            return None

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
        for t in list(self.running.values()):
            t.cancel()
        await asyncio.gather(
            *(t for t in [self._task, *self.running.values()] if t), return_exceptions=True
        )
        self.queue.recover()  # running → queued: they run again after a restart
        if self.client is not None:
            await self.client.close()
        if self.cluster is not None:
            await self.cluster.close()

    def wake(self) -> None:
        self._wake.set()

    async def cancel(self, job_id: str, user: User) -> dict:
        r = self.queue.row(job_id)
        if r["state"] == "running":
            if r["user_id"] != user.id and user.role != "admin":
                raise PermissionDenied(f"job {job_id} belongs to {r['user']!r}")
            self._cancel_requested.add(job_id)

            try:
                client = await self._connect()  # a running job has it (or is connecting)
                from distributed import Event  # deferred: heavy (Dask distributed)

                await Event(_signal_name(job_id, "cancel"), client=client).set()
            except Exception as exc:  # the runner stops waiting after the grace anyway
                log.warning("job %s: cannot signal the cancel to its worker: %s", job_id, exc)
        elif self.queue.cancel_queued(r, user):
            self._publish(job_id)
        return self.queue.public(self.queue.row(job_id))

    def _publish(self, job_id: str) -> None:
        r = self.queue.row(job_id)
        self.hub.publish(
            "job",
            {
                "type": "job",
                "id": job_id,
                "state": r["state"],
                "progress": r["progress"],
                "user": r["user"],
                "error": r["error"],
            },
            key=f"job:{job_id}",
        )

    async def _loop(self) -> None:
        while True:
            try:
                await asyncio.wait_for(self._wake.wait(), 1.0)
            except asyncio.TimeoutError:
                pass
            self._wake.clear()
            try:
                if self.gate is not None:
                    await self._watch_workers()
                self._dispatch()
            except Exception:  # e.g. DiskFull: the job stays queued, tried again in 1 s
                log.exception("the job queue")

    async def _watch_workers(self) -> None:
        """Refuse mismatched workers as they join; note how long no worker was there."""
        if self.gate is None:  # the runner's own cluster: every worker is ours
            return
        accepted = await self.gate.check()
        if accepted:
            self._no_worker_since = None
        elif self._no_worker_since is None:
            self._no_worker_since = time.monotonic()

    def no_worker_for_s(self) -> float:
        """Seconds the external cluster has had no accepted worker (0: it has one)."""
        if self._no_worker_since is None:
            return 0.0
        return time.monotonic() - self._no_worker_since

    def _dispatch(self) -> None:
        while not self.queue.paused and len(self.running) < self.settings.max_running_jobs:
            r = self.queue.next()
            if r is None:
                break
            self.queue.mark_started(r["id"])
            self._publish(r["id"])
            self.running[r["id"]] = asyncio.create_task(self._run(r), name=r["id"])

    def _spec(self, ds: dict, job: JobSpec) -> tuple:
        """The task function and its kind's part of the spec (blocking: a remote store
        stages the inputs; run in a thread)."""
        return kind_of(job).spec(self, ds, job)

    async def _run(self, r: dict) -> None:
        job_id = r["id"]
        waiter = fut = None
        client = await self._connect_for(job_id)
        if client is None:
            return
        from distributed import Event, Variable  # deferred: heavy (Dask distributed)

        progress = Variable(_signal_name(job_id, "progress"), client=client)
        cancel = Event(_signal_name(job_id, "cancel"), client=client)
        try:
            ds = self.queue.datasets.row(r["dataset_id"])
            job = stored_job(r["kind"], r["params_json"])
            task, kind_spec = await asyncio.to_thread(self._spec, ds, job)
            where = kind_spec.get("input", {})
            spec = {
                "kind": ds["kind"],
                **kind_spec,
                "output": self.store.output_ref(job_id),
                "signals": {"progress": progress.name, "cancel": cancel.name},
                "fluxprobe_version": __version__,
                "provenance": {
                    "job_id": job_id,
                    "user": r["user"],
                    "parameters": job.model_dump(mode="json"),
                    "input": where.get("url") or where.get("path") or ds["path"],
                    "dataset_id": ds["id"],
                    "submitted_utc": r["created_utc"],
                },
            }
            fut = client.submit(task, job_id, spec, pure=False, key=job_id)
            waiter = asyncio.ensure_future(fut)
            worker = None
            while True:
                done, _ = await asyncio.wait({waiter}, timeout=0.3)
                if done:
                    break
                try:
                    d, t, w = await progress.get(timeout=0.05)
                except Exception:
                    d = t = w = None
                if t:
                    self.queue.set_progress(job_id, min(1.0, d / t))
                    self._publish(job_id)
                if w and w != worker:
                    if worker is not None:
                        log.warning("job %s: its worker %s was lost; it runs again on %s",
                                    job_id, worker, w)  # fmt: skip
                    worker = w
                # a batch cluster's workers may wait in its queue: a job that has not
                # started there waits for them
                waits = worker is None and self.settings.dask_jobqueue is not None
                if not waits and self.no_worker_for_s() > self.settings.dask_no_worker_timeout_s:
                    await fut.cancel()
                    why = (
                        f"its worker {worker} was lost and none is left"
                        if worker
                        else "the cluster has no worker"
                    )
                    raise _NoWorker(
                        f"no Dask worker for {self.settings.dask_no_worker_timeout_s:g} s: {why}"
                    )
                if job_id in self._cancel_requested:
                    try:
                        await asyncio.wait_for(asyncio.shield(waiter), self.settings.cancel_grace_s)
                    except Exception:
                        pass
                    if not waiter.done():
                        await fut.cancel()
                        raise _GaveUp("job cancelled (stopped waiting for the worker)")
            summary = await asyncio.to_thread(self.store.install, job_id, waiter.result())
            self.queue.finish(job_id, "done", result_store=summary["result_store"])
            log.info(
                "%s job %s done: %d pixel(s) in %.2f s%s",
                r["kind"],
                job_id,
                summary["n_pixels"],
                summary["runtime_s"],
                f" on {summary['worker']}" if summary.get("worker") else "",
            )
        except asyncio.CancelledError:
            if waiter is not None:  # daemon stopping: queued again at start-up
                waiter.cancel()
                await asyncio.gather(waiter, return_exceptions=True)
            raise
        except _GaveUp:
            self.queue.finish(
                job_id,
                "cancelled",
                error=f"cancelled by the user; its worker did not stop within cancel_grace_s "
                f"({self.settings.cancel_grace_s:g} s), its result is discarded",
            )
        except Cancelled:
            self.queue.finish(job_id, "cancelled", error="cancelled by the user")
        except Exception as exc:
            if job_id in self._cancel_requested:
                self.queue.finish(job_id, "cancelled", error="cancelled by the user")
            else:
                error = _failure_line(exc)
                log.warning("job %s failed: %s", job_id, error)
                self.queue.finish(job_id, "failed", error=error)
        finally:
            self.running.pop(job_id, None)
            self._cancel_requested.discard(job_id)
        self._publish(job_id)
        self._wake.set()
        await self._clean_up(job_id, progress, cancel)

    async def _clean_up(self, job_id: str, progress: Variable, cancel: Event) -> None:
        """Forget the job's signals; delete its unserved attempts in a remote store."""
        for what in (progress.delete(), cancel.clear()):
            try:
                await what
            except Exception:
                pass
        r = self.queue.row(job_id)
        if self.store.remote and r["state"] != "done":
            try:
                await asyncio.to_thread(self.store.discard, job_id)
            except Exception as exc:
                log.warning("job %s: its attempts in the store stay: %s", job_id, exc)


class _GaveUp(Cancelled):
    """A cancelled job whose worker had not stopped within ``cancel_grace_s``."""


class _NoWorker(Exception):
    """A job whose cluster has had no worker for ``dask_no_worker_timeout_s``."""


def _signal_name(job_id: str, what: str) -> str:
    """The distributed Variable (progress) or Event (cancel) of a job."""
    return f"fluxprobe-{what}-{job_id}"


def _failure_line(exc: BaseException) -> str:
    """The one line a failed job shows."""
    from distributed import KilledWorker  # deferred: heavy (Dask distributed), a job's

    if isinstance(exc, KilledWorker):
        return (
            "KilledWorker: the Dask workers that ran it died each time "
            "(distributed.scheduler.allowed-failures); see the workers' logs"
        )
    if isinstance(exc, _NoWorker):
        return f"WorkerLost: {exc}"
    line = (str(exc).strip().splitlines() or [""])[0]
    return f"{type(exc).__name__}: {line}"
