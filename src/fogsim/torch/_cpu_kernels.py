"""CPU kernels of the torch fast path (:class:`fogsim.torch.FogTransform` on CPU tensors).

Channel-first uint8 fog from a (H, W) ray distance in one pass: t = exp(-beta d) and the
composition I = t R + (1 - t) L (``docs/physics.md#atmospheric-scattering-model-koschmieder``) without materialising t, releasing the GIL
so the images of a batch run on parallel threads. This is the torch path's twin of the image
plan's fused kernel (:mod:`fogsim.image._fused`); ``tests/torch`` check it against
:func:`fogsim.image.fog_image` pixel for pixel. Imports numpy and numba only.
"""

from __future__ import annotations

import numba
import numpy as np

from fogsim.image.compose import _BOUNDS, _LUT, _START, _UNIT, _round_u8, normalize_mode
from fogsim.physics.color import srgb_to_linear


@numba.njit(cache=True, nogil=True, inline="always")
def _t_rows(dist, y, beta3, grey, trow, stats):  # pragma: no cover - numba
    """t = exp(-beta_c d) of image row y into trow (1 or 3, W): one exp per pixel for grey fog.
    Also accumulates stats = (NaN count, min, largest finite value) of the distances."""
    W = dist.shape[1]
    for x in range(W):
        d = np.float64(dist[y, x])
        if d != d:
            stats[0] += 1.0
        else:
            if d < stats[1]:
                stats[1] = d
            if d > stats[2] and d != np.inf:
                stats[2] = d
    for c in range(1 if grey else 3):
        b = beta3[c]
        if b == 0.0:
            for x in range(W):
                trow[c, x] = 1.0
        else:
            for x in range(W):
                trow[c, x] = np.exp(-b * np.float64(dist[y, x]))


@numba.njit(cache=True, nogil=True)
def _fog_reference_u8_chw_dist(img, dist, beta3, L, unit):  # pragma: no cover - numba
    H, W = img.shape[1], img.shape[2]
    out = np.empty((3, H, W), np.uint8)
    grey = beta3[0] == beta3[1] and beta3[1] == beta3[2]
    trow = np.empty((3, W))
    stats = np.array([0.0, np.inf, -np.inf])
    for y in range(H):
        _t_rows(dist, y, beta3, grey, trow, stats)
        for c in range(3):
            tc = 0 if grey else c
            Lc = L[c]
            for x in range(W):
                t = trow[tc, x]
                out[c, y, x] = _round_u8(t * unit[img[c, y, x]] + (1.0 - t) * Lc)
    return out, stats


@numba.njit(cache=True, nogil=True)
def _fog_linear_u8_chw_dist(img, dist, beta3, L_lin, lut, bounds, start):  # pragma: no cover
    H, W = img.shape[1], img.shape[2]
    out = np.empty((3, H, W), np.uint8)
    n = start.shape[0] - 1
    grey = beta3[0] == beta3[1] and beta3[1] == beta3[2]
    trow = np.empty((3, W))
    stats = np.array([0.0, np.inf, -np.inf])
    for y in range(H):
        _t_rows(dist, y, beta3, grey, trow, stats)
        for c in range(3):
            tc = 0 if grey else c
            Lc = L_lin[c]
            for x in range(W):
                t = trow[tc, x]
                v = t * lut[img[c, y, x]] + (1.0 - t) * Lc
                if v <= 0.0:
                    out[c, y, x] = 0
                elif v >= 1.0:
                    out[c, y, x] = 255
                else:
                    k = start[int(v * n)]
                    while k < 255 and v >= bounds[k]:
                        k += 1
                    out[c, y, x] = np.uint8(k)
    return out, stats


def fog_chw_u8_from_distance(clear_chw: np.ndarray, distance_m: np.ndarray, beta_per_m,
                             airlight: np.ndarray, mode: str = "reference", *,
                             return_stats: bool = False):
    """Channel-first uint8 fog from a (H, W) ray distance and a grey or (3,) extinction: the
    transmittance t = exp(-beta d) and the composition in one pass (no t map is materialised;
    one exp per pixel for grey fog). Releases the GIL, so images can run on parallel threads.
    With ``return_stats`` also returns (NaN count, min, largest finite value) of the distances,
    gathered in the same pass, for input validation."""
    L = np.asarray(airlight, dtype=np.float64).reshape(3)
    b3 = np.broadcast_to(np.asarray(beta_per_m, dtype=np.float64).reshape(-1), (3,)).copy()
    img = np.ascontiguousarray(clear_chw)
    d = np.ascontiguousarray(distance_m)
    if normalize_mode(mode) == "physical":
        out, stats = _fog_linear_u8_chw_dist(img, d, b3, srgb_to_linear(L), _LUT, _BOUNDS, _START)
    else:
        out, stats = _fog_reference_u8_chw_dist(img, d, b3, L, _UNIT)
    if return_stats:
        return out, (int(stats[0]), float(stats[1]), float(stats[2]))
    return out


@numba.njit(cache=True, nogil=True)
def scan_depth(d):  # pragma: no cover - numba
    """One pass over a float array: (number of NaN, minimum, largest finite value, any inf)."""
    nan = 0
    lo = np.inf
    hi = -np.inf
    inf = False
    for v in d.ravel():
        if v != v:
            nan += 1
        elif v == np.inf:
            inf = True
        else:
            if v < lo:
                lo = v
            if v > hi:
                hi = v
    return nan, lo, hi, inf
