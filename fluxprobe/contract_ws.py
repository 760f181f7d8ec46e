"""The WebSocket feed's messages (``/api/v1/ws``): the one definition of what it sends.

Built on :mod:`fluxprobe.contract`'s base models (which do not import this module).
:mod:`server.ws`, :mod:`server.runs` and :mod:`server.jobs` send these
types, :mod:`server.openapi` lists them in the OpenAPI description and adds their schemas,
and the tests validate every received message against :data:`WsMessage`.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .contract import JobState, Role, RunState, _Response

__all__ = ["WS_MESSAGES", "WS_TOPICS", "WsMessage"]

# The one definition of what the feed sends: server.ws and server.runs/jobs send these
# types, the OpenAPI description lists them (server.openapi), the tests validate every
# received message against WsMessage.


class _Ws(_Response):
    type: str


class WsHello(_Ws):
    """First message: who is connected, the topics subscribed, the flush rate."""

    type: Literal["hello"]
    user: str
    role: Role
    topics: list[str]
    max_rate_hz: float


class WsSubscribed(_Ws):
    """Answer to ``{"subscribe": [...]}``: the topics now subscribed."""

    type: Literal["subscribed"]
    topics: list[str]


class WsDropped(_Ws):
    """Events dropped from this client's full buffer since the last flush."""

    type: Literal["dropped"]
    n_messages: int


class WsRate(_Ws):
    """Count rate of the running acquisition or scan, photons/s per TDC channel."""

    type: Literal["rate"]
    run_id: str | None = None
    channels_cps: dict[str, float]


class WsAcquisitionProgress(_Ws):
    """A running acquisition's photons so far and device time, s."""

    type: Literal["acquisition_progress"]
    run_id: str
    n_records: int
    device_s: float | None = None
    exposure_s: float | None = None


class WsScanPreview(_Response):
    nx: int
    ny: int
    counts: list[list[int]] = Field(description="photons per preview bin, [ny][nx]")


class WsScanProgress(_Ws):
    """A running scan's progress with a per-pixel count preview of at most 64 x 64 bins."""

    type: Literal["scan_progress"]
    id: str
    pixels_done: int
    n_pixels: int
    current_pixel: int
    preview: WsScanPreview


class WsRun(_Ws):
    """An acquisition or scan changed state."""

    type: Literal["run"]
    id: str
    kind: Literal["acquisition", "scan"]
    state: RunState
    error: str | None = None


class WsJob(_Ws):
    """A job changed state or progress."""

    type: Literal["job"]
    id: str
    state: JobState
    progress: float
    user: str
    error: str | None = None


class WsDevices(_Ws):
    """The device worker's state changed (crashed, restarted)."""

    type: Literal["devices"]
    state: str
    detail: str | None = None


#: message type -> (model, the subscription topic that carries it; None: always sent)
WS_MESSAGES: dict[str, tuple[type[_Ws], str | None]] = {
    "hello": (WsHello, None),
    "subscribed": (WsSubscribed, None),
    "dropped": (WsDropped, None),
    "rate": (WsRate, "rate"),
    "acquisition_progress": (WsAcquisitionProgress, "acquisition"),
    "scan_progress": (WsScanProgress, "scan"),
    "run": (WsRun, "run"),
    "job": (WsJob, "job"),
    "devices": (WsDevices, "devices"),
}

#: the topics a client may subscribe to
WS_TOPICS = tuple(dict.fromkeys(t for _m, t in WS_MESSAGES.values() if t is not None))

#: any message of the feed (validate with ``pydantic.TypeAdapter(WsMessage)``)
WsMessage = Annotated[
    WsHello
    | WsSubscribed
    | WsDropped
    | WsRate
    | WsAcquisitionProgress
    | WsScanProgress
    | WsRun
    | WsJob
    | WsDevices,
    Field(discriminator="type"),
]
