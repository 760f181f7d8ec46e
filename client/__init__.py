"""The Python HTTP client of the fluxprobe daemon (httpx + the root's wire contract).

It imports nothing of ours but the root package (:mod:`fluxprobe.contract`,
:mod:`fluxprobe.errors`)::

    from fluxprobe.client import Client

    with Client("http://127.0.0.1:8765", token) as c:
        acq = c.acquire(exposure_s=0.5, wait=True)
"""

from .http import API_PREFIX, AsyncClient, Client, Feed, raise_for_error

__all__ = ["API_PREFIX", "AsyncClient", "Client", "Feed", "raise_for_error"]
