"""Datasets: the acquisition and scan stores the daemon wrote, in ``<data_dir>/datasets``.

The database row says who owns a store and which run made it; everything else
(resolution, exposure, counts, completeness) is read from the store itself, which is the
authority (``storage/FORMAT.md``).

Uploads (``POST /datasets``) become acquisition stores like the ones acquisitions write
(:mod:`storage.ingest`): jobs, ``/ticks`` and deletion treat them alike.  The uploaded file
is spooled to ``<data_dir>/uploads``, imported into a store there and moved into
``datasets/`` only once it is complete; its row is written last, so a refused upload
leaves nothing.  The store's ``upload`` attribute records the file's name, type and size
(``origin: "upload"`` in the description).  Leftovers of an interrupted upload are
removed when the daemon starts.
"""

from __future__ import annotations

import io
import logging
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import Conflict, InputError, NotFound, PermissionDenied, StorageError
from fluxprobe.storage import open_acquisition, open_scan, write_ptu
from fluxprobe.storage.ingest import import_stream_file
from fluxprobe.storage.layout import CHUNK_RECORDS
from fluxprobe.storage.ptu import iter_ptu
from fluxprobe.storage.tttr_records import PICOHARP_T2_WRAP

from .auth import User
from .db import Database, new_id, utc_now

if TYPE_CHECKING:
    from fluxprobe.storage.acquisition import AcquisitionReader

__all__ = ["Datasets"]

log = logging.getLogger(__name__)


