"""The one place that talks to pyopencl: device choice, program builds, buffers, launches.

Everything else in :mod:`probing.opencl` uses this narrow interface, so that pyopencl is
imported lazily (``import probing.opencl`` never loads it) and its exceptions are turned into
ours (:mod:`probing.opencl.errors`) here and nowhere else.

Device selection (one setting)
------------------------------
``FLUXPROBE_OPENCL_DEVICE`` or the ``device`` argument, in one of these forms:

``"pocl:0"``, ``"nvidia:1"``
    The n-th device (0-based) among those whose platform name, platform vendor, device name
    or device vendor contains the text (case-insensitive).
``"pthread"``, ``"A100"``
    The first such device.
``"gpu"``, ``"cpu"``, ``"gpu:1"``
    By device type.
``"0:1"``
    Platform index 0, device index 1 (as ``PYOPENCL_CTX``).

Unset or empty: the first GPU of any platform, else the first PoCL CPU device, else the first
device of any kind — among the devices that can build a kernel.

A device counts only if its runtime can compile and run a trivial kernel: a platform can
enumerate devices and still fail every build (PyPI's ``pocl-binary-distribution`` 3.0 on
some CPUs: "unknown target CPU 'generic'").  Each device is probed once per process
(:func:`build_check`); with the setting unset, a device that fails is skipped (another
platform's device is taken, e.g. Debian's ``pocl-opencl-icd`` beside a venv's PyPI PoCL);
a setting that names only failing devices is refused with the runtime's name and its
first compiler line.
"""

from __future__ import annotations

import logging
import os
import re
import threading
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import KernelBuildError, OpenCLError, OpenCLUnavailable

if TYPE_CHECKING:
    import pyopencl as cl_t

__all__ = [
    "DEVICE_ENV",
    "Availability",
    "DeviceContext",
    "DeviceInfo",
    "Program",
    "available",
    "build_check",
    "list_devices",
    "numbered_source",
    "open_device",
    "read_kernel_source",
]

DEVICE_ENV = "FLUXPROBE_OPENCL_DEVICE"
_KERNEL_DIR = Path(__file__).resolve().parent
_log = logging.getLogger(__name__)
_cl: Any = None
_cl_import_error: str | None = None


def _pyopencl() -> Any:
    """Import pyopencl once; raise OpenCLUnavailable (one line) if that fails."""
    global _cl, _cl_import_error
    if _cl is None and _cl_import_error is None:
        try:
            import pyopencl  # deferred: optional (pyopencl needs an OpenCL platform)

            _cl = pyopencl
        except Exception as exc:  # ImportError, or a broken ICD loader (OSError)
            _cl_import_error = f"pyopencl cannot be imported: {type(exc).__name__}: {exc}"
    if _cl is None:
        raise OpenCLUnavailable(f"{_cl_import_error}; hint: the numpy engine is used instead")
    return _cl


@dataclass(frozen=True)
class DeviceInfo:
    """One OpenCL device as enumerated: indices, names and the features we rely on."""

    platform_index: int
    device_index: int
    platform: str
    platform_vendor: str
    name: str
    vendor: str
    kind: str  # "GPU", "CPU", "ACCELERATOR", ...
    compute_units: int
    max_work_group_size: int
    local_mem_bytes: int
    fp64: bool
    platform_version: str = ""

    @property
    def label(self) -> str:
        return f"{self.name} [{self.platform}] ({self.platform_index}:{self.device_index})"

    @property
    def runtime(self) -> str:
        """The OpenCL runtime as it names itself, e.g. ``OpenCL 3.0 PoCL 3.1+debian …``."""
        return self.platform_version or self.platform

    @property
    def is_gpu(self) -> bool:
        return self.kind == "GPU"

    def matches(self, text: str) -> bool:
        t = text.lower()
        if t in ("gpu", "cpu", "accelerator"):
            return self.kind.lower() == t
        hay = (self.platform, self.platform_vendor, self.name, self.vendor)
        return any(t in h.lower() for h in hay)


@dataclass(frozen=True)
class Availability:
    """Whether an OpenCL device can be used; falsy with ``reason`` when not."""

    ok: bool
    reason: str
    device: str | None = None
    info: DeviceInfo | None = None

    def __bool__(self) -> bool:
        return self.ok


