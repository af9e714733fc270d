"""Argument checks shared by the public functions (private).

Each raises ``ValueError`` naming the argument and what it got, before anything is
computed or written.
"""

from __future__ import annotations

__all__ = ["positive_int"]


def positive_int(name: str, value, *, allow_none: bool = False):
    """``value`` if it is an ``int`` >= 1 (not a bool), or None where ``allow_none``."""
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        what = "a positive integer or None" if allow_none else "a positive integer"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return value
