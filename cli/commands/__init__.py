"""CLI subcommands, one module each; every module exposes ``register(subparsers)``.

Each module's ``register`` adds its subparser(s) and sets ``func`` to a callable taking the
parsed ``argparse.Namespace`` and returning an exit code. Heavy imports happen inside the
callables, never at module import time.
"""

COMMAND_MODULES = [
    "fluxprobe.cli.commands.simulate",
    "fluxprobe.cli.commands.probe",
    "fluxprobe.cli.commands.plot",
    "fluxprobe.cli.commands.demo",
    "fluxprobe.cli.commands.acquire",
    "fluxprobe.cli.commands.scan",
    "fluxprobe.cli.commands.image",
    "fluxprobe.cli.commands.render",
    "fluxprobe.cli.commands.experiment",
    "fluxprobe.cli.commands.bench",
    "fluxprobe.cli.commands.serve",
    "fluxprobe.cli.commands.remote",
    "fluxprobe.cli.commands.nlos",
]