def _enumerate() -> list[tuple[DeviceInfo, cl_t.Device]]:
    cl = _pyopencl()
    try:
        platforms = cl.get_platforms()
    except cl.Error as exc:
        raise OpenCLUnavailable(
            f"no OpenCL platform: {exc}; hint: install a driver or Debian's pocl-opencl-icd"
        ) from exc
    found: list[tuple[DeviceInfo, cl_t.Device]] = []
    for pi, p in enumerate(platforms):
        try:
            devices = p.get_devices()
        except cl.Error:  # a platform without devices raises DEVICE_NOT_FOUND
            continue
        for di, d in enumerate(devices):
            info = DeviceInfo(
                platform_index=pi,
                device_index=di,
                platform=p.name.strip(),
                platform_vendor=p.vendor.strip(),
                name=d.name.strip(),
                vendor=d.vendor.strip(),
                kind=cl.device_type.to_string(d.type).split()[-1],
                compute_units=int(d.max_compute_units),
                max_work_group_size=int(d.max_work_group_size),
                local_mem_bytes=int(d.local_mem_size),
                fp64=bool(d.double_fp_config),
                platform_version=p.version.strip(),
            )
            found.append((info, d))
    return found


def list_devices() -> list[DeviceInfo]:
    """All OpenCL devices of all platforms (empty when OpenCL is unusable)."""
    try:
        return [info for info, _ in _enumerate()]
    except OpenCLUnavailable:
        return []


def _select(spec: str | None) -> tuple[DeviceInfo, cl_t.Device]:
    found = _enumerate()
    if not found:
        raise OpenCLUnavailable(
            "no OpenCL device on any platform; hint: install a driver or Debian's "
            "pocl-opencl-icd, or use the numpy engine"
        )
    spec = (spec if spec is not None else os.environ.get(DEVICE_ENV, "")).strip()
    if not spec:
        usable = [(i, d) for i, d in found if build_check(i, d) is None]
        if not usable:
            raise OpenCLUnavailable(_cannot_build(found))
        for want in (lambda i: i.kind == "GPU", lambda i: "pocl" in i.platform_vendor.lower()):
            for info, dev in usable:
                if want(info):
                    return info, dev
        return usable[0]
    m = re.fullmatch(r"(\d+):(\d+)", spec)
    if m:
        pi, di = int(m.group(1)), int(m.group(2))
        hits = [(i, d) for i, d in found if (i.platform_index, i.device_index) == (pi, di)]
        index = 0
    else:
        name, _, idx = spec.rpartition(":") if re.search(r":\d+$", spec) else (spec, "", "0")
        index = int(idx)
        hits = [(i, d) for i, d in found if i.matches(name)]
        # devices whose runtime cannot build do not count: "pocl:0" is the first that works
        working = [(i, d) for i, d in hits if build_check(i, d) is None]
        if hits and not working:
            raise OpenCLUnavailable(_cannot_build(hits, spec))
        hits = working
    if index >= len(hits):
        known = "; ".join(i.label for i, _ in found)
        raise OpenCLUnavailable(
            f"no OpenCL device matches {DEVICE_ENV}={spec!r} (devices: {known}); "
            f"hint: use e.g. 'pocl:0', 'gpu', a name substring or 'PLATFORM:DEVICE' indices"
        )
    info, dev = hits[index]
    if build_check(info, dev) is not None:
        raise OpenCLUnavailable(_cannot_build([(info, dev)], spec))
    return info, dev


_PROBE_SOURCE = (
    "__kernel void fluxprobe_probe(__global REAL *a) {"
    " size_t i = get_global_id(0); a[i] = a[i] * (REAL)2 + (REAL)1; }"
)
_probed: dict[tuple, str | None] = {}
_probe_lock = threading.Lock()


def build_check(info: DeviceInfo, device: cl_t.Device) -> str | None:
    """None if ``device`` compiles and runs a trivial kernel correctly, else why not (one line).

    Probed once per device and process (a few ms on a working runtime); float64 where the
    device has it, else float32.
    """
    key = (info.platform_index, info.device_index, info.platform, info.name, info.runtime)
    with _probe_lock:
        if key not in _probed:
            _probed[key] = _run_probe(info, device)
        return _probed[key]


