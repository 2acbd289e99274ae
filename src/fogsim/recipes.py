"""Named recipes (configs) shared by the sensor plans: a frozen dataclass with a ``name``, copies
named after their base (``physical+refine=guided``), and lookup by name.

:class:`fogsim.image.FogConfig` and :class:`fogsim.lidar.LidarFogConfig` are recipes.

It also holds :func:`plain_numbers` (numbers are checked by :mod:`fogsim.physics.checks`, ``rng``
arguments by :func:`fogsim.physics.checks.as_generator`).
"""

from __future__ import annotations

from dataclasses import fields, is_dataclass, replace
from typing import Any, TypeVar

import numpy as np

from fogsim.errors import FogsimInputError


def plain_numbers(obj: Any, names: Any) -> None:
    """Replace the NumPy scalars and one-element arrays among the (already checked) fields
    ``names`` of the frozen dataclass ``obj`` by the Python int or float they hold, so that a
    number read from an array (``K[0, 0]``) behaves as a number everywhere downstream."""
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, (np.generic, np.ndarray)):
            object.__setattr__(obj, name, np.asarray(v).reshape(()).item())


R = TypeVar("R", bound="NamedRecipe")


class NamedRecipe:
    """Mixin for frozen dataclasses with a ``name`` field."""

    name: str

    def with_(self: R, **changes: Any) -> R:
        """A copy with some fields changed, named after its base (``base+key=value,...``; values
        that are arrays or estimates are left out of the name)."""
        if not changes:
            return self
        if is_dataclass(self):
            known = [f.name for f in fields(self)]
            unknown = sorted(k for k in changes if k not in known)
            if unknown:
                raise FogsimInputError(f"{type(self).__name__}.with_: unknown field(s) "
                                       f"{', '.join(unknown)}; expected one of {', '.join(known)}")
        base = self.name.split("+")[0]
        extra = ",".join(f"{k}={v}" for k, v in sorted(changes.items())
                         if k != "name" and isinstance(v, (str, int, float, bool)))
        changes.setdefault("name", base + ("+" + extra if extra else ""))
        return replace(self, **changes)  # type: ignore[type-var]


def lookup(config: Any, kind: type, named: dict, default: Any) -> Any:
    """``config`` itself (an instance of ``kind``), one of ``named`` by name, or ``default``."""
    if config is None:
        return default
    if isinstance(config, kind):
        return config
    if isinstance(config, str) and config in named:
        return named[config]
    raise FogsimInputError(f"config={config!r}: expected a {kind.__name__} or one of "
                           f"{', '.join(named)}")
