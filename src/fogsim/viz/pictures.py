"""Contact sheets and colour maps (OpenCV only, no matplotlib needed)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_scalar, show


def _plane(values: Any, name: str, func: str) -> np.ndarray:
    """A real (H, W) array (or (H, W, 1)) as float64; NaN and inf kept."""
    if isinstance(values, (bool, np.bool_, str, bytes)) or values is None:
        raise FogsimInputError(f"{func}: {name}={show(values)}: expected an (H, W) array of real numbers")
    try:
        v = np.asarray(values)
    except Exception as exc:  # noqa: BLE001 - ragged lists and the like
        raise FogsimInputError(f"{func}: {name} is not an array ({' '.join(str(exc).split())})") from None
    if v.dtype.kind not in "biuf":
        raise FogsimInputError(f"{func}: {name} has dtype {v.dtype}; expected real numbers")
    if v.ndim == 3 and v.shape[2] == 1:
        v = v[..., 0]
    if v.ndim != 2 or v.size == 0:
        hint = " (one colour map per channel: pass values[..., c])" if v.ndim == 3 else ""
        raise FogsimInputError(f"{func}: {name} has shape {v.shape}; expected a non-empty (H, W) "
                               f"array{hint}")
    return v.astype(np.float64)


def colorize_scalar(values: np.ndarray, vmin: float = 0.0, vmax: float = 1.0) -> np.ndarray:
    """Map a scalar image to RGB uint8 with the turbo colour map.

    ``vmin`` maps to the map's first colour (dark blue) and ``vmax`` to its last (dark red); values
    beyond them (``-inf``, ``inf`` included) take the end colours, NaN is black.

    Parameters
    ----------
    values : ndarray (H, W) or (H, W, 1)
        Real numbers (NaN and inf allowed).
    vmin, vmax : float
        Finite, ``vmin < vmax``.

    Returns
    -------
    ndarray (H, W, 3) uint8
    """
    import cv2

    v = _plane(values, "values", "colorize_scalar")
    lo = real_scalar(vmin, "colorize_scalar: vmin")
    hi = real_scalar(vmax, "colorize_scalar: vmax")
    if not hi > lo:
        raise FogsimInputError(f"colorize_scalar: vmin={lo:g}, vmax={hi:g}: expected vmin < vmax")
    nan = np.isnan(v)
    with np.errstate(invalid="ignore", over="ignore"):
        # halves: hi - lo of a range near the float limits (-1e308 .. 1e308) overflows to inf
        n = np.clip((v * 0.5 - lo * 0.5) / (hi * 0.5 - lo * 0.5), 0.0, 1.0)
    u8 = np.where(nan, 0.0, n * 255.0 + 0.5).astype(np.uint8)
    rgb = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)[..., ::-1].copy()
    rgb[nan] = 0
    return rgb


def colorize_depth(depth_m: np.ndarray, near_m: float = 1.0) -> np.ndarray:
    """Inverse-depth colour map, ``near_m / max(depth_m, near_m)``: depths up to ``near_m`` are dark
    red, far is blue, the sky (inf) dark blue, no measurement (NaN) black.

    Parameters
    ----------
    depth_m : ndarray (H, W) or (H, W, 1)
        Metric depth or distance, >= 0 (inf: sky; NaN: no measurement).
    near_m : float
        Finite, > 0.

    Returns
    -------
    ndarray (H, W, 3) uint8
    """
    d = _plane(depth_m, "depth_m", "colorize_depth")
    near = real_scalar(near_m, "colorize_depth: near_m", lo=0.0, lo_open=True)
    if bool(np.any(d < 0)):
        raise FogsimInputError(f"colorize_depth: depth_m has {int(np.count_nonzero(d < 0))} negative "
                               f"value(s) (min {float(np.nanmin(d)):g}); expected metric depth >= 0")
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = near / np.maximum(d, near)
    inv[np.isinf(d)] = 0.0
    return colorize_scalar(inv, 0.0, 1.0)


_FONT_SCALE = 0.45
_LINE_H = 16


def _wrap(text: str, width_px: int) -> list[str]:
    """``text`` broken into lines of at most ``width_px`` (OpenCV's Hershey font at the caption
    size), at spaces where it can, inside a word where one word is wider than the tile: a
    caption wider than its tile was cut off at the tile's edge."""
    import cv2

    def fits(t: str) -> bool:
        return cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, 1)[0][0] <= width_px

    lines: list[str] = []
    cur = ""
    for word in text.split(" "):
        cand = word if not cur else f"{cur} {word}"
        if fits(cand):
            cur = cand
            continue
        if cur:
            lines.append(cur)
        cur = word
        while len(cur) > 1 and not fits(cur):  # one word wider than the tile
            k = len(cur) - 1
            while k > 1 and not fits(cur[:k]):
                k -= 1
            lines.append(cur[:k])  # at least one character: a tile narrower than one is cut
            cur = cur[k:]
    lines.append(cur)
    return lines


