"""Disparity from a rectified stereo pair with OpenCV's semi-global block matching (SGBM).

For users who have only stereo images. The result is a float disparity in pixels, NaN where the
matcher gives no answer and 0 where it matched at infinity (the sky, far points); turn it into
depth with :func:`fogsim.camera.geometry.disparity_to_depth` (0 -> inf) and fill holes with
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
                   block_size: int = 5, uniqueness_ratio: int = 10, left_name: str = "left",
                   right_name: str = "right") -> np.ndarray:
    """Disparity (H, W) float32 in pixels of a rectified pair; NaN where invalid.

    OpenCV's marker of no match (a negative disparity: the strip at the left edge that the search
    cannot reach, occlusions, speckles, ambiguous blocks) becomes NaN; a disparity of 0 is a valid
    match at infinity and stays 0.

    Parameters
    ----------
    left, right : ndarray (H, W, 3) or (H, W), uint8
        Rectified stereo images (left is the reference view), of the same shape.
    max_disparity_px : int
        Largest disparity searched; rounded up to a multiple of 16. The images must be wider than
        this search range (OpenCV's SGBM cannot match narrower images).
    block_size : int
        Odd matching block size.
    left_name, right_name : str
        How the two images are named in error messages (the CLI passes the file names).

    Raises
    ------
    FogsimInputError
        Images of different shapes or types, not uint8, narrower than the search range, or
        empty; a bad parameter. The message names both images and their shapes.
    """
    import cv2

    L, R = np.asarray(left), np.asarray(right)
    pair = f"stereo pair: left {left_name} {L.shape} and right {right_name} {R.shape}"
    if L.ndim == 3 and L.shape[2] == 1:
        L = L[..., 0]
    if R.ndim == 3 and R.shape[2] == 1:
        R = R[..., 0]
    for a, name in ((L, left_name), (R, right_name)):
        if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
            raise FogsimInputError(f"{pair}: {name} must be (H, W) grey or (H, W, 3) colour, got "
                                   f"shape {a.shape}")
        if a.dtype != np.uint8:
            raise FogsimInputError(f"{pair}: expected uint8 images, {name} is {a.dtype}")
    if L.shape != R.shape:
        raise FogsimInputError(f"{pair} differ in shape; a rectified pair has equal sizes")
    if isinstance(block_size, bool) or not isinstance(block_size, (int, np.integer)) \
            or block_size < 1 or block_size % 2 == 0:
        raise FogsimInputError(f"block_size={block_size!r}: expected an odd integer >= 1")
    if isinstance(max_disparity_px, bool) or not isinstance(max_disparity_px, (int, np.integer, float)) \
            or not np.isfinite(max_disparity_px) or max_disparity_px < 1:
        raise FogsimInputError(f"max_disparity_px={max_disparity_px!r}: expected a number of "
                               "pixels >= 1")
    if isinstance(uniqueness_ratio, bool) or not isinstance(uniqueness_ratio, (int, np.integer)) \
            or not 0 <= uniqueness_ratio <= 100:
        raise FogsimInputError(f"uniqueness_ratio={uniqueness_ratio!r}: expected an integer "
                               "percentage in [0, 100]")
    n = int(np.ceil(max(16, max_disparity_px) / 16.0) * 16)
    h, w = L.shape[:2]
    if h < 1 or w <= n:
        raise FogsimInputError(
            f"{pair}: {w}x{h} px is too small for the SGBM disparity search of {n} px "
            f"(block {block_size}x{block_size}); the images must be wider than {n} px")
    ch = 1 if L.ndim == 2 else 3
    bs = int(block_size)
    matcher = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=n, blockSize=bs,
        P1=8 * ch * bs ** 2, P2=32 * ch * bs ** 2,
        disp12MaxDiff=1, uniquenessRatio=int(uniqueness_ratio), speckleWindowSize=100,
        speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    try:
        disp = matcher.compute(np.ascontiguousarray(L), np.ascontiguousarray(R))
    except cv2.error as exc:  # pragma: no cover - the checks above cover OpenCV's preconditions
        msg = " ".join(str(exc).split())
        raise FogsimInputError(f"{pair}: OpenCV SGBM refused the pair with search {n} px and block "
                               f"{bs} ({msg[-160:]})") from None
    raw = disp.astype(np.float32) / 16.0
    # OpenCV marks no match with (minDisparity - 1) * 16 = -16; 0 is a match at infinity (the sky)
    raw[raw < 0] = np.nan
    return raw
