"""Reading JSON/YAML mapping files (scenes, configs) with one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

from fluxprobe.errors import InputError

__all__ = ["read_mapping"]


def read_mapping(
    path: str | Path, *, what: str = "file", error: type = InputError, empty_ok: bool = False
) -> dict:
    """Parse a ``.json``/``.yaml``/``.yml`` file that must hold a mapping.

    Parameters
    ----------
    path : str or Path
    what : str
        The noun used in error messages ("scene", "config").
    error : exception class
        Raised (one line, naming the file) when the file cannot be read or parsed.
    empty_ok : bool
        An empty file gives ``{}`` instead of an error.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise error(f"cannot read {what} {str(p)!r}: {exc.strerror}") from None
    try:
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml  # deferred: heavy (PyYAML, 0.17 s), YAML files only

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except Exception as exc:
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise error(f"{what} {str(p)!r} is not valid JSON/YAML: {first}") from None
    if data is None and empty_ok:
        return {}
    if not isinstance(data, dict):
        raise error(f"{what} {str(p)!r} must be a mapping (a JSON object)")
    return data
