"""Validation of the viewer's query parameters: every number is parsed, checked for finiteness
and range, and refused with a one-line message (HTTP 400) otherwise."""

from __future__ import annotations

import math
from collections.abc import Mapping

from fogsim.errors import FogsimInputError


class BadParameter(FogsimInputError):
    """A query parameter that is missing, not a number, not finite or out of range (HTTP 400)."""


def number(q: Mapping[str, str], name: str, *, lo: float, hi: float, default: float | None = None,
           lo_open: bool = False) -> float | None:
    """The finite number ``q[name]`` in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), or
    ``default`` when absent or empty."""
    raw = q.get(name)
    if raw is None or raw == "":
        return default
    try:
        v = float(raw)
    except ValueError:
        raise BadParameter(f"{name}: expected a number, got {raw[:40]!r}") from None
    if not math.isfinite(v):
        raise BadParameter(f"{name}: expected a finite number, got {raw[:40]!r}")
    if v > hi or v < lo or (lo_open and v == lo):
        raise BadParameter(f"{name}: expected a number in {'(' if lo_open else '['}{lo:g}, {hi:g}], "
                           f"got {v:g}")
    return v


def integer(q: Mapping[str, str], name: str, *, lo: int, hi: int, default: int | None = None) -> int | None:
    """The integer ``q[name]`` in ``[lo, hi]``, or ``default`` when absent or empty."""
    raw = q.get(name)
    if raw is None or raw == "":
        return default
    try:
        v = int(raw)
    except ValueError:
        raise BadParameter(f"{name}: expected an integer, got {raw[:40]!r}") from None
    if not lo <= v <= hi:
        raise BadParameter(f"{name}: expected an integer in [{lo}, {hi}], got {v}")
    return v


def choice(q: Mapping[str, str], name: str, choices: tuple[str, ...], default: str | None = None) -> str | None:
    """``q[name]`` if it is one of ``choices``, or ``default`` when absent or empty."""
    raw = q.get(name)
    if raw is None or raw == "":
        return default
    if raw not in choices:
        raise BadParameter(f"{name}: expected one of {', '.join(choices)}, got {raw[:40]!r}")
    return raw


def flag(q: Mapping[str, str], name: str) -> bool:
    """A 0/1 (false/true) switch."""
    raw = q.get(name, "")
    if raw in ("", "0", "false"):
        return False
    if raw in ("1", "true"):
        return True
    raise BadParameter(f"{name}: expected 0 or 1, got {raw[:40]!r}")


def number_text(v: float) -> str:
    """A float as the shortest text that parses back to the same float (for argv)."""
    return repr(float(v)) if not float(v).is_integer() else str(int(v)) if abs(v) < 1e15 else repr(float(v))
