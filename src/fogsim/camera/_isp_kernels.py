"""Fused numba kernels of :func:`fogsim.camera.isp.process` (compiled on first use, cached).

The ISP's step functions (:mod:`fogsim.camera.isp`) stay the reference; these kernels fuse them
into three full-frame passes, float32 arithmetic in the order the steps use:

1. :func:`wb_quantise` -- white balance, highlight clip and the integer codes OpenCV's
   demosaicing reads (the codes of the white level's scale: ``v`` in [0, 1] -> ``full v``),
   written straight into the reflected (BORDER_REFLECT_101) padded frame; a mosaic with values
   above the white level (no highlight clipping) is demosaicked in float instead
   (:func:`demosaic_float`, OpenCV's bilinear and edge-aware rules without the codes);
2. :func:`ccm_tone` -- codes -> linear camera RGB, colour correction, clip to [0, 1] and the tone
   curve: the sRGB OETF's power law as a polynomial in the fourth root (:data:`SRGB_POLY`,
   vectorised), other curves as a display ISP's tone lookup table with linear interpolation
   (:func:`tone_lut`); both within 1e-5 of :func:`fogsim.physics.color.linear_to_srgb` / ``tone_map``;
3. :func:`unsharp_clip` -- the unsharp mask's ``I + a (I - blur)`` and the output clip.

tests/camera/test_isp_fast.py compares them with the step functions.
"""

from __future__ import annotations

import functools

import numpy as np

from fogsim._lazy_jit import LazyKernels

kernels = LazyKernels(globals())

#: Entries of the tone lookup table (over [0, 1], linear interpolation between them): the
#: interpolation error of the sRGB OETF is < 1e-7, of Brooks et al.'s curve < 2e-5 (near 0).
TONE_LUT_SIZE = 65536


def _srgb_poly() -> np.ndarray:
    """Coefficients (ascending, float32) of ``1.055 t^(5/3) - 0.055`` in ``u = t - c``,
    ``t = l^(1/4)``, on the power-law segment ``l`` in [0.0031308, 1] of the sRGB OETF (a
    least-squares fit of degree 8 on Chebyshev nodes, centred at the middle ``c`` of the range
    of ``t``, the last entry), error < 3e-7 in float32: no table reads, so the loop vectorises."""
    lo = 0.0031308 ** 0.25
    c = (1.0 + lo) / 2
    t = np.cos(np.pi * (np.arange(4000) + 0.5) / 4000) * (1 - lo) / 2 + c
    p = np.polynomial.Polynomial.fit(t - c, 1.055 * t ** (5.0 / 3.0) - 0.055, 8).convert()
    return np.append(p.coef, c).astype(np.float32)


#: The sRGB OETF's power-law segment as a polynomial in the fourth root (:func:`_srgb_poly`).
SRGB_POLY = _srgb_poly()
SRGB_POLY.setflags(write=False)


def ensure_compiled() -> None:
    kernels.compile()


@functools.cache
def tone_lut(curve: str) -> np.ndarray:
    """The tone curve sampled at ``i / (N - 1)``, i = 0 .. N - 1 (float32, plus a repeated last entry)."""
    from fogsim.camera.isp import tone_map

    x = np.linspace(0.0, 1.0, TONE_LUT_SIZE, dtype=np.float64)
    if curve == "srgb":  # float64 reference (the float32 one is within 2e-7 of it)
        from fogsim.physics.color import linear_to_srgb

        y = linear_to_srgb(x)
    else:
        y = tone_map(x, curve).astype(np.float64)
    lut = np.empty(TONE_LUT_SIZE + 1, dtype=np.float32)
    lut[:-1] = y
    lut[-1] = y[-1]
    lut.setflags(write=False)
    return lut


@kernels.register(inline="always")
def _code(r, g, hi, k, fullf):  # pragma: no cover - numba
    """The demosaic's integer code of one site (float32, as :func:`fogsim.camera.isp.demosaic`):
    the balanced value clipped to [0, ``hi``], times ``k``, clipped to the code range, + 1/2."""
    v = np.float32(r) * g
    v = np.float32(0.0) if v < np.float32(0.0) else (min(v, hi))
    q = v * k
    q = np.float32(0.0) if q < np.float32(0.0) else (min(q, fullf))
    return q + np.float32(0.5)


