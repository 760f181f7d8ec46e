"""Low-level machinery shared by the store writers and readers (internal).

* :class:`AppendColumns` — append-only 1-D arrays that share one committed length and are
  written whole chunks at a time (the crash-safe append protocol of ``FORMAT.md``).
* opening groups and arrays with errors that name the store and the array;
* chunk presence checks and fill-value sentinels that detect deleted chunks;
* a per-store writer lock, fsync helpers, JSON checks.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
import numpy.typing as npt
import zarr
from zarr.codecs import BloscCodec

from fluxprobe import __version__
from fluxprobe.errors import InputError, StorageError

from .layout import CHANNEL_FILL, CHUNK_KEY_ENCODING, LOCK_NAME, TICK_FILL

try:  # pragma: no cover - Windows has no fcntl; the lock is then advisory only
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]  # Windows: checked for None before each use

log = logging.getLogger(__name__)

__all__ = [
    "AppendColumns",
    "WriterLock",
    "check_chunks_present",
    "check_sentinel",
    "commit_attrs",
    "create_array",
    "fsync_chunks",
    "fsync_path",
    "jsonable",
    "open_array",
    "open_root",
    "read_committed",
    "read_slice",
    "software_version",
    "utc_now",
]


def utc_now() -> str:
    """The current UTC time as an ISO 8601 string with a ``Z`` suffix."""
    now = _dt.datetime.now(_dt.timezone.utc)
    return now.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def software_version() -> str:
    """The fluxprobe version that writes a store (the root package's ``__version__``)."""
    return __version__


def jsonable(value: Any, *, what: str) -> Any:
    """Convert numpy scalars/arrays and tuples to plain JSON values, or raise InputError."""

    def conv(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {str(k): conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, np.ndarray):
            return [conv(x) for x in v.tolist()]
        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, Path):
            return str(v)
        return v

    out = conv(value)
    try:
        json.dumps(out, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} is not JSON-serialisable: {exc}") from None
    return out


# ---------------------------------------------------------------------------- files
def fsync_path(path: Path) -> None:
    """Flush a file's (or directory's) data to the disk."""
    flags = os.O_RDONLY
    if path.is_dir() and hasattr(os, "O_DIRECTORY"):
        flags |= os.O_DIRECTORY
    try:
        fd = os.open(path, flags)
    except OSError:  # pragma: no cover - e.g. directories on Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse directory fsync
        pass
    finally:
        os.close(fd)


def fsync_chunks(root: Path, name: str, ndim: int, k0: int, k1: int) -> None:
    """fsync chunk files ``k0 .. k1-1`` of a (row-chunked) array and their folder."""
    folder = root.joinpath(*name.split("/"), "c")
    for k in range(k0, k1):
        fsync_path(folder.joinpath(str(k), *(["0"] * (ndim - 1))))
        if ndim > 1:
            fsync_path(folder / str(k))
    fsync_path(folder)


def remove_partials(root: Path) -> int:
    """Delete ``*.partial`` temporary files that a killed zarr write leaves behind."""
    n = 0
    for p in root.rglob("*.partial"):
        with contextlib.suppress(OSError):
            p.unlink()
            n += 1
    return n


class WriterLock:
    """An exclusive lock file inside a store, held while a writer has it open.

    The operating system drops the lock when the holding process dies (also on SIGKILL),
    so a crashed writer never blocks :meth:`resume`.
    """

    def __init__(self, root: Path) -> None:
        self.path = root / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> None:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            if fcntl is None:
                break
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise StorageError(
                    f"store {self.path.parent}: another process is writing to it"
                ) from None
            # :meth:`release` unlinks the file before closing it: a lock won on a file
            # that was unlinked meanwhile locks nothing (a third writer creates a new
            # file and wins too), so it only counts if the path still names our file
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except OSError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd

    def moved(self, root: Path) -> None:
        """The store directory was renamed to ``root`` (the lock file moved with it)."""
        self.path = Path(root) / LOCK_NAME

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None


# ---------------------------------------------------------------------------- zarr nodes
def _compressor(dtype: np.dtype) -> BloscCodec:
    shuffle: Literal["bitshuffle", "noshuffle"] = (
        "bitshuffle" if np.dtype(dtype).itemsize > 1 else "noshuffle"
    )
    return BloscCodec(cname="zstd", clevel=3, shuffle=shuffle)


def create_array(
    group: zarr.Group,
    name: str,
    *,
    shape: Iterable[int],
    chunks: Iterable[int],
    dtype: npt.DTypeLike,
    fill_value: object,
    attributes: Mapping[str, Any] | None = None,
) -> zarr.Array:
    """Create one array of the store with the format's codecs and chunk key encoding."""
    return group.create_array(
        name,
        shape=tuple(shape),
        chunks=tuple(chunks),
        dtype=np.dtype(dtype),
        fill_value=fill_value,
        compressors=_compressor(np.dtype(dtype)),
        chunk_key_encoding=CHUNK_KEY_ENCODING,
        attributes=dict(attributes or {}),
    )


def create_event_arrays(group: zarr.Group, length: int, chunk: int) -> None:
    """The ``ticks`` (int64) and ``channels`` (uint8) columns of an event table — photons
    of an acquisition or a scan, or their markers — with the format's fill values."""
    create_array(
        group,
        "ticks",
        shape=(length,),
        chunks=(chunk,),
        dtype=np.int64,
        fill_value=TICK_FILL,
        attributes={"units": "ticks"},
    )
    create_array(
        group,
        "channels",
        shape=(length,),
        chunks=(chunk,),
        dtype=np.uint8,
        fill_value=CHANNEL_FILL,
    )


def open_root(path: Path, *, mode: Literal["r", "r+"], kind: str | None = None) -> zarr.Group:
    """Open a store's root group; StorageError (one line, naming the store) otherwise."""
    path = Path(path)
    if not path.exists():
        raise StorageError(f"store {path}: does not exist")
    if not path.is_dir() or not (path / "zarr.json").is_file():
        raise StorageError(f"{path}: not a Zarr v3 store (no zarr.json)")
    try:
        group = zarr.open_group(
            store=zarr.storage.LocalStore(path, read_only=(mode == "r")),
            mode=mode,
            zarr_format=3,
            use_consolidated=False,
        )
    except Exception as exc:  # zarr raises many types for a damaged store
        raise StorageError(
            f"store {path}: cannot open the root group: {_first_line(exc)}"
        ) from None
    if kind is not None:
        fmt = group.attrs.get("format")
        if fmt != kind:
            raise StorageError(f"store {path}: format is {fmt!r}, expected {kind!r}")
    return group


def open_array(
    group: zarr.Group, name: str, path: Path, *, for_writing: bool = False
) -> zarr.Array:
    """Open a named array of a store, or raise StorageError naming the store and array.

    ``for_writing`` makes zarr write chunks that hold only the fill value too (by default it
    skips them, and a skipped chunk would look like a deleted one).
    """
    try:
        arr = group[name]
    except Exception as exc:
        raise StorageError(
            f"store {path}: array {name!r} is missing or unreadable: {_first_line(exc)}"
        ) from None
    if not isinstance(arr, zarr.Array):
        raise StorageError(f"store {path}: {name!r} is a group, expected an array")
    if for_writing:
        arr = arr.with_config({"write_empty_chunks": True})
    return arr


def commit_attrs(group: zarr.Group, attrs: Mapping[str, Any]) -> None:
    """Merge ``attrs`` into a group's attributes in ONE rewrite of its ``zarr.json``.

    The store's commit record: zarr replaces the file atomically, so a reader sees the
    attributes before or after the whole update.  (``group.attrs.update(...)`` is a
    ``MutableMapping.update``: it rewrites ``zarr.json`` once per key, and a reader
    between two of those writes sees e.g. the new ``pixels_done`` with the old
    ``n_ticks``.)
    """
    group.update_attributes(dict(attrs))


_T = TypeVar("_T")


def _commit_record(path: Path) -> bytes | None:
    try:
        return (Path(path) / "zarr.json").read_bytes()
    except OSError:
        return None


def read_committed(path: Path, load: Callable[[], _T], *, attempts: int = 3) -> _T:
    """Run ``load`` (read one commit of the store at ``path`` and check it), retrying a
    torn read.

    The consistency rule of a store being written: the root ``zarr.json`` is the commit
    record (:func:`commit_attrs`), and the data below a commit never changes after it.
    So a check that fails while ``zarr.json`` stayed byte-for-byte the same is real
    damage, raised at once; one that fails while it changed (a store replaced under the
    reader, or a writer that commits in several writes) is retried on the new commit, at
    most ``attempts`` times in all.  A reader never returns a view that failed a check.
    """
    for k in range(attempts):
        before = _commit_record(path)
        try:
            return load()
        except StorageError:
            if k + 1 == attempts or _commit_record(path) == before:
                raise
            log.debug("store %s: the commit moved during a read; reading it again", path)
    raise AssertionError("unreachable")  # pragma: no cover


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def check_chunks_present(path: Path, name: str, arr: zarr.Array, n_valid: int) -> None:
    """Raise StorageError unless every chunk holding the first ``n_valid`` rows exists.

    Zarr silently returns the fill value for a chunk whose file is missing; this check makes
    a deleted chunk an error.  It needs one ``stat`` per chunk.
    """
    if n_valid <= 0:
        return
    c = arr.chunks[0]
    n_chunks = math.ceil(n_valid / c)
    folder = path.joinpath(*name.split("/"), "c")
    try:
        present = set(os.listdir(folder))
    except OSError:
        present = set()
    for k in range(n_chunks):
        key = str(k) if arr.ndim == 1 else "/".join([str(k)] + ["0"] * (arr.ndim - 1))
        if key.split("/")[0] not in present or not (folder / key).is_file():
            lo, hi = k * c, min((k + 1) * c, n_valid) - 1
            raise StorageError(
                f"store {path}: array {name!r} chunk {k} (rows {lo}..{hi}) is missing; "
                "the store is damaged"
            )


def check_sentinel(
    path: Path, name: str, values: np.ndarray, bad: np.ndarray, start: int, chunk: int
) -> None:
    """Raise StorageError if ``bad`` (a boolean mask of fill-value rows) has any True."""
    idx = np.flatnonzero(bad)
    if idx.size:
        row = start + int(idx[0])
        k = row // chunk
        raise StorageError(
            f"store {path}: array {name!r} chunk {k} (row {row}) holds the fill value inside "
            "the committed range: the chunk is missing or was never written"
        )


def read_slice(path: Path, name: str, arr: zarr.Array, start: int, stop: int) -> np.ndarray:
    """``arr[start:stop]`` with zarr and codec failures turned into StorageError."""
    try:
        return np.asarray(arr[start:stop])
    except Exception as exc:
        raise StorageError(
            f"store {path}: array {name!r} rows {start}..{stop - 1} cannot "
            f"be read: {_first_line(exc)}"
        ) from None


# ---------------------------------------------------------------------------- appending
class AppendColumns:
    """Append-only 1-D arrays sharing one length, written as whole chunks.

    The arrays are pre-sized (``capacity`` rows, grown by doubling), records are buffered in
    memory and each :meth:`write` writes every chunk from the first incomplete one to the end
    of the data, padding the trailing chunk with the fill value.  A rewritten chunk replaces
    the old file atomically (zarr's LocalStore writes a temporary file and renames it), so a
    reader sees the old or the new chunk, both correct up to the committed count.  The
    caller commits the new count only after :meth:`write` returns.

    Parameters
    ----------
    root : Path
        Store directory.
    group : zarr.Group
        Root group of the store, open for writing.
    names : sequence of str
        Array paths inside the store (e.g. ``"ticks"``, ``"markers/ticks"``).
    fills : sequence
        Fill value of each array (never a valid value: it marks missing chunks).
    n_committed : int
        Number of valid rows already on disk (0 for a new store).
    durable : bool
        fsync every written chunk before returning from :meth:`write`.
    """

    def __init__(
        self,
        root: Path,
        group: zarr.Group,
        names: Iterable[str],
        fills: Iterable,
        n_committed: int,
        *,
        durable: bool,
    ) -> None:
        self.root = root
        self.names = list(names)
        self.fills = list(fills)
        self.arrays = [open_array(group, n, root, for_writing=True) for n in self.names]
        self.chunk = int(self.arrays[0].chunks[0])
        self.dtypes = [a.dtype for a in self.arrays]
        self.durable = durable
        self.n_committed = int(n_committed)
        self.tail_start = (self.n_committed // self.chunk) * self.chunk
        # The records of the trailing partial chunk, re-read from disk (resume) or empty.
        if self.n_committed > self.tail_start:
            tail = []
            for name, arr in zip(self.names, self.arrays, strict=True):
                tail.append(read_slice(root, name, arr, self.tail_start, self.n_committed))
        else:
            tail = [np.empty(0, dt) for dt in self.dtypes]
        self._tail = tail
        self._pending: list[list[np.ndarray]] = [[] for _ in self.names]
        self.n_total = self.n_committed

    @property
    def n_pending(self) -> int:
        """Rows accepted but not yet committed."""
        return self.n_total - self.n_committed

    def extend(self, columns: list[np.ndarray]) -> None:
        n = len(columns[0])
        for buf, col in zip(self._pending, columns, strict=True):
            buf.append(col)
        self.n_total += n

    def capacity(self) -> int:
        return int(self.arrays[0].shape[0])

    def ensure_capacity(self, n: int) -> None:
        cap = self.capacity()
        if n <= cap:
            return
        new = max(2 * cap, math.ceil(n / self.chunk) * self.chunk, self.chunk)
        for arr in self.arrays:
            arr.resize((new,))
        if self.durable:
            for name in self.names:
                fsync_path(self.root.joinpath(*name.split("/"), "zarr.json"))
        log.debug("store %s: grew %s to %d rows", self.root, self.names, new)

    def write(self) -> int:
        """Write every chunk from the trailing partial one to the end; return the new total.

        Nothing is committed here: the caller stores the count after this returns.
        """
        if self.n_total == self.n_committed:
            return self.n_total
        cols = []
        for i, (tail, pend) in enumerate(zip(self._tail, self._pending, strict=True)):
            cols.append(np.concatenate([tail, *pend]) if pend else tail)
            self._pending[i] = []
        self._tail = cols
        n_total = self.tail_start + len(cols[0])
        assert n_total == self.n_total
        end = math.ceil(n_total / self.chunk) * self.chunk
        self.ensure_capacity(end)
        first_chunk = self.tail_start // self.chunk
        for name, arr, col, fill in zip(self.names, self.arrays, cols, self.fills, strict=True):
            block = np.full(end - self.tail_start, fill, dtype=arr.dtype)
            block[: len(col)] = col
            try:
                arr[self.tail_start : end] = block
            except Exception as exc:
                raise StorageError(
                    f"store {self.root}: writing array {name!r} failed: {_first_line(exc)}"
                ) from None
            if self.durable:
                fsync_chunks(self.root, name, 1, first_chunk, end // self.chunk)
        return n_total

    def committed(self, n: int) -> None:
        """Record that the caller committed ``n`` rows; drop the chunks that are complete."""
        self.n_committed = n
        new_start = (n // self.chunk) * self.chunk
        if new_start > self.tail_start:
            cut = new_start - self.tail_start
            self._tail = [t[cut:].copy() for t in self._tail]
            self.tail_start = new_start

    def trim(self) -> None:
        """Shrink the arrays to exactly the committed rows (when the store is closed)."""
        for arr in self.arrays:
            if arr.shape[0] != self.n_committed:
                arr.resize((self.n_committed,))

    def last_value(self, i: int) -> Any:
        """The last accepted value of column ``i`` (None when there is none)."""
        for block in reversed(self._pending[i]):
            if len(block):
                return block[-1]
        if len(self._tail[i]):
            return self._tail[i][-1]
        if self.tail_start > 0:
            return read_slice(
                self.root, self.names[i], self.arrays[i], self.tail_start - 1, self.tail_start
            )[0]
        return None
