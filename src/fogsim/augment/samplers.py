r"""Fog-density distributions for training-time augmentation (torch-free).

Every sampler is defined by its **quantile function** (inverse CDF) :math:`\beta = Q(u)`, mapping a
uniform draw :math:`u \in [0, 1)` to an extinction coefficient :math:`\beta` in 1/m. ``Q`` is
written with plain arithmetic (``+ - * / **`` and comparisons), so the very same code runs on a
numpy array (:meth:`FogDensitySampler.sample_beta` with a ``numpy.random.Generator``) and on a
torch tensor of any device (``fogsim.torch`` draws ``u`` with a ``torch.Generator`` and calls
:meth:`FogDensitySampler.quantile_beta`). This module imports neither torch nor albumentations.

Distributions (MOR is the 5 % contrast meteorological optical range, :math:`\mathrm{MOR} =
-\ln\varepsilon/\beta` with :math:`\varepsilon = 0.05`, ``docs/physics.md#visibility-mor-and-contrast``):

* :class:`FixedBeta`, :class:`FixedMOR` -- one value.
* :class:`UniformMOR` -- :math:`\mathrm{MOR} \sim U(a, b)`, :math:`\beta = -\ln\varepsilon/\mathrm{MOR}`.
* :class:`UniformBeta` -- :math:`\beta \sim U(a, b)`.
* :class:`LogUniformBeta` -- :math:`\ln\beta \sim U(\ln a, \ln b)`, i.e. :math:`Q(u) = a (b/a)^u`.
* :class:`DiscreteBeta` / :class:`DiscreteMOR` -- a finite list with optional weights, e.g. the
  Foggy Cityscapes densities :math:`\beta \in \{0.005, 0.01, 0.02\}` m\ :sup:`-1`
  (:func:`foggy_cityscapes`; Sakaridis et al., IJCV 2018).

References
----------
.. [1] C. Sakaridis, D. Dai, L. Van Gool, "Semantic Foggy Scene Understanding with Synthetic
       Data", IJCV 2018.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from fogsim.augment._checks import as_generator
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_array, real_scalar
from fogsim.physics.fog import OPTICS_FIELDS, Fog
from fogsim.physics.visibility import CONTRAST_MOR, FOGGY_CITYSCAPES_BETAS_PER_M, check_contrast

__all__ = [
    "SAMPLERS",
    "DiscreteBeta",
    "DiscreteMOR",
    "FixedBeta",
    "FixedMOR",
    "FogDensitySampler",
    "LogUniformBeta",
    "UniformBeta",
    "UniformMOR",
    "as_density_sampler",
    "density_sampler",
    "FogFieldSampler",
    "foggy_cityscapes",
    "sampler_from_dict",
]


def _positive(name: str, value: Any) -> float:
    """A finite number > 0 (a Python or numpy scalar; a bool, a string or None is refused)."""
    return real_scalar(value, name, lo=0.0, lo_open=True, expected="a finite value > 0")


def _non_negative(name: str, value: Any, what: str = "value") -> float:
    """A finite number >= 0 (a Python or numpy scalar; a bool, a string or None is refused)."""
    return real_scalar(value, name, lo=0.0, expected=f"a finite {what} >= 0")


def _numbers(name: str, values: Any, check: Any) -> list[float]:
    """A non-string sequence of numbers, each through ``check(f"{name}[i]", v)``."""
    if isinstance(values, (str, bytes, dict)) or not hasattr(values, "__iter__"):
        raise FogsimInputError(f"{name}={values!r}: expected a list of numbers")
    return [check(f"{name}[{i}]", v) for i, v in enumerate(values)]


def _check_size(size: Any) -> Any:
    """``size`` of :meth:`FogDensitySampler.sample_beta`: None, an int >= 0 or a tuple of them."""
    if size is None:
        return None
    dims = size if isinstance(size, tuple) else (size,)
    if not all(isinstance(n, (int, np.integer)) and not isinstance(n, (bool, np.bool_)) and n >= 0
               for n in dims):
        raise FogsimInputError(f"size={size!r}: expected None, an int >= 0 or a tuple of them")
    return tuple(int(n) for n in dims) if isinstance(size, tuple) else int(size)


def _check_fog_fields(sampler: Any, fog_fields: dict) -> None:
    """The ``fog_fields`` of :meth:`FogDensitySampler.sample_fog`: the drawn fogs' optics only
    (the density is drawn, the contrast is the sampler's); else a one-line error."""
    if "contrast" in fog_fields:
        raise FogsimInputError(f"{type(sampler).__name__}.sample_fog: contrast= is the sampler's "
                               f"({type(sampler).__name__}(..., contrast=...), now "
                               f"{sampler.contrast:g}); fog fields are {', '.join(OPTICS_FIELDS)}")
    unknown = sorted(set(fog_fields) - set(OPTICS_FIELDS))
    if unknown:
        raise FogsimInputError(f"{type(sampler).__name__}.sample_fog: unknown fog field(s) "
                               f"{', '.join(unknown)}; expected {', '.join(OPTICS_FIELDS)} (the "
                               "density is drawn)")


def _with_contrast(s: Any, cfg: dict) -> dict:
    """A config, with the contrast when it is not the default (so that it round-trips)."""
    if s.contrast != CONTRAST_MOR:
        cfg["contrast"] = s.contrast
    return cfg


class FogDensitySampler:
    """Base class: a distribution of the extinction coefficient beta (1/m).

    Subclasses implement :meth:`quantile_beta`. ``contrast`` is the visibility threshold used to
    report MOR (0.05 by default).
    """

    contrast: float = CONTRAST_MOR
    #: True when the distribution is stated in visibility (MOR at :attr:`contrast`): the media it
    #: draws are then stated the same way (``Fog.from_mor``), so names and records round-trip.
    states_visibility: bool = False

    def quantile_beta(self, u: Any) -> Any:  # pragma: no cover - abstract
        r"""Quantile function :math:`\beta = Q(u)` on an array or tensor of uniforms in [0, 1)."""
        raise NotImplementedError

    def sample_beta(self, rng: np.random.Generator | int | None = None,
                    size: int | tuple[int, ...] | None = None) -> np.ndarray | float:
        """Draw beta (1/m) with a numpy Generator: ``Q(rng.random(size))``.

        ``rng`` is required: a ``numpy.random.Generator`` or an int seed >= 0 (randomness only
        from an explicit generator or seed: leaving it out, or None, raises
        :class:`~fogsim.errors.FogsimInputError`; there is no draw from OS entropy). Returns a
        float when ``size`` is None, else a float64 array of that shape.
        """
        g = as_generator(rng)
        size = _check_size(size)
        u = g.random(size if size is not None else 1)
        beta = np.asarray(self.quantile_beta(u), dtype=np.float64)
        return float(beta.reshape(-1)[0]) if size is None else beta

    def sample_mor(self, rng: np.random.Generator | int | None = None,
                   size: int | tuple[int, ...] | None = None) -> np.ndarray | float:
        """Draw the MOR in metres (``-ln(contrast) / beta``; ``inf`` for a drawn beta of 0, clear
        air) with a numpy Generator or an int seed (:meth:`sample_beta`)."""
        beta = self.sample_beta(rng, size)
        return self.beta_to_mor(beta)

    def fog_from_beta(self, beta_per_m: float, **fog_fields: Any) -> Fog:
        """The medium of one drawn extinction, stated as this distribution states densities."""
        _check_fog_fields(self, fog_fields)
        b = float(beta_per_m)
        if b == 0.0:
            return Fog(sigma_t_per_m=0.0, contrast=self.contrast, **fog_fields)
        if self.states_visibility:
            return Fog.from_mor(float(self.beta_to_mor(b)), contrast=self.contrast, **fog_fields)
        return Fog.from_beta(b, contrast=self.contrast, **fog_fields)

    def sample_fog(self, rng: np.random.Generator | int | None = None, size: int | None = None,
                   **fog_fields: Any) -> Fog | list[Fog]:
        """Draw fog media (:class:`~fogsim.physics.fog.Fog`), not bare numbers: the same draws
        as :meth:`sample_beta` (same generator state, ``rng`` required), each stated as the
        distribution states densities. ``fog_fields`` (``albedo``, ``hg_g``,
        ``angstrom_exponent``, ...) are passed to every :class:`Fog`. Pass one drawn medium to
        the camera and the LiDAR of a sample so both see one fog.

        >>> fog = UniformMOR(100.0, 300.0).sample_fog(0)
        >>> 100.0 <= fog.mor_m <= 300.0, fog.stated()["type"]
        (True, 'Fog')
        """
        _check_fog_fields(self, fog_fields)  # before drawing: a bad call uses no randomness
        betas = self.sample_beta(rng, size)
        if size is None:
            return self.fog_from_beta(float(betas), **fog_fields)
        return [self.fog_from_beta(float(b), **fog_fields) for b in np.asarray(betas).reshape(-1)]

    def beta_to_mor(self, beta_per_m: Any) -> Any:
        """MOR (metres) of beta at this sampler's contrast; works on numbers, arrays and tensors.
        A beta of 0 (clear air) gives ``inf``, without a warning."""
        k = -math.log(self.contrast)
        if isinstance(beta_per_m, (int, float, np.integer, np.floating)) and \
                not isinstance(beta_per_m, (bool, np.bool_)):
            b = real_scalar(beta_per_m, "beta_per_m", lo=0, expected="an extinction >= 0 (1/m)")
            return math.inf if b == 0.0 else k / b
        if isinstance(beta_per_m, (np.ndarray, list, tuple, bool, np.bool_)):
            b = real_array(beta_per_m, "beta_per_m", lo=0, expected="extinctions >= 0 (1/m)")
            with np.errstate(divide="ignore"):
                return k / b
        return k / beta_per_m  # a tensor: 0 -> inf without a warning

    def config(self) -> dict:
        """A JSON-friendly description of the distribution (for experiment logs)."""
        return {"distribution": type(self).__name__}

    def __repr__(self) -> str:
        items = ", ".join(f"{k}={v!r}" for k, v in self.config().items() if k != "distribution")
        return f"{type(self).__name__}({items})"


class FixedBeta(FogDensitySampler):
    """Always the same extinction coefficient ``beta_per_m`` (1/m, >= 0; 0 = clear air)."""

    def __init__(self, beta_per_m: float, contrast: float = CONTRAST_MOR) -> None:
        self.beta_per_m = _non_negative("beta_per_m", beta_per_m)
        self.contrast = check_contrast(contrast)

    def quantile_beta(self, u: Any) -> Any:
        return u * 0.0 + self.beta_per_m

    def config(self) -> dict:
        return _with_contrast(self, {"distribution": "FixedBeta", "beta_per_m": self.beta_per_m})


class FixedMOR(FixedBeta):
    """Always the same visibility ``mor_m`` (metres, at ``contrast``)."""

    states_visibility = True

    def fog_from_beta(self, beta_per_m: float, **fog_fields: Any) -> Fog:
        _check_fog_fields(self, fog_fields)
        return Fog.from_mor(self.mor_m, contrast=self.contrast, **fog_fields)  # exactly as stated

    def __init__(self, mor_m: float, contrast: float = CONTRAST_MOR) -> None:
        c = check_contrast(contrast)
        self.mor_m = _positive("mor_m", mor_m)
        super().__init__(-math.log(c) / self.mor_m, c)

    def config(self) -> dict:
        return {"distribution": "FixedMOR", "mor_m": self.mor_m, "contrast": self.contrast}


class UniformMOR(FogDensitySampler):
    r"""MOR uniform in [``low_m``, ``high_m``]: :math:`Q(u) = -\ln\varepsilon / (a + u (b - a))`."""

    states_visibility = True

    def __init__(self, low_m: float, high_m: float, contrast: float = CONTRAST_MOR) -> None:
        self.low_m = _positive("low_m", low_m)
        self.high_m = _positive("high_m", high_m)
        if self.high_m < self.low_m:
            raise FogsimInputError(f"high_m={high_m!r}: expected >= low_m={low_m!r}")
        self.contrast = check_contrast(contrast)

    def quantile_beta(self, u: Any) -> Any:
        return -math.log(self.contrast) / (self.low_m + u * (self.high_m - self.low_m))

    def config(self) -> dict:
        return {"distribution": "UniformMOR", "low_m": self.low_m, "high_m": self.high_m,
                "contrast": self.contrast}


class UniformBeta(FogDensitySampler):
    r"""beta uniform in [``low_per_m``, ``high_per_m``]: :math:`Q(u) = a + u (b - a)`."""

    def __init__(self, low_per_m: float, high_per_m: float, contrast: float = CONTRAST_MOR) -> None:
        lo = _non_negative("low_per_m", low_per_m)
        hi = _non_negative("high_per_m", high_per_m)
        if hi < lo:
            raise FogsimInputError(f"high_per_m={high_per_m!r}: expected a finite value >= low_per_m")
        self.low_per_m, self.high_per_m = lo, hi
        self.contrast = check_contrast(contrast)

    def quantile_beta(self, u: Any) -> Any:
        return self.low_per_m + u * (self.high_per_m - self.low_per_m)

    def config(self) -> dict:
        return _with_contrast(self, {"distribution": "UniformBeta", "low_per_m": self.low_per_m,
                "high_per_m": self.high_per_m})


class LogUniformBeta(FogDensitySampler):
    r"""beta log-uniform in [``low_per_m``, ``high_per_m``]: :math:`Q(u) = a\,(b/a)^u`."""

    def __init__(self, low_per_m: float, high_per_m: float, contrast: float = CONTRAST_MOR) -> None:
        self.low_per_m = _positive("low_per_m", low_per_m)
        self.high_per_m = _positive("high_per_m", high_per_m)
        if self.high_per_m < self.low_per_m:
            raise FogsimInputError(f"high_per_m={high_per_m!r}: expected >= low_per_m={low_per_m!r}")
        self.contrast = check_contrast(contrast)

    def quantile_beta(self, u: Any) -> Any:
        return self.low_per_m * (self.high_per_m / self.low_per_m) ** u

    def config(self) -> dict:
        return _with_contrast(self, {"distribution": "LogUniformBeta", "low_per_m": self.low_per_m,
                "high_per_m": self.high_per_m})


class DiscreteBeta(FogDensitySampler):
    r"""One of a finite list of betas (1/m), with optional ``weights`` (default: equal).

    With cumulative probabilities :math:`c_1 < \dots < c_{n-1}`, the quantile is
    :math:`Q(u) = v_0 + \sum_k [u \ge c_k]\,(v_k - v_{k-1})`.
    """

    def __init__(self, values_per_m: Sequence[float], weights: Sequence[float] | None = None,
                 contrast: float = CONTRAST_MOR) -> None:
        vals = _numbers("values_per_m", values_per_m, lambda n, v: _non_negative(n, v, "beta (1/m)"))
        if not vals:
            raise FogsimInputError("values_per_m: expected at least one beta value")
        if weights is None:
            w = [1.0] * len(vals)
        else:
            w = _numbers("weights", weights, lambda n, v: _non_negative(n, v, "weight"))
            if len(w) != len(vals) or sum(w) <= 0:
                raise FogsimInputError(f"weights={weights!r}: expected {len(vals)} non-negative "
                                       "weights with a positive sum")
        total = sum(w)
        self.values_per_m = tuple(vals)
        self.weights = tuple(x / total for x in w)
        self._cum = tuple(float(c) for c in np.cumsum(self.weights)[:-1])
        self.contrast = check_contrast(contrast)

    def quantile_beta(self, u: Any) -> Any:
        out = u * 0.0 + self.values_per_m[0]
        for c, hi in zip(self._cum, self.values_per_m[1:]):
            ind = u * 0.0 + (u >= c)  # indicator in u's dtype (numpy or torch)
            out = out * (1.0 - ind) + ind * hi  # a select: exactly a listed value, no running sum
        return out

    def config(self) -> dict:
        return _with_contrast(self, {"distribution": "DiscreteBeta", "values_per_m": list(self.values_per_m),
                "weights": list(self.weights)})


class DiscreteMOR(DiscreteBeta):
    """One of a finite list of visibilities (metres at ``contrast``), with optional weights."""

    states_visibility = True

    def fog_from_beta(self, beta_per_m: float, **fog_fields: Any) -> Fog:
        # the listed visibility whose beta was drawn, exactly as stated
        _check_fog_fields(self, fog_fields)
        i = int(np.argmin([abs(b - float(beta_per_m)) for b in self.values_per_m]))
        return Fog.from_mor(self.values_m[i], contrast=self.contrast, **fog_fields)

    def __init__(self, values_m: Sequence[float], weights: Sequence[float] | None = None,
                 contrast: float = CONTRAST_MOR) -> None:
        c = check_contrast(contrast)
        mors = _numbers("values_m", values_m, _positive)
        self.values_m = tuple(mors)
        super().__init__([-math.log(c) / m for m in mors], weights, c)

    def config(self) -> dict:
        return {"distribution": "DiscreteMOR", "values_m": list(self.values_m),
                "weights": list(self.weights), "contrast": self.contrast}


def foggy_cityscapes(weights: Sequence[float] | None = None) -> DiscreteBeta:
    """The Foggy Cityscapes densities beta in {0.005, 0.01, 0.02} 1/m (MOR ~ 600/300/150 m)."""
    return DiscreteBeta(tuple(FOGGY_CITYSCAPES_BETAS_PER_M.values()), weights)


SAMPLERS = {c.__name__: c for c in (FixedBeta, FixedMOR, UniformMOR, UniformBeta, LogUniformBeta,
                                    DiscreteBeta, DiscreteMOR)}


def sampler_from_dict(d: dict, name: str = "beta") -> FogDensitySampler:
    """Inverse of :meth:`FogDensitySampler.config`: a sampler from a plain dict (JSON / YAML).

    ``{"type": "UniformMOR", "low_m": 150, "high_m": 600}`` (``"distribution"`` is accepted for
    ``"type"``); a ``Curriculum`` dict holds its ``stages`` as such dicts (and its current
    ``stage``). ``sampler_from_dict(s.config())`` draws what ``s`` draws.

    >>> sampler_from_dict({"type": "LogUniformBeta", "low_per_m": 0.002, "high_per_m": 0.05})
    LogUniformBeta(low_per_m=0.002, high_per_m=0.05)
    """
    if not isinstance(d, dict):
        raise FogsimInputError(f"{name}={d!r}: expected a dict with a 'type' key")
    kind = d.get("type", d.get("distribution"))
    kwargs = {k: v for k, v in d.items() if k not in ("type", "distribution")}
    if kind == "Curriculum":
        from fogsim.augment.curriculum import Curriculum

        stage = kwargs.pop("stage", 0)
        stages = kwargs.pop("stages", None)
        if not isinstance(stages, (list, tuple)):
            raise FogsimInputError(f"{name}: a Curriculum dict needs 'stages': a list of samplers")
        try:
            cur = Curriculum([as_density_sampler(s, f"{name}.stages[{i}]") for i, s in enumerate(stages)],
                             **kwargs)
        except TypeError as exc:
            raise FogsimInputError(f"{name}={d!r}: {exc}") from None
        cur.set_stage(int_scalar(stage, f"{name}.stage",
                                 expected=f"an int stage index 0..{cur.num_stages - 1}"))
        return cur
    if kind not in SAMPLERS:
        raise FogsimInputError(f"{name}={d!r}: expected 'type' one of {', '.join(SAMPLERS)}, Curriculum")
    if kind in ("DiscreteBeta", "DiscreteMOR") and "weights" in kwargs and kwargs["weights"] is None:
        del kwargs["weights"]
    try:
        return SAMPLERS[kind](**kwargs)
    except TypeError as exc:  # a missing or unknown field
        raise FogsimInputError(f"{name}={d!r}: {exc}") from None
    except FogsimInputError as exc:  # a bad field: its message names it
        raise FogsimInputError(f"{name}: {exc}") from None


def density_sampler(beta: Any = None, *, mor_range: Sequence[float] | None = None,
                    beta_range: Sequence[float] | None = None,
                    default: Any = "foggy_cityscapes") -> FogDensitySampler:
    """The density of an integration from one of ``beta`` (any :func:`as_density_sampler` spec:
    a sampler, a plain dict, a number, a name), ``mor_range=(lo_m, hi_m)`` (:class:`UniformMOR`)
    or ``beta_range=(lo, hi)`` in 1/m (:class:`UniformBeta`); none of them: ``default``.

    >>> density_sampler(mor_range=(150, 600))
    UniformMOR(low_m=150.0, high_m=600.0, contrast=0.05)
    >>> density_sampler(beta_range=[0.005, 0.02])
    UniformBeta(low_per_m=0.005, high_per_m=0.02)
    """
    given = [n for n, v in (("beta", beta), ("mor_range", mor_range), ("beta_range", beta_range))
             if v is not None]
    if len(given) > 1:
        raise FogsimInputError(f"{' and '.join(given)}: give the fog density once")
    for nm, rng in (("mor_range", mor_range), ("beta_range", beta_range)):
        if rng is None:
            continue
        if isinstance(rng, (str, bytes, dict)) or not hasattr(rng, "__len__") or len(rng) != 2:
            raise FogsimInputError(f"{nm}={rng!r}: expected (low, high)")
        return UniformMOR(*rng) if nm == "mor_range" else UniformBeta(*rng)
    return as_density_sampler(default if beta is None else beta)


def as_density_sampler(spec: Any, name: str = "beta") -> FogDensitySampler:
    """Normalise a user spec to a sampler.

    Accepts a :class:`FogDensitySampler` (or a :class:`~fogsim.augment.curriculum.Curriculum`),
    a number (fixed beta in 1/m), ``"foggy_cityscapes"``, one of the named Foggy Cityscapes
    densities ``"light"``, ``"medium"``, ``"dense"``, or a plain dict as written by
    :meth:`FogDensitySampler.config` / a YAML file: ``{"type": "UniformMOR", "low_m": 150,
    "high_m": 600}`` (``"distribution"`` is accepted for ``"type"``).

    >>> as_density_sampler({"type": "UniformMOR", "low_m": 150, "high_m": 600})
    UniformMOR(low_m=150.0, high_m=600.0, contrast=0.05)
    """
    if hasattr(spec, "quantile_beta") and callable(spec.quantile_beta):
        return spec
    if isinstance(spec, dict):
        return sampler_from_dict(spec, name)
    if isinstance(spec, bool):
        raise FogsimInputError(f"{name}={spec!r}: expected a sampler or a beta in 1/m")
    if isinstance(spec, (int, float, np.integer, np.floating)):
        return FixedBeta(float(spec))
    if isinstance(spec, str):
        if spec == "foggy_cityscapes":
            return foggy_cityscapes()
        if spec in FOGGY_CITYSCAPES_BETAS_PER_M:
            return FixedBeta(FOGGY_CITYSCAPES_BETAS_PER_M[spec])
    raise FogsimInputError(f"{name}={spec!r}: expected a fogsim.augment sampler (UniformMOR, "
                           "LogUniformBeta, DiscreteBeta, ...), a beta in 1/m, or "
                           "'foggy_cityscapes' / 'light' / 'medium' / 'dense'")


class FogFieldSampler:
    """Draws heterogeneous fog for training: a reference density from ``density`` (any sampler
    spec, e.g. ``UniformMOR(50, 300)``), a spec from ``specs`` (a field kind with options, see
    :mod:`fogsim.physics.field_spec`, e.g. ``"banks:coverage=0.5"``) and a generator seed, all
    from one explicit ``numpy.random.Generator``; :meth:`sample_fog` returns the
    :class:`~fogsim.physics.field.FogField` (its record rebuilds it), so the camera and the LiDAR
    of a sample can share it.

    >>> s = FogFieldSampler(UniformMOR(60.0, 120.0), ["ground:scale_height_m=6,top_m=30"])
    >>> field = s.sample_fog(np.random.default_rng(0))
    >>> field.kind, 60.0 <= field.ground_fog().mor_m <= 120.0
    ('height', True)
    """

    def __init__(self, density: Any = "foggy_cityscapes", specs: Sequence[str] | str = ("banks",),
                 weights: Sequence[float] | None = None) -> None:
        from fogsim.physics.field_spec import parse_field_spec

        self.density = as_density_sampler(density, "density")
        if isinstance(specs, str):  # one spec, not a sequence of its characters
            specs = (specs,)
        if isinstance(specs, (bytes, dict)) or not hasattr(specs, "__iter__"):
            raise FogsimInputError(f"specs={specs!r}: expected a field spec or a list of them, "
                                   "e.g. ['banks', 'ground:scale_height_m=6']")
        self.specs = tuple(specs)
        if not self.specs:
            raise FogsimInputError("specs: expected at least one field spec, e.g. ['banks']")
        for i, spec in enumerate(self.specs):
            if not isinstance(spec, str):
                raise FogsimInputError(f"specs[{i}]={spec!r}: expected a field spec string, e.g. 'banks'")
            try:  # refuse bad specs now, not in a worker
                parse_field_spec(spec)
            except FogsimInputError as exc:  # its message names the CLI flag: name the parameter
                msg = str(exc)
                if msg.startswith("--fog-field ") and ": " in msg:
                    msg = msg.split(": ", 1)[1]
                raise FogsimInputError(f"specs[{i}]={spec!r}: {msg}") from None
        w = [1.0] * len(self.specs) if weights is None else \
            _numbers("weights", weights, lambda n, v: _non_negative(n, v, "weight"))
        if len(w) != len(self.specs) or sum(w) <= 0:
            raise FogsimInputError(f"weights={weights!r}: expected {len(self.specs)} non-negative "
                                   "weights with a positive sum")
        self.weights = tuple(x / sum(w) for x in w)

    def sample_fog(self, rng: np.random.Generator | int | None = None):
        """One field: the density, the spec and the generator seed drawn from ``rng`` (a
        ``numpy.random.Generator`` or an int seed >= 0; required)."""
        from fogsim.physics.field_spec import field_from_spec

        g = as_generator(rng)
        fog = self.density.sample_fog(g)
        i = int(g.choice(len(self.specs), p=self.weights))
        seed = int(g.integers(0, 2**31 - 1))
        if fog.sigma_t_per_m == 0:
            return fog  # clear air: no field to build
        return field_from_spec(self.specs[i], fog, seed=seed)

    def config(self) -> dict:
        return {"distribution": "FogFieldSampler", "density": self.density.config(),
                "specs": list(self.specs), "weights": list(self.weights)}

    def __repr__(self) -> str:
        return f"FogFieldSampler({self.density!r}, specs={list(self.specs)!r})"

