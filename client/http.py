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
import json
import time
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import httpx
from pydantic import BaseModel

import fluxprobe.errors as _perr
from fluxprobe import contract as S
from fluxprobe import errors as _cerr

__all__ = ["Client", "AsyncClient", "Feed", "raise_for_error", "API_PREFIX"]

from fluxprobe.contract import API_PREFIX  # noqa: E402

M = TypeVar("M", bound=BaseModel)
_FINAL_RUN = ("complete", "failed", "aborted", "interrupted")
_FINAL_JOB = ("done", "failed", "cancelled")
_BY_STATUS = {
    401: _cerr.AuthenticationError,
    403: _cerr.PermissionDenied,
    404: _cerr.NotFound,
    409: _cerr.Conflict,
    413: _cerr.PayloadTooLarge,
}


def raise_for_error(resp: httpx.Response) -> None:
    """Raise the project's exception for an error response (no-op below 400)."""
    if resp.status_code < 400:
        return
    try:
        body = resp.json()
    except ValueError:
        body = {"detail": resp.text.strip()[:200] or resp.reason_phrase}
    detail = str(body.get("detail", "")) or resp.reason_phrase
    name = body.get("error") or ""
    cls = getattr(_cerr, name, None) or getattr(_perr, name, None)
    if not (isinstance(cls, type) and issubclass(cls, _perr.FluxprobeError)):
        cls = _BY_STATUS.get(
            resp.status_code, _cerr.ServerError if resp.status_code >= 500 else _cerr.ApiError
        )
    if issubclass(cls, (_cerr.ApiError, _cerr.LimitExceeded)):
        exc = cls(detail, status_code=resp.status_code, estimate=body.get("estimate"))
    else:
        exc = cls(detail)
        exc.status_code = resp.status_code
    raise exc


def _clean(d: dict) -> dict:
    return {k: v for k, v in d.items() if v is not None}


def _upload_form(
    path, resolution_s: float | str | None, exposure_s: float | None, filename: str | None
) -> tuple[str, dict]:
    """The file name and the text fields of an upload (``POST /datasets``)."""
    from pathlib import Path

    fields = {}
    if resolution_s is not None:
        fields["resolution_s"] = (
            resolution_s if isinstance(resolution_s, str) else repr(float(resolution_s))
        )
    if exposure_s is not None:
        fields["exposure_s"] = repr(float(exposure_s))
    return filename or Path(path).name, fields


_UPLOAD_TIMEOUT = httpx.Timeout(30.0, read=600.0)  # the daemon imports before it answers


