"""Property tests (hypothesis) of transmittance, composition and the fog_image pipeline."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fogsim.image import compose_fog, fog_image, to_uint8
from fogsim.physics import Fog, linear_to_srgb, srgb_to_linear, transmittance

SETTINGS = settings(max_examples=40, deadline=None)
MODES = ("reference", "physical")

unit = st.floats(0.0, 1.0, allow_nan=False)
distance = st.one_of(st.floats(0.0, 1e5, allow_nan=False), st.just(np.inf))
beta = st.floats(0.0, 5.0, allow_nan=False)


@st.composite
def scene(draw, max_side=6, t_channels=None):
    h = draw(st.integers(1, max_side))
    w = draw(st.integers(1, max_side))
    img = draw(hnp.arrays(np.uint8, (h, w, 3)))
    c = draw(st.sampled_from([1, 3])) if t_channels is None else t_channels
    tshape = (h, w) if c == 1 else (h, w, 3)
    t = draw(hnp.arrays(np.float64, tshape, elements=unit))
    L = np.array(draw(st.lists(unit, min_size=3, max_size=3)))
    return img, t, L


# -- transmittance -------------------------------------------------------------------------------

@SETTINGS
@given(d1=distance, d2=distance, b1=beta, b2=beta)
def test_transmittance_bounded_and_monotone(d1, d2, b1, b2):
    d_lo, d_hi = sorted((d1, d2))
    b_lo, b_hi = sorted((b1, b2))
    for d in (d_lo, d_hi):
        for b in (b_lo, b_hi):
            t = float(transmittance(d, b))
            assert 0.0 <= t <= 1.0
    assert transmittance(d_lo, b_hi) >= transmittance(d_hi, b_hi)  # in distance
    assert transmittance(d_hi, b_lo) >= transmittance(d_hi, b_hi)  # in beta
    assert transmittance(d_lo, 0.0) == 1.0 and transmittance(0.0, b_hi) == 1.0


@SETTINGS
@given(d=hnp.arrays(np.float64, st.tuples(st.integers(1, 5), st.integers(1, 5)), elements=distance),
       s=st.lists(beta, min_size=3, max_size=3))
def test_transmittance_per_channel_matches_scalar(d, s):
    t = transmittance(d, np.array(s))
    assert t.shape == d.shape + (3,)
    assert np.all((t >= 0) & (t <= 1))
    for c in range(3):
        np.testing.assert_array_equal(t[..., c], transmittance(d, s[c]))


# -- beta 0 is the identity ---------------------------------------------------------------------

@SETTINGS
@given(sc=scene(), mode=st.sampled_from(MODES))
def test_unit_transmittance_is_identity(sc, mode):
    img, t, L = sc
    ones = transmittance(np.zeros(img.shape[:2]), 0.0)
    ones = ones if t.ndim == 2 else np.repeat(ones[..., None], 3, axis=2)
    np.testing.assert_array_equal(compose_fog(img, ones, L, mode=mode), img)  # uint8 (numba)
    f = compose_fog(img, ones, L, mode=mode, output="float")  # float path
    np.testing.assert_array_equal(to_uint8(f), img)
    if mode == "reference":
        np.testing.assert_array_equal(f, img / 255.0)
    np.testing.assert_array_equal(compose_fog(img / 255.0, ones, L, mode=mode), img)
    np.testing.assert_array_equal(compose_fog(img, np.full(img.shape[:2], 255, np.uint8), L,
                                              mode=mode), img)


@SETTINGS
@given(sc=scene(), mode=st.sampled_from(MODES), d=distance)
def test_clear_fog_image_is_identity(sc, mode, d):
    img, _, L = sc
    dist = np.full(img.shape[:2], d)
    res = fog_image(img, distance_m=dist, fog=Fog.clear(), mode=mode, airlight=L)
    np.testing.assert_array_equal(res.foggy, img)
    np.testing.assert_array_equal(res.transmittance, 1.0)


# -- infinite distance is the airlight ----------------------------------------------------------

@SETTINGS
@given(sc=scene(), b=st.floats(1e-4, 1.0), codes=hnp.arrays(np.uint8, 3))
def test_infinite_distance_gives_airlight(sc, b, codes):
    img, _, L = sc
    dist = np.full(img.shape[:2], np.inf)
    # reference mode: any airlight in [0, 1]; the guided filter (its default) keeps t = 0
    res = fog_image(img, distance_m=dist, beta=b, mode="reference", airlight=L)
    np.testing.assert_array_equal(res.transmittance, 0.0)
    np.testing.assert_array_equal(res.foggy, np.broadcast_to(to_uint8(L), img.shape))
    # linear mode: an airlight on 8-bit codes decodes and re-encodes to itself
    Lc = codes / 255.0
    for refine in ("none", "guided"):
        res = fog_image(img, distance_m=dist, beta=b, mode="physical", airlight=Lc, refine=refine)
        np.testing.assert_array_equal(res.foggy, np.broadcast_to(codes, img.shape))


# -- linear and reference agree where they must ---------------------------------------------------

@SETTINGS
@given(sc=scene(), codes=hnp.arrays(np.uint8, 3))
def test_modes_agree_at_t0_and_t1(sc, codes):
    img, t, _ = sc
    L = codes / 255.0
    for tv in (0.0, 1.0):
        tt = np.full_like(t, tv)
        ref = compose_fog(img, tt, L, mode="reference")
        lin = compose_fog(img, tt, L, mode="physical")
        np.testing.assert_array_equal(ref, lin)
        np.testing.assert_array_equal(ref, img if tv == 1.0 else np.broadcast_to(codes, img.shape))


@SETTINGS
@given(sc=scene(), white_img=hnp.arrays(np.bool_, st.tuples(st.integers(1, 6), st.integers(1, 6))),
       white_fog=st.booleans())
def test_modes_agree_on_black_and_white(sc, white_img, white_fog):
    _, t, _ = sc
    img = np.where(white_img[..., None], 255, 0).astype(np.uint8).repeat(3, axis=2)
    t = np.resize(t, img.shape[:2] + t.shape[2:])
    L = np.full(3, 1.0 if white_fog else 0.0)
    ref = compose_fog(img, t, L, mode="reference")
    lin = compose_fog(img, t, L, mode="physical")
    same = white_img == white_fog  # scene point has the fog's colour: I = R = L in both modes
    np.testing.assert_array_equal(ref[same], img[same])
    np.testing.assert_array_equal(lin[same], img[same])
    # elsewhere the modes differ only by the sRGB curve: lin = encode(ref's linear mix)
    tt = t if t.ndim == 3 else t[..., None]
    mix = np.broadcast_to(tt * (img / 255.0) + (1 - tt) * L, img.shape)
    np.testing.assert_array_equal(ref, to_uint8(mix))
    np.testing.assert_array_equal(lin, to_uint8(linear_to_srgb(mix)))


# -- numba uint8 paths == float paths + to_uint8 -----------------------------------------------

@settings(max_examples=80, deadline=None)
@given(sc=scene(max_side=8), mode=st.sampled_from(MODES))
def test_uint8_path_equals_float_path(sc, mode):
    img, t, L = sc
    fast = compose_fog(img, t, L, mode=mode)
    enc = compose_fog(img, t, L, mode=mode, output="float")
    slow = to_uint8(enc)
    assert fast.dtype == np.uint8 and fast.shape == img.shape
    # The uint8 path picks the code of the composed value exactly (in linear light: against the
    # code boundaries decoded to linear); the float path encodes first and rounds afterwards, so
    # the two may differ by one code where the value sits on a boundary to within rounding
    # (hypothesis found t = 1.6e-16 with L = 0.5: 127 exactly, 128 after encoding).
    x = enc * 255.0
    tie = np.abs(x - np.floor(x) - 0.5) < 1e-9
    diff = fast.astype(int) - slow.astype(int)
    assert np.all(diff[~tie] == 0) and np.all(np.abs(diff[tie]) <= 1)
    np.testing.assert_array_equal(compose_fog(img / 255.0, t, L, mode=mode), slow)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("tch", [1, 3])
def test_uint8_path_equals_float_path_larger_random(mode, tch):
    rng = np.random.default_rng(42 + tch)
    img = rng.integers(0, 256, (64, 80, 3), dtype=np.uint8)
    t = rng.random((64, 80) if tch == 1 else (64, 80, 3))
    for L in (rng.random(3), np.ones(3), np.zeros(3)):
        fast = compose_fog(img, t, L, mode=mode)
        slow = to_uint8(compose_fog(img, t, L, mode=mode, output="float"))
        np.testing.assert_array_equal(fast, slow)
    t8 = rng.integers(0, 256, t.shape, dtype=np.uint8)  # transmittance PNG values
    np.testing.assert_array_equal(compose_fog(img, t8, L, mode=mode),
                                  to_uint8(compose_fog(img, t8 / 255.0, L, mode=mode, output="float")))


@pytest.mark.parametrize("delta", [-1e-6, -1e-9, 1e-9, 1e-6])
def test_linear_uint8_path_near_every_code_boundary(delta):
    # t = 0: the composed linear value is decode(L) for L just below/above each half-code
    k = np.arange(255)
    L = (k + 0.5) / 255.0 + delta
    img = np.zeros((1, 255, 3), np.uint8)
    t = np.zeros((1, 255))
    out = np.stack([compose_fog(img[:, i:i + 1], t[:, i:i + 1], np.full(3, L[i]), mode="physical")
                    for i in range(255)], axis=1)[0, :, 0, 0]
    want = k + (1 if delta > 0 else 0)
    np.testing.assert_array_equal(out, want)
    np.testing.assert_array_equal(to_uint8(linear_to_srgb(srgb_to_linear(L))), want)


# -- more fog never moves a pixel away from the airlight ----------------------------------------

@SETTINGS
@given(sc=scene(), mode=st.sampled_from(MODES), codes=hnp.arrays(np.uint8, 3),
       b1=st.floats(0.0, 0.2), b2=st.floats(0.0, 0.2),
       d=st.data())
def test_more_fog_is_closer_to_airlight(sc, mode, codes, b1, b2, d):
    img, _, _ = sc
    dist = d.draw(hnp.arrays(np.float64, img.shape[:2], elements=distance))
    lo, hi = sorted((b1, b2))
    L = codes / 255.0
    kw = dict(distance_m=dist, mode=mode, airlight=L, refine="none")
    f_lo = fog_image(img, fog=Fog(sigma_t_per_m=lo), **kw).foggy.astype(int)
    f_hi = fog_image(img, fog=Fog(sigma_t_per_m=hi), **kw).foggy.astype(int)
    a = codes.astype(int)
    assert np.all(np.abs(f_hi - a) <= np.abs(f_lo - a))
    # and the pixel moves toward the airlight, never across it
    assert np.all((f_hi - a) * (f_lo - a) >= 0)


@pytest.mark.parametrize("mode", MODES)
def test_exact_half_codes_round_up(mode):
    # round half away from zero (MATLAB), not numpy's half-to-even
    # (docs/reference_algorithms.md#reference-conventions)
    k = np.arange(255)
    x = (k + 0.5) / 255.0
    assert np.all(x * 255.0 == k + 0.5)
    np.testing.assert_array_equal(to_uint8(x), k + 1)
    img = np.zeros((1, 1, 3), np.uint8)
    t0 = np.zeros((1, 1))
    out = [int(compose_fog(img, t0, np.full(3, v), mode=mode)[0, 0, 0]) for v in x]
    np.testing.assert_array_equal(out, k + 1)
    if mode == "reference":  # t R + (1 - t) L with odd codes R = 2j + 1, t = 1/2, L = 0: halves
        j = np.arange(128)
        img2 = np.repeat((2 * j + 1).astype(np.uint8)[None, :, None], 3, axis=2)
        got = compose_fog(img2, np.full((1, 128), 0.5), np.zeros(3), mode=mode)[0, :, 0]
        np.testing.assert_array_equal(got, j + 1)
