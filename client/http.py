"""Python client of the fluxprobe daemon: :class:`Client` and :class:`AsyncClient` on httpx.

They mirror the REST API (``/api/v1``, see ``docs/server.md``) with typed results (the
wire models of :mod:`client.schemas`) and raise the project's exceptions: the server's
``error`` class name comes back as the same class (``InputError``, ``PlanError``,
``LimitExceeded`` with its ``estimate``, ``DeviceError`` ...), or by status code as an
:mod:`client.errors` class (401 :class:`AuthenticationError`, 403
:class:`PermissionDenied`, 404 :class:`NotFound`, 409 :class:`Conflict`, 413
:class:`PayloadTooLarge`)::

    from fluxprobe.client.http import Client
    with Client("http://127.0.0.1:8765", token) as c:
        acq = c.wait_acquisition(c.acquire(exposure_s=0.1).id)
        job = c.wait_job(c.submit_job(acq.dataset_id, bands=["1000:1400"]).id)
        print(job.result["components"])
        with c.watch(["scan", "job"]) as feed:     # WebSocket helper
            for msg in feed: ...

Importing this module needs httpx and pydantic only (numpy for :meth:`Client.ticks`,
websockets for :meth:`Client.watch`, imported when used).
"""

from __future__ import annotations

import asyncio
import io
import json
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, cast, overload

import httpx

import fluxprobe.errors as _perr
from fluxprobe import contract as S
from fluxprobe import errors as _cerr
from fluxprobe.contract import API_PREFIX

from ._api import _Api
from ._wire import (
    _FINAL_JOB,
    _FINAL_RUN,
    _UPLOAD_TIMEOUT,
    AsyncSender,
    Call,
    SyncSender,
    _parse,
    _upload_form,
    _ws_url,
    raise_for_error,
)
from .feed import Feed

if TYPE_CHECKING:
    import numpy as np
    from websockets.asyncio.client import ClientConnection

T = TypeVar("T")


class _Run(Protocol):
    """What :meth:`Client._wait` polls: a run or a job."""

    @property
    def id(self) -> str: ...
    @property
    def state(self) -> str: ...


R = TypeVar("R", bound=_Run)

__all__ = ["Client", "AsyncClient", "Feed", "raise_for_error", "API_PREFIX"]