def _run_probe(info: DeviceInfo, device: cl_t.Device) -> str | None:
    cl = _pyopencl()
    real, dtype = ("double", np.float64) if info.fp64 else ("float", np.float32)
    try:
        ctx = cl.Context([device])
        queue = cl.CommandQueue(ctx, device)
        prog = cl.Program(ctx, _PROBE_SOURCE)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", cl.CompilerWarning)
            prog.build(options=["-D", f"REAL={real}"], devices=[device])
        a = np.arange(8, dtype=dtype)
        flags = cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR
        buf = cl.Buffer(ctx, flags, hostbuf=a)
        prog.fluxprobe_probe(queue, (a.size,), None, buf)
        out = np.empty_like(a)
        cl.enqueue_copy(queue, out, buf).wait()
    except Exception as exc:  # any failure of the runtime: cl.Error, RuntimeError, MemoryError
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        errs = [ln for ln in lines if "error" in ln.lower() and "clbuildprogram" not in ln.lower()]
        why = (errs or lines or [type(exc).__name__])[0]
        _log.info("OpenCL device %s (%s) cannot build kernels: %s", info.label, info.runtime, why)
        return why
    if not np.array_equal(out, np.arange(8, dtype=dtype) * 2 + 1):
        return f"a trivial {real} kernel returned wrong values {out.tolist()}"
    return None


def _cannot_build(devices: list[tuple[DeviceInfo, cl_t.Device]], spec: str | None = None) -> str:
    first_info, first_dev = devices[0]
    why = build_check(first_info, first_dev)
    which = f" matching {DEVICE_ENV}={spec!r}" if spec else ""
    return (
        f"OpenCL runtime {first_info.runtime!r} cannot build kernels on "
        f"{first_info.label}{which}: {why}"
        + (f" (and {len(devices) - 1} more device(s) likewise)" if len(devices) > 1 else "")
        + "; hint: install a working runtime (Debian's pocl-opencl-icd for CPUs) or use "
        "the numpy or nufft engine"
    )


def available(device: str | None = None) -> Availability:
    """Whether :func:`open_device` would succeed for ``device`` (or the setting), and why not.

    Never raises; the result is falsy with a one-line ``reason`` when OpenCL cannot be used.
    """
    try:
        info, _ = _select(device)
    except OpenCLUnavailable as exc:
        return Availability(False, str(exc))
    return Availability(True, "ok", info.label, info)


def read_kernel_source(name: str) -> str:
    """Text of a ``.cl`` file shipped next to this module."""
    return (_KERNEL_DIR / name).read_text(encoding="utf-8")


def numbered_source(files: list[tuple[str, str]]) -> str:
    """Sources as ``file:line | text`` lines, numbered as the compiler reports them."""
    out = []
    for fname, text in files:
        for i, line in enumerate(text.splitlines(), start=1):
            out.append(f"{fname}:{i:>4} | {line}")
    return "\n".join(out)


# clang/NVIDIA: "file:12:5: error: msg"; PoCL: "error: file:12:5: msg".
_ERR_RES = (
    re.compile(r"([\w.\-<>]+):(\d+):(?:\d+:)?\s*error:\s*(.*)"),
    re.compile(r"error:\s*([\w.\-<>]+):(\d+):(?:\d+:)?\s*(.*)"),
)


def _first_error(log: str, files: list[tuple[str, str]]) -> str | None:
    """``file:line: message (`source line`)`` for the first error in a compiler log."""
    for rx in _ERR_RES:
        m = rx.search(log)
        if m:
            fname, line, msg = m.group(1), int(m.group(2)), m.group(3).strip()
            text = dict(files).get(fname, "").splitlines()
            code = f" (`{text[line - 1].strip()}`)" if 0 < line <= len(text) else ""
            return f"{fname}:{line}: {msg}{code}"
    return None


class Program:
    """A built OpenCL program: kernels launched by name with numpy scalars and buffers."""

    def __init__(self, ctx: DeviceContext, program: cl_t.Program, options: list[str]) -> None:
        self._ctx = ctx
        self._program = program
        self.options = options
        self._kernels: dict[str, Any] = {}
        self._lock = threading.Lock()

    def run(
        self, name: str, global_size: Sequence[int], local_size: Sequence[int], *args: object
    ) -> None:
        """Launch kernel ``name`` and wait for it; args are numpy scalars or Buffers."""
        cl = _pyopencl()
        raw = [a.raw if isinstance(a, Buffer) else a for a in args]
        with self._lock:  # kernel argument state is shared: one launch at a time
            try:
                k = self._kernels.get(name)
                if k is None:
                    k = self._kernels[name] = cl.Kernel(self._program, name)
                k(self._ctx.queue, tuple(global_size), tuple(local_size), *raw).wait()
            except cl.Error as exc:
                raise OpenCLError(
                    f"OpenCL kernel {name} failed on {self._ctx.info.label}: {exc}; "
                    f"hint: reduce the problem size or select another device with {DEVICE_ENV}"
                ) from exc