class _Api:
    """Endpoint definitions shared by both clients: each returns ``self._call(...)``."""

    def _call(self, method: str, path: str, model: Any = None, **kw: Any) -> Any:
        raise NotImplementedError

    # health, auth
    def health(self):
        return self._call("GET", "/health", S.Health)

    def whoami(self):
        return self._call("GET", "/whoami", S.WhoAmI)

    def create_token(self, name: str, role: str):
        return self._call("POST", "/tokens", S.TokenCreated, json={"name": name, "role": role})

    def tokens(self):
        return self._call("GET", "/tokens", list[S.TokenPublic])

    def revoke_token(self, token_id: str):
        return self._call("DELETE", f"/tokens/{token_id}")

    def ws_ticket(self):
        return self._call("POST", "/ws-ticket", S.TicketPublic)

    # devices
    def devices(self):
        return self._call("GET", "/devices", S.DevicesPublic)

    def configure_tdc(self, **settings: Any):
        return self._call(
            "PATCH",
            "/devices/tdc",
            S.DevicesPublic,
            json=S.TdcUpdate(**settings).model_dump(exclude_none=True),
        )

    def move_galvo(self, x_deg: float, y_deg: float):
        return self._call(
            "PUT", "/devices/galvo/position", S.DevicesPublic, json={"x_deg": x_deg, "y_deg": y_deg}
        )

    def take_lease(self, force: bool = False):
        return self._call("POST", "/devices/lease", S.LeasePublic, params={"force": force})

    def release_lease(self):
        return self._call("DELETE", "/devices/lease")

    # acquisitions, scans
    def acquire(
        self,
        exposure_s: float,
        *,
        channels: list[int] | None = None,
        position_deg: tuple[float, float] | None = None,
    ):
        return self._call(
            "POST",
            "/acquisitions",
            S.AcquisitionPublic,
            json=_clean(
                {"exposure_s": exposure_s, "channels": channels, "position_deg": position_deg}
            ),
        )

    def acquisitions(self):
        return self._call("GET", "/acquisitions", list[S.AcquisitionPublic])

    def acquisition(self, acq_id: str):
        return self._call("GET", f"/acquisitions/{acq_id}", S.AcquisitionPublic)

    def stop_acquisition(self, acq_id: str):
        return self._call("POST", f"/acquisitions/{acq_id}/stop", S.AcquisitionPublic)

    def scan(
        self,
        nx: int,
        ny: int,
        dwell_time_s: float,
        *,
        x_range_deg: tuple[float, float] | None = None,
        y_range_deg: tuple[float, float] | None = None,
        pattern: str = "raster",
        settle_time_s: float = 0.0,
        filter: str | None = None,
    ):
        return self._call(
            "POST",
            "/scans",
            S.ScanPublic,
            json=_clean(
                {
                    "nx": nx,
                    "ny": ny,
                    "dwell_time_s": dwell_time_s,
                    "x_range_deg": x_range_deg,
                    "y_range_deg": y_range_deg,
                    "pattern": pattern,
                    "settle_time_s": settle_time_s,
                    "filter": filter,
                }
            ),
        )

    def scans(self):
        return self._call("GET", "/scans", list[S.ScanPublic])

    def scan_status(self, scan_id: str, counts: bool = False):
        """A scan's state; ``counts=True`` adds every done pixel's photon count."""
        params = {"counts": "true"} if counts else None
        return self._call("GET", f"/scans/{scan_id}", S.ScanPublic, params=params)

    def pause_scan(self, scan_id: str):
        return self._call("POST", f"/scans/{scan_id}/pause", S.ScanPublic)

    def resume_scan(self, scan_id: str):
        return self._call("POST", f"/scans/{scan_id}/resume", S.ScanPublic)

    def abort_scan(self, scan_id: str):
        return self._call("POST", f"/scans/{scan_id}/abort", S.ScanPublic)

    # datasets
    def datasets(self):
        return self._call("GET", "/datasets", list[S.DatasetPublic])

    def dataset(self, ds_id: str):
        return self._call("GET", f"/datasets/{ds_id}", S.DatasetPublic)

    def ticks_bytes(
        self,
        ds_id: str,
        *,
        format: str = "npy",
        pixel: int | None = None,
        channel: int | None = None,
    ):
        """The raw ``.npy`` / ``.ptu`` bytes of a dataset's (or pixel's) photons."""
        return self._call(
            "GET",
            f"/datasets/{ds_id}/ticks",
            bytes,
            params=_clean({"format": format, "pixel": pixel, "channel": channel}),
        )

    def delete_dataset(self, ds_id: str):
        return self._call("DELETE", f"/datasets/{ds_id}")

    # jobs
    def submit_job(
        self,
        dataset_id: str | None,
        *,
        bands: list[str] | None = None,
        frequencies_hz: list[float] | None = None,
        alpha: float | None = None,
        dead_time_s: float | None = None,
        pixels: list[int] | None = None,
        channel: int | None = None,
        priority: int = 0,
        kind: str = "probe",
        fmax_hz: float | None = None,
        exhaustive: bool = False,
        eps: float | None = None,
        engine: str | None = None,
        allow_aliasing: bool = False,
        **fields: Any,
    ):
        """Queue a job; ``fields``: other :class:`~fluxprobe.contract.JobCreate` fields."""
        extra = {k: v for k, v in (("eps", eps), ("engine", engine)) if v is not None}
        body = S.JobCreate(
            **fields,
            kind=kind,
            dataset_id=dataset_id,
            bands=bands,
            frequencies_hz=frequencies_hz,
            alpha=alpha,
            dead_time_s=dead_time_s,
            pixels=pixels,
            channel=channel,
            priority=priority,
            fmax_hz=fmax_hz,
            exhaustive=exhaustive,
            allow_aliasing=allow_aliasing,
            **extra,
        )
        return self._call("POST", "/jobs", S.JobPublic, json=body.model_dump(exclude_none=True))

    def submit_render(self, image_job_id: str, fps: float | str, **fields: Any):
        """Queue a render of a done image job (``fps`` exact as a decimal string)."""
        return self.submit_job(None, kind="render", image_job_id=image_job_id, fps=fps, **fields)

    def result_file(self, job_id: str, name: str = "video.gif"):
        """The bytes of a render job's file: ``video.gif`` or ``frames.npy``."""
        return self._call("GET", f"/results/{job_id}/files/{name}", bytes)

    def job(self, job_id: str):
        return self._call("GET", f"/jobs/{job_id}", S.JobPublic)

    def cancel_job(self, job_id: str):
        return self._call("DELETE", f"/jobs/{job_id}", S.JobPublic)

    def queue(self):
        return self._call("GET", "/queue", S.QueuePublic)

    def set_queue_paused(self, paused: bool):
        return self._call("PATCH", "/queue", S.QueuePublic, json={"paused": paused})

    def history(self, limit: int = 100):
        return self._call("GET", "/history", list[S.JobPublic], params={"limit": limit})


def _parse(model: Any, resp: httpx.Response) -> Any:
    raise_for_error(resp)
    if model is None:
        return None
    if model is bytes:
        return resp.content
    from pydantic import TypeAdapter

    return TypeAdapter(model).validate_python(resp.json())


