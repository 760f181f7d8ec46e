"""Direct-sum Fourier probing on an OpenCL device, with exact 64.64 fixed-point phases.

Computes ``p_f = (1/W) Σ_j exp(−2πi f n_j Q)`` exactly as :func:`probing.probe.probe_words`
does: the phase word ``w = n·hi + mulhi(n, lo)`` of every (frequency, tick) pair is formed in
integer arithmetic on the device (kernels ``phase.cl``, ``probe.cl``), so the result does not
depend on how large the ticks are.  Two precisions turn the word into ``e^{−iθ}``:

``"float64"``
    ``θ`` = signed word × 2π/2^64 in double, ``sincos`` in double, sums in double.  Agrees
    with the numpy reference to ~10^-15 of the noise level √M/W (tested at 1e-9).
``"fixed"``
    No double on the device (for GPUs with slow or missing float64): the top 10 bits of the
    word index a float32 table of ``e^{2πij/1024}``, the remaining angle δ < 2π/1024 enters
    through ``1 − δ²/2`` and ``δ − δ³/6`` (truncation < 6·10^-11), sums are compensated
    float32 (TwoSum), combined in float64 on the host.  Accuracy target: every term within
    2^-22 ≈ 2.4·10^-7 of ``e^{−iθ}``, hence ``|Δp| ≤ 2.4·10^-7 · M/W`` always and about
    10^-7 of the noise level √M/W for incoherent phases (measured: see the tests and
    ``benchmarks/opencl_bench.py``).

Chunking: at most ``max_freqs`` frequencies and ``max_ticks`` ticks per launch; partial sums
per tick chunk are added on the host in float64, so any M and K work with bounded memory.
One engine per thread is the intended use (launches are serialised by a lock).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError

from . import adapter
from .errors import OpenCLUnavailable

__all__ = ["PRECISIONS", "OpenCLEngine"]

#: a 128-bit phase word: a Python int or a ``(hi, lo)`` pair of 64-bit halves
Word128 = int | np.integer | tuple[int, int]

PRECISIONS = ("float64", "fixed")
TABLE_BITS = 10
_MASK64 = (1 << 64) - 1
_TWO128 = 1 << 128


def _ceil_div(a: int, b: int) -> int:
    return -(-a // b)


def _fixed_table(bits: int) -> np.ndarray:
    """float32 (cos, sin) of 2πj/2^bits, j < 2^bits, rounded once from float64."""
    ang = 2.0 * np.pi * np.arange(1 << bits, dtype=np.float64) / float(1 << bits)
    return np.stack([np.cos(ang), np.sin(ang)], axis=1).astype(np.float32)


def _ticks_u64(ticks: npt.ArrayLike, name: str = "ticks") -> np.ndarray:
    t = np.asarray(ticks)
    if t.ndim != 1:
        raise InputError(f"{name} must be one-dimensional, got shape {t.shape}")
    if t.dtype.kind not in "iu":
        raise InputError(f"{name} must be integer ticks (int64), got dtype {t.dtype}")
    return np.ascontiguousarray(t.astype(np.int64, copy=False)).view(np.uint64)


def _words(hi: npt.ArrayLike, lo: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    h = np.asarray(hi)
    l_ = np.asarray(lo)
    for name, a in (("hi", h), ("lo", l_)):
        if a.dtype.kind not in "iu":
            raise InputError(f"{name} must be uint64 phase words, got dtype {a.dtype}")
    h = np.ascontiguousarray(h.astype(np.uint64, copy=False).ravel())
    l_ = np.ascontiguousarray(l_.astype(np.uint64, copy=False).ravel())
    if h.size != l_.size:
        raise InputError(f"hi and lo differ in length: {h.size} vs {l_.size}")
    return h, l_


def _window(window_s: float, name: str = "window_s") -> float:
    w = float(window_s)
    if not (math.isfinite(w) and w > 0):
        raise InputError(f"{name} must be a positive number of seconds, got {window_s!r}")
    return w


def _word128(word: Word128, name: str) -> int:
    """A 128-bit word given as a Python int or a (hi, lo) pair."""
    if isinstance(word, tuple):
        if len(word) != 2:
            raise InputError(f"{name} must be an int or a (hi, lo) pair")
        return ((int(word[0]) & _MASK64) << 64) | (int(word[1]) & _MASK64)
    if isinstance(word, (int, np.integer)):
        return int(word) % _TWO128
    raise InputError(f"{name} must be a 128-bit int or a (hi, lo) pair, got {type(word)}")


class OpenCLEngine:
    """Exact direct-sum probing on one OpenCL device.

    Parameters
    ----------
    device : str, optional
        Device setting (see :mod:`probing.opencl.adapter`); default ``FLUXPROBE_OPENCL_DEVICE``
        or the first GPU, else PoCL's CPU device.
    precision : {"float64", "fixed"}
        Default precision of the calls (each call may override it).
    max_freqs, max_ticks : int
        Largest number of frequencies / ticks handled by one kernel launch.

    Raises
    ------
    OpenCLUnavailable
        No usable device; callers fall back to :class:`probing.opencl.NumpyEngine`.
    """

    def __init__(
        self,
        device: str | None = None,
        *,
        precision: str = "float64",
        max_freqs: int = 1 << 16,
        max_ticks: int = 1 << 20,
    ) -> None:
        self._ctx = adapter.open_device(device)
        self.precision = self._check_precision(precision)
        self.max_freqs = int(max_freqs)
        self.max_ticks = int(max_ticks)
        self._programs: dict[tuple[str, int, int], adapter.Program] = {}
        self._tables: dict[str, adapter.Buffer] = {}

    # ------------------------------------------------------------------ public API

    def describe(self) -> dict[str, Any]:
        """Device, platform and precision, for logs and benchmark tables."""
        info = self._ctx.info
        return {
            "engine": "opencl",
            "device": info.name,
            "platform": info.platform,
            "device_type": info.kind,
            "compute_units": info.compute_units,
            "fp64": info.fp64,
            "precision": self.precision,
            "fixed_table_bits": TABLE_BITS,
        }

    def probe_words(
        self,
        ticks: npt.ArrayLike,
        hi: npt.ArrayLike,
        lo: npt.ArrayLike,
        window_s: float,
        *,
        precision: str | None = None,
    ) -> np.ndarray:
        """Probing sums at frequencies given by their 128-bit words.

        Parameters
        ----------
        ticks : int64[M]
            Timestamps in ticks (already restricted to the window).
        hi, lo : uint64[K]
            Cycles-per-tick words (:func:`probing.phase.cycles_words`).
        window_s : float
            Window W in seconds (normalisation 1/W).
        precision : {"float64", "fixed"}, optional

        Returns
        -------
        complex128[K]
            ``p_f`` in photons per second.
        """
        n = _ticks_u64(ticks)
        h, l_ = _words(hi, lo)
        w = _window(window_s)
        prec = self._check_precision(precision or self.precision)
        out = np.zeros(h.size, dtype=np.complex128)
        if h.size == 0 or n.size == 0:
            return out
        for m0 in range(0, n.size, self.max_ticks):
            tbuf = self._ctx.to_device(n[m0 : m0 + self.max_ticks])
            mc = min(self.max_ticks, n.size - m0)
            for k0 in range(0, h.size, self.max_freqs):
                kc = min(self.max_freqs, h.size - k0)
                hb = self._ctx.to_device(h[k0 : k0 + kc])
                lb = self._ctx.to_device(l_[k0 : k0 + kc])
                out[k0 : k0 + kc] += self._launch_chunked(
                    prec, "probe_words", tbuf, mc, kc, (hb, lb, np.uint32(kc))
                )
        return out / w

    def probe_grid(
        self,
        ticks: npt.ArrayLike,
        start_word: Word128,
        step_word: Word128,
        count: int,
        window_s: float,
        *,
        precision: str | None = None,
    ) -> np.ndarray:
        """Probing sums on the exact grid ``start + k·step`` (128-bit words), k < count.

        Parameters
        ----------
        ticks : int64[M]
        start_word, step_word : int or (hi, lo)
            128-bit cycles-per-tick words (e.g. :attr:`probing.plan.Band.start_word`).
        count : int
            Number of grid points.
        window_s : float

        Returns
        -------
        complex128[count]
            Equal to :meth:`probe_words` on :func:`probing.phase.grid_words`.
        """
        n = _ticks_u64(ticks)
        start = _word128(start_word, "start_word")
        step = _word128(step_word, "step_word")
        count = int(count)
        if count < 0:
            raise InputError(f"count must be ≥ 0, got {count}")
        w = _window(window_s)
        prec = self._check_precision(precision or self.precision)
        out = np.zeros(count, dtype=np.complex128)
        if count == 0 or n.size == 0:
            return out
        for m0 in range(0, n.size, self.max_ticks):
            tbuf = self._ctx.to_device(n[m0 : m0 + self.max_ticks])
            mc = min(self.max_ticks, n.size - m0)
            for k0 in range(0, count, self.max_freqs):
                kc = min(self.max_freqs, count - k0)
                s = (start + k0 * step) % _TWO128
                words = [np.uint64(x) for x in (s >> 64, s & _MASK64, step >> 64, step & _MASK64)]
                out[k0 : k0 + kc] += self._launch_chunked(
                    prec, "probe_grid", tbuf, mc, kc, (*words, np.uint32(kc))
                )
        return out / w

    def probe_pixels(
        self,
        ticks: npt.ArrayLike,
        offsets: npt.ArrayLike,
        window_s: npt.ArrayLike,
        hi: npt.ArrayLike,
        lo: npt.ArrayLike,
        *,
        precision: str | None = None,
    ) -> np.ndarray:
        """Probe many streams (pixels) at the same known frequencies.

        Parameters
        ----------
        ticks : int64[N]
            All pixels' ticks concatenated; pixel p owns ``ticks[offsets[p]:offsets[p+1]]``.
        offsets : int64[P+1]
            Non-decreasing, ``offsets[0] ≥ 0``, ``offsets[P] ≤ N``.
        window_s : float or float64[P]
            Each pixel's window W_p in seconds.
        hi, lo : uint64[K]

        Returns
        -------
        complex128[P, K]
            ``p_f`` of each pixel in photons per second.
        """
        n = _ticks_u64(ticks)
        off = np.asarray(offsets)
        if off.ndim != 1 or off.size < 1 or off.dtype.kind not in "iu":
            raise InputError("offsets must be int64[P+1] (one more than the number of pixels)")
        off = off.astype(np.int64)
        if off[0] < 0 or off[-1] > n.size or np.any(np.diff(off) < 0):
            raise InputError(
                f"offsets must be non-decreasing within [0, {n.size}] (the number of ticks)"
            )
        n_pix = off.size - 1
        wins = np.broadcast_to(np.asarray(window_s, dtype=np.float64), (n_pix,))
        bad = np.flatnonzero(~(np.isfinite(wins) & (wins > 0)))
        if bad.size:
            raise InputError(f"window_s of pixel {bad[0]} must be positive: {wins[bad[0]]!r}")
        h, l_ = _words(hi, lo)
        prec = self._check_precision(precision or self.precision)
        out = np.zeros((n_pix, h.size), dtype=np.complex128)
        if n_pix == 0 or h.size == 0:
            return out
        counts = np.diff(off)
        big = counts > self.max_ticks
        for p in np.flatnonzero(big):  # a huge pixel: chunk its ticks like probe_words
            out[p] = self.probe_words(n[off[p] : off[p + 1]], h, l_, 1.0, precision=prec)
        max_pix = max(1, (1 << 22) // max(1, min(h.size, self.max_freqs)))
        p0 = 0
        while p0 < n_pix:
            p1 = p0 + 1
            while p1 < n_pix and p1 - p0 < max_pix and off[p1 + 1] - off[p0] <= self.max_ticks:
                p1 += 1
            sel_off = np.where(big[p0:p1], 0, counts[p0:p1])  # huge pixels done above
            local = np.concatenate([[0], np.cumsum(sel_off)]).astype(np.uint64)
            seg = np.concatenate(
                [n[off[p] : off[p + 1]] for p in range(p0, p1) if not big[p]] or [n[:0]]
            )
            if seg.size:
                tbuf = self._ctx.to_device(seg)
                obuf = self._ctx.to_device(local)
                for k0 in range(0, h.size, self.max_freqs):
                    kc = min(self.max_freqs, h.size - k0)
                    sums = self._launch_pixels(
                        prec, tbuf, obuf, p1 - p0, h[k0 : k0 + kc], l_[k0 : k0 + kc]
                    )
                    keep = ~big[p0:p1]
                    out[p0:p1][keep, k0 : k0 + kc] = sums[keep]
            p0 = p1
        return out / wins[:, None]

    # ------------------------------------------------------------------ internals

    @staticmethod
    def _check_precision(precision: str) -> str:
        if precision not in PRECISIONS:
            raise InputError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        return precision

    def _layout(self, k_count: int) -> tuple[int, int]:
        """Work-group shape (LF frequencies, LT tick lanes): narrow groups for few frequencies."""
        wg = 1 << int(math.log2(max(1, min(256, self._ctx.info.max_work_group_size))))
        lt = min(wg, 64) if k_count < 32 else min(wg, 8)
        return wg // lt, lt

    def _program(self, precision: str, layout: tuple[int, int]) -> adapter.Program:
        key = (precision, *layout)
        prog = self._programs.get(key)
        if prog is None:
            if precision == "float64" and not self._ctx.info.fp64:
                raise OpenCLUnavailable(
                    f"{self._ctx.info.label} has no float64; hint: use precision='fixed'"
                )
            opts = [
                "-D", "FP_FLOAT64" if precision == "float64" else "FP_FIXED",
                "-D", f"TABLE_BITS={TABLE_BITS}",
                "-D", f"LF={layout[0]}",
                "-D", f"LT={layout[1]}",
            ]  # fmt: skip
            files = [(f, adapter.read_kernel_source(f)) for f in ("phase.cl", "probe.cl")]
            prog = self._programs[key] = self._ctx.build(files, opts)
        return prog

    def _table(self, precision: str) -> adapter.Buffer:
        if precision not in self._tables:
            t = _fixed_table(TABLE_BITS) if precision == "fixed" else np.zeros((1, 2), np.float32)
            self._tables[precision] = self._ctx.to_device(t)
        return self._tables[precision]

    def _acc_to_complex(self, precision: str, raw: np.ndarray) -> np.ndarray:
        """Device accumulators [..., K] → Σcos − iΣsin as complex128 (summed in float64)."""
        if precision == "float64":
            a = raw.reshape(*raw.shape[:-1], -1, 2)
            return a[..., 0] - 1j * a[..., 1]
        a = raw.reshape(*raw.shape[:-1], -1, 4).astype(np.float64)
        return (a[..., 0] + a[..., 1]) - 1j * (a[..., 2] + a[..., 3])

    def _raw(self, precision: str, shape: tuple[int, int]) -> np.ndarray:
        dt, per = (np.float64, 2) if precision == "float64" else (np.float32, 4)
        return np.empty((*shape[:-1], shape[-1] * per), dtype=dt)

    def _launch_chunked(
        self,
        prec: str,
        kernel: str,
        tbuf: adapter.Buffer,
        m: int,
        kc: int,
        freq_args: tuple[object, ...],
    ) -> np.ndarray:
        """One launch over m ticks split in G chunks; returns Σ over chunks, complex128[kc]."""
        lf, lt = layout = self._layout(kc)
        prog = self._program(prec, layout)
        groups_k = _ceil_div(kc, lf)
        tile = lf * lt
        want = 8 * self._ctx.info.compute_units  # enough work-groups to fill the device
        g = max(1, min(_ceil_div(m, tile), _ceil_div(want, groups_k)))
        chunk = _ceil_div(_ceil_div(m, g), tile) * tile  # ticks per group, whole tiles
        g = _ceil_div(m, chunk)
        raw = self._raw(prec, (g, kc))
        obuf = self._ctx.empty(raw.nbytes)
        prog.run(
            kernel, (groups_k * lf, g * lt), (lf, lt),
            tbuf, np.uint64(m), np.uint64(chunk), *freq_args, self._table(prec), obuf,
        )  # fmt: skip
        self._ctx.read(obuf, raw)
        return self._acc_to_complex(prec, raw).sum(axis=0)

    def _launch_pixels(
        self,
        prec: str,
        tbuf: adapter.Buffer,
        obuf_off: adapter.Buffer,
        n_pix: int,
        h: np.ndarray,
        l_: np.ndarray,
    ) -> np.ndarray:
        kc = h.size
        lf, lt = layout = self._layout(kc)
        prog = self._program(prec, layout)
        groups_k = _ceil_div(kc, lf)
        raw = self._raw(prec, (n_pix, kc))
        obuf = self._ctx.empty(raw.nbytes)
        prog.run(
            "probe_pixels", (groups_k * lf, n_pix * lt), (lf, lt),
            tbuf, obuf_off, self._ctx.to_device(h), self._ctx.to_device(l_), np.uint32(kc),
            self._table(prec), obuf,
        )  # fmt: skip
        self._ctx.read(obuf, raw)
        return self._acc_to_complex(prec, raw)
