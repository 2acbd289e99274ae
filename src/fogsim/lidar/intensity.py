"""Intensity conventions of LiDAR datasets and conversion to float [0, 1].

The conventions of the datasets: docs/reference_algorithms.md#dataset-intensity-conventions.

The fog model works in linear float intensity: normalised to [0, 1] for the linear scales, and
``arctanh`` of the stored value for ``'waymo_tanh'`` (Waymo's raw intensity). The convention of the input is
declared by the caller (``'unit'``, ``'uint8'``, ``'uint16'``, ``'waymo_tanh'``) or, with
``'auto'``, detected from the values **with a warning** naming what was assumed. A value outside the
declared scale raises :class:`fogsim.errors.FogsimInputError`; nothing is guessed silently.
"""

from __future__ import annotations

import warnings

import numpy as np

from fogsim.errors import FogsimInputError

#: Convention -> (maximum of the stored scale, description).
INTENSITY_SCALES: dict[str, tuple[float, str]] = {
    "unit": (1.0, "float reflectance in [0, 1] (KITTI, SemanticKITTI)"),
    "uint8": (255.0, "0..255 (nuScenes, SeeingThroughFog, PandaSet, Argoverse 2)"),
    "uint16": (65535.0, "0..65535 (LAS/LAZ, Ouster)"),
    "waymo_tanh": (1.0, "tanh(raw intensity) in [0, 1) (Waymo via OpenPCDet)"),
}
_ALIASES = {"kitti": "unit", "0-1": "unit", "[0,1]": "unit", "float": "unit",
            "0-255": "uint8", "255": "uint8", "nuscenes": "uint8", "stf": "uint8",
            "0-65535": "uint16", "las": "uint16", "waymo": "waymo_tanh", "tanh": "waymo_tanh"}


class IntensityScaleWarning(UserWarning):
    """The intensity convention was detected from the values, not declared."""


def resolve_scale(scale: str) -> str:
    """Canonical name of an intensity convention (``'auto'`` is returned unchanged)."""
    key = str(scale).strip().lower()
    if key == "auto":
        return key
    key = _ALIASES.get(key, key)
    if key not in INTENSITY_SCALES:
        raise FogsimInputError(f"intensity_scale={scale!r}: expected one of "
                               f"{', '.join(INTENSITY_SCALES)} or 'auto'")
    return key


def detect_scale(intensity: np.ndarray) -> str:
    """Guess the convention from the values: max <= 1 -> unit, <= 255 -> uint8, else uint16."""
    finite = intensity[np.isfinite(intensity)]
    mx = float(finite.max()) if finite.size else 0.0
    if mx <= 1.0:
        return "unit"
    if mx <= 255.0:
        return "uint8"
    return "uint16"


#: ``'waymo_tanh'``: stored values are clipped to the largest float64 below 1 before arctanh
#: (arctanh(1) is inf; float32 stores tanh of a raw intensity beyond ~9 as 1.0).
TANH_CAP = float(np.nextafter(1.0, 0.0))


def to_unit(intensity: np.ndarray, scale: str, *, name: str = "intensity") -> tuple[np.ndarray, str]:
    r"""Convert stored intensities to the model's linear intensity (float64).

    Linear scales: :math:`u = v / v_{max}` in [0, 1]. ``'waymo_tanh'`` stores
    :math:`v = \tanh(I_{raw})`: the linear quantity is :math:`u = \operatorname{arctanh}(v)`
    (Waymo's raw intensity, >= 0 and not bounded by 1; v is clipped to :data:`TANH_CAP` first),
    so attenuating it by a factor a gives :math:`\tanh(a\,\operatorname{arctanh}(v))`.

    Parameters
    ----------
    intensity : ndarray
        Stored values.
    scale : str
        Declared convention or ``'auto'`` (detected, with an :class:`IntensityScaleWarning`).
    name : str
        Name used in error messages.

    Returns
    -------
    unit : ndarray float64
        Normalised intensities.
    scale : str
        The convention used.
    """
    vals = np.asarray(intensity, dtype=np.float64)
    scale = resolve_scale(scale)
    if scale == "auto":
        scale = detect_scale(vals)
        warnings.warn(f"{name}: intensity scale not declared; detected '{scale}' "
                      f"({INTENSITY_SCALES[scale][1]}) from max={np.nanmax(vals) if vals.size else 0:g}."
                      " Pass intensity_scale= to silence this.", IntensityScaleWarning,
                      stacklevel=3)
    if vals.size and not np.all(np.isfinite(vals)):
        raise FogsimInputError(f"{name}: {int((~np.isfinite(vals)).sum())} non-finite "
                               "intensities; expected finite values")
    mx = INTENSITY_SCALES[scale][0]
    if vals.size:
        lo, hi = float(vals.min()), float(vals.max())
        if lo < 0 or hi > mx:
            raise FogsimInputError(f"{name}: values in [{lo:g}, {hi:g}] are outside the declared "
                                   f"'{scale}' scale [0, {mx:g}]; declare the right "
                                   "intensity_scale")
        if scale in ("uint8", "uint16") and hi <= 1.0 and np.any(vals > 0):
            warnings.warn(f"{name}: declared '{scale}' (0..{mx:g}) but every value is <= 1; is "
                          "this KITTI-style [0, 1] data (intensity_scale='unit')?",
                          IntensityScaleWarning, stacklevel=3)
    if scale == "waymo_tanh":
        return np.arctanh(np.minimum(vals, TANH_CAP)), scale
    return vals / mx, scale


def from_unit(unit: np.ndarray, scale: str) -> np.ndarray:
    r"""Inverse of :func:`to_unit`: linear intensities back to the stored convention (float64):
    :math:`v = v_{max}\,\mathrm{clip}(u, 0, 1)`, or :math:`v = \tanh(\max(u, 0))` for
    ``'waymo_tanh'``."""
    scale = resolve_scale(scale)
    if scale == "auto":
        raise FogsimInputError("scale='auto': from_unit needs the resolved convention")
    if scale == "waymo_tanh":
        return np.tanh(np.maximum(np.asarray(unit, dtype=np.float64), 0.0))
    return np.clip(unit, 0.0, 1.0) * INTENSITY_SCALES[scale][0]


def convert_scale(values: np.ndarray, from_scale: str, to_scale: str) -> np.ndarray:
    """Stored intensities of one convention expressed in another (float64): the value over the
    first scale's maximum times the second's (``'unit'`` -> ``'uint8'`` x 255, ``'uint8'`` ->
    ``'uint16'`` x 257, ``'uint16'`` -> ``'unit'`` / 65535, ...). The point-cloud writers use it
    to write every output format in its own convention. Not clipped: a value outside
    ``from_scale`` stays outside ``to_scale``."""
    src, dst = resolve_scale(from_scale), resolve_scale(to_scale)
    if "auto" in (src, dst):
        raise FogsimInputError(f"intensity_scale={from_scale!r} -> {to_scale!r}: converting "
                               "intensities needs declared conventions, not 'auto'")
    vals = np.asarray(values, dtype=np.float64)
    if src == dst:
        return vals
    return vals * (INTENSITY_SCALES[dst][0] / INTENSITY_SCALES[src][0])
