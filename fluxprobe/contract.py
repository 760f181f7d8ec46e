"""Wire schemas of the fluxprobe HTTP API, shared by the server and the client.

They live in the root package because the client must not import ``server`` while the
server may import anything: ``server`` imports these models for its routes (so the
OpenAPI document at ``/docs`` is generated from them) and :mod:`client.http` parses its
responses with them.  The module imports pydantic only.

One model per direction: ``...Create`` / ``...Update`` are request bodies, ``...Public``
are responses.  Units are in the field names (``exposure_s``, ``position_deg``,
``frequencies_hz``); a few request fields also accept the short names of the issue
(``position``, ``x_range``, ``frequencies``) as aliases.  Times are ISO 8601 UTC strings.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    AliasChoices,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    StrictBool,
)

__all__ = [
    "API_PREFIX",
    "Role",
    "Health",
    "DiskPublic",
    "ErrorBody",
    "TokenCreate",
    "TokenPublic",
    "TokenCreated",
    "WhoAmI",
    "TicketPublic",
    "LeasePublic",
    "WorkerPublic",
    "DevicesPublic",
    "TdcUpdate",
    "GalvoPosition",
    "AcquisitionCreate",
    "AcquisitionPublic",
    "ScanCreate",
    "ScanPublic",
    "DatasetPublic",
    "DatasetUpload",
    "JobCreate",
    "JobEstimate",
    "JobPublic",
    "QueuePublic",
    "QueueUpdate",
    "FluxWindowPublic",
    "TcspcHistogramPublic",
]
__all__ += ["WS_MESSAGES", "WS_TOPICS", "WsMessage"]  # noqa: F822 (module __getattr__)

#: every REST path and the WebSocket live under this prefix
API_PREFIX = "/api/v1"

#: list bounds of the request bodies (each far below what a 1 MiB body, the daemon's
#: default ``max_request_bytes``, could carry otherwise)
MAX_CHANNELS = 64
MAX_BANDS = 1000
MAX_FREQUENCY_LIST = 10_000
MAX_PIXEL_LIST = 100_000
#: the TDC's longest measurement (PicoHarp: 100 h), s; exposures are whole milliseconds
MAX_EXPOSURE_S = 360_000.0
#: a scan's side, pixels (so nx·ny <= 10^6, the daemon's limit, holds by the schema)
MAX_SCAN_SIDE = 1000


#: request-body scalars are strict: JSON ``false`` is not the number 0, ``0`` not ``false``
#: (lax coercion accepted bodies the document forbids); an integer is still a number
def _not_bool_or_text(v: Any) -> Any:
    if isinstance(v, bool | str):
        raise ValueError("Input should be a valid integer")
    return v


Num = Annotated[float, Strict()]
#: an integer; 3.0 is one (JSON Schema's integer), true and "3" are not
_NOT_BOOL = BeforeValidator(_not_bool_or_text)
Int = Annotated[int, _NOT_BOOL]
Bool = StrictBool

Role = Literal["admin", "operator", "analyst"]
RunState = Literal["queued", "running", "paused", "complete", "failed", "aborted", "interrupted"]
JobState = Literal["queued", "running", "done", "failed", "cancelled"]


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


class _Response(BaseModel):
    model_config = ConfigDict(extra="allow")


class ErrorBody(_Response):
    """Body of every 4xx/5xx answer: one line, the error class name, an estimate if any."""

    detail: str
    error: str = "ApiError"
    estimate: dict[str, Any] | None = None


class DiskPublic(_Response):
    """Free space where the daemon writes its database and stores (``data_dir``)."""

    state: Literal["ok", "low", "full"] = Field(
        description="low: free space below disk_reserve_bytes; full: at or below disk_full_bytes "
        "(no new run starts, writes answer 507)"
    )
    free_bytes: int = Field(description="bytes free for the daemon's user")
    reserve_bytes: int = Field(description="the configured reserve (disk_reserve_bytes)")
    full_bytes: int = Field(description="at or below this the disk is full (disk_full_bytes)")


class Health(_Response):
    """Liveness and what stops the daemon from working: ``degraded`` names it in ``problems``."""

    status: Literal["ok", "degraded"] = Field(
        "ok",
        description="ok: the disk has space and the device worker (when enabled) is ready or "
        "busy; degraded otherwise",
    )
    version: str
    problems: list[str] = Field(default_factory=list, description="one line per problem")
    disk: DiskPublic | None = None
    devices: dict[str, Any] = {}


# --- auth -------------------------------------------------------------------------


class TokenCreate(_Request):
    name: str = Field(min_length=1, max_length=100)
    role: Role


class TokenPublic(_Response):
    id: str
    name: str
    role: Role
    created_utc: str
    revoked: bool = False


class TokenCreated(TokenPublic):
    token: str = Field(description="the secret; shown once, stored hashed")


class WhoAmI(_Response):
    id: str
    name: str
    role: Role


class TicketPublic(_Response):
    ticket: str
    expires_in_s: float


# --- devices ----------------------------------------------------------------------


class LeasePublic(_Response):
    holder: str
    holder_id: str
    since_utc: str
    expires_in_s: float


class WorkerPublic(_Response):
    state: Literal["starting", "ready", "busy", "crashed", "stopped"]
    pid: int | None = None
    exitcode: int | None = None
    crashes: int = 0
    last_error: str | None = None
    last_crash_utc: str | None = None


class DevicesPublic(_Response):
    worker: WorkerPublic
    tdc: dict[str, Any] = {}
    galvo: dict[str, Any] = {}
    lease: LeasePublic | None = None
    busy_run_id: str | None = None


_CfdLevel = Annotated[int, Field(ge=0, le=800), _NOT_BOOL]
_CfdZero = Annotated[int, Field(ge=0, le=20), _NOT_BOOL]


class TdcUpdate(_Request):
    """TDC settings to change (the fields of :class:`drivers.TdcSettings`)."""

    model_config = ConfigDict(extra="forbid")

    # the PicoHarp 300's ranges (drivers.picoharp_protocol; the drivers check them again)
    binning: Annotated[int, Field(ge=0, le=7), _NOT_BOOL] | None = Field(
        None, description="bin width 2^binning ticks"
    )
    sync_divider: Annotated[int, Field(ge=1, le=8), _NOT_BOOL] | None = Field(None)
    cfd_level_mV: tuple[_CfdLevel, _CfdLevel] | None = Field(None, description="0..800 mV")
    cfd_zero_cross_mV: tuple[_CfdZero, _CfdZero] | None = Field(None, description="0..20 mV")
    channels_enabled: tuple[Bool, Bool] | None = None


class GalvoPosition(_Request):
    x_deg: Num
    y_deg: Num


# --- acquisitions and scans ----------------------------------------------------------


class AcquisitionCreate(_Request):
    exposure_s: Num = Field(
        ge=0.001,
        le=MAX_EXPOSURE_S,
        multiple_of=0.001,
        description="whole milliseconds, 1 ms..100 h",
    )
    channels: list[Int] | None = Field(
        None, max_length=MAX_CHANNELS, description="keep only these TDC inputs (at most 64)"
    )
    position_deg: tuple[Num, Num] | None = Field(
        None,
        validation_alias=AliasChoices("position_deg", "position"),
        description="point the galvos here first (x, y degrees)",
    )


class AcquisitionPublic(_Response):
    id: str
    state: RunState
    owner: str
    exposure_s: float
    n_records: int = 0
    dataset_id: str | None = None
    error: str | None = None
    created_utc: str
    started_utc: str | None = None
    finished_utc: str | None = None


class ScanCreate(_Request):
    nx: Int = Field(ge=1, le=MAX_SCAN_SIDE, description="columns (nx·ny <= 10^6)")
    ny: Int = Field(ge=1, le=MAX_SCAN_SIDE, description="rows")
    x_range_deg: tuple[Num, Num] | None = Field(
        None,
        validation_alias=AliasChoices("x_range_deg", "x_range"),
        description="galvo x of the first and last column (default: the lab scene's)",
    )
    y_range_deg: tuple[Num, Num] | None = Field(
        None, validation_alias=AliasChoices("y_range_deg", "y_range")
    )
    dwell_time_s: Num = Field(
        ge=0.001,
        le=MAX_EXPOSURE_S,
        multiple_of=0.001,
        description="exposure per pixel, whole milliseconds",
    )
    pattern: Literal["raster", "serpentine"] = "raster"
    settle_time_s: Num = Field(0.0, ge=0, le=10)
    filter: Literal["none", "red", "green", "blue"] | None = Field(
        None, description="colour filter in front of the SPAD (default the lab config's)"
    )


class ScanPublic(_Response):
    id: str
    state: RunState
    owner: str
    nx: int
    ny: int
    n_pixels: int
    pixels_done: int = 0
    current_pixel: int | None = None
    progress: float = 0.0
    n_records: int = Field(0, description="photons recorded in the done pixels")
    counts: list[int] | None = Field(
        None,
        description="photons per done pixel, in scan order; only with "
        "GET /scans/{id}?counts=true (one number per pixel: up to 10^6)",
    )
    dwell_time_s: float
    pattern: str
    dataset_id: str | None = None
    error: str | None = None
    created_utc: str
    started_utc: str | None = None
    finished_utc: str | None = None


# --- datasets ------------------------------------------------------------------------


class DatasetPublic(_Response):
    id: str
    kind: Literal["acquisition", "scan"]
    owner: str
    created_utc: str
    resolution_s: float | None = None
    exposure_s: float | None = Field(None, description="acquisition length; per pixel for scans")
    n_records: int = 0
    complete: bool = False
    nx: int | None = None
    ny: int | None = None
    pixels_done: int | None = None
    source_id: str | None = Field(None, description="the acquisition or scan that made it")
    origin: Literal["run", "upload"] = Field(
        "run", description="made by an acquisition/scan run, or uploaded (POST /datasets)"
    )
    filename: str | None = Field(None, description="uploads: the uploaded file's name")


class DatasetUpload(_Request):
    """The multipart/form-data body of ``POST /datasets`` (documents the OpenAPI form).

    The daemon streams it to disk itself (bounded by ``max_upload_bytes``); this model is
    the form's description, not its parser.
    """

    file: bytes = Field(
        description="a PicoQuant .ptu/.pt2/.pt3 file, or a .npy of integer ticks "
        "(1-D, sorted, non-negative); the file name's suffix says which"
    )
    resolution_s: str | None = Field(
        None, description="tick length in seconds (exact decimal); required for .npy"
    )
    exposure_s: float | None = Field(
        None, gt=0, description="exposure in seconds (default: the file's, or (last tick + 1)·Q)"
    )


# --- jobs ----------------------------------------------------------------------------


#: job fields only these kinds use (everything else a probe job uses)
IMAGE_FIELDS = (
    "fundamentals_hz", "discovery_pixels", "harmonic_max_hz", "cross_orders", "alignment",
    "sync_hz", "marker_mask",
)  # fmt: skip
RENDER_FIELDS = (
    "image_job_id", "fps", "start_s", "n_frames", "step_s", "norm", "method", "bin_s",
    "gamma", "gain", "cmap", "scale", "display_fps", "zoom", "rgb_image_job_ids", "gains",
    "scale_bar",
)  # fmt: skip
PROBE_ONLY = ("exhaustive", "alpha", "eps", "precision", "allow_aliasing", "pixels", "channel")
#: the fields a job of each kind may not set (to anything but their default)
FOREIGN_FIELDS = {
    "probe": IMAGE_FIELDS + RENDER_FIELDS,
    "image": RENDER_FIELDS + PROBE_ONLY,
    "render": IMAGE_FIELDS
    + PROBE_ONLY
    + ("bands", "frequencies_hz", "fmax_hz", "dead_time_s", "engine"),
}
#: the field each kind needs: its input
NEEDED_FIELD = {"probe": "dataset_id", "image": "dataset_id", "render": "image_job_id"}


def _job_kinds_schema(schema: dict[str, Any]) -> None:
    """JobCreate's JSON schema as what the daemon accepts: one object per kind (``oneOf``),
    each with only its kind's fields and its input required (server.imagejobs checks the
    same tables)."""
    props = schema.pop("properties")
    schema.pop("required", None)
    schema.pop("additionalProperties", None)
    variants = []
    for kind, foreign in FOREIGN_FIELDS.items():
        need = NEEDED_FIELD[kind]
        p = {k: v for k, v in props.items() if k not in foreign}
        if kind == "render":
            p.pop("dataset_id")  # the image job's
        p["kind"] = {"type": "string", "enum": [kind], "default": "probe"}
        if kind != "probe":
            p["kind"].pop("default")
        text = [b for b in props[need]["anyOf"] if b.get("type") == "string"][0]
        p[need] = {**text, "description": props[need].get("description", "")}
        variants.append(
            {
                "type": "object",
                "title": f"JobCreate ({kind})",
                "properties": p,
                "required": [need] if kind == "probe" else ["kind", need],
                "additionalProperties": False,
            }
        )
    schema["oneOf"] = variants


class JobCreate(_Request):
    """A job: ``probe`` (any dataset), ``image`` (a scan → an image store) or ``render``
    (a done image job → video frames); the fields of the other kinds must stay unset."""

    model_config = ConfigDict(json_schema_extra=_job_kinds_schema)

    kind: Literal["probe", "image", "render"] = "probe"
    dataset_id: str | None = Field(
        None,
        min_length=1,
        max_length=200,
        description="probe, image: the dataset (image: a scan); render: omit",
    )
    bands: list[Annotated[str, Field(max_length=200)]] | None = Field(
        None,
        max_length=MAX_BANDS,
        description="FMIN:FMAX[:STEP][@WINDOW], e.g. '3e6:10e9@0.1' (at most 1000 bands)",
    )
    frequencies_hz: list[Num] | None = Field(
        None,
        max_length=MAX_FREQUENCY_LIST,
        validation_alias=AliasChoices("frequencies_hz", "frequencies"),
        description="known frequencies (oracle probing) instead of bands (at most 10^4)",
    )
    fmax_hz: Annotated[Num, Field(gt=0)] | None = Field(
        None,
        description="no bands: a scene-adaptive plan "
        "up to this frequency (coarse pass, refinement, combs)",
    )
    exhaustive: Bool = Field(
        False, description="with fmax_hz: scan every frequency 0..fmax_hz instead of adapting"
    )
    alpha: Annotated[Num, Field(gt=0, lt=1)] | None = Field(
        None, description="CFAR false-alarm probability"
    )
    dead_time_s: Annotated[Num, Field(gt=0)] | None = Field(
        None,
        description="compensate this non-paralyzable dead time (s) in the scan and the fit "
        "(bands, exhaustive fmax_hz or frequencies_hz)",
    )
    eps: Num = Field(1e-9, gt=0, lt=1, description="NUFFT tolerance")
    precision: Literal["float64", "float32"] = Field(
        "float32",
        description="detection pass of the band scans: float32 (default) is the "
        "single-precision tier (candidates near the threshold re-tested in double: the same "
        "detections); float64 computes every sub-band in double",
    )
    engine: Literal["auto", "direct", "nufft", "opencl", "lattice"] = Field(
        "auto",
        description="probing engine (auto: by problem size and devices); image jobs: "
        "auto (= lattice), lattice, direct or opencl",
    )
    allow_aliasing: Bool = Field(False, description="permit frequencies above 1/(2Q)")
    pixels: list[Int] | None = Field(
        None,
        max_length=MAX_PIXEL_LIST,
        description="scan pixels (default: all done; a list holds at most 10^5); each pixel "
        "gets its own plan (with fmax_hz: its own adaptive plan)",
    )
    channel: Annotated[int, Field(ge=0, le=254), _NOT_BOOL] | None = Field(None)
    priority: Int = Field(0, ge=-10, le=10, description="higher runs first within a user")
    # kind "image" (`fluxprobe image`; also frequencies_hz, fmax_hz, bands, dead_time_s)
    fundamentals_hz: list[Num] | None = Field(
        None, max_length=8, description="image: expand these fundamentals (Hz) to the lattice"
    )
    discovery_pixels: Int | list[Int] | None = Field(
        None, description="image: discover on the N brightest pixels (default 1) or these"
    )
    harmonic_max_hz: list[Num] | None = Field(
        None, max_length=8, description="image: harmonic limit per fundamental, fastest first"
    )
    cross_orders: Int = Field(2, ge=0, le=16, description="image: side lines per harmonic")
    alignment: Literal["auto", "device-clock", "none"] = "auto"
    sync_hz: Annotated[Num, Field(gt=0)] | None = Field(
        None, description="image: sync frequency (Hz)"
    )
    marker_mask: Int = Field(1, ge=0, le=255, description="image: marker bits of pulse 0")
    # kind "render" (`fluxprobe render`)
    image_job_id: str | None = Field(
        None, min_length=1, max_length=200, description="render: the done image job"
    )
    rgb_image_job_ids: list[Annotated[str, Field(min_length=1, max_length=200)]] | None = Field(
        None,
        min_length=3,
        max_length=3,
        description="render: three done image jobs of red, green, blue filter scans (RGB)",
    )
    gains: (
        Annotated[str, Field(max_length=80)]
        | Annotated[list[Num], Field(min_length=3, max_length=3)]
        | None
    ) = Field(None, description="render, RGB: channel gains 'GR,GG,GB' (the seed's: 1,0.75,0.4)")
    fps: Num | Annotated[str, Field(max_length=200)] | None = Field(
        None,
        description="render: frames per second (exact); several comma-separated: a sheet, "
        "one row of frames per rate",
    )
    zoom: str | None = Field(
        None, max_length=80, description="render: 'FPS0:FPS1', a zoom through n_frames rates"
    )
    scale_bar: Bool = Field(True, description="render: draw a scale bar")
    start_s: Num | Annotated[str, Field(max_length=200)] = Field(
        "0", description="render: common time of frame 0 (s, exact); comma-separated: per fps"
    )
    n_frames: Int = Field(10, ge=1, le=10_000, validation_alias=AliasChoices("n_frames", "frames"))
    step_s: Num | str | None = Field(
        None, description="render: s between shown frames' starts (default 1/fps)"
    )
    norm: Literal["max"] | Num = Field("max", description="render: 'max' or a percentile")
    method: Literal["probing", "sharp", "histogram"] = "probing"
    bin_s: Num = Field(4e-12, gt=0, description="render, histogram: bin width (s)")
    gamma: Num = Field(1 / 2.2, gt=0, le=10)
    gain: Num = Field(1.0, gt=0, le=1e6)
    cmap: str = Field("inferno", max_length=40, description="render: matplotlib colour map")
    scale: Int = Field(8, ge=1, le=64, description="render: GIF pixels per image pixel")
    display_fps: Num = Field(10.0, gt=0, le=100, description="render: GIF playback rate")


class JobEstimate(_Response):
    n_frequencies: int
    n_pixels: int
    n_photons: int
    runtime_s: float


class JobPublic(_Response):
    id: str
    kind: str
    state: JobState
    progress: float = 0.0
    user: str
    priority: int = 0
    dataset_id: str
    created_utc: str
    started_utc: str | None = None
    finished_utc: str | None = None
    error: str | None = None
    estimate: JobEstimate | None = None
    result_store: str | None = None
    source_job_id: str | None = Field(None, description="render: the image job it renders")
    result: Any = Field(
        None,
        description="probe: RESULT.json of `fluxprobe probe`; for scans "
        "{nx, ny, pattern, pixels: [index...], results: [RESULT...]}; image: the summary "
        "of `fluxprobe image`; render: {shape, times_s, files: [name...]} "
        "(GET /results/{id}/files/{name})",
    )


class QueuePublic(_Response):
    paused: bool
    running: list[JobPublic]
    queued: list[JobPublic]


class QueueUpdate(_Request):
    paused: Bool


# --- results ---------------------------------------------------------------------------


class FluxWindowPublic(_Response):
    """A result's flux re-sampled as exact frame means over ``n`` frames of ``[t0, t1]``."""

    job_id: str
    pixel: int | None = None
    t0: str = Field(description="window start, s from tick 0, as given")
    t1: str
    n: int
    dt_s: float = Field(description="frame width; frame k is [t0 + k·dt_s, t0 + (k+1)·dt_s]")
    exposure_s: float | None = None
    dc: float = Field(description="mean flux, photons/s")
    n_components: int
    means_cps: list[float] = Field(description="mean flux of each frame, photons/s")
    shown: str | None = Field(
        None,
        description="which flux: under non-negative kernels (the default, physically "
        "possible) or 'sharp: may ring below zero' (sharp=true)",
    )
    noise_sd_cps: list[float] | None = Field(
        None, description="pointwise noise sd of each frame's value, photons/s"
    )


# --- TCSPC histogram ---------------------------------------------------------------------


class TcspcHistogramPublic(_Response):
    """Photons of an acquisition folded onto the laser period against the sync (TCSPC)."""

    dataset_id: str
    acquisition_id: str | None = None
    bins: int
    counts: list[int] = Field(description="photons per bin; bin k is [k·bin_s, (k+1)·bin_s)")
    bin_s: float = Field(description="bin width, s")
    period_s: float = Field(description="laser period, s")
    period_source: Literal["query", "store", "scene"] = Field(
        description="where the period came from: period_s, the store's source file, the lab scene"
    )
    sync: str = Field(description="which records are the sync edges")
    n_sync: int
    periods_per_sync: float | None = Field(
        None, description="median sync-edge spacing in laser periods (the sync divider)"
    )
    n_photons: int = Field(description="photons folded")
    n_before_sync: int = Field(description="photons before the first sync edge (not folded)")
    n_records: int = Field(description="committed photon records read")
    exposure_s: float
    complete: bool = Field(description="the store is closed: the histogram is final")


# The WebSocket messages are fluxprobe.contract_ws (built on this module's base models).