class Datasets:
    def __init__(self, db: Database, data_dir: Path) -> None:
        self.db = db
        self.root = data_dir / "datasets"
        self.root.mkdir(parents=True, exist_ok=True)
        self.spool = data_dir / "uploads"
        shutil.rmtree(self.spool, ignore_errors=True)  # an interrupted upload's leftovers
        self.spool.mkdir(parents=True, exist_ok=True)

    def add_upload(
        self,
        owner: User,
        src: Path,
        filename: str,
        *,
        resolution_s: str | None = None,
        exposure_s: float | None = None,
        suffix: str | None = None,
    ) -> dict:
        """Import an uploaded file (spooled at ``src``) as an acquisition dataset.

        Parameters
        ----------
        src : Path
            The spooled file (left in place; the caller deletes it).
        filename : str
            The uploaded file's name.
        suffix : str, optional
            Its type (.npy, .ptu, .pt2, .pt3; default: the name's suffix).
        resolution_s : str, optional
            Tick length in seconds (exact decimal); required for .npy.
        exposure_s : float, optional
            Exposure in seconds instead of (last tick + 1)·Q or the file's.

        Raises
        ------
        InputError
            The readers' one-line refusal (nothing is stored).
        """
        ds_id = new_id("ds")
        tmp = self.spool / f"{ds_id}.zarr"
        path = self.root / f"{ds_id}.zarr"
        size = src.stat().st_size
        meta = {
            "upload": {
                "filename": filename,
                "type": (suffix or Path(filename).suffix).lower().lstrip("."),
                "size_bytes": size,
                "owner": owner.name,
                "uploaded_utc": utc_now(),
            }
        }
        try:
            as_named = Path(filename).suffix.lower() == (suffix or Path(filename).suffix.lower())
            import_stream_file(
                src,
                tmp,
                name=filename if as_named else f"{filename}{suffix}",
                resolution_s=resolution_s,
                exposure_s=exposure_s,
                metadata=meta,
            )
            os.replace(tmp, path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        row = {
            "id": ds_id,
            "kind": "acquisition",
            "path": str(path),
            "owner": owner.name,
            "owner_id": owner.id,
            "source_id": None,
            "created_utc": utc_now(),
        }
        try:
            self.db.execute(
                "INSERT INTO datasets(id, kind, path, owner, owner_id, source_id, "
                "created_utc) VALUES (:id, :kind, :path, :owner, :owner_id, "
                ":source_id, :created_utc)",
                row,
            )
        except BaseException:
            shutil.rmtree(path, ignore_errors=True)
            raise
        log.info("dataset %s: upload %r (%d bytes) by %s", ds_id, filename, size, owner.name)
        return row

    def create(self, kind: str, owner: User, source_id: str) -> dict:
        ds_id = new_id("ds")
        path = self.root / f"{ds_id}.zarr"
        row = {
            "id": ds_id,
            "kind": kind,
            "path": str(path),
            "owner": owner.name,
            "owner_id": owner.id,
            "source_id": source_id,
            "created_utc": utc_now(),
        }
        self.db.execute(
            "INSERT INTO datasets(id, kind, path, owner, owner_id, source_id, "
            "created_utc) VALUES (:id, :kind, :path, :owner, :owner_id, "
            ":source_id, :created_utc)",
            row,
        )
        return row

    def row(self, ds_id: str) -> dict:
        r = self.db.one("SELECT * FROM datasets WHERE id = ?", (ds_id,))
        if r is None:
            raise NotFound(f"no dataset {ds_id!r}")
        return r

    def list_rows(self) -> list[dict]:
        return self.db.all("SELECT * FROM datasets ORDER BY created_utc")

    def public(self, r: dict) -> dict:
        """The dataset's description from its row and its store."""
        out = {k: r[k] for k in ("id", "kind", "owner", "created_utc", "source_id")}
        out["origin"] = "run" if r["source_id"] else "upload"
        path = Path(r["path"])
        if not path.exists():
            return {**out, "complete": False, "n_records": 0}
        try:
            if r["kind"] == "acquisition":
                a = open_acquisition(path)
                out.update(
                    resolution_s=a.resolution_s,
                    exposure_s=a.exposure_s,
                    n_records=a.n_records,
                    complete=a.complete,
                )
                upload = a.attrs.get("upload")
                if isinstance(upload, dict):
                    out.update(origin="upload", filename=upload.get("filename"))
            else:
                s = open_scan(path)
                out.update(
                    resolution_s=s.resolution_s,
                    exposure_s=s.dwell_time_s,
                    n_records=int(s.offsets[s.pixels_done]) if s.pixels_done else 0,
                    complete=s.complete,
                    nx=s.nx,
                    ny=s.ny,
                    pixels_done=s.pixels_done,
                )
        except StorageError as exc:
            out.update(complete=False, n_records=0, error=str(exc).splitlines()[0])
        return out

    def delete(self, ds_id: str, user: User, busy: set[str]) -> None:
        r = self.row(ds_id)
        if r["owner_id"] != user.id and user.role != "admin":
            raise PermissionDenied(f"dataset {ds_id} belongs to {r['owner']!r}")
        if ds_id in busy:
            raise Conflict(f"dataset {ds_id} is in use (being written or by a queued job)")
        shutil.rmtree(r["path"], ignore_errors=True)
        self.db.execute("DELETE FROM datasets WHERE id = ?", (ds_id,))

    def ticks(
        self, ds_id: str, fmt: str, pixel: int | None, channel: int | None
    ) -> tuple[Iterator[bytes], int]:
        """The photons of an acquisition (or of one scan pixel) as ``.npy`` or ``.ptu``:
        (the file's bytes in pieces, its length in bytes).

        An acquisition is streamed a store chunk at a time (the daemon holds one chunk,
        not the file: a 9.6 M-photon export took +354 MB when built whole); a channel's
        photons are counted in a first pass (over the 1-byte channels for ``.npy``).  A
        scan pixel's ticks (one dwell's worth) are built in memory.
        """
        r = self.row(ds_id)
        if fmt not in ("npy", "ptu"):
            raise InputError(f"format must be 'npy' or 'ptu', got {fmt!r}")
        path = Path(r["path"])
        if not path.exists():
            raise NotFound(f"dataset {ds_id} has no data yet")
        if r["kind"] == "acquisition":
            if pixel is not None:
                raise InputError(f"dataset {ds_id} is an acquisition: drop pixel=")
            a = open_acquisition(path)
            if fmt == "npy":
                return _npy_stream(a, channel)
            return _ptu_stream(a, channel, f"fluxprobe dataset {ds_id}")
        else:
            s = open_scan(path)
            if pixel is None:
                raise InputError(f"dataset {ds_id} is a {s.nx}x{s.ny} scan: give pixel=INDEX")
            if not 0 <= pixel < s.pixels_done:
                raise InputError(f"pixel {pixel} not acquired (0..{s.pixels_done - 1} are)")
            ticks, q, exposure = s.pixel_ticks(pixel), s.resolution_s, s.dwell_time_s
            chans = None
        if fmt == "npy":
            buf = io.BytesIO()
            np.save(buf, np.ascontiguousarray(ticks, dtype=np.int64), allow_pickle=False)
            data = buf.getvalue()
            return iter([data]), len(data)

        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "ticks.ptu"
            ch = None if chans is None else np.minimum(chans, 4)
            write_ptu(
                out,
                ticks,
                q,
                channels=ch,
                exposure_s=exposure,
                comment=f"fluxprobe dataset {ds_id}",
            )
            data = out.read_bytes()
            return iter([data]), len(data)


def _chunk_ranges(a: AcquisitionReader) -> list[tuple[int, int]]:
    n = a.n_records  # fixed when the reader was opened: a live store streams what was then
    return [(i, min(i + CHUNK_RECORDS, n)) for i in range(0, n, CHUNK_RECORDS)]


def _ptu_stream(
    a: AcquisitionReader, channel: int | None, comment: str
) -> tuple[Iterator[bytes], int]:
    """An acquisition (of one channel or all) as a PicoHarp T2 ``.ptu``, one store chunk at
    a time (:func:`fluxprobe.storage.ptu.iter_ptu`): (the pieces, the length in bytes)."""
    ranges = _chunk_ranges(a)
    if channel is None:
        n = ranges[-1][1] if ranges else 0
        last = int(a.read_ticks(n - 1, n)[0]) if n else 0
    else:  # a first pass: the header counts the records
        n = last = 0
        for i, j in ranges:
            t = a.read_ticks(i, j, channel=channel)
            if t.size:
                n, last = n + t.size, int(t[-1])

    def chunks() -> Iterator[tuple[npt.NDArray[np.int64], npt.NDArray[np.integer]]]:
        for i, j in ranges:
            c = a.read_channels(i, j)
            t = a.read_ticks(i, j)
            if channel is not None:
                keep = c == channel
                t, c = t[keep], c[keep]
            yield t, np.minimum(c, 4)

    pieces = iter_ptu(
        chunks(),
        a.resolution_s,
        n_photons=n,
        last_tick=last,
        exposure_s=a.exposure_s,
        comment=comment,
    )
    header = next(pieces)
    n_records = n + (last // PICOHARP_T2_WRAP if n else 0)

    def all_pieces() -> Iterator[bytes]:
        yield header
        yield from pieces

    return all_pieces(), len(header) + 4 * n_records


def _npy_stream(a: AcquisitionReader, channel: int | None) -> tuple[Iterator[bytes], int]:
    """An acquisition's ticks (int64, of one channel or all) as a ``.npy`` file, one store
    chunk at a time: (the pieces, the length in bytes).  ``a`` is an open reader: its
    record count is fixed when it was opened, so a store still being written streams
    the records committed then."""
    ranges = _chunk_ranges(a)
    if channel is None:
        n = a.n_records
    else:
        n = sum(int((a.read_channels(i, j) == channel).sum()) for i, j in ranges)
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        head, {"descr": np.dtype("<i8").str, "fortran_order": False, "shape": (n,)}
    )
    header = head.getvalue()

    def pieces() -> Iterator[bytes]:
        yield header
        for i, j in ranges:
            t = a.read_ticks(i, j, channel=channel)
            yield np.ascontiguousarray(t, dtype="<i8").tobytes()

    return pieces(), len(header) + 8 * n
