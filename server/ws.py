"""WebSocket feeds: live count rates, scan progress with a preview, job and run events.

:class:`Hub` fans messages out to connected clients without ever blocking the publisher
(the device worker's events and the job runner call it on the event loop).  Each client
has a bounded buffer: *state* messages with a ``key`` (count rate, a scan's progress, a
job's progress) are coalesced — only the latest per key is kept — and *events* without a
key go to a deque of ``ws_buffer_messages`` that drops the oldest when full (the count of
dropped messages is reported).  A client's sender flushes at most ``ws_max_rate_hz``
times a second, so a slow client costs memory bounded by the buffer and nothing else.

Protocol: connect to ``/api/v1/ws?ticket=T`` (ticket from ``POST /api/v1/ws-ticket``); the
server sends ``{"type": "hello", "user", "topics"}`` and then messages with a ``type``
(``rate``, ``scan_progress``, ``acquisition_progress``, ``run``, ``job``, ``devices``,
``dropped``, ``subscribed``): their schemas and topics are
:data:`fluxprobe.contract.WS_MESSAGES` (defined in ``contract_ws``), the one definition
the OpenAPI document lists.
The client may send ``{"subscribe": ["rate", "scan", "job", ...]}`` to choose topics.
"""

from __future__ import annotations

import asyncio
import logging
from collections import OrderedDict, deque

from starlette.websockets import WebSocket, WebSocketDisconnect

from fluxprobe.contract import WS_TOPICS

__all__ = ["Hub", "TOPICS"]

log = logging.getLogger(__name__)

TOPICS = WS_TOPICS


class _Feed:
    def __init__(self, buffer: int) -> None:
        self.topics = set(TOPICS)
        self.latest: OrderedDict[str, dict] = OrderedDict()
        self.events: deque[dict] = deque(maxlen=buffer)
        self.buffer = buffer
        self.dropped = 0
        self.ready = asyncio.Event()

    def offer(self, topic: str, msg: dict, key: str | None) -> None:
        if topic not in self.topics:
            return
        if key is not None:
            self.latest.pop(key, None)
            self.latest[key] = msg
            while len(self.latest) > self.buffer:
                self.latest.popitem(last=False)
                self.dropped += 1
        else:
            if len(self.events) == self.events.maxlen:
                self.dropped += 1
            self.events.append(msg)
        self.ready.set()

    def take(self) -> list[dict]:
        out = list(self.events) + list(self.latest.values())
        self.events.clear()
        self.latest.clear()
        self.ready.clear()
        return out


class Hub:
    def __init__(self, max_rate_hz: float, buffer: int) -> None:
        self.interval_s = 1.0 / max_rate_hz
        self.buffer = buffer
        self.feeds: set[_Feed] = set()

    def publish(self, topic: str, msg: dict, key: str | None = None) -> None:
        """Offer ``msg`` to every client (call on the event loop; never blocks)."""
        for f in list(self.feeds):
            f.offer(topic, msg, key)

    async def serve(self, ws: WebSocket, user) -> None:
        feed = _Feed(self.buffer)
        self.feeds.add(feed)
        await ws.send_json(
            {
                "type": "hello",
                "user": user.name,
                "role": user.role,
                "topics": sorted(feed.topics),
                "max_rate_hz": 1.0 / self.interval_s,
            }
        )

        async def receive() -> None:
            while True:
                msg = await ws.receive_json()
                if isinstance(msg, dict) and isinstance(msg.get("subscribe"), list):
                    feed.topics = {t for t in msg["subscribe"] if t in TOPICS}
                    await ws.send_json({"type": "subscribed", "topics": sorted(feed.topics)})

        reader = asyncio.create_task(receive())
        try:
            while not reader.done():
                ready = asyncio.create_task(feed.ready.wait())
                await asyncio.wait({ready, reader}, return_when=asyncio.FIRST_COMPLETED)
                ready.cancel()
                if reader.done():
                    break
                dropped, feed.dropped = feed.dropped, 0
                for m in feed.take():
                    await ws.send_json(m)
                if dropped:
                    await ws.send_json({"type": "dropped", "n_messages": dropped})
                await asyncio.sleep(self.interval_s)  # the rate bound
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            self.feeds.discard(feed)
            reader.cancel()
            try:
                await reader
            except BaseException:
                pass
