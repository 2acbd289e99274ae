"""Colour guided filter against slow, obviously-correct numpy implementations."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.image import guided_filter


def _naive_replicate(p, I, r, eps):
    """He et al. eqs. 19-21 with full-window means over a replicate-padded image."""
    H, W = p.shape
    pp = np.pad(p, r, mode="edge")
    Ip = np.pad(I, ((r, r), (r, r), (0, 0)), mode="edge")
    n = (2 * r + 1) ** 2
    a = np.empty((H, W, 3))
    b = np.empty((H, W))
    for y in range(H):
        for x in range(W):
            wI = Ip[y:y + 2 * r + 1, x:x + 2 * r + 1].reshape(-1, 3)
            wp = pp[y:y + 2 * r + 1, x:x + 2 * r + 1].reshape(-1)
            assert wp.size == n
            mu = wI.mean(axis=0)
            mp = wp.mean()
            cov = (wI * wp[:, None]).mean(axis=0) - mu * mp
            sigma = (wI.T @ wI) / n - np.outer(mu, mu)
            a[y, x] = np.linalg.solve(sigma + eps * np.eye(3), cov)
            b[y, x] = mp - a[y, x] @ mu
    ap = np.pad(a, ((r, r), (r, r), (0, 0)), mode="edge")
    bp = np.pad(b, r, mode="edge")
    q = np.empty((H, W))
    for y in range(H):
        for x in range(W):
            ma = ap[y:y + 2 * r + 1, x:x + 2 * r + 1].reshape(-1, 3).mean(axis=0)
            mb = bp[y:y + 2 * r + 1, x:x + 2 * r + 1].mean()
            q[y, x] = ma @ I[y, x] + mb
    return q


def _naive_shrink(p, I, r, eps):
    """Same, but every mean is over the in-image pixels of the window only."""
    H, W = p.shape

    def win(y, x):
        return slice(max(0, y - r), min(H, y + r + 1)), slice(max(0, x - r), min(W, x + r + 1))

    a = np.empty((H, W, 3))
    b = np.empty((H, W))
    for y in range(H):
        for x in range(W):
            sy, sx = win(y, x)
            wI = I[sy, sx].reshape(-1, 3)
            wp = p[sy, sx].reshape(-1)
            n = wp.size
            mu = wI.mean(axis=0)
            mp = wp.mean()
            cov = (wI * wp[:, None]).mean(axis=0) - mu * mp
            sigma = (wI.T @ wI) / n - np.outer(mu, mu)
            a[y, x] = np.linalg.solve(sigma + eps * np.eye(3), cov)
            b[y, x] = mp - a[y, x] @ mu
    q = np.empty((H, W))
    for y in range(H):
        for x in range(W):
            sy, sx = win(y, x)
            q[y, x] = a[sy, sx].reshape(-1, 3).mean(axis=0) @ I[y, x] + b[sy, sx].mean()
    return q


def _data(seed, h=23, w=31):
    rng = np.random.default_rng(seed)
    I = rng.random((h, w, 3))
    # a smooth-ish map with edges, within [0, 1]
    yy, xx = np.mgrid[0:h, 0:w]
    p = np.clip(0.5 + 0.4 * np.sin(xx / 4.0) * np.cos(yy / 5.0) + 0.1 * rng.standard_normal((h, w)),
                0, 1)
    return p, I


@pytest.mark.parametrize("seed, r, eps", [(0, 3, 1e-3), (1, 3, 1e-2), (2, 1, 1e-4)])
def test_replicate_matches_naive(seed, r, eps):
    p, I = _data(seed)
    got = guided_filter(p, I, radius=r, eps=eps, border="replicate", clip=False)
    want = _naive_replicate(p, I, r, eps)
    np.testing.assert_allclose(got, want, atol=1e-10, rtol=0)
    clipped = guided_filter(p, I, radius=r, eps=eps, border="replicate")
    np.testing.assert_allclose(clipped, np.clip(want, 0, 1), atol=1e-10, rtol=0)


def test_replicate_radius_larger_than_image():
    p, I = _data(3, h=5, w=7)
    got = guided_filter(p, I, radius=6, eps=1e-3, clip=False)
    np.testing.assert_allclose(got, _naive_replicate(p, I, 6, 1e-3), atol=1e-10, rtol=0)


@pytest.mark.parametrize("seed, r", [(4, 3), (5, 2)])
def test_shrink_matches_naive(seed, r):
    p, I = _data(seed)
    got = guided_filter(p, I, radius=r, eps=1e-3, border="shrink", clip=False)
    np.testing.assert_allclose(got, _naive_shrink(p, I, r, 1e-3), atol=1e-10, rtol=0)


def test_shrink_and_replicate_differ_only_near_border():
    p, I = _data(6)
    a = guided_filter(p, I, radius=3, border="replicate", clip=False)
    b = guided_filter(p, I, radius=3, border="shrink", clip=False)
    # the a,b means reach 2r from the border
    np.testing.assert_allclose(a[6:-6, 6:-6], b[6:-6, 6:-6], atol=1e-10)
    assert np.abs(a - b).max() > 1e-6


def test_uint8_guide_is_scaled():
    p, I = _data(7)
    g8 = np.floor(I * 255).astype(np.uint8)
    np.testing.assert_allclose(guided_filter(p, g8, radius=3, clip=False),
                               guided_filter(p, g8 / 255.0, radius=3, clip=False), atol=1e-12)


@pytest.mark.parametrize("border", ["replicate", "shrink"])
@pytest.mark.parametrize("c", [0.0, 0.37, 1.0])
def test_constant_input_stays_constant(border, c):
    _, I = _data(8)
    q = guided_filter(np.full((23, 31), c), I, radius=3, border=border)
    np.testing.assert_allclose(q, c, atol=1e-12)


@pytest.mark.parametrize("border", ["replicate", "shrink"])
def test_output_clipped(border):
    rng = np.random.default_rng(9)
    I = rng.random((20, 20, 3))
    p = (I[..., 0] > 0.5).astype(float)  # a threshold of the guide: the linear model overshoots
    raw = guided_filter(p, I, radius=2, eps=1e-4, border=border, clip=False)
    assert raw.min() < 0 or raw.max() > 1  # the test is meaningful
    q = guided_filter(p, I, radius=2, eps=1e-4, border=border)
    assert q.min() >= 0.0 and q.max() <= 1.0
    np.testing.assert_array_equal(q, np.clip(raw, 0, 1))


def test_errors():
    I = np.zeros((4, 5, 3))
    p = np.zeros((4, 5))
    with pytest.raises(FogsimInputError, match=r"\(H, W\)"):
        guided_filter(np.zeros((4, 5, 1)), I)
    with pytest.raises(FogsimInputError, match="guide"):
        guided_filter(p, np.zeros((4, 5)))
    with pytest.raises(FogsimInputError, match="guide"):
        guided_filter(p, np.zeros((5, 4, 3)))
    with pytest.raises(FogsimInputError, match="radius"):
        guided_filter(p, I, radius=0)
    for eps in (0.0, -1e-3, float("nan")):
        with pytest.raises(FogsimInputError, match="eps"):
            guided_filter(p, I, eps=eps)
    with pytest.raises(FogsimInputError, match="border"):
        guided_filter(p, I, radius=1, border="reflect")
    bad = p.copy()
    bad[0, 0] = np.nan
    with pytest.raises(FogsimInputError, match="NaN"):
        guided_filter(bad, I, radius=1)
