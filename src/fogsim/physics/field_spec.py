"""Fog fields from a short spec (the command line's ``--fog-field``, a YAML/JSON config).

A spec names a generator of :mod:`fogsim.physics.field` and its keyword arguments, or a saved
field::

    banks                          fbm_banks(fog, rng)
    banks:coverage=0.4,bank_size_m=60
    patches:patch_size_m=40        worley_patches(fog, rng, ...)
    ground:scale_height_m=8,top_m=30   (scale_height_m defaults to 40 m here; top 14 H = 560 m)
    banks:shape=8x16x16,center_xy_m=10x-20   tuple options: numbers joined by "x"
    gradient:far_mor_m=inf         clear air at the far end (or far_beta_per_m=0)
    valley:pool_height_m=12
    gradient:far_mor_m=600,end_m=200   visibility_gradient(fog, Fog.from_mor(600), ...)
    fog.npz                        FogField.from_npz("fog.npz")
    fog.nvdb                       fogsim.io.vdb.read_nanovdb_field("fog.nvdb", fog) (NanoVDB, Warp)
    fog.nvdb:grid=smoke,up=y,scale_m=0.01   its grid, up axis, metres per file unit

The density options give the reference fog (``--mor 80``: the extinction where the relative
density is 1); ``seed`` seeds the generator (``numpy.random.default_rng(seed)``), so a spec, a
fog and a seed give the same field on every machine and in every worker. The field remembers its
spec: its :meth:`~FieldFromSpec.stated` record rebuilds it (:func:`fogsim.physics.medium_from_dict`).

Examples
--------
>>> from fogsim.physics import Fog
>>> field = field_from_spec("ground:scale_height_m=5,top_m=20", Fog.from_mor(60.0))
>>> field.kind, field.stated()["spec"]
('height', 'ground:scale_height_m=5,top_m=20')
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_scalar
from fogsim.physics.fog import Fog

#: Spec names and the generator each calls.
FIELD_KINDS = ("banks", "patches", "ground", "valley", "gradient")
#: Options of a ``.nvdb`` spec and the reader's keyword each gives.
NVDB_OPTIONS = {"grid": "grid", "up": "up_axis", "up_axis": "up_axis", "scale_m": "scale_m"}


#: Options of the generators that take a tuple: written with ``x`` between the numbers
#: (``shape=8x16x16``, ``center_xy_m=10x-20``, ``direction=1x1``): no comma (the option
#: separator), no brackets or ``;`` (a shell would read them).
TUPLE_OPTIONS = {"shape": 3, "center_xy_m": 2, "direction": 2}
#: ``ground`` without ``scale_height_m=``: this scale height (m; the box's top 14 H = 560 m).
GROUND_DEFAULT_SCALE_HEIGHT_M = 40.0


def _number(text: str) -> Any:
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return None


def _value(text: str, key: str = "") -> Any:
    if key in TUPLE_OPTIONS and "x" in text.lower():  # direction=x stays the axis name
        parts = text.lower().split("x")
        nums = [_number(p.strip()) for p in parts]
        if len(parts) >= 2 and all(n is not None for n in nums):
            return tuple(nums)
        if key != "direction" or text not in ("x", "-x"):
            n = TUPLE_OPTIONS[key]
            example = {"shape": "8x16x16", "center_xy_m": "10x-20", "direction": "1x1"}[key]
            raise FogsimInputError(f"--fog-field {key}={text}: expected {n} numbers joined by 'x' "
                                   f"(e.g. {key}={example})")
    num = _number(text)
    if num is not None:
        return num
    if text.lower() in ("none", "inf"):
        return None if text.lower() == "none" else float("inf")
    return text


def parse_field_spec(spec: str) -> tuple[str, dict]:
    """``"kind:key=value,..."`` -> (kind, keyword arguments); a ``.npz`` name -> ("file", {...});
    ``file.nvdb[:grid=...,up=...,scale_m=...]`` -> ("nvdb", {"path": ..., options})."""
    if not isinstance(spec, str) or not spec.strip():
        raise FogsimInputError(f"--fog-field {spec!r}: expected a field kind ({', '.join(FIELD_KINDS)}"
                               "[:key=value,...]), a .npz file or a .nvdb file")
    spec = spec.strip()
    if spec.lower().endswith(".npz"):
        return "file", {"path": spec}
    at = spec.lower().rfind(".nvdb")
    if at > 0 and (at + 5 == len(spec) or spec[at + 5] == ":"):
        return "nvdb", _nvdb_options(spec, spec[:at + 5], spec[at + 6:])
    kind, _, rest = spec.partition(":")
    if kind not in FIELD_KINDS:
        raise FogsimInputError(f"--fog-field {spec!r}: unknown kind {kind!r}; expected one of "
                               f"{', '.join(FIELD_KINDS)}, a .npz file or a .nvdb file")
    return kind, _options(spec, rest)


def _nvdb_options(spec: str, path: str, rest: str) -> dict:
    kw: dict[str, Any] = {"path": path}
    for key, val in _options(spec, rest).items():
        if key not in NVDB_OPTIONS:
            raise FogsimInputError(f"--fog-field {spec!r}: unknown option {key!r} of a .nvdb file; "
                                   f"expected {', '.join(NVDB_OPTIONS)}")
        kw[NVDB_OPTIONS[key]] = str(val) if key in ("grid", "up", "up_axis") else val
    return kw


def _options(spec: str, rest: str) -> dict:
    kw: dict[str, Any] = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, val = item.partition("=")
        if not eq or not key.strip():
            hint = " (tuple options are written with 'x': shape=8x16x16, center_xy_m=10x-20, " \
                "direction=1x1)" if any(c in rest for c in "()[]") else ""
            raise FogsimInputError(f"--fog-field {spec!r}: {item!r} is not key=value{hint}")
        if key.strip() in kw:  # the last one silently won
            raise FogsimInputError(f"--fog-field {spec!r}: {key.strip()!r} is given twice")
        kw[key.strip()] = _value(val.strip(), key.strip())
    return kw


def _option_names(kind: str) -> list[str]:
    """The options a generator's spec takes (with the tuple syntax), for messages."""
    import inspect

    from fogsim.physics import field as F

    gen = {"banks": F.fbm_banks, "patches": F.worley_patches, "ground": F.ground_fog,
           "valley": F.valley_fog, "gradient": F.visibility_gradient}[kind]
    skip = {"fog", "rng", "fog_far", "fog_near", "kind", "terrain"}
    names = [n for n, p in inspect.signature(gen).parameters.items()
             if n not in skip and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)]
    if kind == "ground":
        names = sorted(set(names) | {"scale_height_m"})
    if kind == "gradient":
        names = sorted(set(names) | {"far_mor_m", "far_beta_per_m"})
    show = {"shape": "shape=NZxNYxNX", "center_xy_m": "center_xy_m=XxY", "direction": "direction=x|y|-x|-y|XxY",
            "scale_height_m": f"scale_height_m (default {GROUND_DEFAULT_SCALE_HEIGHT_M:g})"
            if kind == "ground" else "scale_height_m"}
    return [show.get(n, n) for n in names]


