"""A daemon on a small, real tmpfs that a test fills and frees (run inside ``unshare -rm``).

``unshare -rm python fullfs_ns.py MOUNT SIZE PORT LOG`` mounts a tmpfs of ``SIZE`` at
``MOUNT`` (a mount namespace of its own: nobody outside sees it), starts ``fluxprobe serve
--data-dir MOUNT/data --port PORT`` (its output in ``LOG``, outside the tmpfs), writes API
tokens into its database, prints them as one JSON line and then obeys one command
per stdin line, answering one line on stdout:

* ``fill`` – write zeros to ``MOUNT/filler`` until the file system says ENOSPC → ``filled N``,
  and keep it full: every 5 ms the filler takes whatever space was freed (a failed write
  that removes its temporary file frees some), as other users of a full disk would;
* ``free`` – stop filling, delete the filler → ``freed N`` (bytes free after);
* ``df`` – ``free N``;
* ``quit`` – SIGTERM the daemon, wait → ``bye CODE``.

The network namespace is the test's, so the test drives the daemon over loopback.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path


def free_bytes(path: Path) -> int:
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def fill(path: Path) -> int:
    n = 0
    block = b"\0" * 65536
    with open(path, "ab", buffering=0) as fh:
        for size in (65536, 4096, 512, 1):
            while True:
                try:
                    n += fh.write(block[:size])
                except OSError as exc:
                    if exc.errno != errno.ENOSPC:
                        raise
                    break
    return n


def main() -> int:
    mount, size, port, log = Path(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "none", str(mount)], check=True)
    data = mount / "data"
    data.mkdir()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from server_helpers import make_tokens

    with open(log, "w") as out:
        daemon = subprocess.Popen(
            [sys.executable, "-m", "fluxprobe.cli", "serve", "--data-dir", str(data)]
            + ["--port", port],
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    tokens = make_tokens(data)  # while the daemon starts (SQLite in WAL mode: both write)
    print(json.dumps(tokens), flush=True)
    filler = mount / "filler"
    stop = threading.Event()
    holder = None

    def hold() -> None:
        while not stop.wait(0.005):
            fill(filler)

    for line in sys.stdin:
        cmd = line.strip()
        if cmd == "fill":
            print(f"filled {fill(filler)}", flush=True)
            stop.clear()
            holder = threading.Thread(target=hold, daemon=True)
            holder.start()
        elif cmd == "free":
            stop.set()
            if holder is not None:
                holder.join()
            filler.unlink(missing_ok=True)
            print(f"freed {free_bytes(mount)}", flush=True)
        elif cmd == "df":
            print(f"free {free_bytes(mount)}", flush=True)
        elif cmd == "quit":
            break
    daemon.send_signal(signal.SIGTERM)
    try:
        code = daemon.wait(20)
    except subprocess.TimeoutExpired:
        daemon.kill()
        code = daemon.wait()
    print(f"bye {code}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
