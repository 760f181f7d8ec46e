"""The endpoints of the REST API, written once for both clients (:class:`_Api`)."""

from __future__ import annotations

from typing import Any

from fluxprobe import contract as S

from ._wire import _clean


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
        precision: str | None = None,
        allow_aliasing: bool = False,
        **fields: Any,
    ):
        """Queue a job; ``fields``: other :class:`~fluxprobe.contract.JobCreate` fields."""
        given = (("eps", eps), ("engine", engine), ("precision", precision))
        extra = {k: v for k, v in given if v is not None}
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
