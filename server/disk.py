"""Free space under the daemon's data directory: what ``/health`` reports and what the
hardware queue checks before it starts a run (issue 14, finding 3)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

__all__ = ["disk_public"]

log = logging.getLogger(__name__)


def disk_public(path: Path, reserve_bytes: int, full_bytes: int) -> dict:
    """The :class:`fluxprobe.contract.DiskPublic` of the file system holding ``path``.

    Parameters
    ----------
    path : Path
        A directory on the disk (the daemon's ``data_dir``).
    reserve_bytes, full_bytes : int
        Below ``reserve_bytes`` free the state is ``low``, at or below ``full_bytes``
        ``full``.

    Returns
    -------
    dict
        ``state`` (ok / low / full), ``free_bytes`` (available to this user, bytes),
        ``reserve_bytes``, ``full_bytes``.  A file system that cannot be asked counts as
        full (free 0): nothing can be written where nothing can be measured.
    """
    try:
        st = os.statvfs(path)
        free = int(st.f_bavail) * int(st.f_frsize)
    except OSError as exc:
        log.error("free space of %s: %s", path, exc)
        free = 0
    state = "full" if free <= full_bytes else "low" if free < reserve_bytes else "ok"
    return {
        "state": state,
        "free_bytes": free,
        "reserve_bytes": int(reserve_bytes),
        "full_bytes": int(full_bytes),
    }
