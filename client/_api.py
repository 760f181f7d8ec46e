"""The endpoints of the REST API, written once for both clients (:class:`_Api`)."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from fluxprobe import contract as S
from fluxprobe import contract_jobs as J
from fluxprobe.contract_jobs import JobSpec
from fluxprobe.errors import InputError

from ._wire import _clean


def _job(kind: str, **fields: Any) -> JobSpec:
    """A job's model from keyword fields (``None``: unset), checked as the daemon checks
    it (:data:`~fluxprobe.contract_jobs.JobCreate`); one line when they do not fit."""
    try:
        return J.JobCreate.model_validate(_clean({"kind": kind, **fields})).job
    except ValidationError as exc:
        raise InputError(J.error_line(exc.errors())) from None


def _job_json(job: JobSpec) -> dict[str, Any]:
    return job.model_dump(mode="json", exclude_none=True)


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

    # jobs: typed requests (fluxprobe.contract_jobs), one model per kind
    def submit(self, job: JobSpec) -> S.JobPublic:
        """Queue a job given as its model (:class:`~fluxprobe.contract_jobs.ProbeJob`,
        ``ImageJob``, ``RenderJob`` or ``RgbRenderJob``)."""
        return self._call("POST", "/jobs", S.JobPublic, json=_job_json(job))

    def estimate(self, job: JobSpec) -> S.JobEstimate:
        """The daemon's estimate of a job, without queueing it (422 with the estimate when
        it is over the limits)."""
        return self._call("POST", "/jobs/estimate", S.JobEstimate, json=_job_json(job))

    def submit_probe(self, dataset_id: str, **fields: Any) -> S.JobPublic:
        """Queue a probe job; ``fields``: those of :class:`~fluxprobe.contract_jobs.ProbeJob`."""
        return self.submit(_job("probe", dataset_id=dataset_id, **fields))

    def submit_image(self, dataset_id: str, **fields: Any) -> S.JobPublic:
        """Queue an image job on a complete scan (fields of
        :class:`~fluxprobe.contract_jobs.ImageJob`)."""
        return self.submit(_job("image", dataset_id=dataset_id, **fields))

    def submit_render(self, image_job_id: str, fps: float | str, **fields: Any) -> S.JobPublic:
        """Queue a render of a done image job (``fps`` exact as a decimal string)."""
        job = _job("render", image_job_id=image_job_id, fps=fps, **fields)
        return self.submit(job)

    def submit_rgb_render(
        self, image_job_ids: list[str], fps: float | str, **fields: Any
    ) -> S.JobPublic:
        """Queue a colour render of three done image jobs (red, green, blue filter scans)."""
        job = _job("render", rgb_image_job_ids=list(image_job_ids), fps=fps, **fields)
        return self.submit(job)

    def submit_job(self, dataset_id: str | None, *, kind: str = "probe", **fields: Any):
        """Queue a job of any kind from its fields as keywords (``None``: unset), as sent;
        the daemon checks them (:meth:`submit` and the ``submit_*`` methods check them here
        first, with the same models)."""
        body = _clean({"kind": kind, "dataset_id": dataset_id, **fields})
        return self._call("POST", "/jobs", S.JobPublic, json=body)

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
