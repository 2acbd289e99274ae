"""Argument and value checks shared by the training transforms and the analysis packages
(torch-free, numpy only).

One implementation each, used by :mod:`fogsim.torch`, every integration (albumentations,
kornia, torchvision), :mod:`fogsim.augment`, :mod:`fogsim.estimate`, :mod:`fogsim.metrics`,
:mod:`fogsim.learn` and :mod:`fogsim.splat`, so that the same mistake gets the same one-line
:class:`~fogsim.errors.FogsimInputError` wherever it is made:

* :func:`as_generator` -- re-exported from :mod:`fogsim.physics.checks`, where it lives (the one
  check of an ``rng`` argument: a ``numpy.random.Generator`` or an int seed >= 0);
* :func:`check_finite`, :func:`check_probability`, :func:`check_dark_channel_window`,
  :func:`check_depth_stats`.

Numbers are checked by :mod:`fogsim.physics.checks` (Python and numpy scalars alike, never a
bool), contrast thresholds by :func:`fogsim.physics.visibility.check_contrast`.
"""

from __future__ import annotations

import math
from typing import Any

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import as_generator, int_scalar, real_scalar

__all__ = ["as_generator", "check_dark_channel_window", "check_depth_stats", "check_finite",
           "check_float_image_stats", "check_probability"]


def check_finite(value: Any, name: str) -> float:
    """``value`` as a finite float (a bool or a string is refused)."""
    return real_scalar(value, name, expected="a finite number")


def check_probability(p: Any, name: str = "p") -> float:
    """``p`` as a float in [0, 1]; a bool, a string, NaN or a value outside [0, 1] is refused."""
    return real_scalar(p, name, lo=0.0, hi=1.0, expected="a probability in [0, 1]")


def check_depth_stats(nan: int, dmin: float, dmax: float, name: str = "depth",
                      allow: str = "check_values=False to allow") -> None:
    """Refuse NaN, negative or non-metric depth from its (NaN count, min, largest finite) stats:
    a depth whose every finite value is <= 1 is normalised or inverse depth, not metres (it
    would give almost no fog). ``allow`` names the switch that turns the check off."""
    if nan:
        raise FogsimInputError(f"{name}: contains NaN; fill invalid pixels first "
                               "(e.g. fogsim.image.fill_invalid_nearest) or mark sky as inf")
    if dmin < 0:
        raise FogsimInputError(f"{name}: contains negative values (min {dmin:g}); expected metres >= 0")
    if 0 < dmax <= 1.0:
        raise FogsimInputError(f"{name}: every finite value is <= 1 (max {dmax:g}); this looks "
                               f"like normalised or inverse depth, expected metres ({allow})")


def check_dark_channel_window(window: Any, name: str = "window") -> int:
    """The dark-channel window of the airlight estimator: an odd int >= 1 (pixels)."""
    expected = "an odd int >= 1 (the dark-channel window in pixels, 15 by default)"
    w = int_scalar(window, name, lo=1, expected=expected)
    if w % 2 == 0:
        raise FogsimInputError(f"{name}={window!r}: expected {expected}")
    return w


def check_float_image_stats(n_nonfinite: int, numel: int, vmin: float, vmax: float,
                            name: str = "images") -> None:
    """Refuse a float image from its statistics: the count of NaN / inf values and the min and
    max of the finite ones (sRGB-encoded values must be finite and in [0, 1])."""
    if numel and n_nonfinite >= numel:
        raise FogsimInputError(f"{name}: holds no finite value (all NaN or inf); float values must "
                               "be finite and in [0, 1]")
    if n_nonfinite:
        raise FogsimInputError(f"{name}: {int(n_nonfinite)} NaN or inf values; float values must be "
                               "finite and in [0, 1]")
    if not (vmin >= 0.0 and vmax <= 1.0) or not (math.isfinite(vmin) and math.isfinite(vmax)):
        raise FogsimInputError(f"{name}: float values must be finite and in [0, 1] (min {vmin:g}, "
                               f"max {vmax:g}); scale 8-bit values by 1/255")