def _unknown(kind: str, key: str) -> FogsimInputError:
    return FogsimInputError(f"--fog-field {kind}: unknown option {key!r} (expected "
                            f"{', '.join(_option_names(kind))})")


def _far_fog(kw: dict, fog: Fog) -> Fog:
    """The far end of a ``gradient`` spec: ``far_mor_m=`` (``inf``: clear air) or
    ``far_beta_per_m=`` (0: clear air), with the near fog's optics."""
    far = kw.pop("far_mor_m", None)
    far_beta = kw.pop("far_beta_per_m", None)
    if (far is None) == (far_beta is None):
        raise FogsimInputError("--fog-field gradient: give far_mor_m= or far_beta_per_m= (the "
                               "fog at the far end; the density options give the near end)")
    from fogsim.physics.fog import OPTICS_FIELDS

    optics = {name: getattr(fog, name) for name in OPTICS_FIELDS}
    if far is not None:
        name = "far_mor_m"
        mor = real_scalar(far, "--fog-field gradient: far_mor_m", lo=0.0, lo_open=True, allow_inf=True,
                          expected="a visibility > 0 m (inf: clear air)")
        if math.isinf(mor):
            return Fog.clear().with_(**optics)
        out = Fog.from_mor(mor, contrast=fog.contrast, **optics)
    else:
        name = "far_beta_per_m"
        beta = real_scalar(far_beta, "--fog-field gradient: far_beta_per_m", lo=0.0,
                           expected="a finite extinction >= 0 per m (0: clear air)")
        if beta == 0.0:
            return Fog.clear().with_(**optics)
        out = Fog.from_beta(beta, **optics)
    # the field stores the far density relative to the near fog's extinction (float32)
    if fog.sigma_t_per_m > 0 and not out.sigma_t_per_m / fog.sigma_t_per_m <= float(np.finfo(np.float32).max):
        given = far if far is not None else far_beta
        raise FogsimInputError(f"--fog-field gradient: {name}={given!r}: the far fog is "
                               f"{out.sigma_t_per_m / fog.sigma_t_per_m:.3g} times denser than the near "
                               "one; expected a ratio within float32 (3.4e38: the field's storage)")
    return out


