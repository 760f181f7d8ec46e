"""The ``fluxprobe`` command line: the front door, the one place that reaches every layer.

:func:`fluxprobe.cli.main.main` is the entry point; each subcommand lives in
:mod:`fluxprobe.cli.commands` and imports what it needs only when it runs, so
``fluxprobe --help`` stays fast.
"""
