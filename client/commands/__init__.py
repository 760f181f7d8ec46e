"""CLI subcommands, one module each; every module exposes ``register(subparsers)``.

Each module's ``register`` adds its subparser(s) and sets ``func`` to a callable taking the
parsed ``argparse.Namespace`` and returning an exit code. Heavy imports happen inside the
callables, never at module import time.
"""

COMMAND_MODULES = [
    "client.commands.simulate",
    "client.commands.probe",
    "client.commands.demo",
    "client.commands.acquire",
    "client.commands.scan",
    "client.commands.experiment",
    "client.commands.bench",
    "client.commands.serve",
    "client.commands.remote",
]
