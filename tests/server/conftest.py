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

    cs = {name: Client(lab.url, tok) for name, tok in lab.tokens.items()}
    yield cs
    for c in cs.values():
        c.close()
