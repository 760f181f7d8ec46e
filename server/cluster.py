"""The daemon's Dask cluster: which one (in-process, an external scheduler, a dask-jobqueue
batch cluster), how it is reached (loopback, or TLS off the host), and which workers may
run jobs (the same fluxprobe and libraries as the daemon, checked when they connect).

Settings (:class:`~fluxprobe.server.settings.Settings`), checked at start-up by
:func:`check_cluster_settings`:

* none of the below: an in-process ``LocalCluster`` on loopback (the single-machine
  default, unchanged);
* ``dask_scheduler_address``: ``tcp://`` on loopback, ``tls://`` anywhere (with
  ``dask_tls_*``: :func:`security`), or ``tcp://`` off loopback only with
  ``dask_allow_plaintext`` (a private network, e.g. compose's);
* ``dask_jobqueue``: ``{"kind": "slurm", "jobs": N, ...}``, the other keys passed to the
  cluster class (``SLURMCluster``, ``PBSCluster``, ``SGECluster``, ``LSFCluster``);
* an external cluster needs ``job_store_url``: its workers share nothing with the daemon
  but the network and that store (:mod:`server.jobstore`).

:class:`WorkerGate` refuses a worker whose versions differ from the daemon's (fluxprobe
and :data:`CHECKED_PACKAGES`): it logs one line naming the worker and the difference and
retires it, so it runs no job.
"""

from __future__ import annotations

import ipaddress
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol
from urllib.parse import urlsplit

from fluxprobe.probing.parallel import loopback_cluster_kwargs
from fluxprobe.storage.remote import SECRET_OPTION_WORDS

if TYPE_CHECKING:
    from distributed import Client
    from distributed.deploy.cluster import Cluster
    from distributed.security import Security

__all__ = ["check_cluster_settings", "security", "connect", "jobqueue_cluster", "WorkerGate"]
__all__ += ["CHECKED_PACKAGES", "JOBQUEUE_KINDS"]

log = logging.getLogger(__name__)

#: packages whose versions a worker must share with the daemon (the same wheel and lock)
CHECKED_PACKAGES = ("fluxprobe", "dask", "distributed", "numpy", "zarr", "finufft")
JOBQUEUE_KINDS = {
    "slurm": "SLURMCluster",
    "pbs": "PBSCluster",
    "sge": "SGECluster",
    "lsf": "LSFCluster",
}


class ClusterSettings(Protocol):
    """The fields of :class:`server.settings.Settings` this module reads (a protocol:
    settings imports this module)."""

    @property
    def data_dir(self) -> Path: ...
    @property
    def dask_scheduler_address(self) -> str | None: ...
    @property
    def dask_jobqueue(self) -> dict[str, Any] | None: ...
    @property
    def dask_tls_ca_file(self) -> Path | None: ...
    @property
    def dask_tls_cert_file(self) -> Path | None: ...
    @property
    def dask_tls_key_file(self) -> Path | None: ...
    @property
    def dask_allow_plaintext(self) -> bool: ...
    @property
    def dask_processes(self) -> bool: ...
    @property
    def dask_workers(self) -> int: ...
    @property
    def dask_threads_per_worker(self) -> int: ...
    @property
    def job_store_url(self) -> str | None: ...
    @property
    def job_store_options(self) -> dict[str, Any]: ...


