"""The endpoints of the REST API, written once for both clients (:class:`_Api`)."""

from __future__ import annotations

from typing import Any

from fluxprobe import contract as S

from ._wire import Call, _clean, endpoint


class _Api:
    """Endpoint definitions shared by both clients: each builds its :class:`Call`, which
    the client sends (:class:`~fluxprobe.client._wire.endpoint`)."""

    # health, auth
    @endpoint
    def health(self) -> Call[S.Health]:
        return Call("GET", "/health", S.Health)

    @endpoint
    def whoami(self) -> Call[S.WhoAmI]:
        return Call("GET", "/whoami", S.WhoAmI)

    @endpoint
    def create_token(self, name: str, role: str) -> Call[S.TokenCreated]:
        return Call("POST", "/tokens", S.TokenCreated, json={"name": name, "role": role})

    @endpoint
    def tokens(self) -> Call[list[S.TokenPublic]]:
        return Call("GET", "/tokens", list[S.TokenPublic])

    @endpoint
    def revoke_token(self, token_id: str) -> Call[None]:
        return Call("DELETE", f"/tokens/{token_id}")

    @endpoint
    def ws_ticket(self) -> Call[S.TicketPublic]:
        return Call("POST", "/ws-ticket", S.TicketPublic)

    # devices
    @endpoint
    def devices(self) -> Call[S.DevicesPublic]:
        return Call("GET", "/devices", S.DevicesPublic)

    @endpoint
    def configure_tdc(self, /, **settings: Any) -> Call[S.DevicesPublic]:
        return Call(
            "PATCH",
            "/devices/tdc",
            S.DevicesPublic,
            json=S.TdcUpdate(**settings).model_dump(exclude_none=True),
        )

    @endpoint
    def move_galvo(self, x_deg: float, y_deg: float) -> Call[S.DevicesPublic]:
        return Call(
            "PUT", "/devices/galvo/position", S.DevicesPublic, json={"x_deg": x_deg, "y_deg": y_deg}
        )

    @endpoint
    def take_lease(self, force: bool = False) -> Call[S.LeasePublic]:
        return Call("POST", "/devices/lease", S.LeasePublic, params={"force": force})

    @endpoint
    def release_lease(self) -> Call[None]:
        return Call("DELETE", "/devices/lease")

    # acquisitions, scans
    @endpoint
    def acquire(
        self,
        exposure_s: float,
        *,
        channels: list[int] | None = None,
        position_deg: tuple[float, float] | None = None,
    ) -> Call[S.AcquisitionPublic]:
        return Call(
            "POST",
            "/acquisitions",
            S.AcquisitionPublic,
            json=_clean(
                {"exposure_s": exposure_s, "channels": channels, "position_deg": position_deg}
            ),
        )

    @endpoint
    def acquisitions(self) -> Call[list[S.AcquisitionPublic]]:
        return Call("GET", "/acquisitions", list[S.AcquisitionPublic])

    @endpoint
    def acquisition(self, acq_id: str) -> Call[S.AcquisitionPublic]:
        return Call("GET", f"/acquisitions/{acq_id}", S.AcquisitionPublic)

    @endpoint
    def stop_acquisition(self, acq_id: str) -> Call[S.AcquisitionPublic]:
        return Call("POST", f"/acquisitions/{acq_id}/stop", S.AcquisitionPublic)

    @endpoint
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
    ) -> Call[S.ScanPublic]:
        return Call(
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

    @endpoint
    def scans(self) -> Call[list[S.ScanPublic]]:
        return Call("GET", "/scans", list[S.ScanPublic])

    @endpoint
    def scan_status(self, scan_id: str, counts: bool = False) -> Call[S.ScanPublic]:
        """A scan's state; ``counts=True`` adds every done pixel's photon count."""
        params = {"counts": "true"} if counts else None
        return Call("GET", f"/scans/{scan_id}", S.ScanPublic, params=params)

    @endpoint
    def pause_scan(self, scan_id: str) -> Call[S.ScanPublic]:
        return Call("POST", f"/scans/{scan_id}/pause", S.ScanPublic)

    @endpoint
    def resume_scan(self, scan_id: str) -> Call[S.ScanPublic]:
        return Call("POST", f"/scans/{scan_id}/resume", S.ScanPublic)

    @endpoint
    def abort_scan(self, scan_id: str) -> Call[S.ScanPublic]:
        return Call("POST", f"/scans/{scan_id}/abort", S.ScanPublic)

    # datasets
    @endpoint
    def datasets(self) -> Call[list[S.DatasetPublic]]:
        return Call("GET", "/datasets", list[S.DatasetPublic])

    @endpoint
    def dataset(self, ds_id: str) -> Call[S.DatasetPublic]:
        return Call("GET", f"/datasets/{ds_id}", S.DatasetPublic)

    @endpoint
    def ticks_bytes(
        self,
        ds_id: str,
        *,
        format: str = "npy",
        pixel: int | None = None,
        channel: int | None = None,
    ) -> Call[bytes]:
        """The raw ``.npy`` / ``.ptu`` bytes of a dataset's (or pixel's) photons."""
        return Call(
            "GET",
            f"/datasets/{ds_id}/ticks",
            bytes,
            params=_clean({"format": format, "pixel": pixel, "channel": channel}),
        )

    @endpoint
    def delete_dataset(self, ds_id: str) -> Call[None]:
        return Call("DELETE", f"/datasets/{ds_id}")

    # jobs
    @endpoint
    def submit_job(
        self,
        /,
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
    ) -> Call[S.JobPublic]:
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
        return Call("POST", "/jobs", S.JobPublic, json=body.model_dump(exclude_none=True))

    @endpoint
    def submit_render(
        self, /, image_job_id: str, fps: float | str, **fields: Any
    ) -> Call[S.JobPublic]:
        """Queue a render of a done image job (``fps`` exact as a decimal string)."""
        return _Api.submit_job.build(
            self, None, kind="render", image_job_id=image_job_id, fps=fps, **fields
        )

    @endpoint
    def result_file(self, job_id: str, name: str = "video.gif") -> Call[bytes]:
        """The bytes of a render job's file: ``video.gif`` or ``frames.npy``."""
        return Call("GET", f"/results/{job_id}/files/{name}", bytes)

    @endpoint
    def job(self, job_id: str) -> Call[S.JobPublic]:
        return Call("GET", f"/jobs/{job_id}", S.JobPublic)

    @endpoint
    def cancel_job(self, job_id: str) -> Call[S.JobPublic]:
        return Call("DELETE", f"/jobs/{job_id}", S.JobPublic)

    @endpoint
    def queue(self) -> Call[S.QueuePublic]:
        return Call("GET", "/queue", S.QueuePublic)

    @endpoint
    def set_queue_paused(self, paused: bool) -> Call[S.QueuePublic]:
        return Call("PATCH", "/queue", S.QueuePublic, json={"paused": paused})

    @endpoint
    def history(self, limit: int = 100) -> Call[list[S.JobPublic]]:
        return Call("GET", "/history", list[S.JobPublic], params={"limit": limit})
