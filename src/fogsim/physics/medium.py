r"""The fog medium protocol: the one way to say fog to any sensor.

A *medium* answers the questions every sensor model asks of fog, in the world frame (metres,
``z`` up) and at a wavelength (nm; ``None`` means the medium's reference wavelength, 550 nm):

========================================  ===================================================
:meth:`FogMedium.extinction_per_m`        :math:`\sigma_t(\mathbf{x}, \lambda)` at points, 1/m
:attr:`FogMedium.albedo`                  single-scattering albedo :math:`\sigma_s/\sigma_t`
:attr:`FogMedium.hg_g`                    Henyey-Greenstein asymmetry :math:`g`
:meth:`FogMedium.backscatter_per_m_sr`    LiDAR backscatter :math:`\beta_{back}(\mathbf{x})`, 1/(m sr)
:meth:`FogMedium.optical_depth_along`     :math:`\tau = \int_0^d \sigma_t(\mathbf{o} + s\mathbf{u})\,ds`
                                          for a batch of rays
:meth:`FogMedium.sample_distance_m`       a free-flight distance with density
                                          :math:`\sigma_t(s)\,e^{-\tau(s)}` (``inf``: no event)
:meth:`FogMedium.stated`                  how the user stated it (MOR and contrast, or beta), so
                                          names and records round-trip (:func:`medium_from_dict`)
:meth:`FogMedium.mitsuba_medium`          the medium exported to the path tracer
========================================  ===================================================

:class:`~fogsim.physics.fog.Fog` is the homogeneous case; :class:`~fogsim.physics.heterogeneous.
ExponentialHeightFog` is a ``Fog`` (its ground level) times a height profile. Wavelength
dependence is one Angstrom law :math:`\sigma_t(\lambda) = \sigma_t(\lambda_0)(\lambda/\lambda_0)^{-q}`
for the whole medium (``docs/physics.md#wavelength-dependence-angstrom-law``), so a medium's optical depth at another wavelength is
the reference optical depth times :func:`angstrom_ratio`.

Examples
--------
>>> import numpy as np
>>> from fogsim.physics import Fog, FogMedium
>>> fog = Fog.from_mor(150.0)
>>> isinstance(fog, FogMedium)
True
>>> o = np.zeros((1, 3)); u = np.array([[1.0, 0.0, 0.0]])
>>> round(float(np.exp(-fog.optical_depth_along(o, u, np.array([150.0]))[0])), 3)
0.05
>>> medium_from_dict(fog.stated()) == fog
True
"""

from __future__ import annotations

import re
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_array, real_scalar


@runtime_checkable
class FogMedium(Protocol):
    """What every fog medium provides (see the module docstring for the equations)."""

    @property
    def albedo(self) -> float: ...

    @property
    def hg_g(self) -> float: ...

    @property
    def angstrom_exponent(self) -> float: ...

    @property
    def reference_wavelength_nm(self) -> float: ...

    @property
    def is_homogeneous(self) -> bool: ...

    def extinction_per_m(self, points_m: ArrayLike, wavelength_nm: float | None = None) -> np.ndarray: ...

    def backscatter_per_m_sr(self, points_m: ArrayLike,
                             wavelength_nm: float | None = None) -> np.ndarray: ...

    def optical_depth_along(self, origins_m: ArrayLike, directions: ArrayLike, distances_m: ArrayLike,
                            wavelength_nm: float | None = None) -> np.ndarray: ...

    def sample_distance_m(self, origins_m: ArrayLike, directions: ArrayLike, rng: np.random.Generator,
                          wavelength_nm: float | None = None) -> np.ndarray: ...

    def stated(self) -> dict: ...

    def mitsuba_medium(self, mi: Any, bounds_min_m: tuple, bounds_max_m: tuple) -> dict: ...


def check_wavelengths(wavelength_nm: ArrayLike, name: str = "wavelength_nm") -> np.ndarray:
    """Wavelengths in nm as a float64 array (a scalar gives a 0-d array): finite and > 0."""
    return real_array(wavelength_nm, name, lo=0.0, lo_open=True, expected="finite wavelengths > 0 nm")


def angstrom_ratio(medium: Any, wavelength_nm: float | None) -> float:
    r""":math:`(\lambda/\lambda_0)^{-q}`: extinction at ``wavelength_nm`` over that at the medium's
    reference wavelength (1 for ``None`` or grey fog). The wavelength must be finite and > 0 nm
    (also for grey fog)."""
    if wavelength_nm is None:
        return 1.0
    lam = real_scalar(wavelength_nm, "wavelength_nm", lo=0.0, lo_open=True,
                      expected="a finite wavelength > 0 nm")
    if medium.angstrom_exponent == 0.0:
        return 1.0
    ratio = (lam / medium.reference_wavelength_nm) ** (-medium.angstrom_exponent)
    if not np.isfinite(ratio):
        raise FogsimInputError(f"wavelength_nm={wavelength_nm!r}: the extinction there overflows; "
                               f"expected a wavelength nearer {medium.reference_wavelength_nm:g} nm")
    return ratio


