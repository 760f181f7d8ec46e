"""Fixtures of the driver tests: the fake PHLib build and a byte-level serial script."""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import threading
import tty
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import pytest

HERE = Path(__file__).parent


def _build(tmp: Path, name: str, *defines: str) -> Path:
    out = tmp / name
    cmd = ["gcc", "-shared", "-fPIC", "-O1", *defines, "-o", str(out), str(HERE / "fake_phlib.c")]
    subprocess.run(cmd, check=True, capture_output=True, timeout=60)
    return out


@pytest.fixture(scope="session")
def fake_phlib(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Paths of the fake PHLib: ``new`` (3.0 API) and ``old`` (2.x CFD setters)."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available to build the fake PHLib")
    tmp = tmp_path_factory.mktemp("phlib")
    return {"new": _build(tmp, "libph300.so"), "old": _build(tmp, "libph300_old.so", "-DOLD_API")}


@contextmanager
def _expected_protocol(
    pairs: Sequence[tuple[bytes, bytes | None]], timeout_s: float = 2.0
) -> Iterator[str]:
    """A pty whose far end expects exactly ``pairs`` (request bytes → reply bytes).

    Yields the port name for the driver.  A reply of None sends nothing (the driver must
    time out).  On exit, asserts that every request arrived in order, byte for byte, and
    that nothing else was sent.
    """
    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    errors: list[str] = []
    served = [0]
    done = threading.Event()

    def serve() -> None:
        buf = b""
        for request, reply in pairs:
            while len(buf) < len(request):
                ready, _, _ = select.select([master], [], [], timeout_s)
                if not ready:
                    errors.append(f"timed out waiting for {request!r}; got {buf!r}")
                    return
                buf += os.read(master, 4096)
            got, buf = buf[: len(request)], buf[len(request) :]
            if got != request:
                errors.append(f"expected request {request!r}, got {got!r}")
                return
            if reply:
                os.write(master, reply)
            served[0] += 1
        extra = buf
        while not done.is_set():
            ready, _, _ = select.select([master], [], [], 0.02)
            if ready:
                extra += os.read(master, 4096)
        if extra:
            errors.append(f"unexpected bytes after the script: {extra!r}")

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield port
    finally:
        done.set()
        thread.join(timeout_s + 1)
        os.close(master)
        os.close(slave)
    assert not errors, errors[0]
    assert served[0] == len(pairs), f"only {served[0]} of {len(pairs)} exchanges happened"


@pytest.fixture
def expected_protocol():
    """``with expected_protocol([(request, reply), ...]) as port: ...`` (pymeasure-style)."""
    return _expected_protocol