def _ws_url(base_url: str, ticket: str) -> str:
    u = httpx.URL(base_url)
    scheme = "wss" if u.scheme == "https" else "ws"
    return (
        str(u.copy_with(scheme=scheme, path=API_PREFIX + "/ws", query=None)) + f"?ticket={ticket}"
    )


class Client(_Api):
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

    def _call(self, method: str, path: str, model: Any = None, **kw: Any) -> Any:
        try:
            resp = self._http.request(method, path, **kw)
        except httpx.TransportError as exc:
            raise _cerr.ApiError(f"cannot reach {self.base_url}: {exc}", status_code=0) from None
        return _parse(model, resp)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def upload_dataset(
        self,
        path,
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
    def ticks(self, ds_id: str, *, pixel: int | None = None, channel: int | None = None):
        """Photon ticks as ``int64[M]`` (numpy)."""
        import io

        import numpy as np

        data = self.ticks_bytes(ds_id, format="npy", pixel=pixel, channel=channel)
        return np.load(io.BytesIO(data), allow_pickle=False)

    def _wait(
        self,
        get: Callable,
        final: tuple,
        timeout_s: float,
        poll_s: float,
        progress: Callable | None,
    ):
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
        progress: Callable | None = None,
    ) -> S.AcquisitionPublic:
        return self._wait(lambda: self.acquisition(acq_id), _FINAL_RUN, timeout_s, poll_s, progress)

    def wait_scan(
        self,
        scan_id: str,
        timeout_s: float = 3600,
        poll_s: float = 0.2,
        progress: Callable | None = None,
    ) -> S.ScanPublic:
        return self._wait(
            lambda: self.scan_status(scan_id), _FINAL_RUN, timeout_s, poll_s, progress
        )

    def wait_job(
        self,
        job_id: str,
        timeout_s: float = 3600,
        poll_s: float = 0.2,
        progress: Callable | None = None,
    ) -> S.JobPublic:
        return self._wait(lambda: self.job(job_id), _FINAL_JOB, timeout_s, poll_s, progress)

    def watch(self, topics: list[str] | None = None, *, timeout_s: float = 10.0) -> Feed:
        """Open the WebSocket feed (a fresh ticket each time); use as a context manager."""
        from websockets.sync.client import connect

        ticket = self.ws_ticket().ticket
        # __enter__ works on every websockets version (>= 14 returns a connector)
        ws = connect(_ws_url(self.base_url, ticket), open_timeout=timeout_s).__enter__()
        try:
            return Feed(ws, topics)
        except BaseException:
            ws.close()
            raise


class Feed:
    """A synchronous WebSocket feed: iterate for messages (dicts), ``recv(timeout_s)``."""

    def __init__(self, ws, topics: list[str] | None) -> None:
        self.ws = ws
        self.hello = self._decode(ws.recv(timeout=10))
        if self.hello.get("type") != "hello":
            raise _cerr.AuthenticationError(f"WebSocket refused: {self.hello}")
        if topics is not None:
            ws.send(json.dumps({"subscribe": list(topics)}))

    @staticmethod
    def _decode(raw) -> dict:
        return json.loads(raw)

    def recv(self, timeout_s: float | None = None) -> dict:
        from websockets.exceptions import ConnectionClosed

        try:
            return self._decode(self.ws.recv(timeout=timeout_s))
        except ConnectionClosed as exc:
            raise _cerr.ApiError(f"WebSocket closed: {exc}") from None

    def __iter__(self) -> Iterator[dict]:
        while True:
            yield self.recv()

    def close(self) -> None:
        self.ws.close()

    def __enter__(self) -> Feed:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class AsyncClient(_Api):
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

    async def _call(self, method: str, path: str, model: Any = None, **kw: Any) -> Any:
        try:
            resp = await self._http.request(method, path, **kw)
        except httpx.TransportError as exc:
            raise _cerr.ApiError(f"cannot reach {self.base_url}: {exc}", status_code=0) from None
        return _parse(model, resp)

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def upload_dataset(
        self,
        path,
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

    async def ticks(self, ds_id: str, *, pixel: int | None = None, channel: int | None = None):
        import io

        import numpy as np

        data = await self.ticks_bytes(ds_id, format="npy", pixel=pixel, channel=channel)
        return np.load(io.BytesIO(data), allow_pickle=False)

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

    async def watch(self, topics: list[str] | None = None):
        """An async WebSocket connection (``websockets``), after the hello message.

        Returns ``(connection, hello)``; ``json.loads(await conn.recv())`` gives messages.
        """
        from websockets.asyncio.client import connect

        ticket = (await self.ws_ticket()).ticket
        conn = await connect(_ws_url(self.base_url, ticket))
        hello = json.loads(await conn.recv())
        if topics is not None:
            await conn.send(json.dumps({"subscribe": list(topics)}))
        return conn, hello
