"""fluxprobe storage: Zarr stores (acquisitions, scans, results) and PicoQuant files.

The stores are a public, documented format (``storage/FORMAT.md``, :mod:`storage.layout`)
that plain ``zarr`` and ``dask.array`` read without this project.  Writers append while
readers in other processes read; a writer killed at any moment leaves a store that opens,
says it is incomplete, and holds every record up to its last flush.

Public API::

    AcquisitionWriter(path, resolution_s, *, metadata, flush_interval_s=0.5, ...)
    AcquisitionWriter.resume(path)
    open_acquisition(path) -> AcquisitionReader
    ScanWriter(path, nx, ny, resolution_s, dwell_time_s, *, pattern, x_range, y_range, ...)
    ScanWriter.resume(path)
    open_scan(path) -> ScanReader
    write_results(path, per_pixel_results, provenance, ...) / read_results(path) -> Results
    open_any(path)            acquisition, scan or results store by its ``format``
    open_input(path, *, pixel=None, channel=None) -> probing.stream.Stream
    read_ptu(path, channel=None) -> TimeTagData; ptu_to_stream(path, channel=None)
    write_ptu(path, ticks, resolution_s, ...)   PicoHarp 300 T2 export
"""

from .acquisition import AcquisitionReader, AcquisitionWriter, open_acquisition
from .inputs import open_any, open_input, store_kind
from .layout import FORMAT_VERSION
from .ptu import TimeTagData, ptu_to_stream, read_ptu, write_ptu
from .results import Results, read_results, write_results
from .scan import ScanReader, ScanWriter, grid_positions, open_scan, scan_order

__all__ = [
    "FORMAT_VERSION",
    "AcquisitionReader",
    "AcquisitionWriter",
    "Results",
    "ScanReader",
    "ScanWriter",
    "TimeTagData",
    "open_acquisition",
    "open_any",
    "open_input",
    "open_scan",
    "ptu_to_stream",
    "read_ptu",
    "read_results",
    "scan_order",
    "grid_positions",
    "store_kind",
    "write_ptu",
    "write_results",
]