def _loopback(host: str) -> bool:
    if host in ("localhost", ""):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_cluster_settings(s: ClusterSettings) -> None:
    """Raise ValueError (one line) for cluster settings that cannot work or would put
    cluster traffic on the network in clear text."""
    if s.dask_scheduler_address and s.dask_jobqueue:
        raise ValueError("give dask_scheduler_address or dask_jobqueue, not both")
    tls_files = [s.dask_tls_ca_file, s.dask_tls_cert_file, s.dask_tls_key_file]
    if any(tls_files) and not all(tls_files):
        raise ValueError("dask_tls_ca_file, dask_tls_cert_file and dask_tls_key_file go together")
    for p in tls_files:
        if p is not None and not p.is_file():
            raise ValueError(f"dask TLS: {p} is not a readable file")
    addr = s.dask_scheduler_address
    if addr:
        u = urlsplit(addr if "://" in addr else f"tcp://{addr}")
        if u.scheme not in ("tcp", "tls"):
            raise ValueError(f"dask_scheduler_address {addr}: use tcp:// or tls://")
        if u.scheme == "tls" and not all(tls_files):
            raise ValueError(f"dask_scheduler_address {addr} is tls://: give dask_tls_* files")
        if u.scheme == "tcp" and not _loopback(u.hostname or "") and not s.dask_allow_plaintext:
            raise ValueError(
                f"dask_scheduler_address {addr} leaves this host in clear text: use tls:// "
                "with dask_tls_* (docs/deploy.md), or set dask_allow_plaintext on a private "
                "network"
            )
    if s.dask_jobqueue is not None:
        kind = s.dask_jobqueue.get("kind")
        if kind not in JOBQUEUE_KINDS:
            raise ValueError(
                f"dask_jobqueue kind {kind!r}: one of {', '.join(sorted(JOBQUEUE_KINDS))}"
            )
    if (addr or s.dask_jobqueue) and not s.job_store_url:
        raise ValueError(
            "an external Dask cluster needs job_store_url (s3://bucket/prefix, or file:// on "
            "a filesystem every worker mounts): its workers do not see the data dir"
        )
    if s.job_store_url:
        u = urlsplit(s.job_store_url)
        if not u.scheme or "@" in u.netloc:
            raise ValueError(
                "job_store_url must be a URL (s3://bucket/prefix, file:///dir) without "
                "credentials in it (they come from the environment)"
            )

    def secret_keys(d: dict[str, Any], where: str = "") -> Iterator[str]:
        for k, v in d.items():
            if any(w in str(k).lower() for w in SECRET_OPTION_WORDS):
                yield f"{where}{k}"
            if isinstance(v, dict):
                yield from secret_keys(v, f"{where}{k}.")

    bad = list(secret_keys(s.job_store_options))
    if bad:
        raise ValueError(
            f"job_store_options {', '.join(bad)}: credentials come from the environment "
            "(e.g. AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY), never from settings"
        )


def security(s: ClusterSettings) -> Security | None:
    """The :class:`distributed.security.Security` of the settings' TLS files, or None."""
    if not s.dask_tls_ca_file:
        return None
    from distributed.security import Security  # deferred: heavy (Dask distributed)

    return Security(
        tls_ca_file=str(s.dask_tls_ca_file),
        tls_client_cert=str(s.dask_tls_cert_file),
        tls_client_key=str(s.dask_tls_key_file),
        require_encryption=True,
    )


def jobqueue_cluster(s: ClusterSettings, **kwargs: Any) -> Cluster:
    """The dask-jobqueue cluster object ``dask_jobqueue`` describes (not scaled yet).

    ``kind`` picks the class, ``jobs`` is read by :func:`connect` (``cluster.scale``), the
    other keys are the class's own arguments (``cores``, ``memory``, ``queue``,
    ``walltime``, ``account``, ``job_extra_directives``, ``job_script_prologue``,
    ``scheduler_options``, ``worker_extra_args``, …).  TLS from ``dask_tls_*``.
    """
    try:
        import dask_jobqueue  # deferred: optional (dask_jobqueue)
    except ImportError:
        raise ValueError(
            "dask_jobqueue is set but dask-jobqueue is not installed "
            "(pip install 'fluxprobe[cluster]')"
        ) from None
    assert s.dask_jobqueue is not None  # connect calls this only when it is set
    opts = {k: v for k, v in s.dask_jobqueue.items() if k not in ("kind", "jobs")}
    sec = security(s)
    if sec is not None:
        opts.setdefault("security", sec)
        opts.setdefault("protocol", "tls://")
    cls = getattr(dask_jobqueue, JOBQUEUE_KINDS[s.dask_jobqueue["kind"]])
    return cls(**opts, **kwargs)