def as_points(points_m: ArrayLike, name: str = "points_m") -> np.ndarray:
    """``(..., 3)`` float64 world points (or directions); a string, complex or ragged value, or
    a wrong shape, is a one-line error naming ``name`` (NaN and inf pass: callers check them)."""
    p = real_array(points_m, name, allow_inf=True, allow_nan=True,
                   expected="(..., 3) real coordinates in metres")
    if p.ndim == 0 or p.shape[-1] != 3:
        raise FogsimInputError(f"{name}: expected (..., 3) coordinates in metres, got shape {p.shape}")
    return p


def as_distances(distances_m: ArrayLike, name: str = "distances_m") -> np.ndarray:
    """Ray lengths (...) as float64: real, >= 0, ``inf`` allowed (no surface), no NaN; else a
    one-line error naming ``name``."""
    d = real_array(distances_m, name, allow_inf=True, allow_nan=True,
                   expected="distances >= 0 m (inf for no surface)")
    if np.isnan(d).any() or (d < 0).any():
        raise FogsimInputError(f"{name}: expected distances >= 0 m (inf for no surface), no NaN")
    return d


def ray_batch(origins_m: np.ndarray, directions: np.ndarray,
              distances_m: np.ndarray | None = None) -> tuple[int, ...]:
    """The broadcast batch shape of origins (..., 3), directions (..., 3) and distances (...), or a
    one-line error giving their shapes (numpy's broadcasting rules)."""
    shapes = [origins_m.shape[:-1], directions.shape[:-1]]
    if distances_m is not None:
        shapes.append(distances_m.shape)
    try:
        return np.broadcast_shapes(*shapes)
    except ValueError:
        given = f"origins_m {origins_m.shape}, directions {directions.shape}" + \
            ("" if distances_m is None else f", distances_m {distances_m.shape}")
        raise FogsimInputError(f"{given}: the ray batches do not broadcast; expected origins (..., 3) "
                               "and directions (..., 3)" + ("" if distances_m is None else " and distances (...)")
                               + " whose batch shapes broadcast") from None


