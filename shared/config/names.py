"""The one rule for a name that becomes a part of the bus's keys (shared/transport/keys.py) and
of a run folder's paths: a robot id, a role, a key prefix, a service. Here, below the bus, so
that a site file's robot id (site.py) is checked by the same rule as `--robot` is."""

from __future__ import annotations

import re

_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
NAME_RULE = "1–64 letters, digits, '_' or '-'"


def is_name(value: object) -> bool:
    """Letters, digits, '_' and '-' only (no '/', '*', '$': a key expression's own)."""
    return isinstance(value, str) and _NAME.fullmatch(value) is not None


def check_name(kind: str, value: str) -> str:
    """A robot id, role or prefix, or ValueError naming `kind` and the value."""
    if not is_name(value):
        raise ValueError(f"{kind} must be {NAME_RULE}, got {value!r}")
    return value
