"""A cluster that shares nothing with the daemon: an S3-protocol server (moto), a Dask
scheduler and workers, each its own process with a private temp dir (cwd, HOME, TMPDIR,
Dask scratch), the workers in their own mount namespace where the daemon's data dir is an
empty tmpfs (``unshare -m``, as root), so nothing of it can be read or written there."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
from server_helpers import free_port, wait_until

BIN = Path(sys.executable).parent


def can_hide_dirs() -> bool:
    """Whether ``unshare -m`` and a tmpfs mount work here (root in a permissive sandbox)."""
    if shutil.which("unshare") is None:
        return False
    r = subprocess.run(
        ["unshare", "-m", "sh", "-c", "mount -t tmpfs none /mnt && umount /mnt"],
        capture_output=True,
    )
    return r.returncode == 0


class Proc:
    """A child process whose output goes to ``<home>/log.txt``."""

    def __init__(self, name: str, argv: list[str], home: Path, env: dict) -> None:
        self.name, self.home = name, home
        self._terminated = False
        home.mkdir(parents=True, exist_ok=True)
        (home / "tmp").mkdir(exist_ok=True)
        self.log_path = home / "log.txt"
        self._log = open(self.log_path, "w")
        full_env = {
            "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
            "HOME": str(home),
            "TMPDIR": str(home / "tmp"),
            "LANG": "C.UTF-8",
            **env,
        }
        self.proc = subprocess.Popen(
            argv, cwd=home, env=full_env, stdout=self._log, stderr=subprocess.STDOUT
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def kill(self) -> None:
        if self.alive():
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def terminate(self) -> None:
        """SIGTERM without waiting (:meth:`stop` waits)."""
        if self.alive() and not self._terminated:
            self.proc.send_signal(signal.SIGTERM)
            self._terminated = True

    def stop(self) -> None:
        if self.alive():
            self.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()
        self._log.close()


def start_moto(home: Path) -> tuple[Proc, str]:
    """moto's S3 server on loopback; its endpoint URL."""
    port = free_port()
    p = Proc("moto", [str(BIN / "moto_server"), "-H", "127.0.0.1", "-p", str(port)], home, {})
    url = f"http://127.0.0.1:{port}"

    def up():
        assert p.alive(), p.log()
        try:
            return httpx.get(url, timeout=1).status_code < 500
        except httpx.HTTPError:
            return False

    wait_until(up, 30, "the S3 server", poll_s=0.1)
    return p, url


def start_scheduler(home: Path, env: dict, wait: bool = True) -> tuple[Proc, str]:
    """``dask scheduler`` on a free port; ``wait=False``: do not wait for it to listen
    (workers started meanwhile retry until it does; :func:`wait_scheduler`)."""
    port = free_port()
    argv = [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port)]
    argv += ["--no-dashboard", "--preload", "fluxprobe.server.tasks"]
    p = Proc("scheduler", argv, home, env)
    addr = f"tcp://127.0.0.1:{port}"
    if wait:
        wait_scheduler(p)
    return p, addr


def wait_scheduler(p: Proc) -> None:
    wait_until(lambda: "Scheduler at:" in p.log() or not p.alive(), 60, "the scheduler")
    assert p.alive(), p.log()


def start_worker(
    name: str,
    home: Path,
    scheduler: str,
    env: dict,
    hide: list[Path] | None = None,
    wait: bool = True,
) -> Proc:
    """``dask worker`` (no nanny: a killed worker stays dead) with one thread, the job
    tasks preloaded (as docs/deploy.md advises); the paths ``hide`` overmounted by empty
    tmpfs in its own mount namespace."""
    argv = [str(BIN / "dask"), "worker", scheduler, "--no-nanny", "--nthreads", "1"]
    argv += ["--name", name, "--local-directory", str(home / "scratch"), "--no-dashboard"]
    argv += ["--host", "127.0.0.1", "--preload", "fluxprobe.server.tasks"]
    if hide:
        mounts = " && ".join(f"mount -t tmpfs -o size=1m none '{d}'" for d in hide)
        argv = ["unshare", "-m", "sh", "-c", f'{mounts} && exec "$@"', "sh", *argv]
    p = Proc(name, argv, home, env)
    if wait:
        wait_registered(p)
    return p


def wait_registered(p: Proc) -> None:
    wait_until(
        lambda: "Registered to:" in p.log() or not p.alive(), 60, f"worker {p.name} to register"
    )
    assert p.alive(), p.log()


def wait_gone(p: Proc, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while p.alive() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not p.alive(), f"{p.name} still running"
