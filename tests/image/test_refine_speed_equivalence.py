"""The sped-up guided filter and airlight estimator against frozen copies of the versions before
(tests/image/_frozen_refine_reference.py), bit for bit: every float64 of the filtered map, and the
airlight's value, row and column."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fogsim.errors import FogsimInputError
from fogsim.image import airlight as new_air
from fogsim.image.guided_filter import guided_filter
from tests.conftest import shared_path
from tests.image import _frozen_refine_reference as old

FRAME = "hamburg_000000_046078"


def assert_bits_equal(a: np.ndarray, b: np.ndarray) -> None:
    """Same shape, dtype and every bit (so -0.0 != 0.0 and NaN payloads count)."""
    a = np.asarray(a)
    b = np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype == np.float64
    if not np.array_equal(a.view(np.uint64), b.view(np.uint64)):
        d = np.flatnonzero(a.view(np.uint64).ravel() != b.view(np.uint64).ravel())
        raise AssertionError(f"{d.size} of {a.size} values differ, first at {np.unravel_index(d[0], a.shape)}: "
                             f"{a.ravel()[d[0]]!r} vs {b.ravel()[d[0]]!r}")


def both_gf(p, guide, **kw):
    return guided_filter(p, guide, **kw), old.guided_filter(p, guide, **kw)


def assert_same_airlight(img, fn="estimate_airlight_reference"):
    a = getattr(new_air, fn)(img)
    b = getattr(old, fn)(img)
    assert (a.row, a.col, a.method) == (b.row, b.col, b.method)
    assert_bits_equal(a.value, b.value)
    return a


# ---- the real frame ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def frame():
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_rgb

    root = shared_path("cityscapes", FRAME)
    rgb = read_rgb(root / f"{FRAME}_leftImg8bit.png")
    cam = read_camera_json(root / f"{FRAME}_camera.json")
    z = np.load(root / "reference" / f"{FRAME}_depth_stereoscopic_float64.npz")["depth_map"]
    return rgb, cam, z


@pytest.fixture(scope="module")
def t0(frame):
    from fogsim.camera.geometry import z_depth_to_distance
    from fogsim.physics.transmittance import transmittance

    _, cam, z = frame
    return transmittance(z_depth_to_distance(z, cam, "reference"), 0.01)


@pytest.mark.parametrize("kw", [{}, {"clip": False}, {"border": "shrink"}, {"radius": 7, "eps": 1e-2}])
def test_real_frame_guided_filter_bit_identical(frame, t0, kw):
    rgb = frame[0]
    assert_bits_equal(*both_gf(t0, rgb, **kw))


def test_real_frame_float_guide_and_per_channel(frame, t0):
    rgb = frame[0]
    guide = rgb.astype(np.float64) / 255.0
    assert_bits_equal(*both_gf(t0, guide))
    # the per-channel path of refine_transmittance: one filter per channel of a (H, W, 3) map
    t3 = t0[..., None] ** np.array([1.0, 0.93, 0.85])
    from fogsim.image.pipeline import refine_transmittance

    new = refine_transmittance(t3, rgb, "guided")
    ref = np.stack([old.guided_filter(t3[..., c], rgb) for c in range(3)], axis=-1)
    assert_bits_equal(new, ref)


def test_real_frame_fog_image_transmittance(frame):
    from fogsim.image.pipeline import FOGGY_CITYSCAPES, ImageGeometry, fog_image
    from fogsim.physics.fog import Fog

    rgb, cam, z = frame
    res = fog_image(rgb, ImageGeometry.from_depth(z, cam), Fog.from_beta(0.01), FOGGY_CITYSCAPES)
    assert_bits_equal(res.transmittance, old.guided_filter(res.transmittance_raw, rgb))


def test_real_frame_airlight_identical(frame):
    rgb = frame[0]
    est = assert_same_airlight(rgb)
    assert_same_airlight(np.ascontiguousarray(rgb[:, ::-1]))
    assert_same_airlight(np.ascontiguousarray(rgb[::-1]))
    assert_same_airlight(rgb, "estimate_airlight_dcp")
    assert_same_airlight(rgb.astype(np.float64) / 255.0)
    chw = np.ascontiguousarray(rgb.transpose(2, 0, 1))
    a = new_air.estimate_airlight_reference_chw(chw)
    assert (a.row, a.col) == (est.row, est.col)
    assert_bits_equal(a.value, est.value)
    np.testing.assert_array_equal(new_air.dark_channel(rgb), old.dark_channel(rgb))


# ---- generated inputs: guided filter ------------------------------------------------------------
def _map(rng, kind, h, w):
    if kind == "uniform":
        return rng.random((h, w))
    if kind == "constant":
        return np.full((h, w), rng.random())
    if kind == "binary":
        return (rng.random((h, w)) < 0.5).astype(np.float64)
    if kind == "tiny":
        return rng.random((h, w)) * 1e-300
    if kind == "huge":
        return (rng.random((h, w)) - 0.5) * 1e6
    if kind == "signed_zero":
        return np.where(rng.random((h, w)) < 0.5, -0.0, 0.0)
    return np.exp(-rng.random((h, w)) * rng.uniform(0.1, 50.0))  # "transmittance"


def _guide(rng, kind, h, w):
    if kind == "u8":
        return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    if kind == "u8_levels":
        return rng.choice(np.array([0, 1, 254, 255], np.uint8), (h, w, 3))
    if kind == "u8_constant":
        return np.full((h, w, 3), rng.integers(0, 256), np.uint8)
    if kind == "float":
        return rng.random((h, w, 3))
    return rng.random((h, w, 3)).astype(np.float32)  # "float32"


@settings(max_examples=300, deadline=None)
@given(h=st.integers(1, 48), w=st.integers(1, 48), radius=st.integers(1, 25),
       eps=st.sampled_from([1e-6, 1e-4, 1e-3, 0.01, 0.3, 2.0]),
       pkind=st.sampled_from(["uniform", "constant", "binary", "tiny", "huge", "signed_zero", "t"]),
       gkind=st.sampled_from(["u8", "u8_levels", "u8_constant", "float", "float32"]),
       border=st.sampled_from(["replicate", "replicate", "shrink"]), clip=st.booleans(),
       seed=st.integers(0, 2**32 - 1))
def test_generated_guided_filter_bit_identical(h, w, radius, eps, pkind, gkind, border, clip, seed):
    rng = np.random.default_rng(seed)
    p = _map(rng, pkind, h, w)
    g = _guide(rng, gkind, h, w)
    assert_bits_equal(*both_gf(p, g, radius=radius, eps=eps, border=border, clip=clip))


@pytest.mark.parametrize("shape", [(1, 1), (1, 300), (300, 1), (2, 700), (41, 41), (97, 515),
                                   (130, 1030)])
@pytest.mark.parametrize("radius", [1, 20])
def test_shapes_bit_identical(shape, radius):
    rng = np.random.default_rng(sum(shape) + radius)
    p = rng.random(shape)
    g = rng.integers(0, 256, shape + (3,), dtype=np.uint8)
    assert_bits_equal(*both_gf(p, g, radius=radius))
    assert_bits_equal(*both_gf(p, g.astype(np.float64) / 255.0, radius=radius, clip=False))


def test_every_u8_level_and_non_contiguous_inputs():
    rng = np.random.default_rng(5)
    g = rng.permutation(np.repeat(np.arange(256, dtype=np.uint8), 3 * 6)).reshape(48, 32, 3)
    p = rng.random((32, 48)).T  # F-ordered
    assert_bits_equal(*both_gf(p, g, radius=3))
    big = rng.integers(0, 256, (60, 90, 4), dtype=np.uint8)
    assert_bits_equal(*both_gf(rng.random((60, 90))[:, ::-1], big[:, :, 1:], radius=4))
    assert_bits_equal(*both_gf(rng.random((60, 90)).astype(np.float32), big[:, :, :3], radius=4))


def test_errors_unchanged():
    p = np.random.default_rng(0).random((20, 30))
    g = np.zeros((20, 30, 3), np.uint8)
    for bad in (np.nan, np.inf, -np.inf):
        q = p.copy()
        q[13, 29] = bad
        for fn in (guided_filter, old.guided_filter):
            with pytest.raises(FogsimInputError, match="NaN or inf"):
                fn(q, g)
            with pytest.raises(FogsimInputError, match="NaN or inf"):
                fn(q, g, border="bogus")
    for fn in (guided_filter, old.guided_filter):
        with pytest.raises(FogsimInputError, match="border"):
            fn(p, g, border="bogus")
    # a constant guide and a vanishing eps: the 3x3 determinant underflows to 0 in the frozen
    # version; eps is now bounded (fogsim.image.guided_filter.EPS_RANGE)
    with pytest.raises(ZeroDivisionError):
        old.guided_filter(p, g, eps=1e-200)
    with pytest.raises(FogsimInputError, match="^eps="):
        guided_filter(p, g, eps=1e-200)
    # empty maps: an empty result (the frozen version wrote out of bounds here: not compared)
    for shape in [(0, 5), (5, 0), (0, 0)]:
        a = guided_filter(np.zeros(shape), np.zeros(shape + (3,), np.uint8))
        assert a.shape == shape and a.dtype == np.float64


# ---- generated inputs: airlight -----------------------------------------------------------------
def _image(rng, kind, h, w):
    if kind == "random":
        return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    if kind == "constant":
        return np.full((h, w, 3), rng.integers(0, 256), np.uint8)
    if kind == "white":
        return np.full((h, w, 3), 255, np.uint8)
    if kind == "black":
        return np.zeros((h, w, 3), np.uint8)
    if kind == "levels":  # many ties at few values
        return rng.choice(np.array([0, 7, 200, 254, 255], np.uint8), (h, w, 3))
    if kind == "blocks":  # flat regions: ties across whole windows
        b = rng.integers(0, 256, (h // 7 + 1, w // 7 + 1, 3), dtype=np.uint8)
        return np.ascontiguousarray(np.repeat(np.repeat(b, 7, 0), 7, 1)[:h, :w])
    if kind == "bright_spot":
        img = rng.integers(0, 60, (h, w, 3), dtype=np.uint8)
        y, x = rng.integers(0, h), rng.integers(0, w)
        img[max(0, y - 9):y + 9, max(0, x - 9):x + 9] = 255
        return img
    grey = rng.integers(0, 256, (h, w, 1), dtype=np.uint8)  # "grey": R = G = B, equal grey values
    return np.ascontiguousarray(np.repeat(grey, 3, axis=2))


@settings(max_examples=300, deadline=None)
@given(h=st.integers(1, 70), w=st.integers(1, 70),
       kind=st.sampled_from(["random", "constant", "white", "black", "levels", "blocks",
                             "bright_spot", "grey"]),
       seed=st.integers(0, 2**32 - 1))
def test_generated_airlight_identical(h, w, kind, seed):
    img = _image(np.random.default_rng(seed), kind, h, w)
    assert_same_airlight(img)
    assert_same_airlight(img, "estimate_airlight_dcp")
    np.testing.assert_array_equal(new_air.dark_channel(img), old.dark_channel(img))
    a = new_air.estimate_airlight_reference_chw(np.ascontiguousarray(img.transpose(2, 0, 1)))
    b = old.estimate_airlight_reference(img)
    assert (a.row, a.col) == (b.row, b.col)
    assert_bits_equal(a.value, b.value)


@pytest.mark.parametrize("shape", [(1, 1), (1, 2000), (2000, 1), (3, 3), (14, 16), (15, 15),
                                   (16, 14), (1024, 2048), (257, 1031)])
@pytest.mark.parametrize("kind", ["random", "constant", "levels", "blocks", "grey"])
def test_airlight_shapes_identical(shape, kind):
    img = _image(np.random.default_rng(shape[0] * 7 + shape[1]), kind, *shape)
    assert_same_airlight(img)


@pytest.mark.parametrize("window", [1, 2, 3, 4, 15, 16, 31])
def test_airlight_windows_and_views(window):
    rng = np.random.default_rng(window)
    img = _image(rng, "blocks", 90, 130)
    a = new_air.estimate_airlight_reference(img, window)
    b = old.estimate_airlight_reference(img, window)
    assert (a.row, a.col) == (b.row, b.col)
    assert_bits_equal(a.value, b.value)
    np.testing.assert_array_equal(new_air.dark_channel(img, window), old.dark_channel(img, window))
    view = rng.integers(0, 256, (90, 130, 4), dtype=np.uint8)[:, :, :3]  # not contiguous
    assert_same_airlight(view)
    assert_same_airlight(view[::2, ::3])
