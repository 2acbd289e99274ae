"""Pinhole camera intrinsics and stereo baseline."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_scalar
from fogsim.recipes import plain_numbers


#: Accepted focal lengths fx, fy in pixels. Real cameras lie far inside (a 640-px fisheye has
#: about 200 px, a 4K telephoto about 1e5 px); beyond this range ray directions (x / fx)^2 under-
#: or overflow in float arithmetic, so such a value is a unit mistake, not a camera.
FOCAL_RANGE_PX = (1e-3, 1e9)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, with an optional stereo baseline.

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels, in the coordinate system given by ``pixel_origin``.
    pixel_origin : {0, 1}
        0: the centre of the top-left pixel is (0, 0) (OpenCV, KITTI). 1: it is (1, 1) (MATLAB;
        Foggy Cityscapes evaluates its distance formula with 1-based X, Y and ``u0, v0`` as given).
    baseline_m : float or None
        Stereo baseline in metres (needed to turn disparity into depth).
    width, height : int or None
        Image size the calibration belongs to, if known.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    pixel_origin: int = 0
    baseline_m: float | None = None
    width: int | None = None
    height: int | None = None

    def __post_init__(self) -> None:
        # NumPy scalars (e.g. read from a K matrix) are stored as Python numbers (plain_numbers)
        lo, hi = FOCAL_RANGE_PX
        for name in ("fx", "fy"):
            v = getattr(self, name)
            f = real_scalar(v, f"intrinsics {name}", lo=0.0, lo_open=True,
                            expected="a focal length > 0 px")
            if not lo <= f <= hi:
                raise FogsimInputError(f"intrinsics {name}={v!r}: expected a focal length between "
                                       f"{lo:g} and {hi:g} px (a unit mistake?)")
        for name in ("cx", "cy"):
            real_scalar(getattr(self, name), f"intrinsics {name}", expected="a finite pixel coordinate")
        if isinstance(self.pixel_origin, (bool, np.bool_)) or self.pixel_origin not in (0, 1):
            raise FogsimInputError(f"pixel_origin={self.pixel_origin!r}: expected 0 or 1")
        if self.baseline_m is not None:
            real_scalar(self.baseline_m, "baseline_m", lo=0.0, lo_open=True,
                        expected="None or a finite baseline > 0 m")
        plain_numbers(self, ("fx", "fy", "cx", "cy", "pixel_origin", "baseline_m"))

    def check_shape(self, shape: tuple[int, ...], name: str = "image") -> None:
        """Raise if ``shape`` (H, W, ...) disagrees with the calibrated size, when known."""
        try:
            h, w = int(shape[0]), int(shape[1])
        except (TypeError, ValueError, IndexError):
            raise FogsimInputError(f"{name}: shape {shape!r}: expected an image shape (H, W, ...)") from None
        if self.width is not None and self.height is not None and (w, h) != (self.width, self.height):
            raise FogsimInputError(f"{name}: size {w}x{h} does not match the camera calibration "
                                   f"{self.width}x{self.height} (the camera's width and height)")

    def scaled(self, factor: float) -> "Intrinsics":
        """Intrinsics of the image resized by ``factor`` (pixel-centre preserving)."""
        o = 0.5 if self.pixel_origin == 0 else -0.5
        return Intrinsics(
            fx=self.fx * factor, fy=self.fy * factor,
            cx=(self.cx + o) * factor - o, cy=(self.cy + o) * factor - o,
            pixel_origin=self.pixel_origin, baseline_m=self.baseline_m,
            width=None if self.width is None else round(self.width * factor),
            height=None if self.height is None else round(self.height * factor))