def as_rays(origins_m: ArrayLike, directions: ArrayLike,
            distances_m: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Broadcast a batch of rays: finite origins (..., 3), unit directions (..., 3), distances
    (...) >= 0 (``inf`` allowed)."""
    o = as_points(origins_m, "origins_m")
    if o.size and not (np.isfinite(o.min()) and np.isfinite(o.max())):  # min/max propagate NaN
        raise FogsimInputError("origins_m: expected finite coordinates in metres (no NaN or inf)")
    u = as_points(directions, "directions")
    norm = np.linalg.norm(u, axis=-1)
    if not np.all(np.abs(norm - 1.0) < 1e-6):  # NaN fails too
        raise FogsimInputError("directions: expected finite unit vectors (|u| = 1)")
    if distances_m is None:
        batch = ray_batch(o, u)
        return np.broadcast_to(o, batch + (3,)), np.broadcast_to(u, batch + (3,)), None
    d = as_distances(distances_m)
    batch = ray_batch(o, u, d)
    return (np.broadcast_to(o, batch + (3,)), np.broadcast_to(u, batch + (3,)),
            np.broadcast_to(d, batch))


def check_rng(rng: Any) -> np.random.Generator:
    """An explicit :class:`numpy.random.Generator` (the only source of randomness)."""
    if not isinstance(rng, np.random.Generator):
        raise FogsimInputError(f"rng={rng!r}: expected a numpy.random.Generator "
                               "(numpy.random.default_rng(seed))")
    return rng


def medium_from_dict(d: dict) -> FogMedium:
    """Rebuild a medium from :meth:`FogMedium.stated` (a JSON record, a YAML config).

    ``{"type": "Fog", "mor_m": 150}``, ``{"type": "Fog", "beta_per_m": 0.01}``,
    ``{"type": "ExponentialHeightFog", "ground": {...}, "scale_height_m": 20}``.
    """
    from fogsim.physics.fog import Fog
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    if not isinstance(d, dict) or "type" not in d:
        raise FogsimInputError(f"medium: expected a dict with a 'type' key, got {d!r}")
    kind = d["type"]
    rest = {k: v for k, v in d.items() if k != "type"}
    if kind == "Fog":
        return Fog.from_dict(rest)
    if kind == "FogFieldSpec":  # a field built from a spec: rebuilt from it (same fog, same seed)
        from fogsim.physics.field_spec import rebuild

        return rebuild(d)
    if kind == "FogField":
        raise FogsimInputError("a FogField record describes a grid (its digest), it cannot rebuild "
                               "it: save the field (FogField.to_npz) and give the .npz file")
    if kind == "ExponentialHeightFog":
        if "ground" not in rest:
            raise FogsimInputError("ExponentialHeightFog: expected a 'ground' fog entry")
        g = rest.pop("ground")
        if not isinstance(g, dict):
            raise FogsimInputError(f"ExponentialHeightFog: 'ground'={g!r}: expected the ground fog's "
                                   "record, a dict such as {'mor_m': 150}")
        ground = medium_from_dict({"type": "Fog", **g})
        unknown = set(rest) - {"scale_height_m", "ground_height_m", "top_m"}
        if unknown:
            raise FogsimInputError(f"ExponentialHeightFog: unknown keys {sorted(unknown)}")
        if "scale_height_m" not in rest:
            raise FogsimInputError("ExponentialHeightFog: expected a 'scale_height_m' entry (m)")
        return ExponentialHeightFog(ground, **rest)  # each value checked under its key's name
    raise FogsimInputError(f"medium type {kind!r}: expected 'Fog', 'ExponentialHeightFog' or "
                           "'FogFieldSpec'")


def _spec_label(text: str, field: Any) -> str:
    """The part of a field spec's label that tells fields of one kind apart: its options, sorted
    and in a file-name-safe form (``_coverage0.3``), or a saved grid's digest (``_file1a2b3c4d``);
    empty for a generator's defaults, so those labels keep their earlier form."""
    from fogsim.physics.field_spec import parse_field_spec

    kind, kw = parse_field_spec(text)
    if kind in ("file", "nvdb"):  # two files of one kind are told apart by their grids
        return f"_{kind}{field.digest()[:8]}"

    def show(v: Any) -> str:
        if isinstance(v, tuple):  # shape=8x16x16
            return "x".join(show(e) for e in v)
        text = f"{v:.6g}" if isinstance(v, float) else str(v)
        return re.sub(r"[^A-Za-z0-9.+-]", "-", text)

    return "".join(f"_{re.sub(r'[^A-Za-z0-9_]', '-', k)}{show(v)}" for k, v in sorted(kw.items()))


def _safe_name(text: Any, limit: int = 64) -> str:
    """A label component safe in a file name: letters, digits, ``.``, ``_``, ``+``, ``-`` (any
    other character, a path separator included, becomes ``-``), at most ``limit`` characters, no
    leading dot (defence in depth: a field's kind is checked when it is made)."""
    out = re.sub(r"[^A-Za-z0-9._+-]", "-", str(text))[:limit]
    return re.sub(r"^\.+", "-", out) or "-"


def medium_label(medium: Any) -> str:
    """A short file-name label of a medium, as the user stated it: ``mor_150``, ``beta_0.01``,
    ``visibility_150_c0.02`` (another contrast), with ``_q0.5`` for a wavelength exponent and
    ``_height20`` / ``_top60`` for height fog. A field from a spec (``--fog-field``) adds its kind,
    its options (sorted), and its seed: ``mor_80_banks_seed0``, ``mor_80_banks_coverage0.3_seed0``;
    a saved grid (``.npz``, ``.nvdb``) its digest instead of options: ``mor_80_banks_file1a2b3c4d_seed0``.
    Distinct fields get distinct labels, so runs into one output root do not overwrite each other.

    >>> from fogsim.physics import Fog
    >>> medium_label(Fog.from_mor(150.0)), medium_label(Fog.from_beta(0.01))
    ('mor_150', 'beta_0.01')
    """
    label = _medium_label(medium)
    return re.sub(r"[^A-Za-z0-9._+-]", "-", label)


def _medium_label(medium: Any) -> str:
    """The label of :func:`medium_label`, before the final clean-up."""
    from fogsim.physics.fog import Fog

    spec = getattr(medium, "_spec", None)  # a field built from a spec: its fog, kind, options, seed
    if spec is not None:
        given = getattr(medium, "_given_fog", None) or medium.fog
        steps = getattr(medium, "steps", None)
        return f"{medium_label(given)}_{_safe_name(medium.kind)}{_spec_label(spec.text, medium)}_seed{spec.seed}" \
            + (f"_steps{steps}" if steps else "")
    if hasattr(medium, "density") and isinstance(getattr(medium, "fog", None), Fog):  # a grid
        digest = medium.digest()[:8] if hasattr(medium, "digest") else "grid"
        return f"{medium_label(medium.fog)}_{_safe_name(getattr(medium, 'kind', 'field'))}_{_safe_name(digest)}"
    ground = medium if isinstance(medium, Fog) else getattr(medium, "ground_fog", lambda: None)()
    if not isinstance(ground, Fog):
        raise FogsimInputError(f"medium {medium!r}: no label for this medium type")
    if ground.stated_as is None:
        label = f"beta_{ground.sigma_t_per_m:.6g}"
    elif ground.contrast == 0.05:
        label = f"mor_{ground.stated_visibility_m:.6g}"
    else:
        label = f"visibility_{ground.stated_visibility_m:.6g}_c{ground.contrast:g}"
    if ground.angstrom_exponent != 0.0:
        label += f"_q{ground.angstrom_exponent:g}"
    if medium is not ground:
        label += f"_height{medium.scale_height_m:g}"
        if np.isfinite(getattr(medium, "top_m", np.inf)):
            label += f"_top{medium.top_m:g}"
    return label


__all__ = ["FogMedium", "angstrom_ratio", "as_distances", "as_points", "as_rays", "check_rng", "medium_from_dict",
           "medium_label", "ray_batch"]
