"""Errors of the OpenCL engine, rooted in the project's tree (:mod:`probing.errors`).

::

    FluxprobeError
    └── OpenCLError (RuntimeError)      anything the OpenCL runtime reports
        ├── OpenCLUnavailable           no platform/device, pyopencl missing, no match
        └── KernelBuildError            a kernel failed to compile (numbered source in the log)

``str(exc)`` is always one line ending in a hint; the multi-line material (compiler log,
numbered kernel source) is on the exception as attributes and goes to the log.
"""

from __future__ import annotations

from collections.abc import Iterable

from fluxprobe.errors import FluxprobeError

__all__ = ["KernelBuildError", "OpenCLError", "OpenCLUnavailable"]


class OpenCLError(FluxprobeError, RuntimeError):
    """The OpenCL runtime failed (enqueue, allocation, device lost)."""


class OpenCLUnavailable(OpenCLError):
    """No usable OpenCL device: pyopencl missing, no platform, or no device matches."""


class KernelBuildError(OpenCLError):
    """An OpenCL program failed to build.

    Attributes
    ----------
    build_log : str
        The compiler's log, verbatim.
    numbered_source : str
        The program source with ``file:line |`` prefixes, as the compiler saw it.
    options : list of str
        The build options.
    """

    def __init__(
        self, message: str, *, build_log: str, numbered_source: str, options: Iterable[str]
    ) -> None:
        super().__init__(message)
        self.build_log = build_log
        self.numbered_source = numbered_source
        self.options = list(options)

    def details(self) -> str:
        """Multi-line report: message, options, compiler log and numbered source."""
        return (
            f"{self}\noptions: {' '.join(self.options)}\n--- compiler log ---\n"
            f"{self.build_log.rstrip()}\n--- source ---\n{self.numbered_source}"
        )
