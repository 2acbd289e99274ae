"""Reading and writing images (PNG, JPEG, ...) with OpenCV; RGB order in fogsim, atomic writes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.io.atomic import atomic_path


def _cv2():
    import cv2

    return cv2


def _existing(path: str | os.PathLike[str], what: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise FogsimInputError(f"{p}: {what} file not found")
    if not p.is_file():
        raise FogsimInputError(f"{p}: expected a {what} file, found a directory")
    return p


def read_image_raw(path: str | os.PathLike[str], what: str = "image") -> np.ndarray:
    """Read an image file unchanged (any bit depth); colour images are returned in RGB order."""
    p = _existing(path, what)
    cv2 = _cv2()
    data = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise FogsimInputError(f"{p}: cannot decode {what} (corrupt or unsupported format)")
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = img[..., :3]
        img = np.ascontiguousarray(img[..., ::-1])
    return img


def read_rgb(path: str | os.PathLike[str], what: str = "image") -> np.ndarray:
    """Read an 8-bit RGB image (H, W, 3) uint8 (grey images are expanded to 3 channels)."""
    img = read_image_raw(path, what)
    if img.dtype != np.uint8:
        raise FogsimInputError(f"{path}: expected an 8-bit {what}, got {img.dtype}")
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    return img


def write_image(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write an (H, W) or (H, W, 3) uint8/uint16 image atomically (format from the suffix)."""
    cv2 = _cv2()
    a = np.asarray(image)
    if a.dtype not in (np.uint8, np.uint16):
        raise FogsimInputError(f"{path}: can only write uint8 or uint16 images, got {a.dtype}")
    if a.ndim == 3:
        a = a[..., ::-1]
    ext = Path(path).suffix or ".png"
    try:
        ok, buf = cv2.imencode(ext, np.ascontiguousarray(a))
    except cv2.error:  # no encoder for this suffix
        ok = False
    if not ok:
        raise FogsimInputError(f"{path}: cannot encode an image with suffix {ext!r}")
    with atomic_path(path) as tmp:
        buf.tofile(tmp)
    return Path(path)


def write_npy(path: str | os.PathLike[str], array: np.ndarray) -> Path:
    """Write a .npy file atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, np.asarray(array))
    return Path(path)