async def connect(s: ClusterSettings) -> tuple[Client, Cluster | None]:
    """``(client, cluster)``: an asynchronous Client of the settings' cluster; ``cluster``
    is the one this process owns (None for an external scheduler)."""
    from distributed import Client, LocalCluster  # deferred: heavy (Dask distributed)

    if s.dask_scheduler_address:
        client = await Client(s.dask_scheduler_address, asynchronous=True, security=security(s))
        return client, None
    if s.dask_jobqueue:
        cluster = await jobqueue_cluster(s, asynchronous=True)
        cluster.scale(jobs=int(s.dask_jobqueue.get("jobs", 1)))
        return await Client(cluster, asynchronous=True, security=security(s)), cluster

    cluster = await LocalCluster(
        n_workers=s.dask_workers,
        threads_per_worker=s.dask_threads_per_worker,
        asynchronous=True,
        local_directory=str(s.data_dir / "dask-scratch"),
        **loopback_cluster_kwargs(processes=s.dask_processes),
    )
    return await Client(cluster, asynchronous=True), cluster


def version_problems(mine: dict, theirs: dict) -> list[str]:
    """``name here X, there Y`` for each checked package whose versions differ."""
    out = []
    for pkg in ("python", *CHECKED_PACKAGES):
        a, b = mine.get(pkg), theirs.get(pkg)
        if pkg == "python":  # the minor version decides pickles and wheels
            a, b = (".".join(str(v).split(".")[:2]) if v else v for v in (a, b))
        if a != b:
            out.append(f"{pkg} {b or 'missing'} there, {a or 'missing'} here")
    return out


class WorkerGate:
    """Refuses workers whose versions differ from the daemon's (checked as they join)."""

    def __init__(self, client: Client) -> None:
        from distributed.versions import get_versions  # deferred: heavy (Dask distributed)

        self.client = client
        self.mine = get_versions(CHECKED_PACKAGES)["packages"]
        self.known: set[str] = set()
        self.refused: dict[str, str] = {}

    async def workers(self) -> set[str]:
        assert self.client.scheduler is not None  # a started client's
        info = await self.client.scheduler.identity(n_workers=-1)
        return set(info.get("workers", {}))

    async def check(self) -> set[str]:
        """Check the workers that joined since the last call; the accepted ones now."""
        current = await self.workers()
        new = current - self.known - set(self.refused)
        if new:
            assert self.client.scheduler is not None  # a started client's
            replies = await self.client.scheduler.broadcast(
                msg={"op": "versions", "packages": list(CHECKED_PACKAGES)},
                workers=sorted(new),
                on_error="return",
            )
            bad = []
            for w in sorted(new):
                r = replies.get(w)
                theirs = r.get("packages", {}) if isinstance(r, dict) else {}
                problems = version_problems(self.mine, theirs) if theirs else ["no answer"]
                if problems:
                    line = (
                        f"refused Dask worker {w}: {'; '.join(problems)} (run the daemon's "
                        "fluxprobe wheel or image on every worker: docs/deploy.md)"
                    )
                    log.error("%s", line)
                    self.refused[w] = line
                    bad.append(w)
                else:
                    self.known.add(w)
            if bad:
                try:
                    await self.client.retire_workers(workers=bad, close_workers=True)
                except Exception as exc:  # the worker may already be gone
                    log.warning("retiring refused worker(s) %s: %s", bad, exc)
        self.known &= current
        return current & self.known

    async def check_scheduler(self) -> None:
        """Raise RuntimeError (one line) when the scheduler's versions differ (it unpickles
        the jobs' tasks, so it runs the same wheel too)."""
        assert self.client.scheduler is not None  # a started client's
        theirs = (await self.client.scheduler.versions(packages=list(CHECKED_PACKAGES)))["packages"]
        problems = version_problems(self.mine, theirs)
        if problems:
            raise RuntimeError(
                f"the Dask scheduler differs from the daemon: {'; '.join(problems)} "
                "(run the daemon's fluxprobe wheel or image there: docs/deploy.md)"
            )
