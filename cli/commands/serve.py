"""``fluxprobe serve`` (the daemon) and ``fluxprobe token create|list|revoke``.

``serve`` runs the REST/WebSocket daemon in the foreground on the simulated lab unless
the config file names real devices (see ``docs/server.md`` and :mod:`server.settings`).
``token`` manages API tokens directly in the data dir's database (only the secret's hash
is stored; the secret is printed once).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "serve",
        help="run the acquisition daemon (REST + WebSocket API)",
        description="Run the fluxprobe daemon: devices, job queue, API under "
        "/api/v1 (OpenAPI at /docs).  Settings: --config FILE (JSON/YAML), "
        "FLUXPROBE_* environment variables, these options (highest).",
    )
    p.add_argument("--config", default=None, metavar="FILE", help="settings file")
    p.add_argument(
        "--data-dir",
        default=None,
        metavar="DIR",
        help="database and stores (default ./fluxprobe-data)",
    )
    p.add_argument("--host", default=None, help="listen address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="listen port (default 8765)")
    p.add_argument(
        "--ssl-certfile",
        default=None,
        metavar="PEM",
        help="serve HTTPS/WSS with this certificate (with --ssl-keyfile); see docs/deploy.md "
        "before listening beyond loopback",
    )
    p.add_argument("--ssl-keyfile", default=None, metavar="PEM", help="its private key")
    p.set_defaults(func=run_serve)

    t = sub.add_parser("token", help="create, list or revoke API tokens (in the data dir)")
    tsub = t.add_subparsers(dest="token_command", metavar="ACTION", required=True)
    c = tsub.add_parser("create", help="create a token and print it (stored hashed)")
    c.add_argument("--role", required=True, choices=("admin", "operator", "analyst"))
    c.add_argument("--name", required=True, help="who the token is for")
    c.add_argument(
        "--output",
        default=None,
        metavar="FILE",
        help="write the secret to this new file, mode 0600 (whatever the umask), "
        "instead of printing it; an existing file is refused",
    )
    c.add_argument("--data-dir", default=None, metavar="DIR")
    c.add_argument("--config", default=None, metavar="FILE")
    c.set_defaults(func=run_token)
    ls = tsub.add_parser("list", help="list tokens (never their secrets)")
    ls.add_argument("--data-dir", default=None, metavar="DIR")
    ls.add_argument("--config", default=None, metavar="FILE")
    ls.set_defaults(func=run_token)
    rv = tsub.add_parser("revoke", help="revoke a token by id")
    rv.add_argument("token_id")
    rv.add_argument("--data-dir", default=None, metavar="DIR")
    rv.add_argument("--config", default=None, metavar="FILE")
    rv.set_defaults(func=run_token)


def run_serve(args: argparse.Namespace) -> int:
    from fluxprobe.server import load_settings, serve

    settings = load_settings(
        args.config,
        data_dir=args.data_dir,
        host=args.host,
        port=args.port,
        ssl_certfile=args.ssl_certfile,
        ssl_keyfile=args.ssl_keyfile,
    )
    host = "127.0.0.1" if settings.host in ("0.0.0.0", "::", "") else settings.host
    if ":" in host:
        host = f"[{host}]"
    scheme = "https" if settings.tls else "http"
    print(
        f"fluxprobe console: {scheme}://{host}:{settings.port}/  (API docs: /docs)",
        flush=True,
    )
    serve(settings)
    return 0


def run_token(args: argparse.Namespace) -> int:
    from fluxprobe.errors import InputError
    from fluxprobe.server.auth import TokenStore
    from fluxprobe.server.db import Database
    from fluxprobe.server.settings import load_settings

    settings = load_settings(args.config, data_dir=args.data_dir)
    db = Database(settings.db_path)
    try:
        store = TokenStore(db)
        if args.token_command == "create":
            if args.output is None:
                print(store.create(args.name, args.role)[1])
            else:
                _write_secret(args.output, lambda: store.create(args.name, args.role))
        elif args.token_command == "list":
            for r in store.list():
                state = " (revoked)" if r["revoked"] else ""
                print(f"{r['id']}  {r['role']:<8} {r['name']}  {r['created_utc']}{state}")
        else:
            if not store.revoke(args.token_id):
                raise InputError(f"no token {args.token_id!r}")
            print(f"revoked {args.token_id}")
    finally:
        db.close()
    return 0


def _write_secret(path: str, make: Callable[[], tuple[dict[str, Any], str]]) -> None:
    """Create ``path`` with mode 0600, then the token (``make()``), and write its secret.

    The file is created first, exclusively, so an unwritable or existing path creates no
    token, and the secret is never readable by others, whatever the shell's umask.
    """
    import os

    from fluxprobe.errors import InputError

    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise InputError(f"{path} exists; the token file must be new") from None
    except OSError as exc:
        raise InputError(f"cannot create {path}: {exc.strerror}") from None
    try:
        os.fchmod(fd, 0o600)  # the umask may have removed bits from the mode asked for
        row, secret = make()
        os.write(fd, (secret + "\n").encode())
    except BaseException:
        os.close(fd)
        os.unlink(path)
        raise
    os.close(fd)
    print(f"token {row['id']} ({row['role']} {row['name']!r}) written to {path} (mode 0600)")
