"""fluxprobe client layer: the command line (and, later, the HTTP client).

Importing this package is light: no numerics, no zarr, no pyopencl. Each CLI subcommand
imports what it needs when it runs.
"""
