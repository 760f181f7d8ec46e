"""The WebSocket feed buffer: order, coalescing and bounded drops (pure, no server)."""

from __future__ import annotations

import asyncio
import json

from fluxprobe.server.ws import _encode, _Feed


def _feed(buffer: int) -> _Feed:
    async def make():
        return _Feed(buffer, "user-id")

    return asyncio.run(make())


def test_a_newer_state_is_delivered_after_an_earlier_event_and_before_a_later_one():
    f = _feed(8)
    f.offer("scan", _encode({"type": "scan_progress", "done": 1}), "scan:a")
    f.offer("run", _encode({"type": "run", "state": "running"}), None)
    f.offer("scan", _encode({"type": "scan_progress", "done": 9}), "scan:a")
    f.offer("run", _encode({"type": "run", "state": "complete"}), None)
    got = [json.loads(t) for t in f.take()]
    assert got == [
        {"type": "run", "state": "running"},
        {"type": "scan_progress", "done": 9},  # coalesced: only the latest, in its place
        {"type": "run", "state": "complete"},
    ]
    assert f.take() == [] and f.dropped == 0


def test_events_beyond_the_buffer_drop_the_oldest_and_are_counted():
    f = _feed(3)
    for i in range(5):
        f.offer("job", _encode({"i": i}), None)
    f.offer("rate", _encode({"r": 1}), "rate")
    assert [json.loads(t) for t in f.take()] == [{"i": 2}, {"i": 3}, {"i": 4}, {"r": 1}]
    assert f.dropped == 2


def test_states_beyond_the_buffer_drop_the_oldest_state_only():
    f = _feed(2)
    f.offer("job", _encode({"e": 0}), None)
    for k in "abc":
        f.offer("job", _encode({"k": k}), k)
    assert [json.loads(t) for t in f.take()] == [{"e": 0}, {"k": "b"}, {"k": "c"}]
    assert f.dropped == 1


def test_topics_not_subscribed_are_not_buffered():
    f = _feed(4)
    f.topics = {"scan"}
    f.offer("rate", _encode({"r": 1}), "rate")
    assert f.take() == []
