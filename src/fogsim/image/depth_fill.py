"""Filling invalid depth pixels: the Foggy Cityscapes ``nearest`` baseline.

Each invalid pixel takes the depth of the Euclidean-nearest valid pixel
(docs/reference_algorithms.md#nearest-baseline; the nearest valid pixel always lies on the boundary
of the invalid region). The valid neighbour's depth may be ``inf`` (sky). Ties between equidistant pixels are broken by
``scipy.ndimage.distance_transform_edt``, which may differ from MATLAB's ``knnsearch`` on about
0.1-0.2 % of pixels.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from fogsim.errors import FogsimInputError


def fill_invalid_nearest(depth_m: np.ndarray, invalid: np.ndarray | None = None, *,
                         name: str = "depth") -> np.ndarray:
    """Replace invalid pixels by the depth of the nearest valid pixel.

    Parameters
    ----------
    depth_m : ndarray (H, W)
        Depth in metres; NaN marks invalid pixels when ``invalid`` is None.
    invalid : ndarray (H, W) of bool, optional
        Pixels to fill (in addition to NaN ones).
    name : str
        The depth's name in error messages (the caller's parameter).

    Returns
    -------
    filled : ndarray (H, W) float64
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 2:
        raise FogsimInputError(f"{name}: expected (H, W), got shape {d.shape}")
    bad = np.isnan(d)
    if invalid is not None:
        inv = np.asarray(invalid, dtype=bool)
        if inv.shape != d.shape:
            raise FogsimInputError(f"invalid mask: shape {inv.shape} does not match {name} {d.shape}")
        bad |= inv
    if not bad.any():
        return d.copy()
    if bad.all():
        raise FogsimInputError(f"{name}: no valid pixel to fill from (every pixel is invalid)")
    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return d[idx[0], idx[1]]
