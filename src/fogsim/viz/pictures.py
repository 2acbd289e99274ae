"""Contact sheets and colour maps (OpenCV only, no matplotlib needed)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fogsim.errors import FogsimInputError


def colorize_scalar(values: np.ndarray, vmin: float = 0.0, vmax: float = 1.0) -> np.ndarray:
    """Map a scalar image to RGB uint8 with the turbo colour map (NaN -> black)."""
    import cv2

    v = np.asarray(values, dtype=np.float64)
    n = np.clip((v - vmin) / max(vmax - vmin, 1e-12), 0, 1)
    u8 = np.nan_to_num(n * 255.0 + 0.5, nan=0).astype(np.uint8)
    rgb = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)[..., ::-1].copy()
    rgb[np.isnan(v)] = 0
    return rgb


def colorize_depth(depth_m: np.ndarray, near_m: float = 1.0) -> np.ndarray:
    """Inverse-depth colour map: near is red, far is blue, sky (inf) is dark blue, NaN black."""
    d = np.asarray(depth_m, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = near_m / np.maximum(d, near_m)
    inv[np.isinf(d)] = 0.0
    return colorize_scalar(inv, 0.0, 1.0)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    import cv2

    bar = np.full((22, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], axis=0)


def contact_sheet(images: Sequence[np.ndarray], titles: Sequence[str] | None = None, *,
                  ncols: int = 4, thumb_width: int = 320, gap: int = 4) -> np.ndarray:
    """Tile RGB (or grey) uint8 images into one labelled RGB sheet.

    Parameters
    ----------
    images : sequence of ndarray (H, W[, 3]) uint8
    titles : sequence of str, optional
        One caption per image.
    ncols : int
        Tiles per row.
    thumb_width : int
        Width of each tile; heights follow the aspect ratio of the first image.
    """
    import cv2

    if not images:
        raise FogsimInputError("contact_sheet: no images")
    if titles is not None and len(titles) != len(images):
        raise FogsimInputError("contact_sheet: need one title per image")
    h0, w0 = images[0].shape[:2]
    th = max(1, round(thumb_width * h0 / w0))
    tiles = []
    for i, im in enumerate(images):
        a = np.asarray(im)
        if a.dtype != np.uint8:
            raise FogsimInputError(f"contact_sheet: image {i} is {a.dtype}, expected uint8")
        if a.ndim == 2:
            a = np.repeat(a[..., None], 3, axis=2)
        a = cv2.resize(a, (thumb_width, th), interpolation=cv2.INTER_AREA)
        tiles.append(_label(a, titles[i]) if titles else a)
    rows = []
    tile_h, tile_w = tiles[0].shape[:2]
    blank = np.full((tile_h, tile_w, 3), 255, np.uint8)
    for r in range(0, len(tiles), ncols):
        row = tiles[r:r + ncols] + [blank] * (ncols - len(tiles[r:r + ncols]))
        sep = np.full((tile_h, gap, 3), 255, np.uint8)
        parts = []
        for j, t in enumerate(row):
            parts.append(t)
            if j < ncols - 1:
                parts.append(sep)
        rows.append(np.concatenate(parts, axis=1))
        rows.append(np.full((gap, rows[-1].shape[1], 3), 255, np.uint8))
    return np.concatenate(rows[:-1], axis=0)
