"""Stores at an fsspec URL (``s3://bucket/prefix``, ``file:///shared/dir``, …): copy a store
tree (a Zarr directory, or one file) to and from it, object by object.

A Zarr v3 store is a tree of small objects (one per chunk plus the ``zarr.json`` metadata),
so a copy moves a few chunks at a time (:data:`BATCH`): memory stays bounded by a few
chunks, whatever the store's size, and the bytes go straight between the store and this
process (a Dask worker reads its job's input here, never through the scheduler).

Consistency.  :func:`put_tree` writes the root ``zarr.json`` (a fluxprobe store's commit
record, :func:`storage._zarrio.read_committed`) *first*: the chunks copied after it hold at
least the rows that commit names, so a copy of a store still being appended to is a
consistent snapshot of the commit it starts with.  :func:`put_marker` / :func:`has_marker`
mark a copy complete: a copy without its marker (a crash half-way) is never used.

Credentials never pass through here: ``options`` are the filesystem's non-secret options
(e.g. ``endpoint_url``); s3fs and the other backends read keys from the environment
(``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY``, a profile, an instance role).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import fsspec
from fsspec.spec import AbstractFileSystem

from fluxprobe.errors import StorageError

__all__ = ["filesystem", "join", "put_tree", "get_tree", "put_marker", "has_marker"]
__all__ += ["remove", "read_text", "SECRET_OPTION_WORDS"]

#: words that mark an fsspec option as a secret (refused in settings: the environment
#: holds credentials, so they never enter job records, task specs or logs)
SECRET_OPTION_WORDS = ("key", "secret", "token", "password", "credential", "session")
#: objects in flight at once in a copy to or from an object store
BATCH = 8


def filesystem(url: str, options: dict[str, Any] | None = None) -> tuple[AbstractFileSystem, str]:
    """``(fs, path)`` of an fsspec URL: the filesystem object and the path inside it.

    Raises
    ------
    StorageError
        An unknown protocol, or its backend (e.g. s3fs) not installed.
    """
    try:
        return fsspec.core.url_to_fs(url, **dict(options or {}))
    except (ImportError, ValueError) as exc:
        line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise StorageError(f"object store {url}: {line}") from None


def join(url: str, *parts: str) -> str:
    """``url`` with ``parts`` appended, one ``/`` between each."""
    return "/".join([url.rstrip("/"), *(p.strip("/") for p in parts)])


def _local_files(local: Path) -> list[Path]:
    if local.is_file():
        return [local]
    files = [Path(d) / f for d, _, names in os.walk(local) for f in names]
    # the root commit record first (see the module docstring)
    return sorted(files, key=lambda p: (p != local / "zarr.json", str(p)))


def put_tree(local: str | Path, url: str, options: dict[str, Any] | None = None) -> int:
    """Copy a local store directory (or one file) to ``url``; the bytes copied."""
    local = Path(local)
    fs, root = filesystem(url, options)
    files = _local_files(local)
    rpaths = [
        root if local.is_file() else f"{root}/{f.relative_to(local).as_posix()}" for f in files
    ]
    if _is_local(fs):
        for r in {fs._parent(r) for r in rpaths}:
            fs.makedirs(r, exist_ok=True)
    # the commit record alone first, then the chunks (BATCH at a time: bounded memory)
    fs.put_file(str(files[0]), rpaths[0])
    _batched(fs, fs.put, [str(f) for f in files[1:]], rpaths[1:])
    return sum(f.stat().st_size for f in files)


def _batched(
    fs: AbstractFileSystem, op: Callable[..., object], src: list[str], dst: list[str]
) -> None:
    if not src:
        return
    if getattr(fs, "async_impl", False):  # s3fs & co: BATCH transfers at once
        op(src, dst, batch_size=BATCH)
    else:
        for a, b in zip(src, dst):
            op(a, b)


def get_tree(url: str, local: str | Path, options: dict[str, Any] | None = None) -> int:
    """Copy the store (directory or file) at ``url`` into ``local``; the bytes copied.

    Raises
    ------
    StorageError
        Nothing at ``url``.
    """
    local = Path(local)
    fs, root = filesystem(url, options)
    fs.invalidate_cache()
    if fs.isfile(root):
        local.parent.mkdir(parents=True, exist_ok=True)
        fs.get_file(root, str(local))
        return local.stat().st_size
    keys = [k for k in fs.find(root) if k.startswith(root.rstrip("/") + "/")]
    if not keys:
        raise StorageError(f"object store {url}: no such store")
    dests = [local / k[len(root.rstrip("/")) + 1 :] for k in keys]
    for d in {d.parent for d in dests}:
        d.mkdir(parents=True, exist_ok=True)
    _batched(fs, fs.get, keys, [str(d) for d in dests])
    return sum(d.stat().st_size for d in dests)


def _is_local(fs: AbstractFileSystem) -> bool:
    protocol = fs.protocol if isinstance(fs.protocol, (tuple, list)) else (fs.protocol,)
    return "file" in protocol or "local" in protocol


def put_marker(url: str, text: str, options: dict[str, Any] | None = None) -> None:
    """Write a small text object (a copy's completion marker, written last)."""
    fs, root = filesystem(url, options)
    if _is_local(fs):
        fs.makedirs(fs._parent(root), exist_ok=True)
    with fs.open(root, "w") as f:
        f.write(text)


def has_marker(url: str, options: dict[str, Any] | None = None) -> bool:
    fs, root = filesystem(url, options)
    fs.invalidate_cache()
    return bool(fs.exists(root))


def read_text(url: str, options: dict[str, Any] | None = None) -> str:
    fs, root = filesystem(url, options)
    with fs.open(root, "r") as f:
        return f.read()


def remove(url: str, options: dict[str, Any] | None = None) -> None:
    """Remove everything under ``url`` (nothing there: nothing to do)."""
    fs, root = filesystem(url, options)
    fs.invalidate_cache()
    try:
        if fs.exists(root):
            fs.rm(root, recursive=True)
    except FileNotFoundError:
        pass
