"""What every store writer shares: the lock, the periodic flush, events, closing (internal)."""

from __future__ import annotations

import logging
import math
import os
import shutil
import threading
import time
import uuid
from collections.abc import Callable, Mapping
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import zarr

if TYPE_CHECKING:
    from typing import Self  # Python 3.11: annotations only (the floor is 3.10)

from fluxprobe.errors import InputError, StorageError
from fluxprobe.probing.phase import exact_resolution

from ._zarrio import (
    WriterLock,
    commit_attrs,
    fsync_path,
    jsonable,
    open_root,
    remove_partials,
    utc_now,
)
from .layout import FORMAT_VERSION

log = logging.getLogger(__name__)

_METADATA_KEYS = ("device", "dead_time_s", "scene", "utc_start")

#: Events kept in a store's ``events`` attribute; later ones are only counted.
MAX_EVENTS = 10_000


def check_interval(flush_interval_s: float) -> float:
    iv = float(flush_interval_s)
    if not math.isfinite(iv) or iv <= 0:
        raise InputError(f"flush_interval_s must be a positive number of seconds, got {iv!r}")
    return iv


def check_chunk(n: int, name: str) -> int:
    if isinstance(n, bool) or int(n) != n or int(n) < 1:
        raise InputError(f"{name} must be a positive integer, got {n!r}")
    return int(n)


def split_metadata(metadata: Mapping | None, reserved: frozenset, path: Path) -> dict:
    """The root attributes that describe the run, from a user metadata mapping."""
    md = dict(metadata or {})
    out: dict[str, Any] = {
        "utc_start": md.pop("utc_start", None) or utc_now(),
        "device": md.pop("device", None) or {},
        "dead_time_s": md.pop("dead_time_s", None),
        "scene": md.pop("scene", None),
    }
    if out["dead_time_s"] is not None:
        out["dead_time_s"] = float(out["dead_time_s"])
    if not isinstance(out["device"], Mapping):
        raise InputError(f"metadata['device'] must be a dict, got {type(out['device']).__name__}")
    clash = sorted(set(md) & reserved)
    if clash:
        raise InputError(f"metadata keys {clash} are reserved by the store format")
    out.update(md)
    return jsonable(out, what=f"metadata of {path}")


