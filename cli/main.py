"""The ``fluxprobe`` command line: the front door to every layer.

Errors of the project (``FluxprobeError``) and of the operating system (unreadable files)
become one line on stderr and exit status 2; Ctrl-C exits with 130.  No traceback reaches
the user unless ``FLUXPROBE_DEBUG=1`` is set.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Callable
from typing import NoReturn, TextIO

from .commands import COMMAND_MODULES


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit 2), as every fluxprobe error is."""

    def error(self, message: str) -> NoReturn:  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="fluxprobe",
        description="Passive ultra-wideband single-photon flux probing.",
    )
    parser.add_argument("--version", action="version", version=f"fluxprobe {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _version() -> str:
    from fluxprobe import __version__

    return __version__


def _leading_remote_options(argv: list[str]) -> list[str]:
    """``fluxprobe --server URL --token T COMMAND ...``: global options before the command
    become ``$FLUXPROBE_SERVER``/``$FLUXPROBE_TOKEN`` (which every remote command reads)."""
    out = list(argv)
    while len(out) >= 2 and out[0] in ("--server", "--token"):
        os.environ["FLUXPROBE_" + out[0][2:].upper()] = out[1]
        out = out[2:]
    while out and (out[0].startswith("--server=") or out[0].startswith("--token=")):
        key, val = out[0][2:].split("=", 1)
        os.environ["FLUXPROBE_" + key.upper()] = val
        out = out[1:]
    return out


def main(argv: list[str] | None = None) -> int:
    argv = _leading_remote_options(sys.argv[1:] if argv is None else argv)
    from fluxprobe.probing.heap import share_main_arena

    share_main_arena()  # before any thread: scans keep finufft's grids in the heap
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    debug = os.environ.get("FLUXPROBE_DEBUG") == "1"
    undo_logging = _configure_logging(debug)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("fluxprobe: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # translated at the boundary, see probing.errors
        if debug:
            raise
        from fluxprobe.errors import FluxprobeError

        if isinstance(exc, FluxprobeError):
            msg = str(exc)
        elif isinstance(exc, OSError):
            target = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
            msg = f"cannot access{target}: {exc.strerror or exc}"
        elif isinstance(exc, MemoryError):
            msg = "out of memory; reduce the problem size (see --max-frequencies)"
        else:
            msg = f"internal error ({type(exc).__name__}: {exc}); rerun with FLUXPROBE_DEBUG=1"
        print(
            f"fluxprobe {args.command}: {msg.splitlines()[0] if msg else type(exc).__name__}",
            file=sys.stderr,
        )
        return 2
    finally:
        undo_logging()


class _StderrHandler(logging.StreamHandler):
    """A handler that writes to whatever ``sys.stderr`` is when a record is emitted (so
    warnings reach a redirected or captured stderr too); one line per record unless
    ``full``."""

    def __init__(self, full: bool = False) -> None:
        super().__init__()
        self.full = full

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, value: object) -> None:  # StreamHandler.__init__ assigns it
        pass

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return text if self.full else (text.splitlines() or [""])[0]


def _configure_logging(debug: bool) -> Callable[[], None]:
    """Library code logs; the CLI shows warnings on stderr, one line each.

    A handler of its own on the root logger, not ``logging.basicConfig`` (which does
    nothing once the root logger has any handler, e.g. a test's capture, and then our
    warnings — damaged records skipped, header values replaced, devices retried — were
    lost); Python warnings (numpy's, ...) go through logging as one line too.
    ``FLUXPROBE_DEBUG=1``: everything at DEBUG, tracebacks included.  Dask's cluster
    chatter is not the user's business and stays at ERROR.

    Returns a function that puts the logging set-up back as it was (``main`` calls it when
    the command ends, so that calling ``main`` in a process leaves no handler behind).
    """
    root = logging.getLogger()
    dist = logging.getLogger("distributed")
    # logging's own flag: whether captureWarnings(True) is in force (not in its stubs)
    saved = (root.level, dist.level, getattr(logging, "_warnings_showwarning", None) is not None)
    handler = _StderrHandler(full=debug)
    handler.setFormatter(logging.Formatter("fluxprobe: %(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if debug else logging.WARNING)
    logging.captureWarnings(True)
    if not debug:
        dist.setLevel(logging.ERROR)

    def undo() -> None:
        root.removeHandler(handler)
        root.setLevel(saved[0])
        dist.setLevel(saved[1])
        logging.captureWarnings(saved[2])

    return undo


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
