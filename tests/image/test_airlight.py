"""Airlight: dark channel, the Foggy Cityscapes estimator, DCP.

The reference estimator: docs/reference_algorithms.md#atmospheric-light.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

import fogsim.image.airlight as airlight_mod
from fogsim.errors import FogsimInputError
from fogsim.image import (
    AirlightEstimate,
    dark_channel,
    estimate_airlight,
    estimate_airlight_dcp,
    estimate_airlight_reference,
)
from fogsim.image.airlight import parse_airlight
from fogsim.physics import MATLAB_RGB2GRAY_WEIGHTS


def _naive_dark(img, window):
    return ndimage.minimum_filter(img, size=(window, window, 1), mode="nearest").min(axis=2)


def _naive_reference(img, window=15):
    """docs/reference_algorithms.md#atmospheric-light spelled out: stable argsort of the negated,
    Fortran-ravelled dark channel."""
    h, w = img.shape[:2]
    k = (h * w) // 1000
    if k % 2 == 0:
        k += 1
    dark = _naive_dark(img, window).astype(np.float64)
    order = np.argsort(-dark.ravel(order="F"), kind="stable")[:k]
    rows, cols = order % h, order // h
    rgb = img[rows, cols].astype(np.float64) / (255.0 if img.dtype == np.uint8 else 1.0)
    g = rgb @ np.array(MATLAB_RGB2GRAY_WEIGHTS)
    j = int(np.flatnonzero(g == np.median(g))[0])
    return rgb[j], int(rows[j]), int(cols[j])


@pytest.mark.parametrize("window", [1, 3, 15])
@pytest.mark.parametrize("dtype", [np.uint8, np.float64, np.float32])
def test_dark_channel_is_minimum_filter(window, dtype):
    rng = np.random.default_rng(window)
    img8 = rng.integers(0, 256, (37, 29, 3), dtype=np.uint8)
    img = img8 if dtype == np.uint8 else (img8 / 255.0).astype(dtype)
    got = dark_channel(img, window)
    assert got.shape == (37, 29) and got.dtype == dtype
    np.testing.assert_array_equal(got, _naive_dark(img, window))


def test_dark_channel_errors():
    with pytest.raises(FogsimInputError, match="window"):
        dark_channel(np.zeros((4, 4, 3), np.uint8), 0)
    with pytest.raises(FogsimInputError, match=r"\(H, W, 3\)"):
        dark_channel(np.zeros((4, 4), np.uint8))
    with pytest.raises(FogsimInputError, match="int32"):
        dark_channel(np.zeros((4, 4, 3), np.int32))
    with pytest.raises(FogsimInputError, match="outside"):
        dark_channel(np.full((4, 4, 3), 2.0))
    with pytest.raises(FogsimInputError, match="NaN"):
        dark_channel(np.full((4, 4, 3), np.nan))


@pytest.mark.parametrize("shape, k_ref, k_dcp", [
    ((720, 1440), 1037, 1036), ((1024, 2048), 2097, 2097), ((10, 12), 1, 1), ((1, 1), 1, 1),
    ((40, 50), 3, 2), ((50, 60), 3, 3),
])
def test_candidate_counts(monkeypatch, shape, k_ref, k_dcp):
    seen = []
    orig = airlight_mod._top_k_stable_colmajor

    def spy(dark, k):
        seen.append(k)
        out = orig(dark, k)
        assert out.size == min(k, dark.size)
        return out

    monkeypatch.setattr(airlight_mod, "_top_k_stable_colmajor", spy)
    img = np.zeros(shape + (3,), np.uint8)
    img[::7, ::5] = 200
    estimate_airlight_reference(img.astype(np.float64) / 255.0)  # the generic (float) path
    estimate_airlight_dcp(img)
    assert seen == [k_ref, k_dcp]


@pytest.mark.parametrize("seed", range(6))
def test_uint8_kernel_equals_generic_path(seed):
    """The fused uint8 kernel (counting sort) picks the same pixel as the generic stable sort,
    on images full of ties, in HWC and CHW layouts."""
    from fogsim.image.airlight import estimate_airlight_reference_chw

    rng = np.random.default_rng(seed)
    h, w = rng.integers(20, 90, 2)
    img = (rng.integers(0, 6, (h, w, 3)) * 40 + rng.integers(0, 2, (h, w, 3))).astype(np.uint8)
    img[: h // 4] = 240  # a saturated 'sky' band: thousands of equal dark values
    a = estimate_airlight_reference(img)
    b = estimate_airlight_reference(img.astype(np.float64) / 255.0)
    c = estimate_airlight_reference_chw(np.ascontiguousarray(img.transpose(2, 0, 1)))
    assert (a.row, a.col) == (b.row, b.col) == (c.row, c.col)
    assert np.array_equal(a.value, b.value) and np.array_equal(a.value, c.value)


def _two_bright(h=10, w=10):
    # dark channel 200 (window 1) at (0, 5) and (5, 0): row-major order sees (0, 5) first,
    # column-major order sees (5, 0) first
    img = np.zeros((h, w, 3), np.uint8)
    img[0, 5] = (255, 255, 200)
    img[5, 0] = (200, 255, 255)
    return img


def test_colmajor_tie_breaking_k1():
    img = _two_bright()
    est = estimate_airlight_reference(img, window=1)
    assert (est.row, est.col) == (5, 0)
    np.testing.assert_array_equal(est.value, np.array([200, 255, 255]) / 255.0)
    assert est.method == "reference"
    assert est.linear_index(10) == 0 * 10 + 5 + 1  # 1-based column-major
    # row-major would have chosen the other pixel
    rm = np.argsort(-_naive_dark(img, 1).astype(float).ravel(), kind="stable")[0]
    assert divmod(int(rm), 10) == (0, 5)
    # float input: same choice
    est_f = estimate_airlight_reference(img / 255.0, window=1)
    assert (est_f.row, est_f.col) == (5, 0)


def test_colmajor_tie_breaking_window15():
    # two bright 15x15 blocks with the same dark value; the one in the earlier column wins
    img = np.zeros((40, 45, 3), np.uint8)  # N = 1800 -> k = 1
    img[0:15, 25:40] = (250, 240, 230)  # top, later columns (row-major first)
    img[22:37, 2:17] = (230, 240, 250)  # bottom, earlier columns
    est = estimate_airlight_reference(img)
    assert est.col < 17 and est.row >= 22
    np.testing.assert_array_equal(est.value, np.array([230, 240, 250]) / 255.0)


def test_median_rule_and_dcp():
    # k = 5 (N = 5000); five candidates with distinct dark values (window 1) so the sort order
    # is fixed: dark 254 > 253 > 252 > 251 > 250. Their greys: 0.9, 0.5, 0.7, 0.7(same RGB), 0.6
    h, w = 50, 100
    img = np.zeros((h, w, 3), np.uint8)
    grey_levels = {}

    def put(r, c, dark, bright):
        img[r, c] = (dark, bright, bright)

    put(40, 90, 254, 255)   # 1st: brightest grey
    put(3, 1, 253, 253)     # 2nd: darkest grey
    put(30, 60, 252, 254)   # 3rd
    put(0, 2, 251, 254)     # 4th: grey below the 3rd (lower red)
    put(20, 10, 250, 253)   # 5th
    grey = lambda r, c: float(img[r, c] / 255.0 @ np.array(MATLAB_RGB2GRAY_WEIGHTS))  # noqa: E731
    gs = [grey(40, 90), grey(3, 1), grey(30, 60), grey(0, 2), grey(20, 10)]
    med = sorted(gs)[2]
    want = [(40, 90), (3, 1), (30, 60), (0, 2), (20, 10)][gs.index(med)]
    est = estimate_airlight_reference(img, window=1)
    assert (est.row, est.col) == want
    v, r, c = _naive_reference(img, window=1)
    assert (r, c) == want
    np.testing.assert_array_equal(est.value, v)
    dcp = estimate_airlight_dcp(img, window=1)
    assert (dcp.row, dcp.col) == (40, 90) and dcp.method == "dcp"


def test_median_rule_first_of_equal_greys():
    # k = 3 (N = 3000). A: grey 1, dark 255. B and D: the same RGB (grey g, dark 200), D earlier in
    # column-major order. C: dark 199, not a candidate. Candidates A, D, B; greys 1, g, g; the
    # median is g and the first candidate with it is D (row-major order would give B).
    h, w = 50, 60
    img = np.zeros((h, w, 3), np.uint8)
    img[10, 50] = (255, 255, 255)  # A
    img[2, 40] = (200, 220, 240)   # B (row 2: row-major first)
    img[5, 3] = (199, 221, 240)    # C
    img[6, 3] = (200, 220, 240)    # D
    est = estimate_airlight_reference(img, window=1)
    assert (est.row, est.col) == (6, 3)
    _, r, c = _naive_reference(img, window=1)
    assert (r, c) == (6, 3)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("window", [1, 15])
def test_reference_matches_naive_on_random_images_with_ties(seed, window):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(40, 90)), int(rng.integers(40, 90))
    # few distinct values -> many ties in the dark channel and in the greys
    img = (rng.integers(0, 4, (h, w, 3)) * 85).astype(np.uint8)
    est = estimate_airlight_reference(img, window=window)
    v, r, c = _naive_reference(img, window=window)
    assert (est.row, est.col) == (r, c)
    np.testing.assert_array_equal(est.value, v)
    estf = estimate_airlight_reference(img / 255.0, window=window)
    assert (estf.row, estf.col) == (r, c)


def test_dcp_takes_max_grey_among_candidates():
    rng = np.random.default_rng(11)
    img = rng.integers(0, 256, (60, 70, 3), dtype=np.uint8)
    est = estimate_airlight_dcp(img)
    k = max(1, img.shape[0] * img.shape[1] // 1000)
    dark = _naive_dark(img, 15).astype(float)
    order = np.argsort(-dark.ravel(order="F"), kind="stable")[:k]
    rows, cols = order % 60, order // 60
    g = (img[rows, cols] / 255.0) @ np.array(MATLAB_RGB2GRAY_WEIGHTS)
    j = int(np.argmax(g))
    assert (est.row, est.col) == (rows[j], cols[j])
    np.testing.assert_array_equal(est.value, img[rows[j], cols[j]] / 255.0)


@pytest.mark.parametrize("text, want", [
    ("1,1,1", [1, 1, 1]), (" 0.5, 0.25 ,0", [0.5, 0.25, 0]), ("0.8", [0.8] * 3),
    (0.3, [0.3] * 3), (1, [1, 1, 1]), ([0.1, 0.2, 0.3], [0.1, 0.2, 0.3]),
    (np.array([0.9]), [0.9] * 3),
])
def test_parse_airlight_ok(text, want):
    got = parse_airlight(text)
    assert got.shape == (3,) and got.dtype == np.float64
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("bad", ["1.5", "1,1,1.01", 255, -0.1, "0.1,0.2", [0.1, 0.2, 0.3, 0.4],
                                 "abc", "nan", "", [0.1, float("nan"), 0.3]])
def test_parse_airlight_refuses(bad):
    with pytest.raises(FogsimInputError, match="^myair"):
        parse_airlight(bad, name="myair")


def test_estimate_airlight_dispatch():
    img = _two_bright(40, 40)
    ref = estimate_airlight_reference(img)
    for m in ("reference", "auto", "rf"):
        e = estimate_airlight(img, m)
        assert e.method == "reference" and (e.row, e.col) == (ref.row, ref.col)
    assert estimate_airlight(img, "dcp").method == "dcp"
    given = estimate_airlight(img, "0.5,0.6,0.7")
    assert given.method == "given" and (given.row, given.col) == (-1, -1)
    np.testing.assert_array_equal(given.value, [0.5, 0.6, 0.7])
    pre = AirlightEstimate(value=np.ones(3), row=1, col=2, method="reference")
    assert estimate_airlight(img, pre) is pre
    with pytest.raises(FogsimInputError):
        estimate_airlight(img, "brightest")
