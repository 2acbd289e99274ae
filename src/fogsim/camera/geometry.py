r"""Depth conventions: planar z-depth, ray distance, disparity.

* **z-depth** is the distance along the optical axis (what stereo and most depth maps give).
* **ray distance** is the Euclidean camera-to-point distance, which is what fog attenuates:

.. math:: D = z \sqrt{1 + \left(\frac{u - c_x}{f_x}\right)^2 + \left(\frac{v - c_y}{f_y}\right)^2}

Foggy Cityscapes evaluates :math:`D = z\sqrt{f_x^2 + (X-u_0)^2 + (Y-v_0)^2}/f_x` with 1-based
X, Y and :math:`f_x` for both axes (docs/physics.md#reference-distance-convention);
``convention="reference"`` reproduces that bit for bit, with :math:`(u_0, v_0)` the principal point
on the 1-based grid (:func:`reference_principal_point`: ``cx + 1 - pixel_origin``, a Cityscapes
camera's ``u0, v0`` as stored), ``convention="physical"`` uses both focal lengths and the
calibration's own pixel origin (docs/physics.md#z-depth-and-ray-distance).

* **disparity**: :math:`z = B f_x / d`; zero disparity is infinitely far, a non-finite disparity
  (NaN, inf: an unknown pixel) gives NaN.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import native, real_scalar


def _check_depth(z: np.ndarray, name: str) -> None:
    if z.ndim != 2:
        raise FogsimInputError(f"{name}: expected a (H, W) depth map, got shape {z.shape}")
    if np.isnan(z).any():
        raise FogsimInputError(f"{name}: contains {int(np.isnan(z).sum())} NaN values; expected "
                               "metric depth (use inf for sky, or fill invalid pixels first)")
    if (z < 0).any():
        raise FogsimInputError(f"{name}: contains negative depth (min {np.nanmin(z):g}); expected >= 0 m")


def reference_principal_point(intrinsics: Intrinsics) -> tuple[float, float]:
    r"""The principal point :math:`(u_0, v_0)` on the reference convention's 1-based pixel grid:
    :math:`u_0 = c_x + 1 - o`, :math:`v_0 = c_y + 1 - o` with :math:`o` the calibration's
    ``pixel_origin``. A Cityscapes/Synscapes camera (``pixel_origin=1``) keeps its ``u0, v0``
    exactly as stored (the reference's own numbers, bit for bit); a 0-based one (OpenCV,
    ``--intrinsics``) is shifted by one pixel, so one camera gives one image whichever way it
    is written."""
    k = intrinsics
    if k.pixel_origin == 1:
        return float(k.cx), float(k.cy)
    return float(k.cx) + 1.0, float(k.cy) + 1.0


def distance_factor(shape: tuple[int, int], intrinsics: Intrinsics,
                    convention: str = "physical") -> np.ndarray:
    """Per-pixel factor D / z, shape (H, W) float64 (see module docstring; the reference
    convention's principal point is :func:`reference_principal_point`)."""
    h, w = int(shape[0]), int(shape[1])
    k = intrinsics
    if convention == "reference":
        x = np.arange(1, w + 1, dtype=np.float64)
        y = np.arange(1, h + 1, dtype=np.float64)
        fx2 = k.fx ** 2
        u0, v0 = reference_principal_point(k)
        return np.sqrt((fx2 + ((x[None, :] - u0) ** 2 + (y[:, None] - v0) ** 2)) / fx2)
    if convention == "physical":
        x = np.arange(w, dtype=np.float64) + k.pixel_origin
        y = np.arange(h, dtype=np.float64) + k.pixel_origin
        return np.sqrt(1.0 + ((x[None, :] - k.cx) / k.fx) ** 2 + ((y[:, None] - k.cy) / k.fy) ** 2)
    raise FogsimInputError(f"convention={convention!r}: expected 'reference' or 'physical'")


def z_depth_to_distance(z_depth_m: ArrayLike, intrinsics: Intrinsics,
                        convention: str = "physical", *, name: str = "depth") -> np.ndarray:
    """Planar z-depth (H, W) in metres -> camera-to-point ray distance (H, W) float64.

    ``inf`` stays ``inf`` (sky) and 0 stays 0.
    """
    z = np.asarray(z_depth_m, dtype=np.float64)
    _check_depth(z, name)
    intrinsics.check_shape(z.shape, name)
    with np.errstate(invalid="ignore", over="ignore"):  # 1.7e308 m: inf (the sky), no warning
        return z * distance_factor(z.shape, intrinsics, convention)


def distance_to_z_depth(distance_m: ArrayLike, intrinsics: Intrinsics,
                        convention: str = "physical", *, name: str = "distance") -> np.ndarray:
    """Inverse of :func:`z_depth_to_distance` (the map's size checked against the camera's
    calibrated size in the same way)."""
    d = np.asarray(distance_m, dtype=np.float64)
    _check_depth(d, name)
    intrinsics.check_shape(d.shape, name)
    return d / distance_factor(d.shape, intrinsics, convention)


def disparity_to_depth(disparity_px: ArrayLike, baseline_m: float, fx_px: float) -> np.ndarray:
    r"""Disparity in pixels -> z-depth in metres, :math:`z = B f_x / d`.

    ``disparity_px`` is a number or an array (a number gives a NumPy float). Zero disparity gives
    ``inf``; non-finite disparity (NaN or ``+-inf``, an unknown pixel, as
    in :func:`middlebury_disparity_to_depth`) gives NaN; negative finite disparity is an error.
    """
    b = real_scalar(baseline_m, "baseline_m", lo=0.0, lo_open=True, expected="a finite baseline > 0 m")
    f = real_scalar(fx_px, "fx_px", lo=0.0, lo_open=True, expected="a finite focal length > 0 px")
    d = _as_disparity(disparity_px)
    finite = np.isfinite(d)
    if (d[finite] < 0).any():
        raise FogsimInputError("disparity: contains negative values; expected disparities >= 0 px")
    with np.errstate(divide="ignore", over="ignore"):  # d = 0 or 5e-324 px: inf (the sky)
        out = np.where(finite, (b * f) / np.where(finite, d, 1.0), np.nan)
    return out if out.ndim else out[()]


def _as_disparity(disparity_px: ArrayLike) -> np.ndarray:
    """Disparities (a number or an array of real numbers) as float64."""
    a = np.asarray(disparity_px)
    if a.dtype.kind not in "fiu":
        raise FogsimInputError(f"disparity: expected real numbers in px, got dtype {a.dtype}")
    return a.astype(np.float64)


def cityscapes_disparity_to_depth(raw: ArrayLike, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Cityscapes 16-bit disparity PNG values -> (z-depth in m, invalid mask).

    Conventions of the reference (docs/reference_algorithms.md#disparity-to-depth): ``p == 0``
    is invalid (depth ``inf``, ``invalid=True``); ``p == 1`` is disparity 0, a *valid* pixel at
    infinity (sky); otherwise ``d = (p - 1) / 256`` px and ``z = B f_x / d``.
    """
    p = native(np.asarray(raw))
    if p.ndim != 2 or p.dtype != np.uint16:
        raise FogsimInputError(f"disparity: expected a (H, W) uint16 Cityscapes disparity image, "
                               f"got {p.dtype} {p.shape}")
    if intrinsics.baseline_m is None:
        raise FogsimInputError("camera: no stereo baseline; Cityscapes disparity needs "
                               "extrinsic.baseline in the camera JSON")
    invalid = p == 0
    d_px = (p.astype(np.float64) - 1.0) / 256.0
    with np.errstate(divide="ignore"):
        depth = intrinsics.baseline_m * intrinsics.fx / d_px
    depth[p <= 1] = np.inf
    return depth, invalid


def middlebury_disparity_to_depth(disparity_px: ArrayLike, baseline_m: float, f_px: float,
                                  doffs_px: float) -> np.ndarray:
    r"""Middlebury 2014 convention :math:`z = B f / (d + d_{offs})`.

    ``disparity_px`` is a number or an array (a number gives a NumPy float). NaN/inf disparity
    (the dataset's mark of an unknown pixel) gives NaN; ``d + doffs = 0`` gives ``inf`` (a point
    at infinity, as zero disparity in :func:`disparity_to_depth`); ``d + doffs < 0`` would put the
    point behind the cameras and is refused, as are ``B, f <= 0`` and a non-finite ``doffs``.
    """
    b = real_scalar(baseline_m, "baseline_m", lo=0.0, lo_open=True, expected="a finite baseline > 0 m")
    f = real_scalar(f_px, "f_px", lo=0.0, lo_open=True, expected="a finite focal length > 0 px")
    off = real_scalar(doffs_px, "doffs_px", expected="a finite disparity offset in px")
    d = _as_disparity(disparity_px)
    finite = np.isfinite(d)
    shifted = np.where(finite, d + off, 1.0)
    if (shifted < 0).any():
        raise FogsimInputError(f"disparity: values below -doffs_px = {-off:g} px (min "
                               f"{float(np.min(d[finite])):g}); expected d + doffs >= 0 (d + doffs "
                               "< 0 puts the point behind the cameras)")
    with np.errstate(divide="ignore", over="ignore"):
        out = np.where(finite, (b * f) / shifted, np.nan)
    return out if out.ndim else out[()]


def ray_directions(shape: tuple[int, int], intrinsics: Intrinsics) -> np.ndarray:
    """Unit ray directions (H, W, 3) in OpenCV camera axes (x right, y down, z forward)."""
    h, w = int(shape[0]), int(shape[1])
    k = intrinsics
    x = (np.arange(w, dtype=np.float64) + k.pixel_origin - k.cx) / k.fx
    y = (np.arange(h, dtype=np.float64) + k.pixel_origin - k.cy) / k.fy
    d = np.empty((h, w, 3))
    d[..., 0] = x[None, :]
    d[..., 1] = y[:, None]
    d[..., 2] = 1.0
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d


def up_component(directions: np.ndarray, pitch_rad: float = 0.0, roll_rad: float = 0.0) -> np.ndarray:
    """World-up component of camera-frame unit rays for a camera pitched up by ``pitch_rad`` and
    rolled by ``roll_rad`` (level camera: up = -y of the camera)."""
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    # world up expressed in camera axes: level (0, -1, 0); pitch tilts it toward +z
    up = np.array([-sr * cp, -cr * cp, sp])
    return directions @ up
