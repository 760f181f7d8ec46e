"""Job request bodies of the wire contract: one model per job kind, chosen by ``kind``.

``POST /jobs`` and ``POST /jobs/estimate`` take a :data:`JobCreate`: a
:class:`ProbeJob` (``kind`` "probe", the default when ``kind`` is left out), an
:class:`ImageJob` ("image") or a render ("render": :class:`RenderJob` of one image job,
or :class:`RgbRenderJob` of three, told apart by ``rgb_image_job_ids``).  The OpenAPI
document shows it as a ``oneOf`` with a discriminator on ``kind``; each variant carries
only its own fields (``additionalProperties: false``), so a field of another kind is a
schema error, and ``gains`` exists on the RGB render only.

Built on :mod:`fluxprobe.contract`'s base models (which do not import this module).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, Literal

from pydantic import (
    AliasChoices,
    ConfigDict,
    Discriminator,
    Field,
    RootModel,
    Tag,
    model_validator,
)

from .contract import (
    _NOT_BOOL,
    MAX_BANDS,
    MAX_FREQUENCY_LIST,
    MAX_PIXEL_LIST,
    Bool,
    Int,
    Num,
    _Request,
)

__all__ = [
    "ProbeJob",
    "ImageJob",
    "RenderJob",
    "RgbRenderJob",
    "RenderJobCreate",
    "JobSpec",
    "JobCreate",
    "JOB_KINDS",
    "error_line",
]

_Id = Annotated[str, Field(min_length=1, max_length=200)]
_Band = Annotated[str, Field(max_length=200)]
_Text = Annotated[str, Field(max_length=200)]
_Hz = Annotated[Num, Field(ge=0)]


_PLAN = "give either bands (e.g. '3e6:10e9@0.1'), frequencies_hz or fmax_hz"
_ARRAY = {"type": "array", "minItems": 1}
_NUMBER = {"type": "number"}


def _given(name: str, schema: dict[str, Any]) -> dict[str, Any]:
    """JSON Schema: the field is present and not null (nor empty, for a list)."""
    return {"required": [name], "properties": {name: schema}}


def _together(rules: dict[str, Any]) -> Callable[[dict[str, Any]], None]:
    """A ``json_schema_extra`` that adds ``rules`` (which fields go together) to a model's
    schema, as its validator checks them."""

    def extra(schema: dict[str, Any]) -> None:
        schema.update(rules)

    return extra


class _Job(_Request):
    """Fields every kind has."""

    priority: Int = Field(0, ge=-10, le=10, description="higher runs first within a user")


class _Plan(_Job):
    """The frequency plan of probe and image jobs (``probing.pipeline.ProbeRequest``)."""

    dataset_id: _Id = Field(description="the dataset (image jobs: a complete scan)")
    bands: list[_Band] | None = Field(
        None,
        max_length=MAX_BANDS,
        description="FMIN:FMAX[:STEP][@WINDOW], e.g. '3e6:10e9@0.1' (at most 1000 bands)",
    )
    frequencies_hz: list[_Hz] | None = Field(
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
    dead_time_s: Annotated[Num, Field(gt=0)] | None = Field(
        None,
        description="compensate this non-paralyzable dead time (s) in the scan and the fit "
        "(bands, exhaustive fmax_hz or frequencies_hz)",
    )
    alpha: Annotated[Num, Field(gt=0, lt=1)] | None = Field(
        None, description="CFAR false-alarm probability"
    )
    eps: Num = Field(1e-9, gt=0, lt=1, description="NUFFT tolerance")


class ProbeJob(_Plan):
    """``fluxprobe probe`` on a dataset: an acquisition, or every (or some) pixel of a scan.

    Exactly one plan: ``bands``, ``frequencies_hz`` or ``fmax_hz``; ``exhaustive`` needs
    ``fmax_hz``; ``dead_time_s`` with ``fmax_hz`` needs ``exhaustive``.
    """

    model_config = ConfigDict(
        json_schema_extra=_together(
            {
                "oneOf": [
                    _given("bands", _ARRAY),
                    _given("frequencies_hz", _ARRAY),
                    _given("fmax_hz", _NUMBER),
                ],
                "allOf": [
                    {
                        "if": _given("exhaustive", {"const": True}),
                        "then": _given("fmax_hz", _NUMBER),
                    },
                    {
                        "if": {
                            "required": ["dead_time_s", "fmax_hz"],
                            "properties": {"dead_time_s": _NUMBER, "fmax_hz": _NUMBER},
                        },
                        "then": _given("exhaustive", {"const": True}),
                    },
                ],
            }
        )
    )

    kind: Literal["probe"] = "probe"
    exhaustive: Bool = Field(
        False, description="with fmax_hz: scan every frequency 0..fmax_hz instead of adapting"
    )
    precision: Literal["float64", "float32"] = Field(
        "float32",
        description="detection pass of the band scans: float32 (default) is the "
        "single-precision tier (candidates near the threshold re-tested in double: the same "
        "detections); float64 computes every sub-band in double",
    )
    engine: Literal["auto", "direct", "nufft", "opencl", "lattice"] = Field(
        "auto", description="probing engine (auto: by problem size and devices)"
    )
    allow_aliasing: Bool = Field(False, description="permit frequencies above 1/(2Q)")
    pixels: list[Annotated[int, Field(ge=0), _NOT_BOOL]] | None = Field(
        None,
        max_length=MAX_PIXEL_LIST,
        description="scan pixels (default: all done; a list holds at most 10^5); each pixel "
        "gets its own plan (with fmax_hz: its own adaptive plan)",
    )
    channel: Annotated[int, Field(ge=0, le=254), _NOT_BOOL] | None = Field(
        None, description="acquisitions: only the photons of this TDC input"
    )

    @model_validator(mode="after")
    def _one_plan(self) -> ProbeJob:
        given = sum(map(bool, (self.bands, self.frequencies_hz, self.fmax_hz is not None)))
        if given != 1:
            raise ValueError(_PLAN if given == 0 else _PLAN + ", not several")
        if self.exhaustive and self.fmax_hz is None:
            raise ValueError("exhaustive needs fmax_hz")
        if self.dead_time_s is not None and self.fmax_hz is not None and not self.exhaustive:
            raise ValueError(
                "dead_time_s needs explicit bands or exhaustive with fmax_hz "
                "(an adaptive plan's stages are not compensated)"
            )
        return self


class ImageJob(_Plan):
    """``fluxprobe image`` on a complete scan: every pixel at one shared frequency set.

    Its set: ``frequencies_hz`` or ``fundamentals_hz`` (not both), or discovered with
    ``fmax_hz`` or ``bands``.
    """

    model_config = ConfigDict(
        json_schema_extra=_together(
            {
                "anyOf": [
                    _given("frequencies_hz", {"type": "array"}),
                    _given("fundamentals_hz", {"type": "array"}),
                    _given("fmax_hz", _NUMBER),
                    _given("bands", _ARRAY),
                ],
                "not": {
                    "required": ["frequencies_hz", "fundamentals_hz"],
                    "properties": {
                        "frequencies_hz": {"type": "array"},
                        "fundamentals_hz": {"type": "array"},
                    },
                },
            }
        )
    )

    kind: Literal["image"]
    engine: Literal["auto", "lattice", "direct", "opencl"] = Field(
        "auto", description="auto (= lattice), lattice, direct or opencl"
    )
    fundamentals_hz: list[_Hz] | None = Field(
        None, max_length=8, description="expand these fundamentals (Hz) to the lattice"
    )
    discovery_pixels: (
        Annotated[int, Field(ge=1), _NOT_BOOL] | list[Annotated[int, Field(ge=0), _NOT_BOOL]] | None
    ) = Field(None, description="discover on the N brightest pixels (default 1) or these")
    harmonic_max_hz: list[_Hz] | None = Field(
        None, max_length=8, description="harmonic limit per fundamental, fastest first"
    )
    cross_orders: Int = Field(2, ge=0, le=16, description="side lines per harmonic")
    alignment: Literal["auto", "device-clock", "none"] = "auto"
    sync_hz: Annotated[Num, Field(gt=0)] | None = Field(None, description="sync frequency (Hz)")
    marker_mask: Int = Field(1, ge=0, le=255, description="marker bits of pulse 0")

    @model_validator(mode="after")
    def _one_set(self) -> ImageJob:
        if self.frequencies_hz is not None and self.fundamentals_hz is not None:
            raise ValueError("give only one of frequencies_hz and fundamentals_hz")
        if self.frequencies_hz is None and self.fundamentals_hz is None:
            if self.fmax_hz is None and not self.bands:
                raise ValueError(
                    "an image job needs frequencies_hz, fundamentals_hz, fmax_hz or bands"
                )
        return self


class _Render(_Job):
    """The options of ``fluxprobe render`` (``storage.rendering.parse_render``); ``fps``
    or ``zoom`` is needed."""

    model_config = ConfigDict(
        json_schema_extra=_together(
            {
                "anyOf": [
                    _given("fps", {"not": {"type": "null"}}),
                    _given("zoom", {"type": "string"}),
                ]
            }
        )
    )

    kind: Literal["render"]
    fps: Num | _Text | None = Field(
        None,
        description="frames per second (exact); several comma-separated: a sheet, "
        "one row of frames per rate",
    )
    zoom: str | None = Field(
        None, max_length=80, description="'FPS0:FPS1', a zoom through n_frames rates"
    )
    scale_bar: Bool = Field(True, description="draw a scale bar")
    start_s: Num | _Text = Field(
        "0", description="common time of frame 0 (s, exact); comma-separated: per fps"
    )
    n_frames: Int = Field(10, ge=1, le=10_000, validation_alias=AliasChoices("n_frames", "frames"))
    step_s: Num | _Text | None = Field(
        None, description="s between shown frames' starts (default 1/fps)"
    )
    norm: Literal["max"] | Annotated[Num, Field(gt=0, le=100)] = Field(
        "max", description="'max' or a percentile (0, 100]"
    )
    method: Literal["probing", "sharp", "histogram"] = "probing"
    bin_s: Num = Field(4e-12, gt=0, description="histogram: bin width (s)")
    gamma: Num = Field(1 / 2.2, gt=0, le=10)
    gain: Num = Field(1.0, gt=0, le=1e6)
    cmap: str = Field("inferno", max_length=40, description="matplotlib colour map")
    scale: Int = Field(8, ge=1, le=64, description="GIF pixels per image pixel")
    display_fps: Num = Field(10.0, gt=0, le=100, description="GIF playback rate")

    @model_validator(mode="after")
    def _rate(self) -> _Render:
        if self.fps is None and self.zoom is None:
            raise ValueError("a render job needs fps (or zoom)")
        return self


class RenderJob(_Render):
    """``fluxprobe render`` of one done image job."""

    image_job_id: _Id = Field(description="the done image job")


class RgbRenderJob(_Render):
    """``fluxprobe render --rgb``: a colour video of three done image jobs (filter scans)."""

    rgb_image_job_ids: list[_Id] = Field(
        min_length=3,
        max_length=3,
        description="three done image jobs of red, green, blue filter scans",
    )
    gains: (
        Annotated[str, Field(max_length=80)]
        | Annotated[list[Num], Field(min_length=3, max_length=3)]
        | None
    ) = Field(None, description="channel gains 'GR,GG,GB' (the seed's: 1,0.75,0.4)")


def _get(v: Any, key: str, default: Any = None) -> Any:
    return v.get(key, default) if isinstance(v, dict) else getattr(v, key, default)


def _render_tag(v: Any) -> str:
    return "rgb" if _get(v, "rgb_image_job_ids") is not None else "one"


def _kind_tag(v: Any) -> str:
    kind = _get(v, "kind", "probe")
    return kind if isinstance(kind, str) else ""


class RenderJobCreate(
    RootModel[
        Annotated[
            Annotated[RenderJob, Tag("one")] | Annotated[RgbRenderJob, Tag("rgb")],
            Discriminator(_render_tag),
        ]
    ]
):
    """A render request: of one image job, or with ``rgb_image_job_ids`` of three."""


#: the leaf models, one per variant
JobSpec = ProbeJob | ImageJob | RenderJob | RgbRenderJob

#: the kinds and their models (a render has two: one image job, or three for RGB)
JOB_KINDS: dict[str, tuple[type[_Job], ...]] = {
    "probe": (ProbeJob,),
    "image": (ImageJob,),
    "render": (RenderJob, RgbRenderJob),
}


def _discriminator_schema(schema: dict[str, Any]) -> None:
    """The OpenAPI discriminator of the union: ``kind`` → the variant's schema."""
    refs = [v.get("$ref") for v in schema.get("oneOf", [])]
    if len(refs) == len(JOB_KINDS) and all(refs):
        schema["discriminator"] = {"propertyName": "kind", "mapping": dict(zip(JOB_KINDS, refs))}