def begin_store(path: Path, *, overwrite: bool) -> tuple[Path, zarr.Group, WriterLock]:
    """Start a new store in a locked temporary directory beside ``path``.

    The writer builds every array and writes the root attributes there, then calls
    :func:`publish_store`, which renames the finished directory to ``path``: a reader sees
    no store or a whole one (format attributes, arrays), never one half made.

    Returns
    -------
    (Path, zarr.Group, WriterLock)
        The temporary directory, its root group and the writer lock held in it.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise StorageError(f"store {path}: already exists (resume it, or pass overwrite=True)")
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.creating")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        group = new_store(tmp, overwrite=False)
        lock = StoreWriter._acquire(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return tmp, group, lock


def publish_store(tmp: Path, path: Path, lock: WriterLock, *, overwrite: bool) -> None:
    """Rename the store built in ``tmp`` (:func:`begin_store`) to ``path``, atomically.

    ``overwrite`` replaces a store already at ``path`` (it is moved aside first and deleted
    after) unless a writer holds it (StorageError: another process is writing to it);
    without it an existing ``path`` is refused.  On failure ``tmp`` is removed and
    the lock released.
    """
    old = old_lock = None
    try:
        if path.exists():
            if not overwrite:
                raise StorageError(f"store {path}: already exists (created meanwhile)")
            if path.is_dir():  # never replace a store under a live writer: it would go on
                old_lock = StoreWriter._acquire(path)  # writing into the new one
            old = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.replaced")
            os.replace(path, old)
            if old_lock is not None:
                old_lock.moved(old)
        os.rename(tmp, path)  # atomic; refuses a (non-empty) directory created meanwhile
    except BaseException as exc:
        if old_lock is not None:
            old_lock.release()
        lock.release()
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, OSError) and not isinstance(exc, StorageError):
            raise StorageError(f"store {path}: cannot create: {exc}") from exc
        raise
    lock.moved(path)
    if old is not None and old.is_dir():
        shutil.rmtree(old, ignore_errors=True)
    elif old is not None:
        old.unlink(missing_ok=True)
    if old_lock is not None:
        old_lock.release()
    fsync_path(path.parent)


def new_store(path: Path, *, overwrite: bool) -> zarr.Group:
    """Create an empty store directory (refusing to clobber one unless asked)."""
    path = Path(path)
    if path.exists():
        if not overwrite:
            raise StorageError(f"store {path}: already exists (resume it, or pass overwrite=True)")
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return zarr.create_group(store=zarr.storage.LocalStore(path), zarr_format=3)
    except OSError as exc:
        raise StorageError(f"store {path}: cannot create: {exc}") from exc


class StoreWriter:
    """Base of the acquisition and scan writers.

    Subclasses implement ``_write_data() -> dict`` (write the buffered data, return the
    attributes that commit it) and ``_after_commit()``; ``_trim()`` for closing.
    """

    kind = ""

    def _start(
        self,
        root: Path,
        group: zarr.Group,
        flush_interval_s: float,
        durable: bool,
        lock: WriterLock,
    ) -> None:
        self.path = Path(root)
        self._group = group
        self._interval = check_interval(flush_interval_s)
        self._durable = bool(durable)
        self._lock_file = lock
        self._mutex = threading.RLock()
        self._dirty_attrs: dict[str, Any] = {}
        attrs: dict[str, Any] = dict(group.attrs)
        self._events: list[Any] = list(attrs.get("events", []))
        self._n_dropped = int(attrs.get("n_events_dropped", 0))
        self._error: BaseException | None = None
        self._closed = False
        self._n_flushes = 0
        self._flush_seconds = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._autoflush, name=f"flush:{root.name}", daemon=True
        )
        self._thread.start()

    def _setup(
        self,
        path: Path,
        group: zarr.Group,
        q: Fraction,
        attrs: dict[str, Any],
        flush_interval_s: float,
        durable: bool,
        lock: WriterLock,
    ) -> None:  # pragma: no cover - the subclasses open their arrays
        raise NotImplementedError

    def _create(
        self,
        path: Path,
        kind: str,
        build: Callable[[zarr.Group], dict[str, Any]],
        *,
        q: Fraction,
        flush_interval_s: float,
        durable: bool,
        overwrite: bool,
    ) -> None:
        """Build a new store beside ``path`` (``build(group)`` makes its arrays and returns
        its root attributes), publish it whole (:func:`publish_store`) and open it for
        writing; on failure nothing is left at ``path`` and the lock is released."""
        tmp, group, lock = begin_store(path, overwrite=overwrite)
        try:
            attrs = build(group)
            commit_attrs(group, attrs)
            if durable:
                fsync_path(tmp / "zarr.json")
        except BaseException:
            lock.release()
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        publish_store(tmp, path, lock, overwrite=overwrite)  # readers: none or a whole one
        try:
            group = open_root(path, mode="r+", kind=kind)
            self._setup(path, group, q, attrs, flush_interval_s, durable, lock)
        except BaseException:
            lock.release()
            raise

    @staticmethod
    def _acquire(root: Path) -> WriterLock:
        lock = WriterLock(Path(root))
        lock.acquire()
        return lock

    @staticmethod
    def _reopen(path: Path, kind: str) -> tuple[zarr.Group, WriterLock]:
        path = Path(path)
        open_root(path, mode="r", kind=kind)  # clear error for a non-store first
        lock = StoreWriter._acquire(path)
        try:
            n = remove_partials(path)
            if n:
                log.info("store %s: removed %d temporary files of an interrupted write", path, n)
            group = open_root(path, mode="r+", kind=kind)
            version = group.attrs.get("format_version")
            if version != FORMAT_VERSION:
                raise StorageError(
                    f"store {path}: format_version {version!r} cannot be "
                    f"resumed (this software writes {FORMAT_VERSION})"
                )
        except BaseException:
            lock.release()
            raise
        return group, lock

    # ------------------------------------------------------------------ public API
    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    @property
    def flush_stats(self) -> tuple[int, float]:
        """(number of flushes that wrote data, total seconds spent in them)."""
        return self._n_flushes, self._flush_seconds

    def record_event(self, kind: str, detail: Any = None) -> None:
        """Log a fault or notable event in the store's ``events`` list.

        Parameters
        ----------
        kind : str
            Short machine-readable name, e.g. ``"usb_disconnect"``, ``"fifo_overrun"``.
        detail : JSON-serialisable, optional
            Human-readable text or a dict with the particulars.
        """
        ev = {"utc": utc_now(), "kind": str(kind), "detail": jsonable(detail, what="detail")}
        with self._mutex:
            self._check_open()
            if len(self._events) >= MAX_EVENTS:
                # the root zarr.json is rewritten on every flush: keep it small
                self._n_dropped += 1
                self._dirty_attrs["n_events_dropped"] = self._n_dropped
            else:
                self._events.append(ev)
                self._dirty_attrs["events"] = self._events
        log.info("store %s: event %s: %s", self.path, kind, detail)

    def update_metadata(self, **values: Any) -> None:
        """Change user metadata attributes (e.g. device settings); committed at next flush."""
        clean = jsonable(values, what="metadata")
        with self._mutex:
            self._check_open()
            bad = sorted(set(clean) & (self._reserved - set(_METADATA_KEYS)))
            if bad:
                raise InputError(f"metadata keys {bad} are managed by the writer")
            self._dirty_attrs.update(clean)

    def flush(self) -> None:
        """Make everything appended so far durable and visible to readers.

        Writes the buffered chunks, then commits the new counts in the root attributes.
        """
        with self._mutex:
            self._check_open()
            self._flush_locked()

    def close(self, complete: bool = True) -> None:
        """Flush, shrink the arrays to their data, set ``complete`` and release the store.

        Parameters
        ----------
        complete : bool
            Whether the store holds the whole run (False: the run was aborted).
        """
        if self._closed:
            return
        self._stop.set()
        self._thread.join()
        with self._mutex:
            try:
                if self._error is None:
                    self._flush_locked()
                    self._trim()
                    self._commit({"complete": self._complete_value(complete), "utc_end": utc_now()})
            finally:
                self._closed = True
                self._lock_file.release()
        if self._error is not None:
            raise StorageError(
                f"store {self.path}: an earlier flush failed, the store "
                f"holds data up to the last good flush: {self._error}"
            )

    def _complete_value(self, complete: bool) -> bool:
        return bool(complete)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close(complete=True)
            return
        try:
            if not self._closed:
                self.record_event("writer_error", f"{exc_type.__name__}: {exc}")
        finally:
            self.close(complete=False)

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise StorageError(f"store {self.path}: writer is closed")
        if self._error is not None:
            raise StorageError(f"store {self.path}: background flush failed: {self._error}")

    def _flush_locked(self) -> None:
        t0 = time.perf_counter()
        attrs = self._write_data()
        if attrs is None and not self._dirty_attrs:
            return
        self._commit(attrs or {})
        self._after_commit()
        self._n_flushes += 1
        self._flush_seconds += time.perf_counter() - t0

    def _commit(self, attrs: Mapping) -> None:
        attrs = {**self._dirty_attrs, **attrs}
        try:
            commit_attrs(self._group, attrs)  # one atomic zarr.json: the commit
        except Exception as exc:
            raise StorageError(
                f"store {self.path}: committing attributes failed: {type(exc).__name__}: {exc}"
            ) from None
        if self._durable:
            fsync_path(self.path / "zarr.json")
            fsync_path(self.path)
        self._dirty_attrs = {}

    def _autoflush(self) -> None:
        while not self._stop.wait(self._interval):
            with self._mutex:
                if self._closed or self._error is not None:
                    return
                try:
                    self._flush_locked()
                except BaseException as exc:  # kept and re-raised to the owner
                    log.exception("store %s: background flush failed", self.path)
                    self._error = exc
                    return

    # implemented by subclasses
    _reserved: frozenset = frozenset()

    def _write_data(self) -> dict | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _after_commit(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _trim(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


def resolution_attrs(resolution_s: float | Fraction | str) -> tuple[Fraction, dict]:
    """The exact tick length and the attributes that record it."""
    q = exact_resolution(resolution_s)
    return q, {"resolution_s": float(q), "resolution": str(q)}


def exact_from_attrs(attrs: Mapping, path: Path) -> Fraction:
    """Read the exact tick length back from a store's attributes."""
    text = attrs.get("resolution")
    try:
        if text is not None:
            return exact_resolution(Fraction(str(text)))
        return exact_resolution(float(attrs["resolution_s"]))
    except (KeyError, ValueError, ZeroDivisionError, TypeError):
        raise StorageError(
            f"store {path}: attribute 'resolution_s' is missing or invalid"
        ) from None
