"""Big-endian images in fogsim.metrics and fogsim.estimate (layout audit, seventeenth session):
'>u2' was refused as "not uint16" (``np.dtype('>u2') == np.uint16`` is False)."""

from __future__ import annotations

import numpy as np

import fogsim.estimate as E
from fogsim.metrics import ciede2000, psnr, ssim


def _pair():
    a = (np.arange(64 * 64 * 3).reshape(64, 64, 3) % 65535).astype(np.uint16)
    b = a.copy()
    b[0, 0, 0] += 100
    return a, b


def test_image_metrics_take_big_endian_uint16():
    a, b = _pair()
    for fn in (psnr, ssim):
        ref = fn(a, b)
        assert fn(a.astype(">u2"), b.astype(">u2")) == ref
        assert fn(a, b.astype(">u2")) == ref  # "give both images at the same bit depth" before
    ref = ciede2000(a, b)
    got = ciede2000(a.astype(">u2"), b.astype(">u2"))
    assert np.array_equal(np.asarray(got), np.asarray(ref))


def test_fade_takes_big_endian_uint16():
    img = np.random.default_rng(0).integers(0, 256, (64, 96, 3)).astype(np.uint8)
    u16 = img.astype(np.uint16) * 257
    assert E.fade_density(u16.astype(">u2")) == E.fade_density(u16)
