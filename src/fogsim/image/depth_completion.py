r"""Stereoscopic depth completion of Cityscapes disparity (Foggy Cityscapes, "stereogf" depth).

This follows Wang, Jin, Yang, Yang, "Stereoscopic Inpainting: Joint Color and Depth Completion
from Stereo Images", CVPR 2008, in the form Foggy Cityscapes uses it (Sakaridis, Dai, Van Gool,
"Semantic Foggy Scene Understanding with Synthetic Data", IJCV 2018), as described in
docs/reference_algorithms.md#stereoscopic-depth-completion:

1. **Unreliable mask** :math:`M_L` (:func:`photo_consistency_mask`,
   docs/reference_algorithms.md#photo-consistency-mask): a pixel is
   unreliable when its disparity is missing (p == 0) or the left/right colour check fails,
   :math:`\sum_c (R_{L,c}(X, Y) - R_{R,c}(\mathrm{round}(X - d), Y))^2 > (12/255)^2`, or the match
   falls outside the right image.
2. **Segments**: SLIC superpixels of the left image, K_req = 2048, m = 10
   (:func:`fogsim.image.slic.slic_achanta`, docs/reference_algorithms.md#slic-superpixels).
3. **Planes** (:func:`fit_segment_planes`,
   docs/reference_algorithms.md#segment-planes): a segment is *visible* when it has at least
   max(20, 0.6 |segment|) reliable pixels. A visible segment whose reliable infinite pixels outnumber
   its finite ones is *at infinity*; otherwise RANSAC fits ``depth = a X + b Y + c`` (1-based
   X, Y, column-major data order) with inlier threshold 0.01 median(depth), at most 2000
   iterations and confidence 0.99, refitted by least squares on the best inlier set; it is at
   infinity after all if the infinite pixels outnumber the inliers.
4. **Descriptors** (:func:`segment_descriptors`,
   docs/reference_algorithms.md#segment-descriptors): mean CIELAB (MATLAB ``rgb2lab``
   constants) and mean 1-based (X, Y) of every segment.
5. **Greedy assignment** (:func:`assign_invisible_planes`,
   docs/reference_algorithms.md#greedy-assignment-of-invisible-segments): invisible segments
   take, in increasing order of cost, the plane of the visible or already assigned invisible
   segment that minimises :math:`E = \lVert lab_s - lab_d\rVert^2 + (\lambda/S)^2 \lVert c_s - c_d\rVert^2`,
   with :math:`S = \sqrt{HW/K}` and :math:`\lambda = 10`.
6. **Apply** (:func:`apply_segment_planes`,
   docs/reference_algorithms.md#segment-planes item 4): ``v = max(a X + b Y + c, 0)`` (inf
   for a plane at infinity) replaces every unreliable pixel and every reliable pixel that differs
   from it by more than 50 m.

RANSAC draws its samples from an explicit :class:`numpy.random.Generator`, so results are
deterministic for a seed but not MATLAB's ``rng('default')`` stream; the completed depth agrees with
the reference statistically (docs/reference_algorithms.md#agreement-and-tolerances). The RANSAC
loop is vectorised: candidate triples are drawn in batches and scored by one matrix product, and
the sequential semantics (keep a sample only
if it strictly improves the inlier count; stop after the first iteration k where
:math:`1 - (1 - w^3)^k \ge 0.99`, :math:`w` the best inlier fraction so far) are evaluated on the
batch with cumulative maxima, so the statistics equal those of the one-sample-at-a-time loop.

Physical options (docs/reference_algorithms.md#quirks-kept-and-physical-options items 1-2), off
under ``preset="reference"``:

* ``planes="inverse_depth"``: a 3-D plane is linear in *inverse* depth in image coordinates, so
  fit ``a X + b Y + c = 1/depth`` (threshold 0.01 median(1/depth)); a plane value <= 0 is beyond the
  horizon and gives ``inf``.
* ``refill_nonpositive=True``: pixels that a plane clamped to depth <= 0 (fog-free holes, t = 1),
  together with the other plane-set pixels of those segments (``is_depth_invalid``), are refilled
  from the nearest remaining valid depth, with a :class:`UserWarning`.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numba
import numpy as np

from fogsim.camera.geometry import cityscapes_disparity_to_depth
from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image.depth_fill import fill_invalid_nearest
from fogsim.image.lab import rgb_to_lab_matlab
from fogsim.image.slic import slic_achanta
from fogsim.physics.checks import native

__all__ = [
    "CompletionResult", "SegmentPlanes", "PRESETS", "photo_consistency_mask",
    "fit_segment_planes", "segment_descriptors", "assign_invisible_planes",
    "apply_segment_planes", "depth_invalid_segments", "refill_nonpositive_segments",
    "complete_depth_stereoscopic", "complete_depth_nearest",
]

#: Foggy Cityscapes constants (docs/reference_algorithms.md#stereoscopic-depth-completion).
PHOTO_EPS = 12.0 / 255.0
SLIC_SEGMENTS = 2048
SLIC_COMPACTNESS = 10.0
MIN_KNOWN = 20
MIN_FRACTION = 0.6
THRESH_LARGE_M = 50.0
RANSAC_ALPHA = 1e-2
RANSAC_MAX_ITER = 2000
RANSAC_P = 0.99
LAMBDA = 10.0

#: ``preset`` -> defaults of (planes, refill_nonpositive).
PRESETS = {"reference": ("depth", False), "physical": ("inverse_depth", True)}
PLANE_MODES = ("depth", "inverse_depth")


@dataclass
class CompletionResult:
    """Output of a depth completion.

    Attributes
    ----------
    depth_m : ndarray (H, W) float64
        Completed z-depth in metres; ``inf`` for infinitely far (sky); 0 where a plane was clamped.
    is_depth_invalid : ndarray (H, W) bool
        Every pixel of every segment that contains a depth <= 0
        (docs/reference_algorithms.md#completion-outputs).
    info : dict
        Counts (``K``, ``visible_segments``, ``invisible_segments``, ``at_infinity_by_count``,
        ``n_unreliable``, ``n_invalid``, ``n_changed``, ``n_inf``, ``n_nonpositive``,
        ``n_clamped``, ``n_is_depth_invalid``, ``n_refilled``, ``ransac_iterations``), the options
        used, and per-stage wall-clock ``timings_s`` and process-time ``cpu_s``.
    labels : ndarray (H, W) int64 or None
        Segment labels 0..K-1 (SLIC); None for the ``nearest`` variant.
    unreliable : ndarray (H, W) bool or None
        The mask M_L (``nearest``: the p == 0 mask).
    """

    depth_m: np.ndarray
    is_depth_invalid: np.ndarray
    info: dict = field(default_factory=dict)
    labels: np.ndarray | None = None
    unreliable: np.ndarray | None = None


@dataclass
class SegmentPlanes:
    """Per-segment planes, K rows.

    Attributes
    ----------
    coef : ndarray (K, 3) float64
        (a, b, c) of ``a X + b Y + c`` (1-based X, Y); the value is depth in metres or inverse depth
        in 1/m (see ``mode``). NaN where the segment has no plane (yet).
    at_infinity : ndarray (K,) bool
        The plane is at infinity (value ``inf``).
    visible : ndarray (K,) bool
        Segment visible (docs/reference_algorithms.md#segment-planes item 1).
    mode : {"depth", "inverse_depth"}
    at_infinity_by_count : int
        Visible segments at infinity from the count test alone (no RANSAC).
    ransac_iterations : int
        Total RANSAC iterations over all segments.
    degenerate : int
        Segments whose reliable finite pixels are collinear (least-squares fallback; the reference
        would loop forever there).
    """

    coef: np.ndarray
    at_infinity: np.ndarray
    visible: np.ndarray
    mode: str = "depth"
    at_infinity_by_count: int = 0
    ransac_iterations: int = 0
    degenerate: int = 0


# ------------------------------------------------------------------------------------------------
# input checks

def _check_rgb(img: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise FogsimInputError(f"{name}: expected an (H, W, 3) uint8 RGB image, got {a.dtype} {a.shape}")
    return a


def _check_mask(mask: np.ndarray, shape: tuple[int, int], name: str) -> np.ndarray:
    m = np.asarray(mask)
    if m.shape != shape:
        raise FogsimInputError(f"{name}: shape {m.shape} does not match the image {shape}")
    if m.dtype != bool:
        raise FogsimInputError(f"{name}: expected a boolean mask, got {m.dtype}")
    return m


def _generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    if rng is None:
        return np.random.default_rng(0)
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise FogsimInputError(f"rng={rng!r}: expected a numpy.random.Generator, a seed >= 0 or None")


# ------------------------------------------------------------------------------------------------
# 5.1 photo-consistency

def photo_consistency_mask(left: np.ndarray, right: np.ndarray, disparity_px: np.ndarray,
                           invalid: np.ndarray, *, eps: float = PHOTO_EPS) -> np.ndarray:
    r"""Unreliable-pixel mask :math:`M_L` of the left/right colour check.

    As in docs/reference_algorithms.md#photo-consistency-mask.

    For every pixel (1-based column X, row Y) the match is :math:`x_R = \mathrm{round}(X - d)`
    (half away from zero). The pixel is photo-consistent iff :math:`1 \le x_R \le W` and
    :math:`\sum_c (R_{L,c}(Y, X) - R_{R,c}(Y, x_R))^2 \le \varepsilon^2` on [0, 1] colours
    (``value/255``). :math:`M_L` = not photo-consistent, or ``invalid``. Wang et al. (CVPR 2008)
    use this check to find occluded and mismatched pixels.

    Parameters
    ----------
    left, right : ndarray (H, W, 3) uint8
        Rectified stereo pair.
    disparity_px : ndarray (H, W) float
        Left-image disparity in pixels (any value where ``invalid``).
    invalid : ndarray (H, W) bool
        Pixels without a disparity (Cityscapes p == 0); always unreliable.
    eps : float
        Colour threshold on [0, 1] RGB (reference 12/255).

    Returns
    -------
    unreliable : ndarray (H, W) bool
        On hamburg_000000_046078, 492,010 pixels.
    """
    L = _check_rgb(left, "left")
    R = _check_rgb(right, "right")
    if R.shape != L.shape:
        raise FogsimInputError(f"right: shape {R.shape} does not match the left image {L.shape}")
    h, w = L.shape[:2]
    d = np.asarray(disparity_px, dtype=np.float64)
    if d.shape != (h, w):
        raise FogsimInputError(f"disparity_px: shape {d.shape} does not match the image {(h, w)}")
    inv = _check_mask(invalid, (h, w), "invalid")
    if not (np.isfinite(eps) and eps >= 0):
        raise FogsimInputError(f"eps={eps!r}: expected a colour threshold >= 0")
    return _photo_kernel(np.ascontiguousarray(L), np.ascontiguousarray(R),
                         np.ascontiguousarray(d), np.ascontiguousarray(inv), float(eps) * float(eps))


@numba.njit(cache=True)
def _photo_kernel(L, R, d, inv, eps2):  # pragma: no cover - numba
    h, w = d.shape
    out = np.empty((h, w), dtype=np.bool_)
    for yy in range(h):
        for xx in range(w):
            if inv[yy, xx]:
                out[yy, xx] = True
                continue
            dv = d[yy, xx]
            if not np.isfinite(dv):
                dv = 0.0
            x = (xx + 1.0) - dv
            # MATLAB round: half away from zero
            xr = math.floor(x + 0.5) if x >= 0 else -math.floor(-x + 0.5)
            inside = xr >= 1 and xr <= w
            col = int(min(max(xr, 1.0), float(w))) - 1
            ssd = 0.0
            for c in range(3):
                diff = L[yy, xx, c] / 255.0 - R[yy, col, c] / 255.0
                ssd += diff * diff
            out[yy, xx] = not (inside and ssd <= eps2)
    return out


# ------------------------------------------------------------------------------------------------
# segments

@numba.njit(cache=True)
def _group_segments(labels, unrel, depth, k):  # pragma: no cover - numba
    """Per-segment counts and the finite reliable pixels, grouped by segment, column-major.

    Returns size, n_known, n_finite, n_inf (reliable), starts (k + 1) and 1-based X, Y and depth
    of the finite reliable pixels, segment i owning ``starts[i]:starts[i + 1]``.
    """
    h, w = labels.shape
    size = np.zeros(k, dtype=np.int64)
    n_known = np.zeros(k, dtype=np.int64)
    n_fin = np.zeros(k, dtype=np.int64)
    n_inf = np.zeros(k, dtype=np.int64)
    for yy in range(h):
        for xx in range(w):
            i = labels[yy, xx]
            size[i] += 1
            if not unrel[yy, xx]:
                n_known[i] += 1
                d = depth[yy, xx]
                if np.isfinite(d):
                    n_fin[i] += 1
                elif d > 0:
                    n_inf[i] += 1
    starts = np.zeros(k + 1, dtype=np.int64)
    for i in range(k):
        starts[i + 1] = starts[i] + n_fin[i]
    pos = starts[:k].copy()
    m = starts[k]
    X = np.empty(m, dtype=np.float64)
    Y = np.empty(m, dtype=np.float64)
    Z = np.empty(m, dtype=np.float64)
    for xx in range(w):  # column-major: MATLAB's linear order
        for yy in range(h):
            if unrel[yy, xx]:
                continue
            d = depth[yy, xx]
            if not np.isfinite(d):
                continue
            i = labels[yy, xx]
            j = pos[i]
            X[j] = xx + 1.0
            Y[j] = yy + 1.0
            Z[j] = d
            pos[i] = j + 1
    return size, n_known, n_fin, n_inf, starts, X, Y, Z


def _fit_normal_equations(X, Y, Z):
    A = np.stack([X, Y, np.ones_like(X)], axis=1)
    ata = A.T @ A
    atz = A.T @ Z
    try:
        return np.linalg.solve(ata, atz)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, Z, rcond=None)[0]


@numba.njit(cache=True)
def _ransac_scan(X, Y, Z, theta, tri, k0, best0, max_iter, log_fail):  # pragma: no cover - numba
    """Run sequential RANSAC iterations on pre-drawn index triples.

    Returns (iterations done, best count, a, b, c, improved, stopped). A triple whose points are
    collinear (or repeat) is a redraw, not an iteration. Counting stops early once the candidate
    can no longer beat ``best`` (its exact count is then irrelevant to the result).
    """
    P = X.shape[0]
    k = k0
    best = best0
    ba = 0.0
    bb = 0.0
    bc = 0.0
    improved = False
    stopped = False
    for t in range(tri.shape[0]):
        i0 = tri[t, 0]
        i1 = tri[t, 1]
        i2 = tri[t, 2]
        x0 = X[i0]
        y0 = Y[i0]
        z0 = Z[i0]
        ux = X[i1] - x0
        uy = Y[i1] - y0
        uz = Z[i1] - z0
        vx = X[i2] - x0
        vy = Y[i2] - y0
        vz = Z[i2] - z0
        nz = ux * vy - uy * vx
        if nz == 0.0:
            continue
        a = -(uy * vz - uz * vy) / nz
        b = -(uz * vx - ux * vz) / nz
        c = z0 - a * x0 - b * y0
        cnt = 0
        q = 0
        while q < P:
            qe = min(q + 256, P)
            for j in range(q, qe):
                r = X[j] * a + Y[j] * b + c - Z[j]
                if abs(r) <= theta:
                    cnt += 1
            q = qe
            if cnt + (P - q) <= best:
                break
        k += 1
        if cnt > best:
            best = cnt
            ba = a
            bb = b
            bc = c
            improved = True
        w3 = (best / P) ** 3
        if w3 >= 1.0 or k * math.log1p(-w3) <= log_fail or k >= max_iter:
            stopped = True
            break
    return k, best, ba, bb, bc, improved, stopped


@numba.njit(cache=True)
def _inliers(X, Y, Z, a, b, c, theta):  # pragma: no cover - numba
    out = np.empty(X.shape[0], dtype=np.bool_)
    for j in range(X.shape[0]):
        out[j] = abs(X[j] * a + Y[j] * b + c - Z[j]) <= theta
    return out


def _ransac_plane(X, Y, Z, theta, rng, max_iter, p_conf):
    """Best-inlier mask of a sequential RANSAC on batches of random triples (module docstring)."""
    P = X.shape[0]
    best = 0
    plane = (0.0, 0.0, 0.0)
    k = 0
    batch = 32
    log_fail = math.log(1.0 - p_conf)
    idle = 0
    while k < max_iter:
        tri = rng.integers(0, P, size=(batch, 3))
        k_new, best_new, a, b, c, improved, stopped = _ransac_scan(
            X, Y, Z, theta, tri, k, best, max_iter, log_fail)
        if improved:
            plane = (a, b, c)
        best = best_new
        if k_new == k:
            idle += 1
            if idle >= 3 and np.linalg.matrix_rank(np.stack([X, Y, np.ones_like(X)], axis=1)) < 3:
                return None, k
        else:
            idle = 0
        k = k_new
        if stopped:
            break
        w3 = (best / P) ** 3
        need = max_iter if w3 <= 0.0 else int(math.ceil(log_fail / math.log1p(-min(w3, 1 - 1e-16))))
        batch = int(min(max(need - k, 16), max_iter - k + 16, 1024))
    if best == 0:
        return None, k
    return _inliers(X, Y, Z, plane[0], plane[1], plane[2], theta), k


def fit_segment_planes(depth_m: np.ndarray, unreliable: np.ndarray, labels: np.ndarray, *,
                       rng: np.random.Generator | int | None = None, planes: str = "depth",
                       n_segments: int | None = None) -> SegmentPlanes:
    r"""Per-segment RANSAC planes of the visible segments.

    As in docs/reference_algorithms.md#segment-planes, items 1-3.

    Segment i is visible iff #reliable >= max(20, 0.6 #segment). Its reliable pixels split into
    finite and infinite depth; if the infinite ones outnumber the finite ones the plane is at
    infinity (no random numbers drawn). Otherwise RANSAC (Fischler & Bolles 1981) on the finite
    reliable pixels in column-major order, data (X, Y, z) with 1-based X, Y and z = depth
    (``planes="depth"``) or 1/depth (``"inverse_depth"``): threshold 0.01 median(z), samples of 3
    non-collinear points, plane through them, inliers ``|a X + b Y + c - z| <= theta``, keep only
    strict improvements, stop after iteration k once :math:`1 - (1 - w^3)^k \ge 0.99` or after
    2000 iterations; final plane by least squares (normal equations) on the best inliers; at
    infinity if the infinite pixels outnumber those inliers.

    Parameters
    ----------
    depth_m : ndarray (H, W) float64
        Raw depth in metres (``inf`` = infinitely far); values under ``unreliable`` are ignored.
    unreliable : ndarray (H, W) bool
        :math:`M_L`.
    labels : ndarray (H, W) int
        Segment labels 0..K-1.
    rng : Generator or int or None
        Random source of RANSAC (None: seed 0).
    planes : {"depth", "inverse_depth"}
        Quantity the planes are linear in.

    Returns
    -------
    SegmentPlanes
        Invisible segments have NaN coefficients.
    """
    if planes not in PLANE_MODES:
        raise FogsimInputError(f"planes={planes!r}: expected one of {', '.join(PLANE_MODES)}")
    gen = _generator(rng)
    depth = np.asarray(depth_m, dtype=np.float64)
    h, w = depth.shape
    unrel = _check_mask(unreliable, (h, w), "unreliable")
    lab = np.ascontiguousarray(labels, dtype=np.int64)
    if lab.shape != (h, w):
        raise FogsimInputError(f"labels: shape {lab.shape} does not match the depth {(h, w)}")
    k_seg = int(lab.max()) + 1 if n_segments is None else int(n_segments)
    size, n_known, n_fin, n_inf, fin_starts, Xall, Yall, Zall = _group_segments(
        lab, np.ascontiguousarray(unrel), np.ascontiguousarray(depth), k_seg)
    visible = n_known >= np.maximum(MIN_KNOWN, MIN_FRACTION * size)
    coef = np.full((k_seg, 3), np.nan)
    at_inf = np.zeros(k_seg, dtype=bool)
    by_count = visible & (n_inf > n_fin)
    at_inf[by_count] = True
    if planes == "inverse_depth":
        Zall = 1.0 / Zall
    total_iter = 0
    degenerate = 0
    for i in np.flatnonzero(visible & ~by_count):
        s, e = fin_starts[i], fin_starts[i + 1]
        X, Y, Z = Xall[s:e], Yall[s:e], Zall[s:e]
        theta = RANSAC_ALPHA * float(np.median(Z))
        mask, iters = (None, 0) if Z.shape[0] < 3 else _ransac_plane(
            X, Y, Z, theta, gen, RANSAC_MAX_ITER, RANSAC_P)
        total_iter += iters
        if mask is None:  # collinear data: least squares on all, as the only defined plane
            degenerate += 1
            A = np.stack([X, Y, np.ones_like(X)], axis=1)
            pl = np.linalg.lstsq(A, Z, rcond=None)[0]
            n_best = int((np.abs(A @ pl - Z) <= theta).sum())
        else:
            pl = _fit_normal_equations(X[mask], Y[mask], Z[mask])
            n_best = int(mask.sum())
        coef[i] = pl
        if n_inf[i] > n_best:
            at_inf[i] = True
    return SegmentPlanes(coef=coef, at_infinity=at_inf, visible=visible, mode=planes,
                         at_infinity_by_count=int(by_count.sum()), ransac_iterations=total_iter,
                         degenerate=degenerate)


# ------------------------------------------------------------------------------------------------
# 5.4 descriptors and 5.5 greedy assignment

def segment_descriptors(image_u8: np.ndarray, labels: np.ndarray,
                        n_segments: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean CIELAB and 1-based centroid of every segment.

    As in docs/reference_algorithms.md#segment-descriptors.

    The colour is MATLAB ``rgb2lab`` of the [0, 1] image
    (:func:`fogsim.image.lab.rgb_to_lab_matlab`), averaged over the segment; the centroid is the
    mean 1-based (X, Y) = (column, row) of its pixels.

    Returns
    -------
    lab_mean : ndarray (K, 3) float64
    centroid_xy : ndarray (K, 2) float64
    """
    img = _check_rgb(image_u8, "image")
    lab_img = rgb_to_lab_matlab(img)
    lab = np.ascontiguousarray(labels, dtype=np.int64)
    if lab.shape != img.shape[:2]:
        raise FogsimInputError(f"labels: shape {lab.shape} does not match the image {img.shape[:2]}")
    k = int(lab.max()) + 1 if n_segments is None else int(n_segments)
    sums = _segment_sums(lab, np.ascontiguousarray(lab_img), k)
    cnt = np.where(sums[:, 0] > 0, sums[:, 0], 1.0)[:, None]
    return sums[:, 1:4] / cnt, sums[:, 4:6] / cnt


@numba.njit(cache=True)
def _segment_sums(labels, lab_img, k):  # pragma: no cover - numba
    """Per segment: pixel count, sums of L, a, b and of the 1-based X, Y (row-major order)."""
    h, w = labels.shape
    out = np.zeros((k, 6), dtype=np.float64)
    for yy in range(h):
        for xx in range(w):
            i = labels[yy, xx]
            out[i, 0] += 1.0
            out[i, 1] += lab_img[yy, xx, 0]
            out[i, 2] += lab_img[yy, xx, 1]
            out[i, 3] += lab_img[yy, xx, 2]
            out[i, 4] += xx + 1.0
            out[i, 5] += yy + 1.0
    return out


def assign_invisible_planes(lab_mean: np.ndarray, centroid_xy: np.ndarray, visible: np.ndarray,
                            image_shape: tuple[int, int], *, compactness: float = LAMBDA) -> np.ndarray:
    r"""Greedy plane sources of the invisible segments.

    As in docs/reference_algorithms.md#greedy-assignment-of-invisible-segments.

    Cost from source s to destination d:
    :math:`E(s, d) = \lVert lab_s - lab_d \rVert^2 + (\lambda/S)^2 \lVert c_s - c_d \rVert^2`,
    :math:`S = \sqrt{HW/K}`. Each round takes the unmatched invisible destination with the smallest
    current best cost (first on ties) and copies the plane of its best visible source if that cost
    is <= the best, else of its best already matched invisible source; the destination then becomes
    a source (strict improvements of the invisible bests). Cf. the greedy propagation of Wang et
    al. (CVPR 2008).

    Parameters
    ----------
    lab_mean, centroid_xy : ndarray (K, 3), (K, 2)
        From :func:`segment_descriptors`.
    visible : ndarray (K,) bool
    image_shape : (H, W)
    compactness : float
        lambda (reference 10).

    Returns
    -------
    source : ndarray (K,) int64
        For every segment the *visible* segment whose plane it ends up with (itself when visible);
        requires at least one visible segment.
    """
    vis = np.asarray(visible, dtype=bool)
    k = vis.shape[0]
    vis_ids = np.flatnonzero(vis)
    inv_ids = np.flatnonzero(~vis)
    source = np.arange(k, dtype=np.int64)
    if inv_ids.size == 0:
        return source
    if vis_ids.size == 0:
        raise FogsimInputError("visible: no visible segment to take planes from")
    h, w = int(image_shape[0]), int(image_shape[1])
    S = math.sqrt(h * w / k)
    wxy = (compactness / S) ** 2
    lm = np.ascontiguousarray(lab_mean, dtype=np.float64)
    cm = np.ascontiguousarray(centroid_xy, dtype=np.float64)
    _greedy_kernel(lm, cm, vis_ids, inv_ids, wxy, source)
    return source


@numba.njit(cache=True, inline="always")
def _cost(lab, cen, s, d, wxy):  # pragma: no cover - numba
    dl0 = lab[s, 0] - lab[d, 0]
    dl1 = lab[s, 1] - lab[d, 1]
    dl2 = lab[s, 2] - lab[d, 2]
    dx = cen[s, 0] - cen[d, 0]
    dy = cen[s, 1] - cen[d, 1]
    return (dl0 * dl0 + dl1 * dl1 + dl2 * dl2) + wxy * (dx * dx + dy * dy)


@numba.njit(cache=True)
def _greedy_kernel(lab, cen, vis_ids, inv_ids, wxy, source):  # pragma: no cover - numba
    u = inv_ids.shape[0]
    best_vis = np.full(u, np.inf)
    arg_vis = np.zeros(u, dtype=np.int64)
    for jd in range(u):
        d = inv_ids[jd]
        for sv in vis_ids:
            e = _cost(lab, cen, sv, d, wxy)
            if e < best_vis[jd]:  # first index on ties
                best_vis[jd] = e
                arg_vis[jd] = sv
    best_inv = np.full(u, np.inf)
    arg_inv = np.full(u, -1, dtype=np.int64)
    best = best_vis.copy()
    matched = np.zeros(u, dtype=np.bool_)
    for _ in range(u):
        j = -1
        bj = np.inf
        for q in range(u):
            if not matched[q] and (j < 0 or best[q] < bj):
                j = q
                bj = best[q]
        if best_vis[j] <= best[j]:
            source[inv_ids[j]] = arg_vis[j]
        else:
            source[inv_ids[j]] = source[inv_ids[arg_inv[j]]]
        s = inv_ids[j]
        for q in range(u):
            e = np.inf if q == j else _cost(lab, cen, s, inv_ids[q], wxy)
            if e < best_inv[q]:
                best_inv[q] = e
                arg_inv[q] = j
            if best_inv[q] < best[q]:
                best[q] = best_inv[q]
        matched[j] = True


# ------------------------------------------------------------------------------------------------
# applying planes

@numba.njit(cache=True)
def _apply_kernel(depth, unrel, labels, coef, at_inf, has, inverse, thresh):  # pragma: no cover
    h, w = depth.shape
    out = depth.copy()
    clamped = np.zeros((h, w), dtype=np.bool_)
    for yy in range(h):
        Y = yy + 1.0
        for xx in range(w):
            k = labels[yy, xx]
            if not has[k]:
                continue
            clamp = False
            if at_inf[k]:
                v = np.inf
            else:
                v = (xx + 1.0) * coef[k, 0] + Y * coef[k, 1] + coef[k, 2]
                if v <= 0.0:
                    v = 0.0
                    clamp = True
                if inverse:
                    v = 1.0 / v if v > 0.0 else np.inf
            cur = depth[yy, xx]
            # |v - cur| > thresh is False for inf - inf (NaN), as in MATLAB
            if unrel[yy, xx] or abs(v - cur) > thresh:
                out[yy, xx] = v
                clamped[yy, xx] = clamp
    return out, clamped


def apply_segment_planes(depth_m: np.ndarray, unreliable: np.ndarray, labels: np.ndarray,
                         plane_coef: np.ndarray, plane_at_infinity: np.ndarray, *,
                         mode: str = "depth", return_clamped: bool = False):
    """Apply one plane per segment (docs/reference_algorithms.md#segment-planes item 4).

    ``v = max(a X + b Y + c, 0)`` with 1-based X, Y (``inf`` for a plane at infinity; in
    ``inverse_depth`` mode the depth is ``1/v``) replaces every unreliable pixel and every reliable
    pixel with ``|v - depth| > 50 m``; ``inf - inf`` compares false, so infinite pixels under an
    infinite plane stay.

    Returns
    -------
    depth : ndarray (H, W) float64
        A new array.
    clamped : ndarray (H, W) bool
        Only with ``return_clamped=True``: pixels set from a plane value <= 0 (depth 0 in
        ``depth`` mode, ``inf`` in ``inverse_depth`` mode).
    """
    if mode not in PLANE_MODES:
        raise FogsimInputError(f"mode={mode!r}: expected one of {', '.join(PLANE_MODES)}")
    depth = np.ascontiguousarray(depth_m, dtype=np.float64)
    lab = np.ascontiguousarray(labels, dtype=np.int64)
    unrel = _check_mask(unreliable, depth.shape, "unreliable")
    coef = np.ascontiguousarray(plane_coef, dtype=np.float64)
    at_inf = np.ascontiguousarray(plane_at_infinity, dtype=bool)
    has = ~np.isnan(coef).any(axis=1) | at_inf
    out, clamped = _apply_kernel(depth, np.ascontiguousarray(unrel), lab, np.nan_to_num(coef),
                                 at_inf, has, mode == "inverse_depth", THRESH_LARGE_M)
    return (out, clamped) if return_clamped else out


def depth_invalid_segments(depth_m: np.ndarray, labels: np.ndarray,
                           n_segments: int | None = None) -> np.ndarray:
    """``is_depth_invalid``: every pixel of every segment with a depth <= 0.

    As in docs/reference_algorithms.md#completion-outputs.
    """
    lab = np.asarray(labels)
    k = int(lab.max()) + 1 if n_segments is None else int(n_segments)
    bad = np.zeros(k, dtype=bool)
    bad[lab[np.asarray(depth_m) <= 0]] = True
    return bad[lab]


def refill_nonpositive_segments(depth_m: np.ndarray, raw_depth_m: np.ndarray, labels: np.ndarray,
                                is_depth_invalid: np.ndarray | None = None,
                                clamped: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Physical fix of quirks 2-3: refill clamped planes from the nearest valid depth.

    Quirks as numbered in docs/reference_algorithms.md#quirks-kept-and-physical-options.

    In the segments of ``is_depth_invalid`` (default: :func:`depth_invalid_segments`, extended by
    the segments of ``clamped``), the pixels whose depth the completion changed, every pixel with
    depth <= 0 and every ``clamped`` pixel take the depth of the Euclidean-nearest other pixel
    (:func:`fogsim.image.depth_fill.fill_invalid_nearest`), so no plane clamped at 0 leaves a
    fog-free hole (or, for inverse-depth planes, a spurious patch of sky).

    Returns
    -------
    depth : ndarray (H, W) float64
    n_refilled : int
        0 (and the input unchanged) when there is nothing to refill or nothing to fill from.
    """
    out = np.asarray(depth_m, dtype=np.float64)
    z0 = np.asarray(raw_depth_m, dtype=np.float64)
    bad = out <= 0 if clamped is None else (out <= 0) | np.asarray(clamped, dtype=bool)
    inv = depth_invalid_segments(np.where(bad, 0.0, 1.0), labels) if is_depth_invalid is None \
        else is_depth_invalid
    with np.errstate(invalid="ignore"):
        changed = ~((out == z0) | (np.isinf(out) & np.isinf(z0)))
    fill = (inv & changed) | bad
    if not fill.any() or fill.all():
        return out, 0
    return fill_invalid_nearest(out, fill), int(fill.sum())


# ------------------------------------------------------------------------------------------------
# entry points

def _depth_and_disparity(depth: object, intrinsics: Intrinsics, invalid: np.ndarray | None,
                         shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(depth_m with inf at invalid pixels, invalid mask, disparity_px)."""
    if not isinstance(intrinsics, Intrinsics):
        raise FogsimInputError(f"intrinsics={intrinsics!r}: expected a fogsim Intrinsics")
    if hasattr(depth, "depth_m") and hasattr(depth, "invalid"):  # fogsim.io.depth.DepthMap
        if invalid is None:
            invalid = depth.invalid
        depth = depth.depth_m
    arr = native(np.asarray(depth))
    if arr.shape != shape:
        raise FogsimInputError(f"depth: shape {arr.shape} does not match the image {shape}")
    if intrinsics.baseline_m is None:
        raise FogsimInputError("intrinsics: no stereo baseline_m; stereoscopic completion needs "
                               "the baseline (Cityscapes camera JSON extrinsic.baseline)")
    bf = intrinsics.baseline_m * intrinsics.fx
    if arr.dtype == np.uint16:
        if invalid is not None:
            raise FogsimInputError("invalid: not allowed with raw uint16 disparity (p == 0 is invalid)")
        z, inv = cityscapes_disparity_to_depth(arr, intrinsics)
        disp = (arr.astype(np.float64) - 1.0) / 256.0
        return z, inv, disp
    if not np.issubdtype(arr.dtype, np.floating):
        raise FogsimInputError(f"depth: expected raw uint16 Cityscapes disparity or float metres, "
                               f"got {arr.dtype}")
    z = arr.astype(np.float64)
    inv = np.isnan(z)
    if invalid is not None:
        inv = inv | _check_mask(invalid, shape, "invalid")
    if (z[~inv] <= 0).any() or np.isneginf(z).any():
        raise FogsimInputError("depth: valid pixels must be > 0 m (inf for infinitely far)")
    z = np.where(inv, np.inf, z)
    with np.errstate(divide="ignore"):
        disp = np.where(inv, 0.0, bf / z)
    return z, inv, disp


def _too_small_for_completion(w: int, h: int) -> FogsimInputError:
    """The one message of an image too small for the stereoscopic completion (its superpixels)."""
    return FogsimInputError(f"left: a {w}x{h} image is too small for stereoscopic completion "
                            f"(its {SLIC_SEGMENTS} superpixels need at least 2 pixels per side, "
                            f"{(SLIC_SEGMENTS + 3) // 4} pixels and a grid of them); use the "
                            "nearest completion")


def complete_depth_stereoscopic(left: np.ndarray, right: np.ndarray, depth: object,
                                intrinsics: Intrinsics, *, invalid: np.ndarray | None = None,
                                rng: np.random.Generator | int | None = None,
                                preset: str = "reference", planes: str | None = None,
                                refill_nonpositive: bool | None = None) -> CompletionResult:
    """Stereoscopic depth completion of Foggy Cityscapes (see the module docstring).

    Parameters
    ----------
    left, right : ndarray (H, W, 3) uint8
        Rectified stereo pair (sRGB). The left image is the SLIC input and the reference view.
    depth : ndarray (H, W) uint16, or float ndarray, or DepthMap
        Raw Cityscapes disparity PNG values p (p == 0 invalid, p == 1 infinitely far, else
        d = (p - 1)/256 px); or metric z-depth (``inf`` = infinitely far, NaN or ``invalid`` =
        unknown), converted to disparity ``B fx / z`` for the colour check; or a
        :class:`fogsim.io.depth.DepthMap`.
    intrinsics : Intrinsics
        Needs ``fx`` and ``baseline_m``.
    invalid : ndarray (H, W) bool, optional
        Unknown pixels of a float depth.
    rng : Generator or int or None
        RANSAC random source or seed; None means seed 0. Same seed, same result.
    preset : {"reference", "physical"}
        Defaults for ``planes`` and ``refill_nonpositive``: reference = ("depth", False), the Foggy
        Cityscapes behaviour; physical = ("inverse_depth", True)
        (docs/reference_algorithms.md#quirks-kept-and-physical-options items 1-2).
    planes : {"depth", "inverse_depth"}, optional
        Quantity the segment planes are linear in.
    refill_nonpositive : bool, optional
        Refill pixels that planes set in segments with depth <= 0 from the nearest other valid depth
        (with a warning).

    Returns
    -------
    CompletionResult
        ``info`` holds ``K``, ``visible_segments``, ``invisible_segments``,
        ``at_infinity_by_count``, ``n_unreliable``, ``n_changed``, ``n_inf``, ``n_nonpositive``,
        ``n_clamped``, ``n_is_depth_invalid``, ``n_refilled``, ``ransac_iterations``, the
        options, and the wall-clock ``timings_s`` and process ``cpu_s`` of the stages (slic, mask,
        ransac, assignment, apply, total). On hamburg_000000_046078:
        K = 2052, 1608 visible and 444 invisible segments, |M_L| = 492,010.
    """
    t_start, c_start = time.perf_counter(), time.process_time()
    if preset not in PRESETS:
        raise FogsimInputError(f"preset={preset!r}: expected one of {', '.join(PRESETS)}")
    planes = PRESETS[preset][0] if planes is None else planes
    refill = PRESETS[preset][1] if refill_nonpositive is None else refill_nonpositive
    if planes not in PLANE_MODES:
        raise FogsimInputError(f"planes={planes!r}: expected one of {', '.join(PLANE_MODES)}")
    if not isinstance(refill, (bool, np.bool_)):
        raise FogsimInputError(f"refill_nonpositive={refill_nonpositive!r}: expected True or False")
    L = _check_rgb(left, "left")
    R = _check_rgb(right, "right")
    if R.shape != L.shape:
        raise FogsimInputError(f"right: shape {R.shape} does not match the left image {L.shape}")
    h, w = L.shape[:2]
    if min(h, w) < 2:  # SLIC's own check, said here in the completion's terms
        raise _too_small_for_completion(w, h)
    gen = _generator(rng)
    z0, inv, disp = _depth_and_disparity(depth, intrinsics, invalid, (h, w))
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}

    t, c = time.perf_counter(), time.process_time()
    unrel = photo_consistency_mask(L, R, disp, inv)
    timings["mask"], cpu["mask"] = time.perf_counter() - t, time.process_time() - c
    t, c = time.perf_counter(), time.process_time()
    try:
        labels = slic_achanta(L, SLIC_SEGMENTS, SLIC_COMPACTNESS)
    except FogsimInputError as exc:
        if not str(exc).startswith("n_segments="):
            raise
        # the segment count is fixed by the method, not the caller's: say what is wrong
        raise _too_small_for_completion(w, h) from None
    k_seg = int(labels.max()) + 1
    timings["slic"], cpu["slic"] = time.perf_counter() - t, time.process_time() - c
    t, c = time.perf_counter(), time.process_time()
    pl = fit_segment_planes(z0, unrel, labels, rng=gen, planes=planes, n_segments=k_seg)
    timings["ransac"], cpu["ransac"] = time.perf_counter() - t, time.process_time() - c
    n_vis = int(pl.visible.sum())
    info: dict = {"K": k_seg, "visible_segments": n_vis, "invisible_segments": k_seg - n_vis,
                  "at_infinity_by_count": pl.at_infinity_by_count,
                  "n_unreliable": int(unrel.sum()), "n_invalid": int(inv.sum()),
                  "ransac_iterations": pl.ransac_iterations, "degenerate_segments": pl.degenerate,
                  "preset": preset, "planes": planes, "refill_nonpositive": bool(refill)}
    if n_vis == 0:
        warnings.warn("depth completion: no visible segment; falling back to nearest-neighbour "
                      "fill (the reference behaviour is undefined here)", UserWarning, stacklevel=2)
        out = fill_invalid_nearest(z0, inv)
        clamped = np.zeros((h, w), dtype=bool)
        info["fallback"] = "nearest"
        timings["assignment"] = timings["apply"] = cpu["assignment"] = cpu["apply"] = 0.0
    else:
        t, c = time.perf_counter(), time.process_time()
        lab_mean, cen = segment_descriptors(L, labels, k_seg)
        src = assign_invisible_planes(lab_mean, cen, pl.visible, (h, w))
        coef = pl.coef[src]
        at_inf = pl.at_infinity[src]
        timings["assignment"], cpu["assignment"] = time.perf_counter() - t, time.process_time() - c
        t, c = time.perf_counter(), time.process_time()
        out, clamped = apply_segment_planes(z0, unrel, labels, coef, at_inf, mode=planes,
                                            return_clamped=True)
        timings["apply"], cpu["apply"] = time.perf_counter() - t, time.process_time() - c
    is_invalid = depth_invalid_segments(out, labels, k_seg)
    nonpos = out <= 0
    info["n_nonpositive"] = int(nonpos.sum())
    info["n_is_depth_invalid"] = int(is_invalid.sum())
    info["n_clamped"] = int(clamped.sum())
    info["n_refilled"] = 0
    if refill and clamped.any():
        out, n_fill = refill_nonpositive_segments(out, z0, labels, None, clamped)
        info["n_refilled"] = n_fill
        if n_fill:
            warnings.warn(f"depth completion: {info['n_clamped']} px had a plane value <= 0; "
                          f"refilled {n_fill} px from the nearest valid depth", UserWarning,
                          stacklevel=2)
    with np.errstate(invalid="ignore"):
        same = (out == z0) | (np.isinf(out) & np.isinf(z0))
    info["n_changed"] = int((~same).sum())
    info["n_inf"] = int(np.isinf(out).sum())
    timings["total"], cpu["total"] = time.perf_counter() - t_start, time.process_time() - c_start
    info["timings_s"] = timings
    info["cpu_s"] = cpu
    return CompletionResult(depth_m=out, is_depth_invalid=is_invalid, info=info, labels=labels,
                            unreliable=unrel)


def complete_depth_nearest(depth: object, intrinsics: Intrinsics | None = None, *,
                           invalid: np.ndarray | None = None) -> CompletionResult:
    """The Foggy Cityscapes ``nearest`` baseline (docs/reference_algorithms.md#nearest-baseline).

    Only unknown pixels (Cityscapes p == 0) are filled, each with the depth of the
    Euclidean-nearest known pixel (which may be ``inf``) by
    :func:`fogsim.image.depth_fill.fill_invalid_nearest`; no colour check, no segments. Ties are
    broken by ``scipy.ndimage.distance_transform_edt`` (MATLAB ``knnsearch`` may differ on ~0.1 %).

    Parameters
    ----------
    depth : ndarray (H, W) uint16, or float ndarray, or DepthMap
        Raw Cityscapes disparity (needs ``intrinsics`` with a baseline), or z-depth in metres
        (>= 0, ``inf`` for sky) with NaN / ``invalid`` marking unknown pixels.
    intrinsics : Intrinsics, optional
        Needed for raw disparity.
    invalid : ndarray (H, W) bool, optional

    Returns
    -------
    CompletionResult
        ``is_depth_invalid`` is all False; ``info`` has ``n_invalid``, ``n_inf``, ``timings_s``.
    """
    t0 = time.perf_counter()
    if hasattr(depth, "depth_m") and hasattr(depth, "invalid"):
        if invalid is None:
            invalid = depth.invalid
        depth = depth.depth_m
    arr = native(np.asarray(depth))
    if arr.ndim != 2:
        raise FogsimInputError(f"depth: expected an (H, W) array, got shape {arr.shape}")
    if arr.dtype == np.uint16:
        if intrinsics is None:
            raise FogsimInputError("intrinsics: raw Cityscapes disparity needs the camera (baseline, fx)")
        if invalid is not None:
            raise FogsimInputError("invalid: not allowed with raw uint16 disparity (p == 0 is invalid)")
        z, inv = cityscapes_disparity_to_depth(arr, intrinsics)
    elif np.issubdtype(arr.dtype, np.floating):
        z = arr.astype(np.float64)
        inv = np.isnan(z)
        if invalid is not None:
            inv = inv | _check_mask(invalid, arr.shape, "invalid")
        negative = (z < 0) & ~inv  # -inf too; the pixels to fill may hold anything
        if negative.any():
            raise FogsimInputError(f"depth: {int(negative.sum())} known pixels are negative (min "
                                   f"{float(z[negative].min()):g}); expected z-depth in metres >= 0 "
                                   "(inf for sky, NaN or invalid= for unknown)")
    else:
        raise FogsimInputError(f"depth: expected raw uint16 Cityscapes disparity or float metres, "
                               f"got {arr.dtype}")
    out = fill_invalid_nearest(z, inv)
    info = {"n_invalid": int(inv.sum()), "n_inf": int(np.isinf(out).sum()),
            "timings_s": {"total": time.perf_counter() - t0}}
    return CompletionResult(depth_m=out, is_depth_invalid=np.zeros(arr.shape, dtype=bool),
                            info=info, labels=None, unreliable=inv)