@kernels.register(error_model="numpy")
def wb_quantise(raw, gains, hi, scan, float_above_white, full, out, pad):  # pragma: no cover - numba
    """codes of ``g_c m`` clipped to [0, ``hi``] into ``out`` (H + 2 pad, W + 2 pad).

    The codes are ``int(min(max(v, 0), hi) k + 0.5)`` with ``k = full`` (the white level 1 is the
    top code), clipped to ``[0, full]``, in float32 as :func:`fogsim.camera.isp.demosaic` computes
    them, then the reflected border. ``hi``: the highlight clip (``min(1, min g)`` with
    ``clip_highlights``; 1 for VNG, whose 8-bit codes hold [0, 1] only; inf otherwise).
    ``scan`` (no highlight clipping): a first pass finds the largest ``v``; when it exceeds 1 and
    ``float_above_white``, nothing is written (the caller demosaics in float,
    :func:`demosaic_float`). Returns (number of values that are not finite in float32, max v);
    with such values ``out`` is garbage.
    """
    h, w = raw.shape
    g00 = np.float32(gains[0, 0])
    g01 = np.float32(gains[0, 1])
    g10 = np.float32(gains[1, 0])
    g11 = np.float32(gains[1, 1])
    bad = 0
    top = 1.0
    if scan:
        top = -np.inf
        for y in range(h):
            ga = g00 if y % 2 == 0 else g10
            gb = g01 if y % 2 == 0 else g11
            for x in range(w):
                r = raw[y, x]
                if not np.isfinite(np.float32(r)):  # beyond float32: inf in the float32 pipeline
                    bad += 1
                    continue
                v = np.float32(r) * (ga if x % 2 == 0 else gb)
                top = max(top, v)
        if bad:
            return bad, top
        if float_above_white and top > 1.0:
            return bad, top
    k = np.float32(full)
    fullf = np.float32(full)
    hif = np.float32(hi)
    w2 = w // 2
    for y in range(h):
        ga = g00 if y % 2 == 0 else g10
        gb = g01 if y % 2 == 0 else g11
        src = raw[y]
        row = out[y + pad]
        if not scan:
            for x in range(w):
                bad += not np.isfinite(np.float32(src[x]))
        for x2 in range(w2):
            x = 2 * x2
            row[x + pad] = int(_code(src[x], ga, hif, k, fullf))
            row[x + 1 + pad] = int(_code(src[x + 1], gb, hif, k, fullf))
        if w % 2:
            row[w - 1 + pad] = int(_code(src[w - 1], ga, hif, k, fullf))
        for i in range(pad):  # reflect_101 columns
            row[pad - 1 - i] = row[pad + 1 + i]
            row[pad + w + i] = row[pad + w - 2 - i]
    for i in range(pad):  # reflect_101 rows (padded columns included)
        out[pad - 1 - i, :] = out[pad + 1 + i, :]
        out[pad + h + i, :] = out[pad + h - 2 - i, :]
    return bad, top


@kernels.register(error_model="numpy")
def demosaic_float(raw, gains, tile, edge_aware, out):  # pragma: no cover - numba
    """OpenCV's bilinear (``edge_aware`` False) or edge-aware demosaic of ``max(g_c m, 0)`` in
    float32, without its integer codes: the path for values above the white level, where codes
    of the mosaic's maximum would posterise the rest of the image.

    ``raw`` (H, W) float, ``gains`` (2, 2) the gain of each site of the 2x2 cell, ``tile`` (2, 2)
    its colour (0 R, 1 G, 2 B), ``out`` (H, W, 3) float32. Measured sites are kept; at a green
    site the colour of its row's other sites is the mean of the horizontal pair and the third
    colour the mean of the vertical pair; red at blue sites and blue at red ones the mean of the 4
    diagonals; green at a red or blue site the mean of the 4 neighbours (bilinear) or, edge-aware,
    of the vertical pair where the horizontal difference is larger (compared on the codes
    ``floor(65535 v + 1/2)``, as OpenCV compares its 16-bit codes), else of the horizontal pair.
    Reflected border (BORDER_REFLECT_101). The rules of
    :func:`fogsim.torch.capture.demosaic_bilinear` / ``demosaic_edge_aware``.
    """
    h, w = raw.shape
    half = np.float32(0.5)
    quarter = np.float32(0.25)
    zero = np.float32(0.0)
    # the balanced mosaic with a 1-pixel reflected border, and (edge-aware) its codes
    p = np.empty((h + 2, w + 2), dtype=np.float32)
    for yy in range(h + 2):
        y = yy - 1
        y = -y if y < 0 else (2 * h - 2 - y if y >= h else y)
        for xx in range(w + 2):
            x = xx - 1
            x = -x if x < 0 else (2 * w - 2 - x if x >= w else x)
            v = np.float32(raw[y, x]) * np.float32(gains[y % 2, x % 2])
            p[yy, xx] = zero if v < zero else v
    q = np.empty((h + 2, w + 2) if edge_aware else (1, 1), dtype=np.float32)
    if edge_aware:
        k = np.float32(65535.0)
        for yy in range(h + 2):
            pr = p[yy]
            qr = q[yy]
            for xx in range(w + 2):
                qr[xx] = np.floor(pr[xx] * k + half)
    for y in range(h):
        yy = y + 1
        for x in range(w):
            xx = x + 1
            c = tile[y % 2, x % 2]
            v = p[yy, xx]
            horiz = half * (p[yy, xx - 1] + p[yy, xx + 1])
            vert = half * (p[yy - 1, xx] + p[yy + 1, xx])
            if c == 1:
                ch = tile[y % 2, (x + 1) % 2]  # the colour of this row's other sites
                out[y, x, 1] = v
                out[y, x, ch] = horiz
                out[y, x, 2 - ch] = vert
            else:
                diag = quarter * (((p[yy - 1, xx - 1] + p[yy - 1, xx + 1]) + p[yy + 1, xx - 1])
                                  + p[yy + 1, xx + 1])
                if edge_aware:
                    dh = abs(q[yy, xx - 1] - q[yy, xx + 1])
                    dv = abs(q[yy + 1, xx] - q[yy - 1, xx])
                    g = vert if dh > dv else horiz
                else:
                    g = quarter * (((p[yy - 1, xx] + p[yy + 1, xx]) + p[yy, xx - 1]) + p[yy, xx + 1])
                out[y, x, c] = v
                out[y, x, 1] = g
                out[y, x, 2 - c] = diag