def _label(img: np.ndarray, lines: list[str], n_lines: int) -> np.ndarray:
    import cv2

    bar = np.full((22 + _LINE_H * (n_lines - 1), img.shape[1], 3), 255, np.uint8)
    for k, line in enumerate(lines):
        cv2.putText(bar, line, (4, 16 + _LINE_H * k), cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE,
                    (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], axis=0)


def _tile(a: Any, i: int) -> np.ndarray:
    """One contact-sheet image as (H, W, 3) uint8 (grey repeated, an alpha channel dropped)."""
    if isinstance(a, (str, bytes)) or a is None:
        raise FogsimInputError(f"contact_sheet: image {i} is {show(a)}; expected an (H, W[, 3]) uint8 array")
    try:
        a = np.asarray(a)
    except Exception as exc:  # noqa: BLE001 - ragged nested lists
        raise FogsimInputError(f"contact_sheet: image {i} is not an array ({' '.join(str(exc).split())})") from None
    if a.dtype != np.uint8:
        raise FogsimInputError(f"contact_sheet: image {i} is {a.dtype}, expected uint8 (8-bit sRGB; "
                               "convert float images first, e.g. (fogsim.physics.color.linear_to_srgb(x) * 255 + 0.5).astype(np.uint8))")
    if a.ndim == 3 and a.shape[2] in (1, 3, 4):
        a = np.repeat(a[..., :1], 3, axis=2) if a.shape[2] == 1 else a[..., :3]
    elif a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    else:
        raise FogsimInputError(f"contact_sheet: image {i} has shape {a.shape}; expected (H, W), "
                               "(H, W, 1), (H, W, 3) or (H, W, 4)")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise FogsimInputError(f"contact_sheet: image {i} is empty (shape {a.shape})")
    return np.ascontiguousarray(a)


def contact_sheet(images: Sequence[np.ndarray], titles: Sequence[str] | None = None, *,
                  ncols: int = 4, thumb_width: int = 320, gap: int = 4) -> np.ndarray:
    """Tile RGB (or grey) uint8 images into one labelled RGB sheet on white.

    Parameters
    ----------
    images : sequence of ndarray (H, W), (H, W, 1), (H, W, 3) or (H, W, 4) uint8
        Or one (N, H, W[, C]) uint8 batch. An alpha channel is ignored.
    titles : sequence of str, optional
        One caption per image (drawn in a white bar above it; OpenCV's Hershey font, ASCII;
        wrapped to the tile's width, every bar as tall as the longest caption's).
    ncols : int
        Tiles per row, at least 1 (at most the number of images: no blank columns).
    thumb_width : int
        Width of each tile in pixels, at least 1; the heights follow the aspect ratio of the first
        image (the others are scaled to it).
    gap : int
        White pixels between tiles, at least 0.

    Returns
    -------
    ndarray (H', W', 3) uint8
    """
    import cv2

    if isinstance(images, np.ndarray):
        if images.ndim not in (3, 4):
            raise FogsimInputError(f"contact_sheet: an array of images has shape {images.shape}; "
                                   "expected an (N, H, W[, C]) batch")
        images = list(images)
    elif isinstance(images, (str, bytes)) or not isinstance(images, Iterable):
        raise FogsimInputError(f"contact_sheet: images={show(images)}: expected a sequence of images")
    images = list(images)
    if not images:
        raise FogsimInputError("contact_sheet: no images")
    if titles is not None:
        if isinstance(titles, (str, bytes)) or not isinstance(titles, Iterable):
            raise FogsimInputError(f"contact_sheet: titles={show(titles)}: expected one string per image")
        titles = list(titles)
        if len(titles) != len(images):
            raise FogsimInputError(f"contact_sheet: {len(titles)} titles for {len(images)} images; "
                                   "need one title per image")
        bad = [k for k, t in enumerate(titles) if not isinstance(t, str)]
        if bad:
            raise FogsimInputError(f"contact_sheet: title {bad[0]} is {show(titles[bad[0]])}; expected a string")
    ncols = min(int_scalar(ncols, "contact_sheet: ncols", lo=1), len(images))
    thumb_width = int_scalar(thumb_width, "contact_sheet: thumb_width", lo=1, hi=1 << 15)
    gap = int_scalar(gap, "contact_sheet: gap", lo=0, hi=1 << 12)
    arrays = [_tile(im, i) for i, im in enumerate(images)]
    h0, w0 = arrays[0].shape[:2]
    th = max(1, round(thumb_width * h0 / w0))
    if th > 1 << 15:
        raise FogsimInputError(f"contact_sheet: the first image ({w0}x{h0}) gives {thumb_width}x{th} "
                               "tiles; expected a height up to 32768 (a smaller thumb_width)")
    tiles = []
    wrapped = [_wrap(t, thumb_width - 8) for t in titles] if titles else []
    n_lines = max((len(w) for w in wrapped), default=1)  # one bar height for every tile
    for i, a in enumerate(arrays):
        a = cv2.resize(a, (thumb_width, th), interpolation=cv2.INTER_AREA)
        tiles.append(_label(a, wrapped[i], n_lines) if titles else a)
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