class Buffer:
    """Device memory holding a known number of bytes."""

    def __init__(self, raw: cl_t.Buffer, nbytes: int) -> None:
        self.raw = raw
        self.nbytes = nbytes


class DeviceContext:
    """Context and in-order queue on one device."""

    def __init__(self, info: DeviceInfo, device: cl_t.Device) -> None:
        cl = _pyopencl()
        self.info = info
        self.device = device
        try:
            self.context = cl.Context([device])
            self.queue = cl.CommandQueue(self.context, device)
        except cl.Error as exc:
            raise OpenCLUnavailable(
                f"cannot open OpenCL device {info.label}: {exc}; hint: select another "
                f"device with {DEVICE_ENV}"
            ) from exc

    def build(self, files: list[tuple[str, str]], options: list[str]) -> Program:
        """Compile the concatenation of ``(file name, text)`` sources.

        Each file is preceded by a ``#line 1 "name"`` directive so compiler messages name the
        ``.cl`` file and line.  Raises :class:`KernelBuildError` with the numbered source.
        """
        cl = _pyopencl()
        text = "".join(f'#line 1 "{fname}"\n{body}\n' for fname, body in files)
        program = cl.Program(self.context, text)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", cl.CompilerWarning)
                program.build(options=options, devices=[self.device])
        except cl.Error as exc:
            try:
                log = program.get_build_info(self.device, cl.program_build_info.LOG)
            except cl.Error:
                log = ""
            log = log or str(exc)
            where = _first_error(log, files) or str(exc)
            where = where.splitlines()[0] if where.strip() else "unknown error"
            err = KernelBuildError(
                f"OpenCL kernel build failed on {self.info.label}: {where}; hint: the "
                f"compiler log and numbered source are in the log (logger {__name__})",
                build_log=log,
                numbered_source=numbered_source(files),
                options=options,
            )
            _log.error("%s", err.details())
            raise err from exc
        return Program(self, program, options)

    def to_device(self, array: np.ndarray) -> Buffer:
        """Copy a contiguous array into a new read-only device buffer."""
        cl = _pyopencl()
        a = np.ascontiguousarray(array)
        if a.nbytes == 0:
            a = np.zeros(1, dtype=a.dtype)
        flags = cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR
        return self._alloc(lambda: cl.Buffer(self.context, flags, hostbuf=a), a.nbytes)

    def empty(self, nbytes: int) -> Buffer:
        """A new write-only device buffer of ``nbytes`` bytes."""
        cl = _pyopencl()
        n = max(int(nbytes), 1)
        return self._alloc(lambda: cl.Buffer(self.context, cl.mem_flags.WRITE_ONLY, n), n)

    def read(self, buf: Buffer, out: np.ndarray) -> np.ndarray:
        """Copy ``out.nbytes`` bytes of ``buf`` into the contiguous host array ``out``."""
        cl = _pyopencl()
        try:
            cl.enqueue_copy(self.queue, out, buf.raw).wait()
        except cl.Error as exc:
            raise OpenCLError(f"OpenCL read back failed on {self.info.label}: {exc}") from exc
        return out

    def _alloc(self, make: Callable[[], cl_t.Buffer], nbytes: int) -> Buffer:
        cl = _pyopencl()
        try:
            return Buffer(make(), nbytes)
        except cl.Error as exc:
            raise OpenCLError(
                f"cannot allocate {nbytes} bytes on {self.info.label}: {exc}; "
                f"hint: reduce the problem size"
            ) from exc


def open_device(device: str | None = None) -> DeviceContext:
    """Open the device named by ``device`` or ``FLUXPROBE_OPENCL_DEVICE`` (module docstring).

    Raises
    ------
    OpenCLUnavailable
        pyopencl missing, no platform or device, or nothing matches the setting.
    """
    info, dev = _select(device)
    _log.info("OpenCL device %s", info.label)
    return DeviceContext(info, dev)
