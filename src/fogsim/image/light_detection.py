r"""Light sources detected in a clear image with depth (``docs/night_fog.md#detecting-lights``).

Bright blobs (OpenCV connected components of the pixels whose brightest linear channel reaches
the threshold, or with a clipped channel: a red or green lamp's luminance never reaches a white
threshold), optionally restricted to Cityscapes traffic lights (label id 19) and vehicles
(26-33), become :class:`LightSource` points:

* position: the blob centroid :math:`(u, v)` back-projected with the blob's median depth,
  :math:`X = z (u - c_x)/f_x,\ Y = z (v - c_y)/f_y,\ Z = z`;
* intensity (**an assumption**, the image being saturated there): each blob pixel is given the
  luminance :math:`L_p` = its linear luminance times ``white_nits``, or ``saturated_nits`` where
  it is clipped; the illuminance at the camera is :math:`E = \sum_p L_p \Omega_p` with the pixel
  solid angle :math:`\Omega_p = \cos^3\theta_p / (f_x f_y)`, and :math:`I = E D^2` (inverse
  square law in clear air, :math:`D` the light's distance). The colour is the blob's mean linear
  RGB, scaled to that luminance (a red lamp: red light of that luminance).

A blob whose implied intensity exceeds :data:`fogsim.image.lights.MAX_INTENSITY_CD` in a channel
(a bright patch on a far background depth, e.g. a sky stored as 1e5 m) is no lamp: it is skipped,
with one warning for the image naming the brightest such blob.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image.lights import MAX_INTENSITY_CD, LightSource
from fogsim.physics.checks import int_scalar, real_scalar
from fogsim.physics.color import REC709_LUMINANCE_WEIGHTS, srgb_uint8_to_linear_lut

#: Cityscapes label ids of light-carrying objects: traffic light, and the vehicle classes
#: (car, truck, bus, caravan, trailer, train, motorcycle, bicycle).
LIGHT_LABEL_IDS = (19, 26, 27, 28, 29, 30, 31, 32, 33)


def detect_lights(clear: np.ndarray, intrinsics: Intrinsics, *, depth_m: np.ndarray | None = None,
                  distance_m: np.ndarray | None = None, labels: np.ndarray | None = None,
                  label_ids: tuple[int, ...] = LIGHT_LABEL_IDS, threshold: float = 0.9,
                  min_area_px: int = 2, max_area_frac: float = 0.01, white_nits: float = 10.0,
                  saturated_nits: float = 2.0e5, max_lights: int = 200) -> list[LightSource]:
    """Bright blobs of ``clear`` as point lights in the camera frame.

    Parameters
    ----------
    clear : ndarray (H, W, 3) uint8
        Clear sRGB image.
    intrinsics : Intrinsics
    depth_m, distance_m : ndarray (H, W), one of them
        Planar z-depth or ray distance (m); ``inf``/NaN pixels are skipped for the blob depth.
    labels : ndarray (H, W) int, optional
        Cityscapes label ids (a grey labelIds image, not a colour one): keep only blobs whose
        majority label is in ``label_ids``.
    threshold : float
        Linear value in (0, 1] a pixel's brightest channel needs to belong to a blob (0.9 ~ sRGB
        243); a pixel with a clipped channel (code >= 254) always belongs.
    min_area_px, max_area_frac : int, float
        Blob size limits (pixels, an int >= 1; fraction of the image, in (0, 1]).
    white_nits, saturated_nits : float
        Luminance (cd/m^2, > 0) of linear 1.0, and the assumed luminance of clipped pixels.
    max_lights : int
        Keep the brightest this many (an int >= 0).

    Returns
    -------
    list of LightSource
        ``kind="point"``, with ``pixel`` set to the centroid (column, row). Blobs implying more
        than :data:`~fogsim.image.lights.MAX_INTENSITY_CD` are skipped (one warning).
    """
    img = np.asarray(clear)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise FogsimInputError(f"image: expected an (H, W, 3) uint8 RGB image, got {img.dtype} {img.shape}")
    if (depth_m is None) == (distance_m is None):
        raise FogsimInputError("detect_lights: give exactly one of depth_m= or distance_m=")
    threshold = real_scalar(threshold, "threshold", lo=0.0, hi=1.0, lo_open=True,
                            expected="a linear value in (0, 1] (0.9 ~ sRGB 243)")
    min_area_px = int_scalar(min_area_px, "min_area_px", lo=1)
    max_area_frac = real_scalar(max_area_frac, "max_area_frac", lo=0.0, hi=1.0, lo_open=True)
    white_nits = real_scalar(white_nits, "white_nits", lo=0.0, lo_open=True)
    saturated_nits = real_scalar(saturated_nits, "saturated_nits", lo=0.0, lo_open=True)
    max_lights = int_scalar(max_lights, "max_lights", lo=0)
    z_given = depth_m is not None
    depth = np.asarray(depth_m if z_given else distance_m, dtype=np.float64)
    if depth.shape != img.shape[:2]:
        raise FogsimInputError(f"depth: shape {depth.shape} does not match the image {img.shape[:2]}")
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != img.shape[:2] or not np.issubdtype(labels.dtype, np.integer):
            raise FogsimInputError(f"labels: expected (H, W) = {img.shape[:2]} integer label ids (a grey "
                                   f"labelIds image), got {labels.dtype} {labels.shape}")
    import cv2

    lin = srgb_uint8_to_linear_lut()[img]
    w = REC709_LUMINANCE_WEIGHTS
    y = lin[..., 0] * w[0] + lin[..., 1] * w[1] + lin[..., 2] * w[2]
    sat = (img >= 254).any(axis=2)
    mask = ((lin.max(axis=2) >= threshold) | sat).astype(np.uint8)
    n, comp, stats, cent = cv2.connectedComponentsWithStats(mask, connectivity=8)
    h, wd = y.shape
    k = intrinsics
    too_bright: list[tuple[float, float, float, float]] = []  # (intensity, u, v, depth) of the skipped
    found: list[tuple[float, LightSource]] = []
    for i in range(1, n):
        area = int(stats[i, cv2.CC_STAT_AREA])
        if area < min_area_px or area > max_area_frac * h * wd:
            continue
        x0, y0 = stats[i, cv2.CC_STAT_LEFT], stats[i, cv2.CC_STAT_TOP]
        bw, bh = stats[i, cv2.CC_STAT_WIDTH], stats[i, cv2.CC_STAT_HEIGHT]
        sl = (slice(y0, y0 + bh), slice(x0, x0 + bw))
        sel = comp[sl] == i
        if labels is not None:
            lab = labels[sl][sel]
            vals, counts = np.unique(lab, return_counts=True)
            if int(vals[np.argmax(counts)]) not in label_ids:
                continue
        dvals = depth[sl][sel]
        dvals = dvals[np.isfinite(dvals) & (dvals > 0)]
        if dvals.size == 0:  # a lamp against the sky in the depth map: look at its border
            ring = cv2.dilate((comp == i).astype(np.uint8), np.ones((9, 9), np.uint8), iterations=2)
            dvals = depth[ring > 0]
            dvals = dvals[np.isfinite(dvals) & (dvals > 0)]
            if dvals.size == 0:
                continue
        d = float(np.median(dvals))
        u, v = float(cent[i, 0]), float(cent[i, 1])
        xn = (u + k.pixel_origin - k.cx) / k.fx
        yn = (v + k.pixel_origin - k.cy) / k.fy
        f = math.sqrt(1.0 + xn * xn + yn * yn)
        z = d if z_given else d / f
        pos = (z * xn, z * yn, z)
        dist = z * f
        rr, cc = np.nonzero(sel)
        px_lin = lin[sl][sel]
        lum = np.where(sat[sl][sel], saturated_nits, y[sl][sel] * white_nits)
        xs = (cc + x0 + k.pixel_origin - k.cx) / k.fx
        ys = (rr + y0 + k.pixel_origin - k.cy) / k.fy
        omega = 1.0 / (k.fx * k.fy) / (1.0 + xs ** 2 + ys ** 2) ** 1.5
        e_lux = float(np.sum(lum * omega))
        i_cd = e_lux * dist * dist
        col = px_lin.mean(axis=0)
        ycol = float(col @ np.asarray(w))
        rgb = col / ycol * i_cd if ycol > 0 else np.full(3, i_cd)
        if not (i_cd <= MAX_INTENSITY_CD and np.all(rgb <= MAX_INTENSITY_CD)):  # NaN too
            too_bright.append((float(np.max(rgb)), u, v, d))
            continue
        found.append((i_cd, LightSource(pos, tuple(rgb), name=f"blob {i}", pixel=(u, v))))
    if too_bright:
        i_max, u, v, d = max(too_bright, key=lambda t: -math.inf if math.isnan(t[0]) else t[0])
        warnings.warn(f"detect_lights: skipped {len(too_bright)} bright blob(s) implying more than "
                      f"{MAX_INTENSITY_CD:g} cd (E D^2 with a far background depth, e.g. a sky stored "
                      f"as a large finite depth instead of inf); the brightest at pixel ({u:.1f}, "
                      f"{v:.1f}), depth {d:g} m: {i_max:.3g} cd", stacklevel=2)
    found.sort(key=lambda t: -t[0])
    return [li for _, li in found[:max_lights]]


__all__ = ["LIGHT_LABEL_IDS", "detect_lights"]
