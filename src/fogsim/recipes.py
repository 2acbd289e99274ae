"""Named recipes (configs) shared by the sensor plans: a frozen dataclass with a ``name``, copies
named after their base (``physical+refine=guided``), and lookup by name.

:class:`fogsim.image.FogConfig` and :class:`fogsim.lidar.LidarFogConfig` are recipes.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, TypeVar

from fogsim.errors import FogsimInputError

R = TypeVar("R", bound="NamedRecipe")


class NamedRecipe:
    """Mixin for frozen dataclasses with a ``name`` field."""

    name: str

    def with_(self: R, **changes: Any) -> R:
        """A copy with some fields changed, named after its base (``base+key=value,...``; values
        that are arrays or estimates are left out of the name)."""
        if not changes:
            return self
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
