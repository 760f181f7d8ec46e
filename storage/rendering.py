"""One render request, for ``fluxprobe render`` and the daemon's render job alike.

:func:`parse_render` checks a request given as the command line's strings (``fps="1e3,
250e9"``, ``zoom="1e3:250e9"``, ``gains="1,0.75,0.4"``; one line on bad input),
:func:`render` makes its frames (:func:`storage.imaging.render_frames`, exact) and
:func:`write_render` writes them: ``.npy`` raw frames, ``.gif`` / ``.mp4`` / a folder of PNGs
(one frame rate) or a ``.png`` sheet (one row of frames per rate).  The CLI calls these three
with its arguments; the daemon with a job's fields, so both give the same frames and files.

Forms of a request:

- one frame rate (``fps`` one value): ``n_frames`` frames from ``start`` every ``step``;
- several rates (``fps`` comma-separated, a ``start`` and ``step`` each or one for all):
  one row per rate, each row tone mapped on its own (a sheet);
- a zoom in time (``zoom`` ``FPS0:FPS1``): ``n_frames`` single frames at log-spaced rates
  from ``start``, each normalised on its own;
- RGB (three image stores, ``gains``): each channel rendered from its own filter scan's
  image, times its gain, tone mapped by the red channel.  The three stores must share the
  grid, the tick and the time origin (alignment) and may not record filters other than
  red, green, blue in that order.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, SupportsFloat

import numpy as np

from fluxprobe.errors import InputError

from .image import open_image
from .imaging import render_frames
from .video import Look, write_frames, write_sheet

__all__ = ["RenderRequest", "Rendered", "parse_render", "render", "write_render", "rate_label"]

_RGB_FILTERS = ("red", "green", "blue")

#: exact numbers as the CLI and the jobs give them: a comma-separated string, or numbers
Numbers = str | float | Fraction | Sequence[str | float | Fraction]


@dataclass(frozen=True)
class RenderRequest:
    """A checked render request (see the module docstring); times and rates exact."""

    images: tuple[str, ...]
    fps: tuple[Fraction, ...]
    start: tuple[Fraction, ...]
    step: tuple[Fraction | None, ...]
    n_frames: int
    zoom: tuple[float, float] | None = None
    gains: tuple[float, float, float] | None = None
    method: str = "probing"
    scan_path: str | None = None
    bin_s: float = 4e-12
    tone: dict[str, Any] = field(default_factory=dict)
    scale_bar: bool = True

    @property
    def rgb(self) -> bool:
        return len(self.images) == 3


@dataclass
class Rendered:
    """Frames of a request: ``rows`` of float64[N, ny, nx] (or [N, ny, nx, 3] for RGB),
    mean photons/s over each frame, their start times (s), row and frame labels."""

    rows: list[np.ndarray]
    times: list[np.ndarray]
    row_labels: list[str]
    frame_labels: list[str] | None
    each: bool
    geometry: Mapping[str, Any] | None

    def raw(self) -> np.ndarray:
        """float64[N, ...] for one row, [R, N, ...] for several."""
        return self.rows[0] if len(self.rows) == 1 else np.stack(self.rows)


def _exact(text: str | SupportsFloat, what: str) -> Fraction:
    try:
        v = Fraction(text if isinstance(text, str) else repr(float(text)))
    except (ValueError, ZeroDivisionError, TypeError):
        raise InputError(f"{what} must be a number, got {text!r}") from None
    return v


def _list(value: Numbers, what: str) -> list[Fraction]:
    parts = value.split(",") if isinstance(value, str) else list(np.ravel(np.array(value, object)))
    return [_exact(v.strip() if isinstance(v, str) else v, what) for v in parts]


def rate_label(fps: SupportsFloat) -> str:
    """``250 Gfps``, ``1 kfps``."""
    v = float(fps)
    for unit, scale in (("Tfps", 1e12), ("Gfps", 1e9), ("Mfps", 1e6), ("kfps", 1e3)):
        if v >= scale:
            return f"{v / scale:g} {unit}"
    return f"{v:g} fps"


def parse_render(
    images: str | Path | Sequence[str | Path],
    *,
    fps: Numbers | None = None,
    start: Numbers | None = "0",
    step: Numbers | None = None,
    n_frames: int = 10,
    zoom: str | None = None,
    gains: str | Sequence[float] | None = None,
    method: str = "probing",
    scan_path: str | None = None,
    bin_s: float = 4e-12,
    norm: str | float = "max",
    gamma: float = 1 / 2.2,
    gain: float = 1.0,
    cmap: str = "inferno",
    scale: int = 8,
    display_fps: float = 10.0,
    scale_bar: bool = True,
) -> RenderRequest:
    """Check a request given as the CLI's strings; one line on bad input.

    Parameters
    ----------
    images : str or sequence of str
        One image store, or three (red, green, blue filter scans' images).
    fps : str
        Frames per second, exact decimals, comma-separated for several rates.
    start, step : str
        Common time of the first frame and seconds between shown frames' starts (exact;
        one, or one per rate); ``start`` None: 0; ``step`` None: consecutive frames.
    zoom : str, optional
        ``FPS0:FPS1``: a zoom through ``n_frames`` log-spaced rates (``fps`` ignored).
    gains : str or sequence of 3 floats, optional
        Channel gains of an RGB request.
    """
    imgs = (str(images),) if isinstance(images, (str, Path)) else tuple(map(str, images))
    if len(imgs) not in (1, 3):
        raise InputError(f"give one image store, or three for RGB, not {len(imgs)}")
    n = int(n_frames)
    if n < 1:
        raise InputError("frames must be >= 1")
    if int(scale) < 1:
        raise InputError("--scale must be ≥ 1")
    if method not in ("probing", "sharp", "histogram"):
        raise InputError(f"method must be 'probing', 'sharp' or 'histogram', got {method!r}")
    if norm != "max" and not 0 < float(norm) <= 100:
        raise InputError("norm must be 'max' or a percentile in (0, 100]")
    g3 = None
    if len(imgs) == 3:
        g3 = (1.0, 1.0, 1.0) if gains is None else _gains(gains)
    elif gains is not None and _gains(gains) != (1.0, 1.0, 1.0):
        raise InputError("--gains apply to --rgb renders only")
    tone = {
        "norm": norm, "gamma": float(gamma), "gain": float(gain), "cmap": str(cmap),
        "scale": int(scale), "fps_display": float(display_fps),
    }  # fmt: skip
    starts = _list("0" if start is None else start, "--start")
    common: dict[str, Any] = {
        "images": imgs,
        "n_frames": n,
        "gains": g3,
        "method": method,
        "bin_s": bin_s,
    }
    common |= {"scan_path": scan_path, "tone": tone, "scale_bar": bool(scale_bar)}
    if zoom is not None:
        try:
            a, b = (float(v) for v in str(zoom).split(":"))
        except ValueError:
            raise InputError(f"--zoom must be FPS0:FPS1, got {zoom!r}") from None
        if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
            raise InputError("--zoom frame rates must be positive")
        if n < 2:
            raise InputError("--zoom needs --frames ≥ 2")
        zoom_rates = tuple(
            _exact(repr(float(f"{a * (b / a) ** (k / (n - 1)):.6g}")), "rate") for k in range(n)
        )
        return RenderRequest(
            fps=zoom_rates, start=(starts[0],), step=(None,), zoom=(a, b), **common
        )
    if fps is None:
        raise InputError("give --fps (or --zoom FPS0:FPS1)")
    rates = _list(fps, "--fps")
    if any(f <= 0 for f in rates):
        raise InputError("--fps must be positive")
    if len(starts) == 1:
        starts = starts * len(rates)
    if len(starts) != len(rates):
        raise InputError(f"{len(rates)} frame rates need 1 or {len(rates)} --start values")
    steps: list = [None] * len(rates)
    if step is not None:
        steps = _list(step, "--step")
        if len(steps) == 1:
            steps = steps * len(rates)
        if len(steps) != len(rates) or any(v <= 0 for v in steps):
            raise InputError(f"--step needs 1 or {len(rates)} positive values")
    return RenderRequest(fps=tuple(rates), start=tuple(starts), step=tuple(steps), **common)


def _gains(gains: str | Sequence[float]) -> tuple[float, float, float]:
    try:
        g = [float(v) for v in (gains.split(",") if isinstance(gains, str) else gains)]
    except (ValueError, TypeError):
        raise InputError(f"--gains must be three numbers, got {gains!r}") from None
    if len(g) != 3 or any(not (v >= 0 and math.isfinite(v)) for v in g):
        raise InputError(f"--gains must be three non-negative numbers, got {gains!r}")
    return g[0], g[1], g[2]


def check_rgb(paths: Sequence[str | Path]) -> None:
    """Refuse three image stores that cannot be channels of one video (one line)."""
    ims = [open_image(p) for p in paths]
    r = ims[0]
    for c, im, p in zip(_RGB_FILTERS, ims, paths):
        if (im.nx, im.ny) != (r.nx, r.ny):
            raise InputError(
                f"--rgb: {Path(p).name} is {im.nx}x{im.ny} pixels, "
                f"{Path(paths[0]).name} {r.nx}x{r.ny}: the grids differ"
            )
        ga, gb = im.geometry or {}, r.geometry or {}
        for k in ("x_range", "y_range"):
            if ga.get(k) != gb.get(k):
                raise InputError(
                    f"--rgb: {Path(p).name} scanned {k} {ga.get(k)}, "
                    f"{Path(paths[0]).name} {gb.get(k)}: the grids differ"
                )
        if im.resolution != r.resolution:
            raise InputError(
                f"--rgb: {Path(p).name} has a tick of {float(im.resolution):g} s, "
                f"{Path(paths[0]).name} {float(r.resolution):g} s: the clocks differ"
            )
        a, b = im.alignment, r.alignment
        if (a.get("method"), a.get("sync_period_s")) != (b.get("method"), b.get("sync_period_s")):
            raise InputError(
                f"--rgb: {Path(p).name} is aligned by {a.get('method')!r}, "
                f"{Path(paths[0]).name} by {b.get('method')!r}: their time origins differ"
            )
        if im.filter not in (None, "none", c):
            raise InputError(f"--rgb: the {c} channel {Path(p).name} was scanned through "
                             f"the {im.filter} filter")  # fmt: skip


def _frames(
    req: RenderRequest,
    fps: Fraction,
    start: Fraction,
    step: Fraction | None,
    n: int,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    kw: dict[str, Any] = {"method": req.method, "bin_s": req.bin_s}
    if not req.rgb:
        return render_frames(
            req.images[0], fps=fps, start_s=start, n_frames=n, step_s=step,
            scan_path=req.scan_path, progress=progress, **kw,
        )  # fmt: skip
    chans, t = [], None
    assert req.gains is not None  # an RGB request carries its gains
    for path, g in zip(req.images, req.gains):
        fr, t = render_frames(path, fps=fps, start_s=start, n_frames=n, step_s=step, **kw)
        chans.append(g * fr)
    assert t is not None  # three channels rendered
    return np.stack(chans, axis=-1), t


def render(req: RenderRequest, progress: Callable[[int, int], None] | None = None) -> Rendered:
    """The frames of ``req`` (exact; see :func:`storage.imaging.render_frames`).

    ``progress(done, total)`` is called after each row (or zoom frame).
    """
    if req.rgb:
        check_rgb(req.images)
    geometry = open_image(req.images[0]).geometry if req.scale_bar else None
    if req.zoom is not None:
        parts = []
        for k, f in enumerate(req.fps):
            parts.append(_frames(req, f, req.start[0], None, 1)[0])
            if progress is not None:
                progress(k + 1, len(req.fps))
        frames = np.concatenate(parts)
        return Rendered(
            [frames], [np.full(len(req.fps), float(req.start[0]))], [],
            [rate_label(f) for f in req.fps], True, geometry,
        )  # fmt: skip
    rows, times = [], []
    for k, (f, s, st) in enumerate(zip(req.fps, req.start, req.step)):
        fr, t = _frames(req, f, s, st, req.n_frames)
        rows.append(fr)
        times.append(t)
        if progress is not None:
            progress(k + 1, len(req.fps))
    labels = [rate_label(f) for f in req.fps]
    frame_labels = None
    if req.method == "sharp":  # a video of the plain sums says so
        labels = [f"{x} sharp: may ring below zero" for x in labels]
        frame_labels = ["sharp: may ring below zero"] * req.n_frames
    return Rendered(rows, times, labels, frame_labels, False, geometry)


def write_render(rendered: Rendered, req: RenderRequest, out: str | Path) -> Path:
    """Write ``rendered`` to ``out``: ``.npy`` raw (:meth:`Rendered.raw`), a ``.png``
    sheet (several rates, or several frames of one rate), else a video
    (:func:`storage.video.write_frames`)."""
    out = Path(out)
    tone = dict(req.tone)
    if out.suffix.lower() == ".npy":
        out.parent.mkdir(parents=True, exist_ok=True)
        np.save(out, rendered.raw())
        return out
    several = len(rendered.rows) > 1
    if several and out.suffix.lower() != ".png":
        raise InputError("several --fps values are written as one .png sheet (or .npy)")
    if several or (out.suffix.lower() == ".png" and rendered.rows[0].shape[0] > 1 and
                   not rendered.each):  # fmt: skip
        tone.pop("fps_display")
        return write_sheet(
            out, rendered.rows, times_s=rendered.times, labels=rendered.row_labels,
            geometry=rendered.geometry, look=Look(**tone),
        )  # fmt: skip
    if req.rgb:
        tone.pop("cmap")
    fps = tone.pop("fps_display", 10.0)
    return write_frames(
        out, rendered.rows[0], times_s=rendered.times[0], labels=rendered.frame_labels,
        each=rendered.each, geometry=rendered.geometry, fps_display=fps, look=Look(**tone),
    )  # fmt: skip