def _build(kind: str, kw: dict, fog: Fog, seed: int):
    try:
        return _build_raw(kind, kw, fog, seed)
    except FogsimInputError as exc:  # a generator's message names its option: say where it came from
        msg = str(exc)
        if msg.startswith("--fog-field"):
            raise
        raise FogsimInputError(f"--fog-field {msg}") from None


def _build_raw(kind: str, kw: dict, fog: Fog, seed: int):
    from fogsim.physics import field as F

    rng = np.random.default_rng(seed)
    kw = dict(kw)
    if kind not in ("file", "nvdb") and "kind" in kw:  # a field's kind names output folders
        raise _unknown(kind, "kind")
    try:
        if kind == "file":  # the stored grid in the given fog (the file's own fog ignored --mor)
            return replace(F.FogField.from_npz(kw["path"]), fog=fog)
        if kind == "nvdb":
            from fogsim.io.vdb import read_nanovdb_field

            return read_nanovdb_field(kw.pop("path"), fog, **kw)
        if kind == "banks":
            return F.fbm_banks(fog, rng, **kw)
        if kind == "patches":
            return F.worley_patches(fog, rng, **kw)
        if kind == "ground":  # the API requires scale_height_m; the spec defaults it
            return F.ground_fog(fog, kw.pop("scale_height_m", GROUND_DEFAULT_SCALE_HEIGHT_M), **kw)
        if kind == "valley":
            if "terrain" in kw:  # a function: not a spec option
                raise _unknown(kind, "terrain")
            return F.valley_fog(fog, **kw)
        return F.visibility_gradient(fog, _far_fog(kw, fog), **kw)
    except TypeError as exc:  # an unknown keyword of the generator: name the ones it takes
        m = re.search(r"unexpected keyword argument '(\w+)'", str(exc))
        if kind in ("file", "nvdb") or m is None:
            raise FogsimInputError(f"--fog-field {kind}: {' '.join(str(exc).split())}") from None
        raise _unknown(kind, m[1]) from None


@dataclass(frozen=True, eq=False)
class _Spec:
    text: str
    seed: int


