"""The synchronous WebSocket feed of :meth:`Client.watch <fluxprobe.client.http.Client.watch>`."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from fluxprobe import errors as _cerr

if TYPE_CHECKING:
    from websockets.sync.client import ClientConnection

__all__ = ["Feed"]


class Feed:
    """A synchronous WebSocket feed: iterate for messages (dicts), ``recv(timeout_s)``."""

    def __init__(self, ws: ClientConnection, topics: list[str] | None) -> None:
        self.ws = ws
        self.hello = self._decode(ws.recv(timeout=10))
        if self.hello.get("type") != "hello":
            raise _cerr.AuthenticationError(f"WebSocket refused: {self.hello}")
        if topics is not None:
            ws.send(json.dumps({"subscribe": list(topics)}))

    @staticmethod
    def _decode(raw: str | bytes) -> dict[str, Any]:
        msg: dict[str, Any] = json.loads(raw)
        return msg

    def recv(self, timeout_s: float | None = None) -> dict[str, Any]:
        from websockets.exceptions import ConnectionClosed

        try:
            return self._decode(self.ws.recv(timeout=timeout_s))
        except ConnectionClosed as exc:
            raise _cerr.ApiError(f"WebSocket closed: {exc}") from None

    def __iter__(self) -> Iterator[dict[str, Any]]:
        while True:
            yield self.recv()

    def close(self) -> None:
        self.ws.close()

    def __enter__(self) -> Feed:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