class Client(_Api, SyncSender):
    """Synchronous client.

    Parameters
    ----------
    base_url : str
        The daemon, e.g. ``http://127.0.0.1:8765``.
    token : str, optional
        API token (``fluxprobe token create``); only ``health()`` works without one.
    timeout_s : float
        Per-request timeout.
    """

    def __init__(
        self,
        base_url: str,
        token: str | None = None,
        *,
        timeout_s: float = 30.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(
            base_url=self.base_url + API_PREFIX,
            headers=headers,
            timeout=timeout_s,
            transport=transport,
        )

    @overload
    def _call(self, method: str, path: str, model: None = None, **kw: Any) -> None: ...
    @overload
    def _call(self, method: str, path: str, model: type[T], **kw: Any) -> T: ...
    def _call(self, method: str, path: str, model: type[T] | None = None, **kw: Any) -> T | None:
        try:
            resp = self._http.request(method, path, **kw)
        except httpx.TransportError as exc:
            raise _cerr.ApiError(f"cannot reach {self.base_url}: {exc}", status_code=0) from None
        return _parse(model, resp)

    def _send(self, call: Call[T]) -> T:
        # a Call[None] has no model and answers None
        return cast(T, self._call(call.method, call.path, call.model, **call.kw))

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def upload_dataset(
        self,
        path: str | Path,
        *,
        resolution_s: float | str | None = None,
        exposure_s: float | None = None,
        filename: str | None = None,
    ) -> S.DatasetPublic:
        """Upload a photon file as a dataset you own (``POST /datasets``).

        Parameters
        ----------
        path : str or Path
            A PicoQuant ``.ptu``/``.pt2``/``.pt3`` file, or a ``.npy`` of integer ticks
            (streamed from disk, not read into memory).
        resolution_s : float or str, optional
            Tick length in seconds; required for ``.npy`` (a string is sent as written).
        exposure_s : float, optional
            Exposure in seconds (default: the file's, or (last tick + 1)·Q).
        filename : str, optional
            The name the daemon sees (its suffix sets the type); default the file's name.

        Raises
        ------
        PayloadTooLarge
            The file exceeds the daemon's ``max_upload_bytes`` (413).
        InputError
            The daemon's readers refused the file (422, one line).
        """
        name, fields = _upload_form(path, resolution_s, exposure_s, filename)
        with open(path, "rb") as fh:
            return self._call(
                "POST",
                "/datasets",
                S.DatasetPublic,
                files={"file": (name, fh, "application/octet-stream")},
                data=fields,
                timeout=_UPLOAD_TIMEOUT,
            )

    # helpers beyond the endpoints
    def ticks(
        self, ds_id: str, *, pixel: int | None = None, channel: int | None = None
    ) -> np.ndarray:
        """Photon ticks as ``int64[M]`` (numpy)."""
        import numpy as np  # deferred: heavy (numpy); importing the client stays light

        data = self.ticks_bytes(ds_id, format="npy", pixel=pixel, channel=channel)
        ticks: np.ndarray = np.load(io.BytesIO(data), allow_pickle=False)
        return ticks

    def _wait(
        self,
        get: Callable[[], R],
        final: tuple[str, ...],
        timeout_s: float,
        poll_s: float,
        progress: Callable[[R], object] | None,
    ) -> R:
        deadline = time.monotonic() + timeout_s
        while True:
            obj = get()
            if progress is not None:
                progress(obj)
            if obj.state in final:
                return obj
            if time.monotonic() > deadline:
                raise _perr.DeviceTimeout(f"{obj.id} still {obj.state} after {timeout_s:g} s")
            time.sleep(poll_s)

    def wait_acquisition(
        self,
        acq_id: str,
        timeout_s: float = 600,
        poll_s: float = 0.1,
        progress: Callable[[S.AcquisitionPublic], object] | None = None,
    ) -> S.AcquisitionPublic:
        return self._wait(
            partial(self.acquisition, acq_id), _FINAL_RUN, timeout_s, poll_s, progress
        )

    def wait_scan(
        self,
        scan_id: str,
        timeout_s: float = 3600,
        poll_s: float = 0.2,
        progress: Callable[[S.ScanPublic], object] | None = None,
    ) -> S.ScanPublic:
        return self._wait(
            partial(self.scan_status, scan_id), _FINAL_RUN, timeout_s, poll_s, progress
        )

    def wait_job(
        self,
        job_id: str,
        timeout_s: float = 3600,
        poll_s: float = 0.2,
        progress: Callable[[S.JobPublic], object] | None = None,
    ) -> S.JobPublic:
        return self._wait(partial(self.job, job_id), _FINAL_JOB, timeout_s, poll_s, progress)

    def watch(self, topics: list[str] | None = None, *, timeout_s: float = 10.0) -> Feed:
        """Open the WebSocket feed (a fresh ticket each time); use as a context manager."""
        from websockets.sync.client import connect  # deferred: heavy (websockets)

        ticket = self.ws_ticket().ticket
        # __enter__ works on every websockets version (>= 14 returns a connector)
        ws = connect(_ws_url(self.base_url, ticket), open_timeout=timeout_s).__enter__()
        try:
            return Feed(ws, topics)
        except BaseException:
            ws.close()
            raise


class AsyncClient(_Api, AsyncSender):
    """Asynchronous client: the same methods as :class:`Client`, awaited."""

    def __init__(
        self,
        base_url: str,
        token: str | None = None,
        *,
        timeout_s: float = 30.0,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.AsyncClient(
            base_url=self.base_url + API_PREFIX,
            headers=headers,
            timeout=timeout_s,
            transport=transport,
        )

    @overload
    async def _call(self, method: str, path: str, model: None = None, **kw: Any) -> None: ...
    @overload
    async def _call(self, method: str, path: str, model: type[T], **kw: Any) -> T: ...
    async def _call(
        self, method: str, path: str, model: type[T] | None = None, **kw: Any
    ) -> T | None:
        try:
            resp = await self._http.request(method, path, **kw)
        except httpx.TransportError as exc:
            raise _cerr.ApiError(f"cannot reach {self.base_url}: {exc}", status_code=0) from None
        return _parse(model, resp)

    async def _send(self, call: Call[T]) -> T:
        # a Call[None] has no model and answers None
        return cast(T, await self._call(call.method, call.path, call.model, **call.kw))

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def upload_dataset(
        self,
        path: str | Path,
        *,
        resolution_s: float | str | None = None,
        exposure_s: float | None = None,
        filename: str | None = None,
    ) -> S.DatasetPublic:
        """Upload a photon file as a dataset you own (see :meth:`Client.upload_dataset`)."""
        name, fields = _upload_form(path, resolution_s, exposure_s, filename)
        with open(path, "rb") as fh:
            return await self._call(
                "POST",
                "/datasets",
                S.DatasetPublic,
                files={"file": (name, fh, "application/octet-stream")},
                data=fields,
                timeout=_UPLOAD_TIMEOUT,
            )

    async def ticks(
        self, ds_id: str, *, pixel: int | None = None, channel: int | None = None
    ) -> np.ndarray:
        import numpy as np  # deferred: heavy (numpy); importing the client stays light

        data = await self.ticks_bytes(ds_id, format="npy", pixel=pixel, channel=channel)
        ticks: np.ndarray = np.load(io.BytesIO(data), allow_pickle=False)
        return ticks

    async def wait_job(
        self, job_id: str, timeout_s: float = 3600, poll_s: float = 0.2
    ) -> S.JobPublic:
        deadline = time.monotonic() + timeout_s
        while True:
            j = await self.job(job_id)
            if j.state in _FINAL_JOB:
                return j
            if time.monotonic() > deadline:
                raise _perr.DeviceTimeout(f"{job_id} still {j.state} after {timeout_s:g} s")
            await asyncio.sleep(poll_s)

    async def watch(
        self, topics: list[str] | None = None
    ) -> tuple[ClientConnection, dict[str, Any]]:
        """An async WebSocket connection (``websockets``), after the hello message.

        Returns ``(connection, hello)``; ``json.loads(await conn.recv())`` gives messages.
        """
        from websockets.asyncio.client import connect  # deferred: heavy (websockets)

        ticket = (await self.ws_ticket()).ticket
        conn = await connect(_ws_url(self.base_url, ticket))
        hello = json.loads(await conn.recv())
        if topics is not None:
            await conn.send(json.dumps({"subscribe": list(topics)}))
        return conn, hello
