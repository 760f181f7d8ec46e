"""Receiving an upload: a ``multipart/form-data`` body streamed to a file in the data dir.

The body is parsed while it arrives (``python-multipart``'s streaming parser); the ``file``
part goes straight to a temporary file in ``<data_dir>/uploads``, the few form fields stay
in memory (at most 1 KiB each), and the byte count is checked against the limit on every
chunk, so no body is ever held in memory whole and none beyond the limit is written.  A
declared ``Content-Length`` beyond the limit is refused before anything is read.  On any
refusal the temporary file is removed.

What the upload then becomes (an acquisition store) is :meth:`server.datasets.Datasets.
add_upload`'s job.
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from python_multipart.exceptions import FormParserError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect, Request

if TYPE_CHECKING:
    from python_multipart.multipart import MultipartCallbacks

from fluxprobe.errors import InputError, PayloadTooLarge

__all__ = ["Received", "receive_upload"]

log = logging.getLogger(__name__)

_FIELD_MAX_BYTES = 1024
_WRITE_BYTES = 1 << 20  # buffered file data written per thread hop
_DRAIN_MAX_BYTES = 64 << 20  # read and drop this much of a refused body, so the 413 arrives


@dataclass
class Received:
    """A received upload: the spooled file and the form's other fields."""

    path: Path
    filename: str
    size_bytes: int
    fields: dict[str, str] = field(default_factory=dict)


def _safe_name(raw: str) -> str:
    """The file's base name without directories or control characters."""
    name = Path(raw.replace("\\", "/")).name
    name = re.sub(r"[\x00-\x1f\x7f]", "", name).strip()
    return name[:255]


def _too_large(limit: int) -> PayloadTooLarge:
    return PayloadTooLarge(
        f"upload larger than the limit of {limit} bytes (max_upload_bytes)",
        status_code=413,
    )


class _Form:
    """python-multipart callbacks collecting one file part and small text fields."""

    def __init__(
        self, file_field: str, fields: tuple[str, ...], check_name: Callable | None
    ) -> None:
        self.file_field, self.allowed, self.check_name = file_field, fields, check_name
        self.fields: dict[str, str] = {}
        self.filename: str | None = None
        self.file_bytes = 0
        self.pending: list[bytes] = []  # file data not yet written
        self.error: str | None = None
        self._header_name = self._header_value = b""
        self._disposition = b""
        self._name: str | None = None
        self._is_file = False
        self._data = bytearray()

    def callbacks(self) -> MultipartCallbacks:
        return {
            "on_part_begin": self._begin,
            "on_part_data": self._part_data,
            "on_part_end": self._end,
            "on_header_field": self._hfield,
            "on_header_value": self._hvalue,
            "on_header_end": self._hend,
            "on_headers_finished": self._headers_done,
        }

    def _fail(self, text: str) -> None:
        if self.error is None:
            self.error = text

    def _begin(self) -> None:
        self._disposition, self._name, self._is_file = b"", None, False
        self._data = bytearray()

    def _hfield(self, data: bytes, start: int, end: int) -> None:
        self._header_name += data[start:end]

    def _hvalue(self, data: bytes, start: int, end: int) -> None:
        self._header_value += data[start:end]

    def _hend(self) -> None:
        if self._header_name.lower() == b"content-disposition":
            self._disposition = self._header_value
        self._header_name = self._header_value = b""

    def _headers_done(self) -> None:
        _, opts = parse_options_header(self._disposition)
        name = opts.get(b"name")
        if name is None:
            return self._fail("a form part has no name")
        self._name = name.decode("utf-8", "replace")
        if self._name == self.file_field:
            if self.filename is not None:
                return self._fail(f"give one {self.file_field!r} part, not several")
            raw = opts.get(b"filename")
            self.filename = _safe_name(raw.decode("utf-8", "replace")) if raw else ""
            self._is_file = True
            if self.filename and self.check_name is not None:
                try:
                    self.check_name(self.filename)
                except InputError as exc:  # refused before its bytes arrive
                    self._fail(str(exc))
        elif self._name not in self.allowed:
            known = ", ".join((self.file_field, *self.allowed))
            self._fail(f"unknown form field {self._name!r} (expected {known})")

    def _part_data(self, data: bytes, start: int, end: int) -> None:
        if self.error is not None:
            return
        if self._is_file:
            self.pending.append(bytes(data[start:end]))
            self.file_bytes += end - start
        else:
            self._data += data[start:end]
            if len(self._data) > _FIELD_MAX_BYTES:
                self._fail(f"form field {self._name!r} is longer than {_FIELD_MAX_BYTES} bytes")

    def _end(self) -> None:
        if self.error is None and not self._is_file and self._name in self.allowed:
            self.fields[self._name] = self._data.decode("utf-8", "replace").strip()


