"""Argument and value checks shared by the training transforms (torch-free).

One implementation each, used by :mod:`fogsim.torch` and every integration (albumentations,
kornia, torchvision), so that the same mistake gets the same one-line
:class:`~fogsim.errors.FogsimInputError` whichever library the transform runs in.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError

__all__ = ["check_dark_channel_window", "check_finite", "check_float_image_stats", "check_probability"]


def check_finite(value: Any, name: str) -> float:
    """``value`` as a finite float (a bool or a string is refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)):
        raise FogsimInputError(f"{name}={value!r}: expected a finite number")
    return float(value)


def check_probability(p: Any, name: str = "p") -> float:
    """``p`` as a float in [0, 1]; a bool, a string, NaN or a value outside [0, 1] is refused."""
    if isinstance(p, (bool, np.bool_)) or not isinstance(p, (int, float, np.integer, np.floating)) \
            or not 0.0 <= float(p) <= 1.0:
        raise FogsimInputError(f"{name}={p!r}: expected a probability in [0, 1]")
    return float(p)


def check_dark_channel_window(window: Any, name: str = "window") -> int:
    """The dark-channel window of the airlight estimator: an odd int >= 1 (pixels)."""
    if isinstance(window, (bool, np.bool_)) or not isinstance(window, (int, np.integer)) \
            or window < 1 or window % 2 == 0:
        raise FogsimInputError(f"{name}={window!r}: expected an odd int >= 1 (the dark-channel "
                               "window in pixels, 15 by default)")
    return int(window)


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