class JobCreate(
    RootModel[
        Annotated[
            Annotated[ProbeJob, Tag("probe")]
            | Annotated[ImageJob, Tag("image")]
            | Annotated[RenderJobCreate, Tag("render")],
            Discriminator(
                _kind_tag,
                custom_error_type="invalid_kind",
                custom_error_message="kind must be 'probe' (the default), 'image' or 'render'",
            ),
        ]
    ]
):
    """A job request of any kind; :attr:`job` is its model (``kind`` left out: probe)."""

    model_config = ConfigDict(json_schema_extra=_discriminator_schema)

    @property
    def job(self) -> JobSpec:
        r = self.root
        return r.root if isinstance(r, RenderJobCreate) else r


_RENDER_ONLY = {
    ("one", "gains"): "gains apply to RGB renders (rgb_image_job_ids) only",
    ("rgb", "image_job_id"): "an RGB render names its images in rgb_image_job_ids: "
    "drop image_job_id",
}


def error_line(errors: Sequence[Mapping[str, Any]]) -> str:
    """One line for pydantic's validation errors of a job body (``errors()``): a field of
    another kind reads "fps is not a field of image jobs"."""
    parts = []
    for e in errors:
        loc = [str(p) for p in e.get("loc", ()) if p != "body"]
        if loc and loc[0] in JOB_KINDS:
            kind, loc = loc[0], loc[1:]
            variant = loc[0] if loc and loc[0] in ("one", "rgb") else None
            loc = loc[1:] if variant else loc
            extra = e.get("type") == "extra_forbidden" and len(loc) == 1
            why = _RENDER_ONLY.get((variant or "", loc[0])) if extra else None
            if why is not None:
                parts.append(why)
                continue
            if extra:
                parts.append(f"{loc[0]} is not a field of {kind} jobs")
                continue
        where = ".".join(loc)
        msg = str(e.get("msg"))
        if e.get("type") == "value_error":  # a model's rule: its own words
            msg = msg.removeprefix("Value error, ")
        parts.append(f"{where}: {msg}" if where else msg)
    return "invalid request: " + "; ".join(dict.fromkeys(parts))