async def _drain(request_stream: AsyncIterator[bytes], budget: int) -> None:
    """Read and drop up to ``budget`` more bytes of a refused body (so the client, still
    sending, gets to read the answer instead of a reset connection)."""
    n = 0
    try:
        async for chunk in request_stream:
            n += len(chunk)
            if n > budget:
                return
    except ClientDisconnect:
        return


async def receive_upload(
    request: Request,
    spool_dir: Path,
    max_bytes: int,
    *,
    file_field: str = "file",
    fields: tuple[str, ...] = (),
    check_name: Callable[[str], object] | None = None,
) -> Received:
    """Stream a multipart body to a temporary file in ``spool_dir``.

    Parameters
    ----------
    request : Request
        The HTTP request (its body not yet read).
    spool_dir : Path
        Where the file part is written (``<data_dir>/uploads``).
    max_bytes : int
        Largest accepted body, bytes.
    file_field : str
        Name of the one file part.
    fields : tuple of str
        Names of the text fields accepted beside it.
    check_name : callable, optional
        Called with the file's name as soon as its part begins; an :class:`InputError`
        it raises refuses the upload before the file's bytes are stored.

    Returns
    -------
    Received
        The caller owns ``path`` and must delete it.

    Raises
    ------
    PayloadTooLarge
        The body (declared or received) exceeds ``max_bytes`` (HTTP 413).
    InputError
        Not multipart/form-data, malformed, no file part, unknown or oversized fields.
    """
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data" or not params.get(b"boundary"):
        raise InputError(
            f"send the upload as multipart/form-data with a {file_field!r} part "
            f"(got content type {ctype.decode('latin-1') or 'none'!r})"
        )
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > max_bytes:
        if int(declared) <= max_bytes + _DRAIN_MAX_BYTES:
            await _drain(request.stream(), _DRAIN_MAX_BYTES)
        raise _too_large(max_bytes)
    spool_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="upload-", suffix=".part", dir=spool_dir)
    path = Path(tmp)
    form = _Form(file_field, fields, check_name)
    parser = MultipartParser(params[b"boundary"], form.callbacks())
    total = 0
    stream = request.stream()
    try:
        with os.fdopen(fd, "wb") as fh:

            def flush() -> None:
                data = b"".join(form.pending)
                form.pending.clear()
                if data:
                    fh.write(data)

            async for chunk in stream:
                total += len(chunk)
                if total > max_bytes:
                    await _drain(stream, _DRAIN_MAX_BYTES)
                    raise _too_large(max_bytes)
                try:
                    parser.write(chunk)
                except FormParserError as exc:
                    raise InputError(f"malformed multipart body: {exc}") from None
                if form.error is not None:
                    await _drain(stream, _DRAIN_MAX_BYTES)
                    raise InputError(form.error)
                if sum(len(b) for b in form.pending) >= _WRITE_BYTES:
                    await run_in_threadpool(flush)
            try:
                parser.finalize()
            except FormParserError as exc:
                raise InputError(f"malformed multipart body: {exc}") from None
            await run_in_threadpool(flush)
        if form.error is not None:
            raise InputError(form.error)
        if form.filename is None:
            raise InputError(f"the form has no {file_field!r} part")
        if not form.filename:
            raise InputError(f"the {file_field!r} part has no file name (it sets the type)")
    except ClientDisconnect:
        path.unlink(missing_ok=True)
        raise InputError("the client went away during the upload") from None
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    log.info("received upload %r: %d bytes", form.filename, form.file_bytes)
    return Received(path, form.filename, form.file_bytes, form.fields)
