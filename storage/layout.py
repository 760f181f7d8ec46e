"""The on-disk layout of fluxprobe stores: a public format (version 1).

Every store is a Zarr v3 directory store that plain ``zarr`` (and ``dask.array.from_zarr``)
opens without this project.  ``storage/FORMAT.md`` is the same description written for
users; the constants below are the names used by the code.

Common rules
------------
* The root group's attributes hold ``format`` (``"fluxprobe-acquisition"``,
  ``"fluxprobe-scan"`` or ``"fluxprobe-results"``) and ``format_version`` (1).
* Times are int64 ticks of ``resolution_s`` seconds.  Frequencies are Hz, flux photons/s,
  phases radians.
* Arrays use Blosc (zstd, bit-shuffle) compression and the chunk key encoding
  ``{"name": "default", "separator": "/"}`` (chunk ``k`` of ``ticks`` is ``ticks/c/k``).
* Append-only arrays are pre-sized: while a store is being written an array may be longer
  than its data.  **The committed count in the root attributes is the only length a reader
  may trust** (``n_records``, ``n_markers``, ``n_ticks``/``pixels_done``); rows beyond it hold
  the fill value or stale data.  When a writer closes a store it shrinks the arrays to the
  committed length.
* Fill values are never valid data: ticks and offsets use -1, channels 255, positions NaN.
  A row inside the committed range that reads back as the fill value means a chunk file is
  missing (zarr silently substitutes the fill value); readers report it as damage.
* ``complete`` is true only when the writer closed the store normally.  A store left by a
  crashed writer has ``complete: false`` and holds every record up to the last flush.

Crash-safe append protocol (writers)
------------------------------------
1. Grow the arrays (rarely, by doubling) before writing beyond their shape.
2. Write every chunk from the trailing partial chunk to the end of the buffered data,
   padding the last one with the fill value; each chunk file is replaced atomically
   (temporary file + rename), and with ``durable=True`` fsynced.
3. Only then rewrite the root ``zarr.json`` with the new committed counts, all attributes
   of the commit in ONE write (also an atomic rename): it is the commit record.

A reader takes the counts from one read of the root ``zarr.json`` and reads only rows below
them; a check that fails while ``zarr.json`` is unchanged means damage, one that fails
while it changed is read again on the new commit (``_zarrio.read_committed``).

Acquisition store (``format = "fluxprobe-acquisition"``)
--------------------------------------------------------
Arrays:

``ticks``            int64[n_records]   photon detection times, non-decreasing, ticks
``channels``         uint8[n_records]   detector channel of each photon (0-254)
``markers/ticks``    int64[n_markers]   marker times, non-decreasing, ticks
``markers/channels`` uint8[n_markers]   marker code: 0 sync event, 1-15 external marker bit
                                        mask (PicoQuant convention; line/pixel/frame markers
                                        are bits of it), other codes user-defined

Root attributes: ``resolution_s`` (float, s), ``resolution`` (the exact tick length as a
rational string, e.g. ``"1/250000000000"``),
``n_records`` (int), ``n_markers`` (int), ``exposure_ticks`` (int) and ``exposure_s``
(float, s; grows while acquiring; every committed tick is < ``exposure_ticks``),
``complete`` (bool), ``utc_start`` (ISO 8601), ``utc_end`` (ISO 8601 or null), ``device``
(dict: identity and settings), ``dead_time_s`` (float or null), ``scene`` (dict or null,
simulated runs), ``software_version``, ``n_overflows``, ``n_lost_records`` (ints),
``events`` (list of ``{"utc", "kind", "detail"}``, at most 10,000; further ones are counted
in ``n_events_dropped``), ``chunk_records`` (int), plus any user metadata keys.

Scan store (``format = "fluxprobe-scan"``)
------------------------------------------
Pixels are numbered in scan order ``i = 0 .. nx·ny-1``; pixel ``i`` lies in row
``iy = i // nx`` and column ``ix = i % nx`` for ``pattern = "raster"``, and for
``"serpentine"`` odd rows run backwards (``ix = nx-1 - i % nx``).

``ticks``        int64[n_ticks]       all pixels' photon times concatenated; each pixel's
                                      ticks count from that pixel's own start
``offsets``      int64[n_pixels + 1]  pixel ``i`` owns ``ticks[offsets[i]:offsets[i+1]]``;
                                      ``offsets[0] = 0``
``counts``       int64[n_pixels]      photons per pixel
``positions``    float64[n_pixels,2]  galvo position (x, y) of each pixel (scanner units)
``pixel_state``  uint8[n_pixels]      0 not acquired, 1 acquired
``markers/ticks``     int64[n_markers]     all pixels' marker records concatenated, ticks
                                           from each pixel's own start
``markers/channels``  uint8[n_markers]     marker code: 0 sync input, 1-15 marker bit mask
``marker_offsets``    int64[n_pixels + 1]  pixel ``i`` owns ``markers/*[mo[i]:mo[i+1]]``
``pixel_start_ns``    int64[n_pixels]      host UTC ns at each pixel's start (-1 unknown)
``pixel_start_ticks`` int64[n_pixels]      the TDC's free-running clock (ticks) at each
                                           pixel's start (-1 unknown); root attribute
                                           ``start_clock``: ``"device"`` when every
                                           committed pixel has one, else ``"host"``

(The four marker arrays and ``n_markers`` are absent in stores written before them, and
``pixel_start_ticks``/``start_clock`` in stores written before those.)

Root attributes: ``nx``, ``ny``, ``n_pixels``, ``pattern`` (``"raster"`` or
``"serpentine"``), ``x_range``/``y_range`` (``[start, stop]`` or null), ``dwell_time_s``
(float, s, the exposure of every pixel), ``dwell_ticks`` (int), ``resolution_s``,
``resolution``, ``pixels_done`` (pixels committed, always a prefix in scan order),
``n_ticks`` (committed length of ``ticks`` = ``offsets[pixels_done]``), ``n_markers``
(``marker_offsets[pixels_done]``), ``complete``,
``utc_start``, ``utc_end``, ``device``, ``dead_time_s``, ``scene``, ``software_version``,
``events``, plus user metadata keys.

Results store (``format = "fluxprobe-results"``)
------------------------------------------------
A flux reconstruction ``dc + Σ amplitude·cos(2π·frequency·t + phase)`` per pixel.

``dc``                    float64[n_pixels]      photons/s
``component_offsets``     int64[n_pixels + 1]    pixel ``i`` owns components
                                                 ``offsets[i]:offsets[i+1]``
``components/frequency``  float64[n_components]  Hz
``components/amplitude``  float64[n_components]  photons/s
``components/phase``      float64[n_components]  rad
``components/<key>``      extra per-component numeric fields
``pixels/<key>``          extra per-pixel numeric fields, [n_pixels]
``bands/<key>``           per-pixel per-band numeric fields, [n_pixels, n_bands, ...];
                          when pixels have different numbers of bands (a plan per
                          pixel), ``n_bands`` is null and the fields are flat
                          [n_bands_total, ...]:
``band_offsets``          int64[n_pixels + 1]    (ragged stores only) pixel ``i`` owns
                                                 bands ``band_offsets[i]:band_offsets[i+1]``

Numeric columns are bool or int64 when every value is, float64 otherwise (a missing value
or ``None`` is stored as NaN and read back as ``None``).  Non-numeric values are kept as
JSON in the attribute ``json_fields``.  Root attributes: ``n_pixels``, ``n_components``,
``n_bands``, ``nx``/``ny``/``pattern`` (or null), ``complete`` (always true: a results
store appears by an atomic rename), ``provenance`` (``engine``, ``parameters``,
``software_version``, ``input``, ``created_utc``, ...).
"""