@kernels.register(error_model="numpy")
def ccm_tone(codes, pad, dq, m, tone, lut, coef, out):  # pragma: no cover - numba
    """``out = tone(clip(M (codes * dq), 0, 1))`` per pixel (float32), row by row.

    ``codes`` (H + 2 pad, W + 2 pad, 3) OpenCV's demosaicked padded frame (C-contiguous, its
    interior read), ``m`` (3, 3) float32,
    ``out`` (H, W, 3) C-contiguous float32. ``tone``: 0 none, 1 the sRGB OETF (``coef``: the
    polynomial of :data:`SRGB_POLY`, vectorised), 2 the lookup table ``lut`` (linear interpolation).
    """
    h, w = out.shape[0], out.shape[1]
    n1 = np.float32(lut.shape[0] - 2)
    m00, m01, m02 = m[0, 0], m[0, 1], m[0, 2]
    m10, m11, m12 = m[1, 0], m[1, 1], m[1, 2]
    m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = (coef[0], coef[1], coef[2], coef[3], coef[4], coef[5],
                                          coef[6], coef[7], coef[8])
    mid = coef[9]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    thr = np.float32(0.0031308)
    slope = np.float32(12.92)
    for y in range(h):
        row = out[y].reshape(3 * w)
        src = codes[y + pad].reshape(-1)[3 * pad:3 * (pad + w)]
        for x in range(w):
            r = np.float32(src[3 * x]) * dq
            g = np.float32(src[3 * x + 1]) * dq
            b = np.float32(src[3 * x + 2]) * dq
            o0 = m00 * r + m01 * g + m02 * b
            o1 = m10 * r + m11 * g + m12 * b
            o2 = m20 * r + m21 * g + m22 * b
            row[3 * x] = zero if o0 < zero else (min(o0, one))
            row[3 * x + 1] = zero if o1 < zero else (min(o1, one))
            row[3 * x + 2] = zero if o2 < zero else (min(o2, one))
        if tone == 1:
            for j in range(3 * w):
                v = row[j]
                t = np.sqrt(np.sqrt(v)) - mid
                p = c8 * t + c7
                p = p * t + c6
                p = p * t + c5
                p = p * t + c4
                p = p * t + c3
                p = p * t + c2
                p = p * t + c1
                p = p * t + c0
                p = min(p, one)
                row[j] = slope * v if v <= thr else p
        elif tone == 2:
            for j in range(3 * w):
                t = row[j] * n1
                i = int(t)
                a = lut[i]
                row[j] = a + (t - np.float32(i)) * (lut[i + 1] - a)


@kernels.register(error_model="numpy")
def unsharp_clip(img, blur, amount):  # pragma: no cover - numba
    """In place: ``img = clip(img + a (img - blur), 0, 1)`` (float32, flat contiguous arrays)."""
    a = np.float32(amount)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for i in range(img.shape[0]):
        v = img[i]
        v = v + a * (v - blur[i])
        img[i] = min(max(v, zero), one)
