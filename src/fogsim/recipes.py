"""Named recipes (configs) shared by the sensor plans: a frozen dataclass with a ``name``, copies
named after their base (``physical+refine=guided``), and lookup by name.

:class:`fogsim.image.FogConfig` and :class:`fogsim.lidar.LidarFogConfig` are recipes.

It also holds :func:`plain_numbers` (numbers are checked by :mod:`fogsim.physics.checks`, ``rng``
arguments by :func:`fogsim.physics.checks.as_generator`).
"""

from __future__ import annotations

import re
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

#: Where the tags of a recipe name split: a ``+`` or ``,`` followed by ``key=`` (``night.glow=``:
#: a field of a nested recipe) or by a bare tag (``+night``); not inside a value such as ``1e+20``.
_TAG_SPLIT = re.compile(r"[+,](?=[A-Za-z_][\w.]*(?:=|[+,]|$))")
_KEY = re.compile(r"[A-Za-z_][\w.]*")


def _name_tags(name: str) -> tuple[str, dict[str, str], list[str]]:
    """A recipe name split into its base, its ``key=value`` tags (values as written) and its
    other tags (``night``), in order: ``"physical+refine=guided+night"`` gives
    ``("physical", {"refine": "guided"}, ["night"])``."""
    base, _, tail = name.partition("+")
    pairs: dict[str, str] = {}
    bare: list[str] = []
    for tag in _TAG_SPLIT.split(tail) if tail else []:
        key, eq, value = tag.partition("=")
        if eq and _KEY.fullmatch(key):
            pairs[key] = value
        elif tag:
            bare.append(tag)
    return base, pairs, bare


def _plain(v: Any) -> bool:
    return isinstance(v, (str, int, float, bool))


def _nested_changes(key: str, old: Any, new: Any) -> dict[str, Any] | None:
    """The ``key.field`` tags of a nested recipe value (a dataclass such as a ``NightConfig``):
    its fields that differ from ``old`` (the current value; None: the type's defaults), plain
    values only; None when ``new`` is not a dataclass instance (or its defaults cannot be made)."""
    if not (is_dataclass(new) and not isinstance(new, type)):
        return None
    if type(old) is not type(new):
        try:
            old = type(new)()
        except (TypeError, FogsimInputError):
            return None
    out: dict[str, Any] = {}
    for f in fields(new):
        a, b = getattr(old, f.name), getattr(new, f.name)
        if not _same_value(a, b):
            out[f"{key}.{f.name}"] = b
    return out


def _same_value(a: Any, b: Any) -> bool:
    """Whether two name-able values are equal (``True`` is not ``1``; arrays never compare)."""
    return _plain(a) and _plain(b) and isinstance(a, bool) == isinstance(b, bool) and \
        isinstance(a, str) == isinstance(b, str) and a == b


class NamedRecipe:
    """Mixin for frozen dataclasses with a ``name`` field."""

    name: str

    def with_(self: R, **changes: Any) -> R:
        """A copy with some fields changed, named after its base and every change so far
        (``base+key=value,...``, keys sorted; values that are arrays or estimates are left out
        of the name, and a change to a field's current value adds nothing). A nested recipe
        value (a dataclass, e.g. ``night=NightConfig(...)``) is named by its fields that differ
        from the current value (from its defaults when there is none), as ``key.field=value``:
        ``NIGHT.with_(night=replace(NIGHT.night, glow=True)).name == "night+night.glow=True"``.

        The ``key=value`` tags of this recipe's name carry over, updated by ``changes``; other
        tags (``+night``) are kept after them. ``name=`` in ``changes`` sets the name as given.

        Examples
        --------
        >>> from fogsim.image.pipeline import PHYSICAL
        >>> PHYSICAL.with_(refine="guided").with_(guided_radius=5).name
        'physical+guided_radius=5,refine=guided'
        """
        if not changes:
            return self
        if is_dataclass(self):
            known = [f.name for f in fields(self)]
            unknown = sorted(k for k in changes if k not in known)
            if unknown:
                raise FogsimInputError(f"{type(self).__name__}.with_: unknown field(s) "
                                       f"{', '.join(unknown)}; expected one of {', '.join(known)}")
        if "name" not in changes:
            base, tags, bare = _name_tags(self.name)
            for k, v in changes.items():
                cur = getattr(self, k, None)
                if _same_value(cur, v):
                    continue  # unchanged: its tag (if any) still holds
                tags.pop(k, None)  # an array or estimate is left out of the name
                if _plain(v):
                    tags[k] = str(v)
                    continue
                nested = _nested_changes(k, cur, v)
                for sub, sv in (nested or {}).items():
                    tags.pop(sub, None)
                    if _plain(sv):
                        tags[sub] = str(sv)
            extra = ",".join(f"{k}={tags[k]}" for k in sorted(tags))
            changes["name"] = "+".join([base] + ([extra] if extra else []) + bare)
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