from __future__ import annotations

from typing import Any

FORMAT_VERSION = 1
ACQUISITION = "fluxprobe-acquisition"
SCAN = "fluxprobe-scan"
RESULTS = "fluxprobe-results"
KINDS = (ACQUISITION, SCAN, RESULTS)

#: Chunk key encoding of every array: chunk ``k`` of ``ticks`` is the file ``ticks/c/k``.
CHUNK_KEY_ENCODING: dict[str, Any] = {"name": "default", "separator": "/"}

#: Lock file held by a live writer (the OS releases it when the process dies).
LOCK_NAME = ".fluxprobe-writer.lock"

TICK_FILL = -1
CHANNEL_FILL = 255
MAX_CHANNEL = 254

#: Marker codes.
MARKER_SYNC = 0

#: Default chunk lengths (rows).
CHUNK_RECORDS = 1 << 18
MARKER_CHUNK_RECORDS = 1 << 14
PIXEL_CHUNK = 1 << 12

#: Per-pixel state codes of a scan store.
PIXEL_PENDING = 0
PIXEL_DONE = 1

#: Root attributes that the writers own (user metadata may not use these names).
ACQUISITION_RESERVED = frozenset(
    {
        "format",
        "format_version",
        "resolution_s",
        "resolution",
        "n_records",
        "n_markers",
        "exposure_ticks",
        "exposure_s",
        "complete",
        "utc_start",
        "utc_end",
        "device",
        "dead_time_s",
        "scene",
        "software_version",
        "n_overflows",
        "n_lost_records",
        "events",
        "chunk_records",
        "n_events_dropped",
    }
)
SCAN_RESERVED = frozenset(
    {
        "format",
        "format_version",
        "nx",
        "ny",
        "n_pixels",
        "pattern",
        "x_range",
        "y_range",
        "dwell_time_s",
        "dwell_ticks",
        "resolution_s",
        "resolution",
        "pixels_done",
        "n_ticks",
        "n_markers",
        "start_clock",
        "complete",
        "utc_start",
        "utc_end",
        "device",
        "dead_time_s",
        "scene",
        "software_version",
        "events",
        "chunk_records",
        "n_events_dropped",
    }
)
PATTERNS = ("raster", "serpentine")
