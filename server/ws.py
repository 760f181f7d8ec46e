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
:data:`fluxprobe.contract_ws.WS_MESSAGES`, the one definition
the OpenAPI document lists.
The client may send ``{"subscribe": ["rate", "scan", "job", ...]}`` to choose topics.

Revocation.  A feed lives no longer than its token: :meth:`Hub.revoke` (called by
``DELETE /tokens/{id}``) closes that token's feeds at once, and each feed re-checks its
token every ``ws_auth_recheck_s`` (a token revoked by ``fluxprobe token revoke``, outside
the daemon).  Either way the close code is 1008 (policy violation), reason "token revoked".
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import TYPE_CHECKING

from starlette.websockets import WebSocket, WebSocketDisconnect

from fluxprobe.contract_ws import WS_TOPICS

if TYPE_CHECKING:
    from .auth import User

__all__ = ["Hub", "TOPICS", "REVOKED_CLOSE_CODE"]

log = logging.getLogger(__name__)

TOPICS = WS_TOPICS
REVOKED_CLOSE_CODE = 1008  # RFC 6455: policy violation


class _Feed:
    """One client's pending messages, in the order they were offered.

    A state (a message with a key) offered again replaces the pending one and moves to
    the end, so a client never receives an older state after a newer event (a scan's last
    progress arrives before its ``run complete``); events beyond ``buffer`` drop the
    oldest.  Messages are kept as JSON text, encoded once for every client.
    """

    def __init__(self, buffer: int, user_id: str) -> None:
        self.user_id = user_id
        self.revoked = False
        self.loop = asyncio.get_running_loop()  # made in Hub.serve, on the event loop
        self.topics = set(TOPICS)
        self.pending: OrderedDict[tuple, str] = OrderedDict()
        self.events: deque[tuple] = deque()
        self.n_states = 0
        self.buffer = buffer
        self.dropped = 0
        self.ready = asyncio.Event()
        self._seq = 0

    def offer(self, topic: str, text: str, key: str | None) -> None:
        if topic not in self.topics:
            return
        if key is not None:
            if self.pending.pop(("s", key), None) is None:
                self.n_states += 1
            self.pending[("s", key)] = text
            while self.n_states > self.buffer:
                oldest = next(k for k in self.pending if k[0] == "s")
                del self.pending[oldest]
                self.n_states -= 1
                self.dropped += 1
        else:
            self._seq += 1
            k = ("e", self._seq)
            self.pending[k] = text
            self.events.append(k)
            if len(self.events) > self.buffer:
                del self.pending[self.events.popleft()]
                self.dropped += 1
        self.ready.set()

    def take(self) -> list[str]:
        out = list(self.pending.values())
        self.pending.clear()
        self.events.clear()
        self.n_states = 0
        self.ready.clear()
        return out


def _encode(msg: dict) -> str:
    return json.dumps(msg, separators=(",", ":"), ensure_ascii=False)


class Hub:
    """The feeds of the connected clients.

    Parameters
    ----------
    max_rate_hz : float
        Most flushes per second and client.
    buffer : int
        Messages kept per client (events; states coalesce per key).
    still_valid : callable(user) -> bool, optional
        Whether a feed's user may still listen (its token not revoked); asked every
        ``recheck_s`` seconds, in a worker thread.
    recheck_s : float
        Seconds between those checks.
    """

    def __init__(
        self,
        max_rate_hz: float,
        buffer: int,
        still_valid: Callable[[User], bool] | None = None,
        recheck_s: float = 2.0,
    ) -> None:
        self.interval_s = 1.0 / max_rate_hz
        self.buffer = buffer
        self.still_valid = still_valid
        self.recheck_s = recheck_s
        self.feeds: set[_Feed] = set()

    def revoke(self, user_id: str) -> int:
        """Close every feed of ``user_id`` (a revoked token) now; returns how many.

        Safe from any thread (a sync route's worker thread included).
        """
        n = 0
        for f in list(self.feeds):
            if f.user_id == user_id:
                f.revoked = True
                f.loop.call_soon_threadsafe(f.ready.set)
                n += 1
        return n

    def publish(self, topic: str, msg: dict, key: str | None = None) -> None:
        """Offer ``msg`` to every client (call on the event loop; never blocks)."""
        text = None
        for f in list(self.feeds):
            if topic in f.topics:
                text = text if text is not None else _encode(msg)
                f.offer(topic, text, key)

    async def serve(self, ws: WebSocket, user: User) -> None:
        feed = _Feed(self.buffer, user.id)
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

        async def recheck() -> None:
            assert self.still_valid is not None  # started only when there is one
            while not feed.revoked:
                await asyncio.sleep(self.recheck_s)
                if not await asyncio.to_thread(self.still_valid, user):
                    feed.revoked = True
                    feed.ready.set()

        reader = asyncio.create_task(receive())
        checker = asyncio.create_task(recheck()) if self.still_valid is not None else None
        try:
            while not reader.done():
                ready = asyncio.create_task(feed.ready.wait())
                await asyncio.wait({ready, reader}, return_when=asyncio.FIRST_COMPLETED)
                ready.cancel()
                if reader.done():
                    break
                if feed.revoked:
                    await ws.close(code=REVOKED_CLOSE_CODE, reason="token revoked")
                    break
                dropped, feed.dropped = feed.dropped, 0
                for m in feed.take():
                    await ws.send_text(m)
                if dropped:
                    await ws.send_json({"type": "dropped", "n_messages": dropped})
                await asyncio.sleep(self.interval_s)  # the rate bound
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            self.feeds.discard(feed)
            for t in (reader, checker):
                if t is None:
                    continue
                t.cancel()
                try:
                    await t
                except BaseException:
                    pass
