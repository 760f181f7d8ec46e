"""Fixtures of the server tests: one real daemon (uvicorn + Dask + device worker) per module."""

from __future__ import annotations

import pytest
from server_helpers import ThreadServer, make_tokens


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A running daemon on the simulated lab (tones scene, unpaced) and its tokens."""
    data = tmp_path_factory.mktemp("daemon")
    tokens = make_tokens(data)
    with ThreadServer(data) as srv:
        srv.tokens = tokens
        yield srv


@pytest.fixture
def clients(lab):
    from fluxprobe.client.http import Client

    class _Clients(dict):  # made on first use: each Client costs an SSL context (~30 ms)
        def __missing__(self, name: str) -> Client:
            self[name] = Client(lab.url, lab.tokens[name])
            return self[name]

    cs = _Clients()
    yield cs
    for c in cs.values():
        c.close()
