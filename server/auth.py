"""Authentication and authorisation: API tokens, roles, the hardware lease, WS tickets.

Tokens are random (``fp_`` + 32 bytes, URL-safe) and stored as their SHA-256 (a token has
256 bits of entropy, so a fast hash is enough).  Roles are ordered
``analyst < operator < admin``: analysts use datasets and jobs, operators also control the
hardware, admins everything including tokens.  One operator at a time holds the hardware
*lease*; a hardware request takes a free lease implicitly and renews it (only if the
request succeeds: one refused for its body or state leaves the lease as it was), someone
else's lease gives 409 until it expires (``lease_ttl_s``) or is released.  Admins may
break it.

Browsers cannot set headers on a WebSocket, so ``POST /ws-ticket`` trades the bearer token
for a short-lived, single-use ticket passed as ``?ticket=`` (kept in memory only).
"""

from __future__ import annotations

import hashlib
import secrets
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from fluxprobe.errors import AuthenticationError, Conflict, InputError, PermissionDenied

from .db import Database, new_id, utc_now

__all__ = ["User", "TokenStore", "Lease", "Tickets", "ROLES", "role_at_least"]

ROLES = ("analyst", "operator", "admin")


def role_at_least(role: str, needed: str) -> bool:
    return ROLES.index(role) >= ROLES.index(needed)


def _hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


@dataclass(frozen=True)
class User:
    id: str
    name: str
    role: str


class TokenStore:
    """Tokens in the database, hashed."""

    def __init__(self, db: Database) -> None:
        self.db = db

    def create(self, name: str, role: str) -> tuple[dict, str]:
        """A new token: (its public row, the secret shown once)."""
        if role not in ROLES:
            raise InputError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
        if not name or len(name) > 100:
            raise InputError("token name must be 1..100 characters")
        secret = "fp_" + secrets.token_urlsafe(32)
        row = {"id": new_id("tok"), "name": name, "role": role, "created_utc": utc_now()}
        self.db.execute(
            "INSERT INTO tokens(id, name, role, hash, created_utc) VALUES (?, ?, ?, ?, ?)",
            (row["id"], name, role, _hash(secret), row["created_utc"]),
        )
        return {**row, "revoked": False}, secret

    def authenticate(self, secret: str | None) -> User:
        if not secret:
            raise AuthenticationError("missing token: send 'Authorization: Bearer TOKEN'")
        r = self.db.one(
            "SELECT id, name, role, revoked FROM tokens WHERE hash = ?", (_hash(secret),)
        )
        if r is None or r["revoked"]:
            raise AuthenticationError("invalid or revoked token")
        return User(r["id"], r["name"], r["role"])

    def active(self, token_id: str) -> bool:
        """Whether token ``token_id`` exists and is not revoked."""
        r = self.db.one("SELECT revoked FROM tokens WHERE id = ?", (token_id,))
        return r is not None and not r["revoked"]

    def list(self) -> list[dict]:
        rows = self.db.all(
            "SELECT id, name, role, created_utc, revoked FROM tokens ORDER BY created_utc"
        )
        return [{**r, "revoked": bool(r["revoked"])} for r in rows]

    def revoke(self, token_id: str) -> bool:
        return self.db.execute("UPDATE tokens SET revoked = 1 WHERE id = ?", (token_id,)) > 0


class Lease:
    """The hardware lease: at most one operator (or admin) at a time."""

    def __init__(self, ttl_s: float) -> None:
        self.ttl_s = ttl_s
        self._lock = threading.Lock()
        self._holder: User | None = None
        self._since = ""
        self._expires = 0.0

    def _expired(self) -> bool:
        return self._holder is not None and time.monotonic() > self._expires

    def take(self, user: User, *, force: bool = False) -> None:
        """Take or renew the lease for ``user``.

        Raises
        ------
        PermissionDenied
            The user may not control hardware.
        Conflict
            Another user holds it (admins may ``force``).
        """
        with self._lock:
            self._take_locked(user, force)

    def _take_locked(self, user: User, force: bool) -> None:
        if not role_at_least(user.role, "operator"):
            raise PermissionDenied(f"role {user.role!r} may not control the hardware")
        if self._expired():
            self._holder = None
        if self._holder is not None and self._holder.id != user.id:
            if not (force and user.role == "admin"):
                left = self._expires - time.monotonic()
                raise Conflict(
                    f"the hardware lease is held by {self._holder.name!r} for {left:.0f} s more"
                )
        if self._holder is None or self._holder.id != user.id:
            self._since = utc_now()
        self._holder = user
        self._expires = time.monotonic() + self.ttl_s

    @contextmanager
    def hold(self, user: User) -> Iterator[None]:
        """Take or renew the lease for one hardware request, only if the request succeeds.

        The lease is checked and taken on entry (so two operators cannot both act), and
        put back as it was if the block raises: a request refused for its body or its
        state (422, 409, ...) leaves the lease to whoever had it, or to nobody.

        Raises
        ------
        PermissionDenied, Conflict
            As :meth:`take`.
        """
        with self._lock:
            before = (self._holder, self._since, self._expires)
            self._take_locked(user, False)
            ours = self._expires
        try:
            yield
        except BaseException:
            with self._lock:
                if self._holder is user and self._expires == ours:  # nobody changed it since
                    self._holder, self._since, self._expires = before
            raise

    def release(self, user: User) -> bool:
        with self._lock:
            if self._holder is None:
                return False
            if self._holder.id != user.id and user.role != "admin":
                raise Conflict(f"the hardware lease is held by {self._holder.name!r}")
            self._holder = None
            return True

    def public(self) -> dict | None:
        with self._lock:
            if self._holder is None or self._expired():
                return None
            return {
                "holder": self._holder.name,
                "holder_id": self._holder.id,
                "since_utc": self._since,
                "expires_in_s": max(0.0, self._expires - time.monotonic()),
            }


class Tickets:
    """Single-use WebSocket tickets (in memory)."""

    def __init__(self, ttl_s: float) -> None:
        self.ttl_s = ttl_s
        self._lock = threading.Lock()
        self._tickets: dict[str, tuple[User, float]] = {}

    def issue(self, user: User) -> dict:
        t = secrets.token_urlsafe(24)
        now = time.monotonic()
        with self._lock:
            self._tickets = {k: v for k, v in self._tickets.items() if v[1] > now}
            self._tickets[t] = (user, now + self.ttl_s)
        return {"ticket": t, "expires_in_s": self.ttl_s}

    def redeem(self, ticket: str | None) -> User:
        with self._lock:
            hit = self._tickets.pop(ticket or "", None)
        if hit is None or hit[1] < time.monotonic():
            raise AuthenticationError("invalid or expired WebSocket ticket")
        return hit[0]
