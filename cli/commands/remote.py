"""CLI subcommands that talk to a fluxprobe daemon over HTTP (:mod:`client.http`).

``fluxprobe acquire`` and ``fluxprobe scan`` drive local hardware; their remote twins are
``fluxprobe remote acquire|scan|stop|pause|resume|abort|devices``.  Datasets, jobs, the
queue and the live feed have top-level commands::

    fluxprobe remote acquire --exposure 0.1          # waits, prints the dataset id
    fluxprobe remote scan --nx 8 --ny 8 --dwell 0.05
    fluxprobe datasets [list|show ID|fetch ID -o F|delete ID]
    fluxprobe datasets upload FILE [--resolution S] [--exposure S]   # .ptu/.pt2/.pt3/.npy
    fluxprobe jobs submit DATASET --band 1000:1400 --wait -o RESULT.json
    fluxprobe jobs submit DATASET --fmax 1e5 | --frequencies F,F,... | --frequencies FILE
    fluxprobe jobs submit SCAN --image --frequencies F,F --wait     # fluxprobe image
    fluxprobe jobs submit IMAGE_JOB --render --fps 1e3 --frames 20 --wait -o video.gif
    fluxprobe jobs [show|wait|cancel|result] JOB ; fluxprobe jobs history
    fluxprobe jobs download RENDER_JOB -o video.gif|frames.npy
    fluxprobe queue [--pause | --resume]
    fluxprobe watch [--topics rate,scan,job] [--seconds S] [--count N]

Every one takes ``--server URL`` (default ``$FLUXPROBE_SERVER`` or
``http://127.0.0.1:8765``) and ``--token T`` (default ``$FLUXPROBE_TOKEN``), after the
subcommand.  Progress bars (stderr, terminals only) follow scans and jobs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from fluxprobe.errors import InputError

from . import remote_imaging
from ._common import Progress, positive_float, read_frequencies, write_json

if TYPE_CHECKING:
    from fluxprobe.client.http import Client
    from fluxprobe.contract import JobPublic

_T = TypeVar("_T")


def _common() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("server")
    g.add_argument(
        "--server",
        default=os.environ.get("FLUXPROBE_SERVER", "http://127.0.0.1:8765"),
        metavar="URL",
        help="daemon URL (default $FLUXPROBE_SERVER)",
    )
    g.add_argument(
        "--token",
        default=os.environ.get("FLUXPROBE_TOKEN"),
        metavar="T",
        help="API token (default $FLUXPROBE_TOKEN)",
    )
    return p


def _client(args: argparse.Namespace) -> Client:
    from fluxprobe.client.http import Client  # deferred: fast CLI startup

    return Client(args.server, args.token)


def _print(obj: object) -> int:
    """Print ``obj`` (a model or JSON data) as JSON; returns 0, the exit status."""
    data = obj.model_dump(mode="json") if hasattr(obj, "model_dump") else obj
    print(json.dumps(data, indent=1))
    return 0


def _pair(text: str, what: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{what} must be two numbers 'A,B', got {text!r}") from None
    return a, b


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """The ``remote`` subcommands and their options.

    Long by design: one argparse declaration per action and option, with its help text;
    splitting it would scatter the command's interface over several functions.
    """
    common = _common()
    r = sub.add_parser("remote", help="drive a daemon's hardware: acquire, scan, ...")
    rs = r.add_subparsers(dest="remote_command", metavar="ACTION", required=True)
    a = rs.add_parser("acquire", parents=[common], help="record a photon stream on the daemon")
    a.add_argument("--exposure", type=positive_float, required=True, metavar="SECONDS")
    a.add_argument("--position", default=None, metavar="X,Y", help="galvo position, degrees")
    a.add_argument("--channels", default=None, metavar="C,C", help="keep only these inputs")
    a.add_argument("--no-wait", action="store_true", help="print the handle and return")
    a.set_defaults(func=run_acquire)
    s = rs.add_parser("scan", parents=[common], help="run a 2-D galvo scan on the daemon")
    s.add_argument("--nx", type=int, required=True)
    s.add_argument("--ny", type=int, required=True)
    s.add_argument("--dwell", type=positive_float, required=True, metavar="SECONDS")
    s.add_argument("--x-range", default=None, metavar="A,B")
    s.add_argument("--y-range", default=None, metavar="A,B")
    s.add_argument("--pattern", choices=("raster", "serpentine"), default="raster")
    s.add_argument("--settle", type=float, default=0.0, metavar="SECONDS")
    s.add_argument("--filter", choices=("none", "red", "green", "blue"), default=None)
    s.add_argument("--no-wait", action="store_true")
    s.set_defaults(func=run_scan)
    for name, helptext in (
        ("stop", "stop an acquisition"),
        ("pause", "pause a scan"),
        ("resume", "resume a paused or failed scan"),
        ("abort", "abort a scan"),
    ):
        c = rs.add_parser(name, parents=[common], help=helptext)
        c.add_argument("run_id")
        c.set_defaults(func=run_control, action=name)
    d = rs.add_parser("devices", parents=[common], help="device state and hardware lease")
    d.set_defaults(func=lambda args: _print(_client(args).devices()))

    ds = sub.add_parser(
        "datasets",
        parents=[common],
        help="list, show, fetch, delete, upload datasets on a daemon",
    )
    ds.add_argument(
        "action",
        nargs="?",
        default="list",
        choices=("list", "show", "fetch", "delete", "upload"),
    )
    ds.add_argument("dataset_id", nargs="?", metavar="ID|FILE", help="dataset id; upload: FILE")
    ds.add_argument("--format", choices=("npy", "ptu"), default="npy")
    ds.add_argument("--pixel", type=int, default=None)
    ds.add_argument("--output", "-o", default=None, metavar="FILE")
    ds.add_argument(
        "--resolution",
        type=positive_float,
        default=None,
        metavar="SECONDS",
        help="upload: tick length (required for .npy unless its .json sidecar has it)",
    )
    ds.add_argument(
        "--exposure",
        type=positive_float,
        default=None,
        metavar="SECONDS",
        help="upload: exposure (default: the file's, or (last tick + 1) x resolution)",
    )
    ds.set_defaults(func=run_datasets)

    j = sub.add_parser("jobs", parents=[common], help="submit, show, wait for, cancel jobs")
    j.add_argument(
        "action", choices=("submit", "show", "wait", "cancel", "result", "history", "download")
    )
    j.add_argument(
        "target", nargs="?", help="DATASET for submit (--render: the IMAGE job), else JOB"
    )
    j.add_argument("--band", action="append", default=None, metavar="FMIN:FMAX[:STEP][@W]")
    j.add_argument(
        "--frequencies",
        default=None,
        metavar="FILE|F,F,...",
        help="oracle probing: a text file of frequencies (Hz, one per line) or a comma list",
    )
    j.add_argument(
        "--fmax",
        type=positive_float,
        default=None,
        metavar="HZ",
        help="no bands: a scene-adaptive plan up to HZ",
    )
    j.add_argument(
        "--exhaustive", action="store_true", help="with --fmax: scan every frequency up to it"
    )
    j.add_argument("--alpha", type=float, default=None)
    j.add_argument("--dead-time", type=positive_float, default=None, metavar="SECONDS")
    j.add_argument("--eps", type=positive_float, default=None, help="NUFFT tolerance")
    j.add_argument(
        "--precision",
        choices=["float64", "float32"],
        default=None,
        help="detection pass of the band scans (float32: the single-precision tier)",
    )
    j.add_argument(
        "--engine", choices=["auto", "direct", "nufft", "opencl", "lattice"], default=None
    )
    j.add_argument("--channel", type=int, default=None, help="detector channel")
    j.add_argument(
        "--pixels", default=None, metavar="I,I,...", help="scan pixels (default: every one)"
    )
    j.add_argument("--priority", type=int, default=0)
    j.add_argument("--wait", action="store_true", help="submit: wait for the result")
    j.add_argument("--output", "-o", default=None, metavar="RESULT.json")
    j.add_argument("--quiet", "-q", action="store_true")
    remote_imaging.add_arguments(j)
    j.set_defaults(func=run_jobs)

    q = sub.add_parser("queue", parents=[common], help="the job queue in run order")
    g = q.add_mutually_exclusive_group()
    g.add_argument("--pause", action="store_true", help="stop starting jobs (admin)")
    g.add_argument("--resume", action="store_true", help="start jobs again (admin)")
    q.set_defaults(func=run_queue)

    w = sub.add_parser("watch", parents=[common], help="print the live feed (JSON lines)")
    w.add_argument(
        "--topics",
        default=None,
        metavar="T,T",
        help="rate, scan, acquisition, run, job, devices (default all)",
    )
    w.add_argument("--seconds", type=positive_float, default=None, help="stop after this long")
    w.add_argument("--count", type=int, default=None, help="stop after N messages")
    w.set_defaults(func=run_watch)


def run_acquire(args: argparse.Namespace) -> int:
    chans = [int(c) for c in args.channels.split(",")] if args.channels else None
    pos = _pair(args.position, "--position") if args.position else None
    with _client(args) as c:
        acq = c.acquire(args.exposure, channels=chans, position_deg=pos)
        if args.no_wait:
            _print(acq)
            return 0
        acq = c.wait_acquisition(acq.id, timeout_s=args.exposure * 10 + 600)
    print(
        f"{acq.id} {acq.state}: {acq.n_records} photons -> dataset {acq.dataset_id}"
        + (f" ({acq.error})" if acq.error else "")
    )
    return 0 if acq.state == "complete" else 1


def run_scan(args: argparse.Namespace) -> int:
    xr = _pair(args.x_range, "--x-range") if args.x_range else None
    yr = _pair(args.y_range, "--y-range") if args.y_range else None
    with _client(args) as c:
        sc = c.scan(
            args.nx,
            args.ny,
            args.dwell,
            x_range_deg=xr,
            y_range_deg=yr,
            pattern=args.pattern,
            settle_time_s=args.settle,
            filter=args.filter,
        )
        if args.no_wait:
            _print(sc)
            return 0
        bar = Progress("scan", unit="pix")
        sc = c.wait_scan(sc.id, progress=lambda s: bar(s.pixels_done, s.n_pixels))
        bar.close()
    print(
        f"{sc.id} {sc.state}: {sc.pixels_done}/{sc.n_pixels} pixels, {sc.n_records} "
        f"photons -> dataset {sc.dataset_id}" + (f" ({sc.error})" if sc.error else "")
    )
    return 0 if sc.state == "complete" else 1


def run_control(args: argparse.Namespace) -> int:
    with _client(args) as c:
        if args.action == "stop":
            _print(c.stop_acquisition(args.run_id))
        else:
            _print(getattr(c, f"{args.action}_scan")(args.run_id))
    return 0


def _need(value: _T | None, what: str) -> _T:
    if not value:
        raise InputError(f"give {what}")
    return value


def _sidecar(path: Path) -> dict[str, Any]:
    """resolution_s / exposure_s of the ``.json`` that ``fluxprobe simulate`` writes beside
    a ``.npy`` (as ``fluxprobe probe FILE.npy`` reads them)."""
    side = path.with_suffix(".json")
    if path.suffix.lower() != ".npy" or not side.is_file():
        return {}
    try:
        meta = json.loads(side.read_text())
    except (OSError, ValueError):
        return {}
    return meta if isinstance(meta, dict) else {}


def _upload(c: Client, args: argparse.Namespace) -> int:
    path = Path(_need(args.dataset_id, "the FILE to upload"))
    if not path.is_file():
        raise InputError(f"no such file: {str(path)!r}")
    meta = _sidecar(path)
    res = args.resolution if args.resolution is not None else meta.get("resolution_s")
    exp = args.exposure if args.exposure is not None else meta.get("exposure_s")
    d = c.upload_dataset(path, resolution_s=res, exposure_s=exp)
    print(
        f"{d.id}  {d.n_records} photons, {d.exposure_s:g} s at {d.resolution_s:g} s/tick "
        f"<- {path.name}"
    )
    return 0


def run_datasets(args: argparse.Namespace) -> int:
    with _client(args) as c:
        if args.action == "upload":
            return _upload(c, args)
        if args.action == "list":
            for d in c.datasets():
                size = f"{d.nx}x{d.ny} " if d.kind == "scan" else ""
                print(
                    f"{d.id}  {d.kind:<11} {size}{d.n_records:>10} photons  "
                    f"{'complete' if d.complete else 'INCOMPLETE'}  {d.owner}"
                    + (f"  (upload {d.filename})" if d.origin == "upload" else "")
                )
        elif args.action == "show":
            _print(c.dataset(_need(args.dataset_id, "a dataset id")))
        elif args.action == "delete":
            c.delete_dataset(_need(args.dataset_id, "a dataset id"))
            print(f"deleted {args.dataset_id}")
        else:
            data = c.ticks_bytes(
                _need(args.dataset_id, "a dataset id"), format=args.format, pixel=args.pixel
            )
            out = _need(args.output, "--output FILE")
            with open(out, "wb") as f:
                f.write(data)
            print(f"{len(data)} bytes -> {out}")
    return 0


def _write_result(job: JobPublic, path: str | None) -> None:
    if path:
        write_json(path, job.result)
        print(f"{job.id} done -> {path}")
    else:
        print(json.dumps(job.result, indent=1))


def _ints(text: str, what: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{what} must be whole numbers 'I,I,...', got {text!r}") from None


def run_jobs(args: argparse.Namespace) -> int:
    with _client(args) as c:
        if args.action == "history":
            for j in c.history():
                print(
                    f"{j.id}  {j.state:<9} {j.user:<12} {j.dataset_id}  {j.finished_utc}"
                    + (f"  {j.error}" if j.error else "")
                )
            return 0
        target = _need(args.target, "a dataset id" if args.action == "submit" else "a job id")
        if args.action == "download":
            remote_imaging.download(c, target, _need(args.output, "-o FILE (.gif or .npy)"))
            return 0
        if args.action == "submit":
            freqs = read_frequencies(args.frequencies).tolist() if args.frequencies else None
            pix = _ints(args.pixels, "--pixels") if args.pixels else None
            if args.image or args.render:
                job = remote_imaging.submit(c, args, target, freqs, pix)
            else:
                remote_imaging.check_no_foreign(args)
                job = c.submit_probe(
                    target,
                    bands=args.band,
                    frequencies_hz=freqs,
                    alpha=args.alpha,
                    dead_time_s=args.dead_time,
                    pixels=pix,
                    channel=args.channel,
                    priority=args.priority,
                    fmax_hz=args.fmax,
                    exhaustive=args.exhaustive,
                    eps=args.eps,
                    engine=args.engine,
                    precision=args.precision,
                )
            if not args.wait:
                print(job.id)
                return 0
            target = job.id
        if args.action == "show":
            _print(c.job(target))
            return 0
        if args.action == "cancel":
            j = c.cancel_job(target)
            print(f"{j.id} {j.state}")
            return 0
        if args.action in ("wait", "submit"):
            bar = Progress("job", enabled=False if args.quiet else None, unit="")
            job = c.wait_job(target, progress=lambda j: bar(int(j.progress * 1000), 1000))
            bar.close()
        else:
            job = c.job(target)
        if job.state != "done":
            print(
                f"{job.id} {job.state}" + (f": {job.error}" if job.error else ""), file=sys.stderr
            )
            return 1
        if remote_imaging.wants_file(job, args.output):
            remote_imaging.download(c, job.id, args.output)
        else:
            _write_result(job, args.output)
    return 0


def run_queue(args: argparse.Namespace) -> int:
    with _client(args) as c:
        q = (
            c.set_queue_paused(True if args.pause else False)
            if (args.pause or args.resume)
            else c.queue()
        )
    print(
        f"queue {'PAUSED' if q.paused else 'running'}: {len(q.running)} running, "
        f"{len(q.queued)} queued"
    )
    for i, j in enumerate([*q.running, *q.queued]):
        tag = "run " if j.state == "running" else f"{i - len(q.running) + 1:>4}"
        print(
            f"{tag} {j.id}  {j.user:<12} prio {j.priority:>3}  {j.dataset_id}  "
            f"{100 * j.progress:5.1f}%"
        )
    return 0


def run_watch(args: argparse.Namespace) -> int:
    topics = args.topics.split(",") if args.topics else None
    n = 0
    t_end = time.monotonic() + args.seconds if args.seconds else None
    with _client(args) as c, c.watch(topics) as feed:
        while True:
            left = None if t_end is None else t_end - time.monotonic()
            if left is not None and left <= 0:
                break
            try:
                msg = feed.recv(timeout_s=left)
            except TimeoutError:
                break
            print(json.dumps(msg), flush=True)
            n += 1
            if args.count is not None and n >= args.count:
                break
    return 0