def field_from_spec(spec: str | dict, fog: Fog, seed: int = 0):
    """The :class:`~fogsim.physics.field.FogField` of a spec (see the module docstring) with the
    reference fog ``fog``; ``spec`` may also be ``{"spec": "...", "seed": 0}``."""
    from fogsim.physics.field import FogField

    if isinstance(spec, dict):
        seed = int(spec.get("seed", seed))
        spec = spec.get("spec", "")
    if not isinstance(fog, Fog):
        raise FogsimInputError(f"fog={fog!r}: a field's reference density is a fogsim.Fog")
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise FogsimInputError(f"seed={seed!r}: expected an integer >= 0")
    kind, kw = parse_field_spec(spec)
    if kind in ("file", "nvdb") and not Path(kw["path"]).is_file():
        raise FogsimInputError(f"--fog-field {kw['path']}: no such file")
    field = _build(kind, kw, fog, int(seed))
    if not isinstance(field, FogField):
        raise FogsimInputError(f"--fog-field {spec!r}: the generator did not return a FogField")
    if kind in ("file", "nvdb"):  # the record names the file by its absolute path (it rebuilds
        # from any working directory; on another machine, where the same path holds the file)
        text = spec.strip()
        spec = os.path.abspath(kw["path"]) + text[len(kw["path"]):]
    cls = globals().get("FieldFromSpec") or __getattr__("FieldFromSpec")
    return cls.of(field, _Spec(spec, int(seed)), fog)


def _subclass():
    from fogsim.physics.field import FogField

    class FieldFromSpec(FogField):
        """A :class:`~fogsim.physics.field.FogField` that remembers the spec, seed and reference
        fog it was built from, so its record rebuilds it (in a worker, on another machine)."""

        _spec: _Spec | None = None
        _given_fog: Fog | None = None

        @classmethod
        def of(cls, field: FogField, spec: _Spec, fog: Fog) -> FieldFromSpec:
            out = cls.__new__(cls)
            out.__dict__.update(field.__dict__)
            object.__setattr__(out, "_spec", spec)
            object.__setattr__(out, "_given_fog", fog)
            return out

        def with_steps(self, steps):  # keeps the spec (dataclasses.replace would drop it)
            return FieldFromSpec.of(FogField.with_steps(self, steps), self._spec, self._given_fog)

        def stated(self) -> dict:
            base = super().stated()
            if self._spec is None:  # derived without its spec (e.g. advected): a plain grid
                return base
            given = self._given_fog if self._given_fog is not None else self.fog
            return {**base, "type": "FogFieldSpec", "spec": self._spec.text, "seed": self._spec.seed,
                    "given_fog": {k: v for k, v in given.stated().items() if k != "type"}}

    # pickled by reference as fogsim.physics.field_spec.FieldFromSpec (the module's __getattr__
    # builds it in a worker that unpickles one); a local qualname could not be pickled
    FieldFromSpec.__qualname__ = "FieldFromSpec"
    return FieldFromSpec


def __getattr__(name: str):
    if name == "FieldFromSpec":  # built on first use: fogsim.physics.field loads numba kernels
        cls = _subclass()
        globals()["FieldFromSpec"] = cls
        return cls
    raise AttributeError(name)


def rebuild(stated: dict):
    """The field of a ``FogFieldSpec`` record (:meth:`FieldFromSpec.stated`)."""
    if not isinstance(stated.get("spec"), str):
        raise FogsimInputError(f"FogFieldSpec: expected a 'spec' entry (a field spec string such as "
                               f"'banks:coverage=0.4'), got {stated.get('spec')!r}")
    fog = Fog.from_dict(stated.get("given_fog", stated.get("fog", {})))
    seed = int_scalar(stated.get("seed", 0), "seed", lo=0, expected="an integer seed >= 0")
    field = field_from_spec(stated["spec"], fog, seed)
    want = stated.get("digest")
    # a record written before steps and the box were recorded (no "steps" key) holds the digest of
    # the grid alone
    legacy = "steps" not in stated and want == field.grid_digest()
    if want is not None and want != field.digest() and not legacy:  # a changed .npz, generator or library
        raise FogsimInputError(f"FogFieldSpec {stated['spec']!r} (seed {seed}): the rebuilt grid has "
                               f"digest {field.digest()} (of its grid, box and ground), the record says "
                               f"{want}; the field is not the "
                               "one recorded (a changed file, or another fogsim / numpy / scipy)")
    if "steps" not in stated:  # a record written before steps=None was recorded: the file's
        return field
    steps = stated["steps"]  # None: the exact integrator, whatever a saved file says
    return field.with_steps(None if steps is None else int_scalar(steps, "steps", lo=1))


__all__ = ["FIELD_KINDS", "field_from_spec", "parse_field_spec", "rebuild"]
