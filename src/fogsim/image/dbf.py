r"""Dual-reference cross-bilateral filter (DBF) of Foggy Cityscapes-DBF, on bilateral grids.

Sakaridis, Dai, Hecker, Van Gool (ECCV 2018) refine the transmittance :math:`t_0` with two
references at once, the semantic labels :math:`h` and the CIELAB colour :math:`\mathbf{c}` of the
clear image:

.. math::
    t(p) = \frac{\sum_q G_{\sigma_s}(\|q - p\|)\,\big[\delta(h(q) - h(p))
                 + \lambda\, G_{\sigma_r}(\|\mathbf{c}(q) - \mathbf{c}(p)\|)\big]\, t_0(q)}
                {\sum_q G_{\sigma_s}(\|q - p\|)\,\big[\delta(h(q) - h(p))
                 + \lambda\, G_{\sigma_r}(\|\mathbf{c}(q) - \mathbf{c}(p)\|)\big]}

evaluated, as the reference does (docs/reference_algorithms.md#dual-reference-cross-bilateral-filter),
with bilateral grids (Paris & Durand): a 3-D *label grid* (spatial cells x label) and a 5-D *colour grid* (spatial
cells x three CIELAB/100 cells), each holding :math:`(\sum t_0, \sum 1)`, both sampled at
:math:`\sigma` (20 px, 0.1) and padded by 3 cells; pixel (i, j) (0-based row, column) falls in the
1-based cell round(i/20) + 4, round(j/20) + 4, round((c_k - \min c_k)/0.1) + 4. The grids are
blurred with normalised 3-tap Gaussians (:math:`\sigma` = 1 cell; the label grid only
spatially), sliced by multilinear interpolation at the unrounded positions i/20 + 4, ... and
combined as :math:`t = (n_h + \lambda n_c)/(w_h + \lambda w_c)` (0 where the denominator is 0).

Implementation: the 5-D colour grid of a Cityscapes frame has ~29 M cells (~230 MB per float64
array) but only ~3e4 are occupied. Each spatial cell therefore keeps only the bounding box of its
occupied colour cells, grown by one cell per blur step (colour axes, then x, then y), so the grids
take ~10 MB; the result equals the dense computation up to float64 summation order (~1e-15).
CIELAB is evaluated once per distinct uint8 colour (with numpy's ``cbrt``/``pow``, as verified).
"""

from __future__ import annotations

import numba
import numpy as np
from scipy import ndimage

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_scalar
from fogsim.image.lab import rgb_to_lab_matlab, unique_colours_u8

#: Cityscapes instance id of the "out of roi" region, replaced by its nearest neighbour's id.
OUT_OF_ROI_ID = 3

_PAD = 3  # cells of padding on each side of every grid axis: floor(2 * 1) + 1
_MAX_DENSE_LABEL = 4096
#: The smallest accepted colour sigma (CIELAB/100 units; 0.1 in the reference).
MIN_SIGMA_R = 1e-3
#: At most this many float64 values in the label grid, and in the boxed colour grid (1 GiB each).
MAX_GRID_VALUES = 1 << 27


