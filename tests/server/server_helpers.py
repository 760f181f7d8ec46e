"""Helpers of the server tests: tokens, a uvicorn server in a thread, a daemon process."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_tokens(data_dir: Path) -> dict[str, str]:
    """admin, operator, operator2, analyst, analyst2 → secret."""
    from fluxprobe.server.auth import TokenStore
    from fluxprobe.server.db import Database

    db = Database(Path(data_dir) / "fluxprobe.db")
    store = TokenStore(db)
    out = {}
    for name, role in (
        ("admin", "admin"),
        ("operator", "operator"),
        ("operator2", "operator"),
        ("analyst", "analyst"),
        ("analyst2", "analyst"),
    ):
        out[name] = store.create(name, role)[1]
    db.close()
    return out


def wait_until(pred, timeout_s: float, what: str, poll_s: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)


class ThreadServer:
    """``build_app(settings)`` served by a real uvicorn in a thread on a free port."""

    def __init__(self, data_dir: Path, serve_config: bool = False, **overrides) -> None:
        import uvicorn

        from fluxprobe.server import build_app, load_settings

        self.port = free_port()
        kw = {"lab_scene": "tones", "sim_paced": False, "cancel_grace_s": 3.0, **overrides}
        self.settings = load_settings(data_dir=str(data_dir), port=self.port, **kw)
        self.app = build_app(self.settings)
        if serve_config:  # the uvicorn configuration of ``fluxprobe serve`` (its limits)
            from fluxprobe.server.limits import uvicorn_config

            config = uvicorn_config(self.app, self.settings)
        else:
            config = uvicorn.Config(
                self.app, host="127.0.0.1", port=self.port, log_level="warning", lifespan="on"
            )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.url = f"http://127.0.0.1:{self.port}"
        self._http: httpx.Client | None = None

    @property
    def http(self) -> httpx.Client:
        """One shared client for the module's requests (``httpx.get`` makes a client, and
        an SSL context, ~30-50 ms of CPU, per call)."""
        if self._http is None:
            self._http = httpx.Client(timeout=30)
        return self._http

    def __enter__(self) -> ThreadServer:
        self.thread.start()
        wait_until(
            lambda: self.server.started or not self.thread.is_alive(), 120, "uvicorn to start"
        )
        assert self.server.started, "server failed to start"
        return self

    def __exit__(self, *exc) -> None:
        if self._http is not None:
            self._http.close()
        self.server.should_exit = True
        self.thread.join(60)


class Daemon:
    """``fluxprobe serve`` in its own process (real signals)."""

    def __init__(self, data_dir: Path, port: int, env: dict | None = None) -> None:
        self.data_dir, self.port = Path(data_dir), port
        self.url = f"http://127.0.0.1:{port}"
        self.env = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "FLUXPROBE_LAB_SCENE": "tones",
            "FLUXPROBE_SIM_PACED": "false",
            "FLUXPROBE_LOG_LEVEL": "INFO",
            **(env or {}),
        }
        self.proc: subprocess.Popen | None = None

    def start(self) -> Daemon:
        self.log = open(self.data_dir / f"daemon-{time.monotonic_ns()}.log", "w")
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fluxprobe.cli",
                "serve",
                "--data-dir",
                str(self.data_dir),
                "--port",
                str(self.port),
            ],
            cwd=ROOT,
            env=self.env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )

        def up(http: httpx.Client) -> bool:
            if self.proc.poll() is not None:
                raise AssertionError(
                    f"daemon exited with {self.proc.returncode}: "
                    + Path(self.log.name).read_text()[-2000:]
                )
            try:
                h = http.get(self.url + "/api/v1/health").json()
            except httpx.HTTPError:
                return False
            return h["devices"].get("worker") == "ready"

        with httpx.Client(timeout=1) as http:  # one client: each costs an SSL context
            wait_until(lambda: up(http), 120, "the daemon to come up", poll_s=0.1)
        return self

    def signal(self, sig: int, timeout_s: float = 60) -> int:
        self.proc.send_signal(sig)
        code = self.proc.wait(timeout_s)
        self.log.close()
        return code

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.signal(signal.SIGTERM)
