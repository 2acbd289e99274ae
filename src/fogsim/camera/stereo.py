"""Disparity from a rectified stereo pair with OpenCV's semi-global block matching (SGBM).

For users who have only stereo images. The result is a float disparity in pixels, NaN where the
matcher gives no answer; turn it into depth with
:func:`fogsim.camera.geometry.disparity_to_depth` and fill holes with
:func:`fogsim.image.depth_fill.fill_invalid_nearest`.

References
----------
.. [1] H. Hirschmuller, "Stereo Processing by Semiglobal Matching and Mutual Information",
       TPAMI 2008.
"""

from __future__ import annotations

import numpy as np

from fogsim.errors import FogsimInputError


def disparity_sgbm(left: np.ndarray, right: np.ndarray, *, max_disparity_px: int = 128,
                   block_size: int = 5, uniqueness_ratio: int = 10) -> np.ndarray:
    """Disparity (H, W) float32 in pixels of a rectified pair; NaN where invalid.

    Parameters
    ----------
    left, right : ndarray (H, W, 3) or (H, W), uint8
        Rectified stereo images (left is the reference view).
    max_disparity_px : int
        Largest disparity searched; rounded up to a multiple of 16.
    block_size : int
        Odd matching block size.
    """
    import cv2

    if left.shape != right.shape:
        raise FogsimInputError(f"stereo pair: left {left.shape} and right {right.shape} differ in shape")
    if left.dtype != np.uint8 or right.dtype != np.uint8:
        raise FogsimInputError("stereo pair: expected uint8 images")
    if block_size < 1 or block_size % 2 == 0:
        raise FogsimInputError(f"block_size={block_size}: expected an odd number >= 1")
    n = int(np.ceil(max(16, max_disparity_px) / 16.0) * 16)
    ch = 1 if left.ndim == 2 else 3
    matcher = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=n, blockSize=block_size,
        P1=8 * ch * block_size ** 2, P2=32 * ch * block_size ** 2,
        disp12MaxDiff=1, uniquenessRatio=uniqueness_ratio, speckleWindowSize=100, speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    raw = matcher.compute(left, right).astype(np.float32) / 16.0
    raw[raw <= 0] = np.nan
    return raw