def dbf_labels_from_instance_ids(instance_ids: np.ndarray, *,
                                 merge_instances: bool = False) -> np.ndarray:
    """DBF semantic labels 1..L from a Cityscapes ``gtFine_instanceIds`` map.

    Pixels with id 3 ('out of roi') take the id of the Euclidean-nearest pixel outside that region,
    which lies on its outer boundary (docs/reference_algorithms.md#dual-reference-cross-bilateral-filter
    item 1; ties are broken by ``scipy.ndimage.distance_transform_edt``). Each distinct remaining id, sorted ascending, is
    mapped to the labels 1..L, so every instance is its own label.

    Parameters
    ----------
    instance_ids : ndarray (H, W) of non-negative integers (uint16 in Cityscapes)
        id < 1000: class id; id >= 1000: class id * 1000 + instance number.
    merge_instances : bool
        Map ids >= 1000 to their class id ``id // 1000`` first, so all instances of a class share
        a label (physical-mode option; docs/reference_algorithms.md#quirks-kept-and-physical-options
        item 9). Off in the reference.

    Returns
    -------
    labels : ndarray (H, W) int32
        Values 1..L; L = ``labels.max()`` (86 on Cityscapes hamburg_000000_046078).

    References
    ----------
    .. [1] C. Sakaridis, D. Dai, S. Hecker, L. Van Gool, "Model Adaptation with Synthetic and Real
       Data for Semantic Dense Foggy Scene Understanding", ECCV 2018.
    """
    ids = np.asarray(instance_ids)
    if ids.ndim != 2 or ids.size == 0:
        raise FogsimInputError(f"instance_ids: expected a non-empty (H, W) map, got shape {ids.shape}")
    if not np.issubdtype(ids.dtype, np.integer):
        raise FogsimInputError(f"instance_ids: expected integer ids (uint16), got {ids.dtype}")
    if ids.min() < 0:
        raise FogsimInputError(f"instance_ids: contains negative ids (min {int(ids.min())})")
    ids = ids.astype(np.int64)
    if merge_instances:
        ids = np.where(ids >= 1000, ids // 1000, ids)
    roi = ids == OUT_OF_ROI_ID
    if roi.all():
        raise FogsimInputError("instance_ids: every pixel is 'out of roi' (id 3); no id to fill from")
    if roi.any():
        rr, cc = ndimage.distance_transform_edt(roi, return_distances=False, return_indices=True)
        ids = ids[rr, cc]
    _, inv = np.unique(ids, return_inverse=True)
    return (inv.reshape(ids.shape) + 1).astype(np.int32)


# ---- numba kernels -------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _cell(x: float) -> int:
    """0-based cell of a value already divided by the sampling: round half away (x >= 0) + pad."""
    return int(np.floor(x + 0.5)) + 3


@numba.njit(cache=True)
def _label_grid(t0, labels, sig_s, gy, gx, nl):  # pragma: no cover - numba
    """Label grid (gy, gx, labels, 2) of (sum t0, count), blurred spatially per label."""
    H, W = t0.shape
    g = np.zeros((gy, gx, nl, 2))
    for i in range(H):
        y = _cell(i / sig_s)
        for j in range(W):
            v = t0[i, j]
            if v != v:  # NaN counts with weight 0
                continue
            x = _cell(j / sig_s)
            lab = labels[i, j]
            g[y, x, lab, 0] += v
            g[y, x, lab, 1] += 1.0
    k0 = np.exp(-0.5) / (1.0 + 2.0 * np.exp(-0.5))
    k1 = 1.0 / (1.0 + 2.0 * np.exp(-0.5))
    h = np.zeros_like(g)
    for y in range(gy):  # along y
        for x in range(gx):
            for lab in range(nl):
                for c in range(2):
                    s = k1 * g[y, x, lab, c]
                    if y > 0:
                        s = k0 * g[y - 1, x, lab, c] + s
                    if y + 1 < gy:
                        s = s + k0 * g[y + 1, x, lab, c]
                    h[y, x, lab, c] = s
    for y in range(gy):  # along x
        for x in range(gx):
            for lab in range(nl):
                for c in range(2):
                    s = k1 * h[y, x, lab, c]
                    if x > 0:
                        s = k0 * h[y, x - 1, lab, c] + s
                    if x + 1 < gx:
                        s = s + k0 * h[y, x + 1, lab, c]
                    g[y, x, lab, c] = s
    return g


@numba.njit(cache=True)
def _alloc(lo, dims):  # pragma: no cover - numba
    """Offsets of the per-spatial-cell boxes (2 values per cell); empty boxes have dims 0."""
    S = lo.shape[0]
    off = np.zeros(S + 1, np.int64)
    for s in range(S):
        off[s + 1] = off[s] + 2 * dims[s, 0] * dims[s, 1] * dims[s, 2]
    return off


@numba.njit(cache=True)
def _spatial_pass(src, lo_s, dm_s, off_s, gy, gx, step_y, step_x, k0, k1):  # pragma: no cover
    """Blur the boxed grid along one spatial axis; each box becomes the union of its neighbours'."""
    S = gy * gx
    lo = np.zeros((S, 3), np.int64)
    dm = np.zeros((S, 3), np.int64)
    for y in range(gy):
        for x in range(gx):
            s = y * gx + x
            first = True
            for d in range(-1, 2):
                yy = y + d * step_y
                xx = x + d * step_x
                if yy < 0 or yy >= gy or xx < 0 or xx >= gx:
                    continue
                n = yy * gx + xx
                if dm_s[n, 0] == 0:
                    continue
                for k in range(3):
                    a = lo_s[n, k]
                    b = lo_s[n, k] + dm_s[n, k]
                    if first:
                        lo[s, k] = a
                        dm[s, k] = b
                    else:
                        lo[s, k] = min(lo[s, k], a)
                        dm[s, k] = max(dm[s, k], b)
                first = False
            if first:
                for k in range(3):
                    dm[s, k] = 0
            else:
                for k in range(3):
                    dm[s, k] = dm[s, k] - lo[s, k]
    off = _alloc(lo, dm)
    out = np.zeros(off[S])
    for y in range(gy):
        for x in range(gx):
            s = y * gx + x
            if dm[s, 0] == 0:
                continue
            d1 = dm[s, 1]
            d2 = dm[s, 2]
            base = off[s]
            for d in range(-1, 2):  # order: previous, centre, next (as a 3-tap convolution)
                yy = y + d * step_y
                xx = x + d * step_x
                if yy < 0 or yy >= gy or xx < 0 or xx >= gx:
                    continue
                n = yy * gx + xx
                if dm_s[n, 0] == 0:
                    continue
                kw = k1 if d == 0 else k0
                e0, e1, e2 = dm_s[n, 0], dm_s[n, 1], dm_s[n, 2]
                o0 = lo_s[n, 0] - lo[s, 0]
                o1 = lo_s[n, 1] - lo[s, 1]
                o2 = lo_s[n, 2] - lo[s, 2]
                nb = off_s[n]
                for a in range(e0):
                    for b in range(e1):
                        src_row = nb + 2 * ((a * e1 + b) * e2)
                        dst_row = base + 2 * (((a + o0) * d1 + (b + o1)) * d2 + o2)
                        for c in range(2 * e2):
                            out[dst_row + c] += kw * src[src_row + c]
    return out, lo, dm, off


@numba.njit(cache=True)
def _colour_boxes(t0, idx, cell, sig_s, gy, gx, gc0, gc1, gc2):  # pragma: no cover - numba
    """Per spatial cell: bounding box of the occupied colour cells, grown by one cell."""
    H, W = t0.shape
    S = gy * gx
    gcs = (gc0, gc1, gc2)
    lo = np.full((S, 3), 1 << 30, np.int64)
    hi = np.full((S, 3), -1, np.int64)
    for i in range(H):
        y = _cell(i / sig_s)
        for j in range(W):
            if t0[i, j] != t0[i, j]:
                continue
            s = y * gx + _cell(j / sig_s)
            u = idx[i, j]
            for k in range(3):
                c = cell[u, k]
                if c < lo[s, k]:
                    lo[s, k] = c
                if c > hi[s, k]:
                    hi[s, k] = c
    dm = np.zeros((S, 3), np.int64)
    for s in range(S):
        if hi[s, 0] >= 0:
            for k in range(3):
                a = max(lo[s, k] - 1, 0)
                b = min(hi[s, k] + 1, gcs[k] - 1)
                lo[s, k] = a
                dm[s, k] = b - a + 1
        else:
            for k in range(3):
                lo[s, k] = 0
    return lo, dm


@numba.njit(cache=True)
def _colour_accumulate(t0, idx, cell, sig_s, gx, lo, dm, off):  # pragma: no cover - numba
    """Boxed colour grid of (sum t0, count); NaN pixels count with weight 0."""
    H, W = t0.shape
    g = np.zeros(off[-1])
    for i in range(H):
        y = _cell(i / sig_s)
        for j in range(W):
            v = t0[i, j]
            if v != v:
                continue
            s = y * gx + _cell(j / sig_s)
            u = idx[i, j]
            c0 = cell[u, 0] - lo[s, 0]
            c1 = cell[u, 1] - lo[s, 1]
            c2 = cell[u, 2] - lo[s, 2]
            q = off[s] + 2 * ((c0 * dm[s, 1] + c1) * dm[s, 2] + c2)
            g[q] += v
            g[q + 1] += 1.0
    return g


@numba.njit(cache=True)
def _colour_blur(g, dm, off, k0, k1):  # pragma: no cover - numba
    """In place: 3-tap blur (k0, k1, k0) along the three colour axes of every box, zero outside."""
    for s in range(dm.shape[0]):
        d0, d1, d2 = dm[s, 0], dm[s, 1], dm[s, 2]
        if d0 == 0:
            continue
        base = off[s]
        strides = (2 * d1 * d2, 2 * d2, 2)
        for ax in range(3):
            n = dm[s, ax]
            st = strides[ax]
            for a in range(d0 if ax != 0 else 1):
                for b in range(d1 if ax != 1 else 1):
                    for c in range(d2 if ax != 2 else 1):
                        start = base + a * strides[0] + b * strides[1] + c * strides[2]
                        for comp in range(2):
                            p0 = start + comp
                            prev = 0.0
                            for m in range(n):
                                cur = g[p0 + m * st]
                                val = k1 * cur
                                if m > 0:
                                    val = k0 * prev + val
                                if m + 1 < n:
                                    val = val + k0 * g[p0 + (m + 1) * st]
                                g[p0 + m * st] = val
                                prev = cur


@numba.njit(cache=True)
def _slice(t0, idx, labels, lab_grid, g, lo, dm, off, gx, a0c, r0c, sig_s, lam):  # pragma: no cover
    """Slice both grids (bilinear in the label grid, 32-corner multilinear in the colour grid)
    and combine t = (n_h + lam n_c) / (w_h + lam w_c), 0 where the denominator is 0."""
    H, W = t0.shape
    out = np.empty((H, W))
    ys = np.empty(H, np.int64)
    fys = np.empty(H)
    for i in range(H):
        py = i / sig_s + 4.0
        f = np.floor(py)
        fys[i] = py - f
        ys[i] = int(f) - 1
    xs = np.empty(W, np.int64)
    fxs = np.empty(W)
    for j in range(W):
        px = j / sig_s + 4.0
        f = np.floor(px)
        fxs[j] = px - f
        xs[j] = int(f) - 1
    for i in range(H):
        y0 = ys[i]
        fy = fys[i]
        for j in range(W):
            x0 = xs[j]
            fx = fxs[j]
            w00 = (1.0 - fy) * (1.0 - fx)
            w01 = (1.0 - fy) * fx
            w10 = fy * (1.0 - fx)
            w11 = fy * fx
            lab = labels[i, j]
            nh = (w00 * lab_grid[y0, x0, lab, 0] + w01 * lab_grid[y0, x0 + 1, lab, 0]
                  + w10 * lab_grid[y0 + 1, x0, lab, 0] + w11 * lab_grid[y0 + 1, x0 + 1, lab, 0])
            wh = (w00 * lab_grid[y0, x0, lab, 1] + w01 * lab_grid[y0, x0 + 1, lab, 1]
                  + w10 * lab_grid[y0 + 1, x0, lab, 1] + w11 * lab_grid[y0 + 1, x0 + 1, lab, 1])
            u = idx[i, j]
            a0 = a0c[u, 0]
            a1 = a0c[u, 1]
            a2 = a0c[u, 2]
            r0 = r0c[u, 0]
            r1 = r0c[u, 1]
            r2 = r0c[u, 2]
            v0 = 1.0 - r0
            v1 = 1.0 - r1
            v2 = 1.0 - r2
            c00 = v0 * v1
            c01 = v0 * r1
            c10 = r0 * v1
            c11 = r0 * r1
            k000 = c00 * v2
            k001 = c00 * r2
            k010 = c01 * v2
            k011 = c01 * r2
            k100 = c10 * v2
            k101 = c10 * r2
            k110 = c11 * v2
            k111 = c11 * r2
            sn = 0.0
            sw = 0.0
            for corner in range(4):
                dy = corner >> 1
                dx = corner & 1
                if corner == 0:
                    wyx = w00
                elif corner == 1:
                    wyx = w01
                elif corner == 2:
                    wyx = w10
                else:
                    wyx = w11
                s = (y0 + dy) * gx + (x0 + dx)
                e0 = dm[s, 0]
                e1 = dm[s, 1]
                e2 = dm[s, 2]
                b0 = a0 - lo[s, 0]
                b1 = a1 - lo[s, 1]
                b2 = a2 - lo[s, 2]
                if b0 >= 0 and b0 + 1 < e0 and b1 >= 0 and b1 + 1 < e1 and b2 >= 0 and b2 + 1 < e2:
                    # fast path (always taken for non-NaN pixels): all 8 colour corners in the box
                    st1 = 2 * e2
                    st0 = st1 * e1
                    q = off[s] + b0 * st0 + b1 * st1 + 2 * b2
                    tn = (k000 * g[q] + k001 * g[q + 2] + k010 * g[q + st1] + k011 * g[q + st1 + 2]
                          + k100 * g[q + st0] + k101 * g[q + st0 + 2] + k110 * g[q + st0 + st1]
                          + k111 * g[q + st0 + st1 + 2])
                    q += 1
                    tw = (k000 * g[q] + k001 * g[q + 2] + k010 * g[q + st1] + k011 * g[q + st1 + 2]
                          + k100 * g[q + st0] + k101 * g[q + st0 + 2] + k110 * g[q + st0 + st1]
                          + k111 * g[q + st0 + st1 + 2])
                    sn += wyx * tn
                    sw += wyx * tw
                    continue
                if e0 == 0:
                    continue
                base = off[s]
                for d0 in range(2):  # checked path: corners outside the box hold 0
                    u0 = b0 + d0
                    if u0 < 0 or u0 >= e0:
                        continue
                    for d1 in range(2):
                        u1 = b1 + d1
                        if u1 < 0 or u1 >= e1:
                            continue
                        for d2 in range(2):
                            u2 = b2 + d2
                            if u2 < 0 or u2 >= e2:
                                continue
                            w = ((r0 if d0 == 1 else v0) * (r1 if d1 == 1 else v1)
                                 * (r2 if d2 == 1 else v2))
                            q = base + 2 * ((u0 * e1 + u1) * e2 + u2)
                            sn += wyx * (w * g[q])
                            sw += wyx * (w * g[q + 1])
            den = wh + lam * sw
            out[i, j] = (nh + lam * sn) / den if den != 0.0 else 0.0
    return out


def _colour_tables(rgb: np.ndarray, sig_r: float):
    """Per distinct colour: 0-based grid cell, lower slicing corner and its fraction; grid sizes.

    C = rgb2lab(R)/100 with a*, b* minus their image minimum; q = (C - min C)/sigma_r; cell =
    round(q) + 4 and position q + 4 (1-based), here returned 0-based.
    """
    if rgb.dtype == np.uint8:
        colours, idx = unique_colours_u8(rgb)
        lab = rgb_to_lab_matlab(colours)
    else:
        lab = rgb_to_lab_matlab(rgb).reshape(-1, 3)
        idx = np.arange(lab.shape[0], dtype=np.int32).reshape(rgb.shape[:2])
    C = lab / 100.0
    C[:, 1] -= C[:, 1].min()
    C[:, 2] -= C[:, 2].min()
    cmin = C.min(axis=0)
    cmax = C.max(axis=0)
    q = (C - cmin) / sig_r
    cell = np.floor(q + 0.5).astype(np.int64) + (_PAD + 1) - 1
    pos = q + (_PAD + 1)
    fl = np.floor(pos)
    gc = [int(np.floor((cmax[k] - cmin[k]) / sig_r)) + 1 + 2 * _PAD for k in range(3)]
    return idx, cell, fl.astype(np.int64) - 1, pos - fl, gc


def _as_guide(rgb: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    g = np.asarray(rgb)
    if g.shape != tuple(shape) + (3,):
        raise FogsimInputError(f"rgb: guide must be (H, W, 3) = {tuple(shape) + (3,)}, got {g.shape}")
    return g


def _blurred_box_values(lo: np.ndarray, dm: np.ndarray, gy: int, gx: int) -> float:
    """Values (2 per cell) of the boxed colour grid after the spatial passes: each spatial cell's
    box becomes the union of its occupied 3x3 neighbours' boxes."""
    from scipy.ndimage import maximum_filter, minimum_filter

    occupied = (dm[:, 0] > 0).reshape(gy, gx)[..., None]
    a = np.where(occupied, lo.reshape(gy, gx, 3), np.inf)
    b = np.where(occupied, (lo + dm).reshape(gy, gx, 3), -np.inf)
    a = minimum_filter(a, size=(3, 3, 1), mode="constant", cval=np.inf)
    b = maximum_filter(b, size=(3, 3, 1), mode="constant", cval=-np.inf)
    with np.errstate(invalid="ignore"):
        sizes = np.where((b > a).all(axis=2, keepdims=True), b - a, 0.0)
    return 2.0 * float(np.prod(sizes, axis=2).sum())


def dual_bilateral_filter(t0: np.ndarray, rgb: np.ndarray, labels: np.ndarray, *,
                          sigma_s_px: float = 20.0, sigma_r: float = 0.1,
                          lam: float = 5.0) -> np.ndarray:
    r"""Dual-reference cross-bilateral filter of a transmittance map (Foggy Cityscapes-DBF).

    .. math::
        t = \frac{n_h + \lambda\, n_c}{w_h + \lambda\, w_c}, \qquad t = 0 \text{ where the
        denominator is } 0,

    where :math:`(n_h, w_h)` are sliced from the blurred label grid (spatial cells x label) and
    :math:`(n_c, w_c)` from the blurred 5-D colour grid (spatial cells x CIELAB/100 cells, with
    :math:`a^*, b^*` shifted by their image minimum); see the module docstring and
    docs/reference_algorithms.md#dual-reference-cross-bilateral-filter. There is no clipping: t is a
    convex combination of t0.

    Parameters
    ----------
    t0 : ndarray (H, W) float64
        Transmittance to refine, e.g. exp(-beta d), in [0, 1]. NaN pixels are unknown (they
        count with weight 0).
    rgb : ndarray (H, W, 3)
        Clear sRGB image, uint8 or float in [0, 1] (the colour reference, via
        :func:`~fogsim.image.lab.rgb_to_lab_matlab`).
    labels : ndarray (H, W) of non-negative integers
        Semantic reference, e.g. :func:`dbf_labels_from_instance_ids`. Only equality matters.
    sigma_s_px : float
        Spatial sigma and grid sampling in pixels (20 in the reference), > 0.
    sigma_r : float
        Colour sigma and grid sampling in CIELAB/100 units (0.1 in the reference), at least
        :data:`MIN_SIGMA_R` (1e-3). Either grid (label, colour) may hold at most
        :data:`MAX_GRID_VALUES` values: a finer sampling is refused with the grid's size.
    lam : float
        Weight of the colour term against the label term (5 in the reference).

    Returns
    -------
    t : ndarray (H, W) float64

    References
    ----------
    .. [1] C. Sakaridis, D. Dai, S. Hecker, L. Van Gool, "Model Adaptation with Synthetic and Real
       Data for Semantic Dense Foggy Scene Understanding", ECCV 2018, eq. (5) and Sect. 4.
    .. [2] S. Paris, F. Durand, "A Fast Approximation of the Bilateral Filter using a Signal
       Processing Approach", IJCV 81(1), 2009 (bilateral grid).
    """
    t = np.asarray(t0)
    if t.ndim != 2 or t.size == 0:
        raise FogsimInputError(f"t0: expected a non-empty (H, W) map, got shape {t.shape}")
    if not (np.issubdtype(t.dtype, np.floating) or np.issubdtype(t.dtype, np.integer)):
        raise FogsimInputError(f"t0: expected a float transmittance map, got {t.dtype}")
    t = np.ascontiguousarray(t, dtype=np.float64)
    if np.isinf(t).any():
        raise FogsimInputError("t0: contains inf; expected finite transmittance (NaN = unknown)")
    outside = (t < 0.0) | (t > 1.0)  # NaN is neither: it stays unknown
    if outside.any():
        raise FogsimInputError(f"t0: {int(outside.sum())} values outside [0, 1] (min "
                               f"{float(np.nanmin(t)):g}, max {float(np.nanmax(t)):g}); expected a "
                               "transmittance in [0, 1] (NaN = unknown; scale 8-bit values by 1/255)")
    g = _as_guide(rgb, t.shape)
    lab = np.asarray(labels)
    if lab.shape != t.shape:
        raise FogsimInputError(f"labels: shape {lab.shape} does not match t0 {t.shape}")
    if not np.issubdtype(lab.dtype, np.integer):
        raise FogsimInputError(f"labels: expected integer labels, got {lab.dtype}")
    if lab.min() < 0:
        raise FogsimInputError(f"labels: contains negative values (min {int(lab.min())})")
    sig_s = real_scalar(sigma_s_px, "sigma_s_px", lo=0.0, lo_open=True,
                        expected="a finite spatial sigma > 0 px (20 in the reference)")
    sig_r = real_scalar(sigma_r, "sigma_r", lo=MIN_SIGMA_R,
                        expected=f"a finite colour sigma >= {MIN_SIGMA_R:g} (0.1 in the reference)")
    lam_f = real_scalar(lam, "lam", lo=0.0)

    if int(lab.max()) >= _MAX_DENSE_LABEL:  # only equality matters: compact the label values
        _, inv = np.unique(lab, return_inverse=True)
        lab = inv.reshape(lab.shape)
    lab = np.ascontiguousarray(lab, dtype=np.int32)
    n_lab = int(lab.max()) + 1

    H, W = t.shape
    # Python floats: a huge grid overflows to inf without a warning, and is refused
    gyf = float(np.floor((H - 1) / sig_s)) + 1 + 2 * _PAD
    gxf = float(np.floor((W - 1) / sig_s)) + 1 + 2 * _PAD
    if not 2.0 * gyf * gxf * n_lab <= MAX_GRID_VALUES:
        raise FogsimInputError(f"sigma_s_px={sigma_s_px!r}: the label grid would hold "
                               f"{2.0 * gyf * gxf * n_lab:.3g} values ({n_lab} labels); expected at "
                               f"most {MAX_GRID_VALUES} (a larger sigma_s_px, 20 in the reference)")
    gy, gx = int(gyf), int(gxf)
    idx, cell, a0c, r0c, gc = _colour_tables(g, sig_r)

    lo, dm = _colour_boxes(t, idx, cell, sig_s, gy, gx, gc[0], gc[1], gc[2])
    n_values = _blurred_box_values(lo, dm, gy, gx)
    if not n_values <= MAX_GRID_VALUES:
        raise FogsimInputError(f"sigma_r={sigma_r!r}: the colour grid would hold {n_values:.3g} values "
                               f"with sigma_s_px={sigma_s_px!r}; expected at most {MAX_GRID_VALUES} (a "
                               "larger sigma_r or sigma_s_px; 0.1 and 20 in the reference)")
    lab_grid = _label_grid(t, lab, sig_s, gy, gx, n_lab)
    off = _alloc(lo, dm)
    grid = _colour_accumulate(t, idx, cell, sig_s, gx, lo, dm, off)
    k0 = np.exp(-0.5) / (1.0 + 2.0 * np.exp(-0.5))
    k1 = 1.0 / (1.0 + 2.0 * np.exp(-0.5))
    _colour_blur(grid, dm, off, k0, k1)
    grid, lo, dm, off = _spatial_pass(grid, lo, dm, off, gy, gx, 0, 1, k0, k1)  # along x
    grid, lo, dm, off = _spatial_pass(grid, lo, dm, off, gy, gx, 1, 0, k0, k1)  # along y
    return _slice(t, idx, lab, lab_grid, grid, lo, dm, off, gx, a0c, r0c, sig_s, lam_f)
