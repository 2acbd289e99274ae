"""Unusual but legal arrays in fogsim.image: huge float guides, empty images, big-endian
transmittance and disparity (layout audit, seventeenth session)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import fogsim.image as I
from tests.checks import refused


@pytest.mark.parametrize("scale", [1.0, 2.0 ** 70, 1e60, 1e200, 1e300])
def test_guided_filter_with_a_huge_float_guide(scale):
    # the replicate border's 3 x 3 cofactors overflowed from a guide scale of about 1e52: all NaN
    rng = np.random.default_rng(0)
    t, g = rng.random((30, 40)), rng.random((30, 40, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rep = I.guided_filter(t, g * scale, radius=2, clip=False)
        shr = I.guided_filter(t, g * scale, radius=2, border="shrink", clip=False)
    assert np.isfinite(rep).all()
    # the two borders agree away from the border (the shrink path never overflowed)
    assert np.abs(rep - shr)[5:-5, 5:-5].max() < 1e-12


def test_guided_filter_ordinary_guides_are_untouched_by_the_rescaling():
    # guides below 2^64 take the path as before, bit for bit: the scale-invariance identity
    # holds exactly only for the rescaled ones, so check the plain path against the shrink one
    rng = np.random.default_rng(1)
    t, g = rng.random((30, 40)), rng.random((30, 40, 3))
    a = I.guided_filter(t, g * 2.0 ** 60, radius=2, eps=1e-3, clip=False)
    b = I.guided_filter(t, g * 2.0 ** 60, radius=2, eps=1e-3, border="shrink", clip=False)
    assert np.abs(a - b)[5:-5, 5:-5].max() < 1e-12


def test_guided_filter_empty_images():
    for border in ("replicate", "shrink"):  # shrink raised OpenCV's "!_src.empty()"
        assert I.guided_filter(np.zeros((0, 5)), np.zeros((0, 5, 3)), border=border).shape == (0, 5)
    refused(I.guided_filter, np.zeros((0, 5)), np.zeros((0, 5, 3)), border="bogus",
            match="border='bogus'")


def test_compose_accepts_big_endian_transmittance_and_images():
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (6, 7, 3)).astype(np.uint8)
    t = rng.random((6, 7))
    t16 = (t * 65535).astype(np.uint16)
    for tt in (t, t16):
        ref = I.compose_fog(img, tt, 0.8)
        assert np.array_equal(I.compose_fog(img, tt.astype(tt.dtype.newbyteorder(">")), 0.8), ref)
    f = img / 255.0
    ref = I.compose_fog(f, t, 0.8, output="float")
    assert np.array_equal(I.compose_fog(f.astype(">f8"), t.astype(">f8"), 0.8, output="float"), ref)


def test_depth_completion_accepts_big_endian_disparity():
    from fogsim.camera import Intrinsics

    K = Intrinsics(fx=2262.52, fy=2265.3, cx=8.0, cy=6.0, baseline_m=0.209)
    raw = np.random.default_rng(3).integers(1, 30000, (12, 16)).astype(np.uint16)
    raw[0, :4] = 0
    ref = I.complete_depth_nearest(raw, K)
    got = I.complete_depth_nearest(raw.astype(">u2"), K)  # "expected raw uint16" before
    assert np.array_equal(got.depth_m, ref.depth_m) and np.isfinite(ref.depth_m).all()


@pytest.mark.parametrize("config", ["physical", "foggy_synscapes", "foggy_cityscapes"])
def test_fog_image_results_pickle(config):
    # the fused path's lazy maps were closures: returning a result from a process pool failed
    import copy
    import pickle

    img = np.random.default_rng(4).integers(0, 256, (24, 32, 3)).astype(np.uint8)
    d = np.full((24, 32), 30.0, np.float32)
    for get in (lambda r: pickle.loads(pickle.dumps(r)), copy.deepcopy):
        r = I.fog_image(img, distance_m=d, mor_m=100.0, config=config)
        g = get(r)
        assert np.array_equal(g.foggy, r.foggy) and np.array_equal(g.transmittance, r.transmittance)
        assert np.array_equal(g.distance_m, r.distance_m) and g.parameters() == r.parameters()
