r"""Fog density of one image with depth: extinction, MOR and airlight by a robust fit of the
atmospheric scattering model (``docs/estimate.md#with-depth-a-physical-fit``).

The model (Koschmieder; ``docs/physics.md#atmospheric-scattering-model-koschmieder``) is

.. math:: I = J\,t + A\,(1 - t), \qquad t = e^{-\beta d}

with the foggy image :math:`I`, the clear image :math:`J`, the airlight :math:`A` and the ray
distance :math:`d`. Both estimators work on distance bins (geometric, far/near edge 1.2, merged
until each holds ``min_bin_pixels``) and fit :math:`\beta` to per-bin statistics, with the bin's
mean :math:`\bar T_k(\beta)` of :math:`e^{-\beta d}` over its distance quantiles:

``clear_regression`` (the clear image is known)
    The airlight from a robust fit of the model to all pixels at once (:func:`global_fit`:
    grid over :math:`\beta`, then ``scipy.optimize.least_squares``, ``soft_l1`` loss); then every
    pixel's transmittance as the least-squares slope of :math:`I - A` on :math:`J - A` over its
    three channels, :math:`t_p = (I_p - A)\cdot(J_p - A) / |J_p - A|^2`
    (:func:`pixel_transmittance`; pixels whose clear colour lies near the airlight are left out);
    the bin's median :math:`t_k`; and the robust weighted fit of :math:`t_k = s\,\bar T_k(\beta)`
    (``s = 1``, or fitted with ``fit_dimming``). The median makes it robust to a refined
    transmittance (guided filter, DBF), which a per-bin regression of :math:`I` on :math:`J` is
    not: there :math:`t` follows the clear image's colours.
``dark_channel_profile`` (no clear image)
    The dark channel :math:`\min_c I_c / A_c` (:math:`A` from the sky pixels, which show it, else
    :func:`fogsim.image.airlight.estimate_airlight_dcp` of the foggy image) has in each bin a
    lower percentile :math:`q_k = a (1 - \bar T_k) + m \bar T_k` with the dark-channel prior's
    dark end :math:`m \approx 0` (He et al. 2009; ``dark_end``: 0.05 of the airlight on sRGB
    values, 0.004 in linear light). Bins of a scene without dark pixels lie
    above this lower envelope, so residuals above the model weigh less (``above_weight``);
    pixels next to depth edges (``edge_margin_px``, 2 px) and on the far side of one within the
    refinement's reach (``far_margin_px``, 20 px from a larger side of 256 px up, less below:
    :func:`auto_far_margin`; :func:`far_side_of_depth_edges`) are left out:
    a refinement gives them the near side's larger transmittance, they look clearer than their
    distance and would drag the lower envelope down. (:math:`\ln\beta`, :math:`a` [, :math:`m`]) are fitted from a grid
    start with ``scipy.optimize.least_squares`` (the bins under ``soft_l1``) and a Gaussian prior
    :math:`a \approx 1`; a far tail of bins far below the profile (wrong depth: a stereo
    disparity of 1-2 px) is left out and the profile refitted (:func:`_far_tail`).

The 95 % interval of :math:`\beta` is a seeded bootstrap over the distance bins (``ci="bootstrap"``)
or the Jacobian's normal approximation in :math:`\ln\beta` (``ci="jacobian"``); the dark-channel
profile's interval also holds the prior's systematic error (``prior_error``, 10 %, added in
quadrature in :math:`\ln\beta`).

Colour space (``space``): Foggy Cityscapes composes on sRGB code values (``"srgb"``), fogsim's
physical mode, the path tracer and a real camera in linear light (``"linear"``, the default).
uint8 / uint16 input is sRGB-encoded and decoded for ``"linear"``; float input is taken as linear
radiance (any scale, HDR) for ``"linear"`` and as sRGB-encoded values in [0, 1] for ``"srgb"``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import as_generator, int_scalar, native, real_array, real_scalar

SPACES = ("linear", "srgb")
METHODS = ("auto", "clear_regression", "dark_channel_profile")
CI_METHODS = ("bootstrap", "jacobian", "none")
LN20 = math.log(20.0)

#: Fewest distance bins the fits accept.
MIN_BINS = 4
#: Lower and upper ends of the beta grid (1/m): MOR 30 km .. 3 m.
BETA_GRID = (1e-4, 1.0)
#: The ends of the beta search (the fits' bounds, two e-folds beyond :data:`BETA_GRID`).
BETA_BOUNDS = (math.exp(math.log(BETA_GRID[0]) - 2), math.exp(math.log(BETA_GRID[1]) + 2))


@dataclass(frozen=True)
class FogEstimate:
    """What :func:`estimate_fog` found.

    Attributes
    ----------
    beta_per_m : float
        Extinction coefficient (1/m).
    mor_m : float
        Meteorological optical range ``ln(20) / beta`` (5 % contrast), metres.
    airlight_rgb : tuple of 3 floats
        Airlight in the fit's colour space (``space``): sRGB-encoded [0, 1] or linear (the image's
        own scale for float input).
    beta_ci95 : (low, high)
        95 % interval of beta (``ci_method``; ``(nan, nan)`` with ``ci="none"``).
    residual : float
        RMS of the model's residuals over the pixels used (``clear_regression``) or of the bins'
        dark-channel percentiles (``dark_channel_profile``), in the colour space's units.
    n_pixels : int
        Pixels that entered the fit.
    method : str
        ``"clear_regression"`` or ``"dark_channel_profile"``.
    space : str
        ``"linear"`` or ``"srgb"``.
    ci_method : str
    n_bins : int
        Distance bins used.
    distance_range_m : (near, far)
        Distances of the pixels used.
    dimming : float
        The fitted surface dimming ``s`` (1 unless ``fit_dimming``).
    airlight_source : str
        ``"given"``, ``"fit"`` (:func:`global_fit`), ``"sky"`` (median of the sky pixels) or
        ``"estimator"`` (:func:`~fogsim.image.airlight.estimate_airlight_dcp`), scaled by the
        profile's fitted ``a``.
    flags : tuple of str
        Warnings about the fit: ``"beta_at_bound"`` (the fit ran to a limit of its search,
        :data:`BETA_BOUNDS`: at the upper one no fog model explains the image, at the lower one
        the image shows no fog at the distances seen), ``"weak_signal"`` (no distance bin has a
        transmittance between 0.05 and 0.95: the fog is too light or too dense for the distances
        seen), ``"airlight_negative"`` (``clear_regression``: the fitted airlight is not above 0
        in some channel -- below :data:`AIRLIGHT_ZERO` of the image's scale --, which is
        unphysical: e.g. a black foggy image; the estimate is not to be trusted),
        ``"airlight_off_prior"`` (``dark_channel_profile``: the fitted airlight lies more than
        :data:`AIRLIGHT_PRIOR_SD_FLAG` prior standard deviations from the sky's or the
        estimator's: the sky does not show the fog's airlight, or the profile does not hold).
        At either bound the interval is open on the bound's side (:func:`_open_at_bound`).
    bins : dict
        Per-bin arrays (``distance_m``, ``n``, and ``t``, ``t_se`` or ``q``): for plots;
        ``dark_channel_profile`` adds ``dark_end`` and ``n_far_dropped`` (pixels of a far tail
        of wrong depth left out, :func:`_far_tail`).
    """

    beta_per_m: float
    mor_m: float
    airlight_rgb: tuple
    beta_ci95: tuple
    residual: float
    n_pixels: int
    method: str
    space: str = "linear"
    ci_method: str = "bootstrap"
    n_bins: int = 0
    distance_range_m: tuple = (math.nan, math.nan)
    dimming: float = 1.0
    airlight_source: str = ""
    flags: tuple = ()
    bins: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def mor_ci95(self) -> tuple:
        """95 % interval of the MOR, ``ln 20 / beta`` of the beta interval (reversed); its upper
        end is ``inf`` when beta sits at the lower end of the search (no fog seen: the beta
        interval then starts at 0)."""
        lo, hi = self.beta_ci95
        return (_mor(hi), _mor(lo))

    def fog(self):
        """The estimate as a :class:`fogsim.Fog` (grey fog)."""
        from fogsim.physics.fog import Fog

        return Fog.from_beta(self.beta_per_m)

    def to_dict(self) -> dict:
        """JSON-friendly fields (without the per-bin arrays)."""
        d = asdict(self)
        d.pop("bins")
        d["airlight_rgb"] = [float(v) for v in self.airlight_rgb]
        d["beta_ci95"] = [float(v) for v in self.beta_ci95]
        d["mor_ci95"] = [float(v) for v in self.mor_ci95]
        d["distance_range_m"] = [float(v) for v in self.distance_range_m]
        d["flags"] = list(self.flags)
        return d


def _mor(beta: float) -> float:
    """``ln 20 / beta``: ``inf`` at beta 0, 0 at beta ``inf`` (an open interval's ends), NaN for NaN."""
    if math.isnan(beta):
        return math.nan
    if math.isinf(beta):
        return 0.0 if beta > 0 else math.nan
    return math.inf if beta <= 0 else LN20 / beta


# ---------------------------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------------------------

def _working_image(img: Any, name: str, space: str, saturation: float | None,
                   shape: tuple | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(values (H, W, 3) float64 in the working space, saturated (H, W), unusable (H, W))."""
    from fogsim.physics.color import srgb_to_linear

    a = native(np.asarray(img))
    if a.ndim != 3 or a.shape[2] != 3:
        raise FogsimInputError(f"{name}: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if shape is not None and a.shape[:2] != tuple(shape):
        raise FogsimInputError(f"{name}: shape {a.shape[:2]} does not match the foggy image {tuple(shape)}")
    if a.shape[0] * a.shape[1] == 0:
        raise FogsimInputError(f"{name}: empty image {a.shape}")
    bad = np.zeros(a.shape[:2], bool)
    if a.dtype in (np.uint8, np.uint16):
        top = 255 if a.dtype == np.uint8 else 65535
        sat = (a >= top).any(axis=2) if saturation is None else \
            (a.astype(np.float64) / top >= saturation).any(axis=2)
        if a.dtype == np.uint8:
            lut = np.arange(256, dtype=np.float64) / 255.0
            if space == "linear":
                lut = srgb_to_linear(lut)
            x = lut[a]
        else:
            x = a.astype(np.float64) / top
            if space == "linear":
                x = srgb_to_linear(x)
        return x, sat, bad
    if not np.issubdtype(a.dtype, np.floating):
        raise FogsimInputError(f"{name}: expected uint8, uint16 or float values, got {a.dtype}")
    x = a.astype(np.float64)
    bad = ~np.isfinite(x).all(axis=2)
    if bad.all():
        raise FogsimInputError(f"{name}: no finite pixel")
    xf = x[~bad]
    if xf.min() < 0:
        raise FogsimInputError(f"{name}: contains negative values (min {xf.min():.3g}); expected "
                               "radiance or encoded values >= 0")
    if space == "srgb" and xf.max() > 1.0 + 1e-6:
        raise FogsimInputError(f"{name}: float values up to {xf.max():.3g} with space='srgb'; "
                               "sRGB-encoded floats lie in [0, 1] (use space='linear' for radiance)")
    x[bad] = 0.0
    level = saturation if saturation is not None else (1.0 if space == "srgb" else math.inf)
    sat = (x >= level).any(axis=2)
    return x, sat, bad


def _check_distance(distance_m: Any, shape: tuple, check_metric: bool) -> np.ndarray:
    d = np.asarray(distance_m)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise FogsimInputError(f"distance_m: expected an (H, W) distance map in metres, got shape {d.shape}")
    if d.shape != tuple(shape):
        raise FogsimInputError(f"distance_m: shape {d.shape} does not match the foggy image {tuple(shape)}")
    if d.dtype == np.bool_ or not (np.issubdtype(d.dtype, np.floating) or np.issubdtype(d.dtype, np.integer)):
        raise FogsimInputError(f"distance_m: expected a numeric array in metres, got {d.dtype}")
    d = d.astype(np.float64)
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        raise FogsimInputError("distance_m: no pixel with a finite distance > 0 (an empty or "
                               "sky-only image?); the fit needs surfaces at known distances")
    if check_metric:
        _check_metric(d, valid)
    return d


def _check_metric(d: np.ndarray, valid: np.ndarray) -> None:
    """Refuse depth that is not metres: values all in [0, 1] (normalised or relative depth), or
    values that grow towards the bottom of the image as a disparity map's do (for a camera
    looking at the road the near road is at the bottom; its disparity is largest there)."""
    v = d[valid]
    if float(v.max()) <= 1.0:
        raise FogsimInputError(f"distance_m: values all lie in (0, 1] (max {v.max():.3g}); this "
                               "looks like normalised or relative depth, not metres")
    h = d.shape[0]
    if h < 8:
        return
    rows = np.arange(h // 2, h)
    med = []
    for r in rows:
        m = valid[r]
        med.append(np.median(d[r, m]) if m.sum() >= max(3, 0.1 * d.shape[1]) else np.nan)
    med = np.asarray(med)
    ok = np.isfinite(med)
    if ok.sum() < 4 or np.ptp(med[ok]) == 0:
        return
    from scipy.stats import spearmanr

    rho = spearmanr(rows[ok], med[ok]).statistic
    ratio = med[ok][-1] / max(med[ok][0], 1e-12)
    if rho > 0.9 and ratio > 2.0:
        raise FogsimInputError(
            f"distance_m: values grow towards the bottom of the image ({ratio:.1f}x from the "
            "middle row to the last), as a disparity map's do; expected the metric ray distance "
            "in metres (disparity -> depth: fogsim.camera.geometry.disparity_to_depth; pass "
            "check_metric=False if the scene really is like that)")


#: A step of the log distance between neighbours larger than this is a depth edge (15 %).
DEPTH_JUMP = 0.14


def depth_edges(d: np.ndarray, margin_px: int, jump: float = DEPTH_JUMP) -> np.ndarray:
    """Pixels within ``margin_px`` of a depth edge: a step of more than ``jump`` in ln(distance)
    between neighbours, or a boundary to the sky (+inf); unknown depth (NaN, <= 0) makes no
    edge. A transmittance refinement (guided filter, DBF) mixes the transmittances of both sides.

    >>> import numpy as np
    >>> d = np.full((5, 8), 10.0); d[:, 4:] = 40.0
    >>> depth_edges(d, 1).astype(int)[0].tolist()
    [0, 0, 1, 1, 1, 1, 0, 0]
    """
    import cv2

    ld = np.full(d.shape, np.nan)
    fin = np.isfinite(d) & (d > 0)
    ld[fin] = np.log(d[fin])
    ld[np.isposinf(d)] = 30.0  # the sky: beyond any surface
    e = np.zeros(d.shape, np.uint8)
    with np.errstate(invalid="ignore"):
        dx = np.abs(np.diff(ld, axis=1)) > jump
        dy = np.abs(np.diff(ld, axis=0)) > jump
    e[:, :-1] |= dx
    e[:, 1:] |= dx
    e[:-1] |= dy
    e[1:] |= dy
    if margin_px > 0:
        e = cv2.dilate(e, np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8))
    return e.astype(bool)


#: How far a transmittance refinement reaches across a depth edge (px): the guided filter's
#: radius (20, a 41 x 41 window) and the DBF's spatial sigma (20 px) of the Foggy Cityscapes
#: configs (2048 x 1024 frames), the same at any image width.
REFINE_REACH_PX = 20
#: The image size (larger side, px) from which the automatic far-side margin is the full
#: :data:`REFINE_REACH_PX`; below it the margin shrinks with the square of the size (5 px at
#: 128 x 64): a fixed 20 px leaves none of a small image's far pixels and biased the profile
#: low (street 0 at 128 x 64, linear light: -31 / -41 % at beta 0.02 / 0.06; 5 px: -2 / -9 %).
#: Empirical (streets 0-3 at 128 x 64 and 256 x 128, docs/estimate.md): 10 px at 256 x 128 was
#: worse than 20 (street 0: -12 % vs +0.1 % at beta 0.02), 10 px at 128 x 64 no better than 20.
REFINE_REACH_SIZE_PX = 256
#: The margins shrink (1 px at a time) until at least this share of the usable pixels remains.
MIN_KEPT_FRACTION = 0.25


def auto_far_margin(shape: tuple) -> int:
    """The automatic far-side margin (px) for an image of ``shape`` (H, W, ...):
    :data:`REFINE_REACH_PX` from a larger side of :data:`REFINE_REACH_SIZE_PX` up, times
    (side / :data:`REFINE_REACH_SIZE_PX`) ** 2 below, at least 1.

    >>> auto_far_margin((64, 128)), auto_far_margin((128, 256)), auto_far_margin((1024, 2048))
    (5, 20, 20)
    """
    side = max(int(shape[0]), int(shape[1]))
    frac = min(1.0, side / REFINE_REACH_SIZE_PX) ** 2
    return max(1, min(REFINE_REACH_PX, round(REFINE_REACH_PX * frac)))


def _margin_steps(margin: int, far: int):
    """(edge, far) margins to try, largest first: the far margin shrinks 1 px at a time, then
    the edge margin (a smooth rule: a few pixels more or less move the margin by 1 px, not by
    half)."""
    for f in range(far, -1, -1):
        yield margin, f
    for m in range(margin - 1, -1, -1):
        yield m, 0


def far_side_of_depth_edges(d: np.ndarray, margin_px: int, jump: float = DEPTH_JUMP) -> np.ndarray:
    r"""Surface pixels with a nearer surface within ``margin_px`` (a square window): their
    ln(distance) exceeds the window's minimum by more than ``jump``. The sky (+inf) is beyond
    every surface and itself never flagged; unknown depth (NaN, <= 0) is never the nearer surface.

    A refinement that smooths :math:`t` across an edge (guided filter, DBF) gives the far side
    the larger transmittance of the near side: the far side looks *clearer* than its distance,
    its dark channel drops below the model and drags the lower envelope (beta too small). The
    near side looks foggier and lies above the envelope, which the profile fit down-weights.

    >>> import numpy as np
    >>> d = np.full((5, 8), 10.0); d[:, 4:] = 40.0
    >>> far_side_of_depth_edges(d, 2).astype(int)[0].tolist()
    [0, 0, 0, 0, 1, 1, 0, 0]
    """
    import cv2

    ld = np.full(d.shape, 60.0, np.float32)  # unknown depth: never nearer
    fin = np.isfinite(d) & (d > 0)
    ld[fin] = np.log(d[fin])
    ld[np.isposinf(d)] = 30.0  # the sky: beyond any surface
    if margin_px <= 0:
        return np.zeros(d.shape, bool)
    nearest = cv2.erode(ld, np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8),
                        borderType=cv2.BORDER_REPLICATE)
    return fin & ((ld - nearest) > jump)


def _sky_mask(sky_mask: Any, shape: tuple) -> np.ndarray | None:
    if sky_mask is None:
        return None
    m = np.asarray(sky_mask)
    if m.shape != tuple(shape):
        raise FogsimInputError(f"sky_mask: shape {m.shape} does not match the foggy image {tuple(shape)}")
    if m.dtype != np.bool_:
        if not np.isin(np.unique(m), (0, 1)).all():
            raise FogsimInputError("sky_mask: expected a boolean (H, W) mask (True = sky)")
        m = m.astype(bool)
    return m


def _given_airlight(airlight: Any, space: str) -> np.ndarray:
    """A known airlight as (3,) float64: one grey value or three, finite and > 0 (an airlight of
    0 is no fog light at all: neither estimator can use it)."""
    want = (f"airlight={airlight!r}: expected one or three finite values > 0 in the fit's colour "
            f"space ({space})")
    if isinstance(airlight, (str, bytes, bool, np.bool_)):
        raise FogsimInputError(want)
    try:
        a = np.asarray(airlight, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise FogsimInputError(want) from None
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.shape != (3,) or not np.isfinite(a).all() or not (a > 0).all():
        raise FogsimInputError(want)
    return a


# ---------------------------------------------------------------------------------------------
# distance bins
# ---------------------------------------------------------------------------------------------

def distance_bins(d: np.ndarray, *, ratio: float = 1.2, min_pixels: int = 30,
                  max_bins: int = 64) -> list[np.ndarray]:
    """Split pixel distances (1-D, > 0) into geometric bins (far edge / near edge = ``ratio``),
    merging neighbours until each holds ``min_pixels``; returns the index arrays, near to far.

    ``d`` must be finite and > 0 (a 1-D array; empty gives no bin), ``ratio`` a finite number
    > 1, ``min_pixels`` and ``max_bins`` ints >= 1 (else :class:`FogsimInputError`).

    >>> import numpy as np
    >>> bins = distance_bins(np.linspace(10.0, 100.0, 1000), ratio=1.5, min_pixels=50)
    >>> len(bins), sum(len(b) for b in bins)
    (6, 1000)
    """
    ratio = real_scalar(ratio, "ratio", lo=1.0, lo_open=True, expected="a finite bin ratio > 1")
    min_pixels = int_scalar(min_pixels, "min_pixels", lo=1)
    max_bins = int_scalar(max_bins, "max_bins", lo=1)
    d = real_array(d, "d", lo=0.0, lo_open=True, expected="finite distances > 0 m")
    if d.ndim != 1:
        raise FogsimInputError(f"d: expected a 1-D array of pixel distances, got shape {d.shape}")
    if d.size == 0:
        return []
    lo, hi = float(d.min()), float(d.max())
    n = max(1, math.ceil(math.log(max(hi / lo, 1.0 + 1e-12)) / math.log(ratio)))
    n = min(n, 4 * max_bins)
    edges = lo * np.exp(np.linspace(0.0, math.log(hi / lo) if hi > lo else 0.0, n + 1))
    idx = np.clip(np.searchsorted(edges, d, side="right") - 1, 0, n - 1)
    order = np.argsort(idx, kind="stable")
    counts = np.bincount(idx, minlength=n)
    groups, cur, acc = [], [], 0
    for k in range(n):
        if counts[k] == 0:
            continue
        cur.append(k)
        acc += counts[k]
        if acc >= min_pixels:
            groups.append(cur)
            cur, acc = [], 0
    if cur:  # the far rest joins the last full bin
        if groups:
            groups[-1] += cur
        else:
            groups.append(cur)
    while len(groups) > max_bins:  # merge the two smallest neighbours
        sizes = [sum(counts[k] for k in g) for g in groups]
        j = int(np.argmin([sizes[i] + sizes[i + 1] for i in range(len(groups) - 1)]))
        groups[j:j + 2] = [groups[j] + groups[j + 1]]
    starts = np.concatenate([[0], np.cumsum(counts)])
    return [order[starts[g[0]]:starts[g[-1] + 1]] for g in groups]


def _bin_distance_samples(d: np.ndarray, bins: list[np.ndarray], m: int = 9) -> np.ndarray:
    """(K, m) quantiles of each bin's distances: mean(exp(-beta q)) is the bin's mean t."""
    qs = (np.arange(m) + 0.5) / m
    return np.stack([np.quantile(d[b], qs) for b in bins])


def _mean_t(beta: float, dq: np.ndarray) -> np.ndarray:
    return np.exp(-beta * dq).mean(axis=1)


def _mean_t_dbeta(beta: float, dq: np.ndarray) -> np.ndarray:
    return (-dq * np.exp(-beta * dq)).mean(axis=1)


# ---------------------------------------------------------------------------------------------
# the estimators
# ---------------------------------------------------------------------------------------------

def _scale_of(x: np.ndarray) -> float:
    """The radiance scale of colours: the 99th percentile of their magnitude (their largest
    magnitude where that is 0; 0 for black), what the fits divide by to be unit-free."""
    a = np.abs(x)
    return float(np.percentile(a, 99)) or float(a.max(initial=0.0))


def global_fit(I: np.ndarray, J: np.ndarray, d: np.ndarray, *, fit_dimming: bool = False,
               max_pixels: int = 30000) -> tuple[float, np.ndarray, float]:
    r"""Fit :math:`I = s\,e^{-\beta d} J + (1 - e^{-\beta d}) A` to the pixels at once.

    A grid over :math:`\beta` (for each, :math:`A` by linear least squares), then
    ``scipy.optimize.least_squares`` with the ``soft_l1`` loss over (:math:`\ln\beta`, :math:`A`
    [, :math:`s`]). Its airlight starts the per-pixel transmittances of ``clear_regression``.

    The colours may have any scale (linear radiance in any unit): they are divided by their
    99th percentile for the fit, so that the result does not depend on it.

    Parameters
    ----------
    I, J : ndarray (N, 3)
        Foggy and clear colours of the same pixels (one colour space), finite, N >= 1.
    d : ndarray (N,)
        Their distances in metres, finite and > 0.
    fit_dimming : bool
        Fit the surface dimming :math:`s` (else 1).
    max_pixels : int
        A regular subsample of at most this many pixels enters the fit.

    Returns
    -------
    beta, A (3,), s

    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> J = rng.uniform(0, 1, (500, 3)); d = rng.uniform(5, 200, 500)
    >>> t = np.exp(-0.01 * d)[:, None]; A = np.array([0.8, 0.85, 0.9])
    >>> beta, A_fit, s = global_fit(t * J + (1 - t) * A, J, d)
    >>> round(beta, 6), np.round(A_fit, 6).tolist(), s
    (0.01, [0.8, 0.85, 0.9], 1.0)
    """
    from scipy.optimize import least_squares

    I = real_array(I, "I", expected="finite colours")
    J = real_array(J, "J", expected="finite colours")
    d = real_array(d, "d", lo=0.0, lo_open=True, expected="finite distances > 0 m")
    if I.ndim != 2 or I.shape[1] != 3 or I.shape[0] == 0:
        raise FogsimInputError(f"I: expected an (N, 3) array of colours with N >= 1, got shape {I.shape}")
    if J.shape != I.shape or d.shape != I.shape[:1]:
        raise FogsimInputError(f"I {I.shape}, J {J.shape}, d {d.shape}: expected (N, 3), (N, 3) and "
                               "(N,) for the same N pixels")
    max_pixels = int_scalar(max_pixels, "max_pixels", lo=1)
    step = max(1, I.shape[0] // max_pixels)
    I, J, d = I[::step], J[::step], d[::step]
    # the fit in units of the image's scale: its tolerances and the robust loss's f_scale are
    # then the same at any radiance unit (1e-12 W or 1e6 cd/m^2)
    k = _scale_of(I) or _scale_of(J) or 1.0  # a black foggy image: the clear one's scale
    I, J = I / k, J / k
    fs = 0.02
    best = None
    for b in np.exp(np.linspace(math.log(BETA_GRID[0]), math.log(BETA_GRID[1]), 61)):
        t = np.exp(-b * d)[:, None]
        den = float(((1 - t) ** 2).sum())
        if den <= 1e-12:
            continue
        A = ((1 - t) * (I - t * J)).sum(axis=0) / den
        r = I - (t * J + (1 - t) * A)
        c = float(np.sum(np.log1p((r / fs) ** 2)))
        if best is None or c < best[0]:
            best = (c, b, A)
    if best is None:
        raise FogsimInputError("distance_m: the usable pixels are too near for any fog to show")

    n = I.shape[0]
    eye = np.tile(np.eye(3), (n, 1))  # d r / d A: -(1 - t) in the pixel's own channel

    def resid(x):
        t = np.exp(-math.exp(x[0]) * d)[:, None]
        sv = x[4] if fit_dimming else 1.0
        return (I - (sv * t * J + (1 - t) * x[1:4])).ravel()

    def jac(x):
        b = math.exp(x[0])
        t = np.exp(-b * d)[:, None]
        sv = x[4] if fit_dimming else 1.0
        cols = [((sv * J - x[1:4]) * (b * d[:, None] * t)).ravel()[:, None],
                -eye * np.repeat(1 - t[:, 0], 3)[:, None]]
        if fit_dimming:
            cols.append(-(t * J).ravel()[:, None])
        return np.hstack(cols)

    x0 = np.concatenate([[math.log(best[1])], best[2], [1.0] if fit_dimming else []])
    sol = least_squares(resid, x0, jac=jac, loss="soft_l1", f_scale=fs, x_scale="jac")
    return math.exp(sol.x[0]), sol.x[1:4] * k, float(sol.x[4]) if fit_dimming else 1.0


def pixel_transmittance(I: np.ndarray, J: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Per-pixel transmittance :math:`t_p = (I_p - A)\cdot(J_p - A) / |J_p - A|^2` (the
    least-squares slope over the three channels) and its leverage :math:`|J_p - A|^2`."""
    dj = J - A
    den = (dj * dj).sum(axis=-1)
    num = ((I - A) * dj).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = num / den
    return t, den


def _bin_medians(v: np.ndarray, bins: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Median and its standard error (1.25 * 1.4826 MAD / sqrt(n)) of each bin."""
    med = np.empty(len(bins))
    se = np.empty(len(bins))
    for k, b in enumerate(bins):
        x = v[b]
        m = float(np.median(x))
        med[k] = m
        se[k] = 1.2533 * 1.4826 * float(np.median(np.abs(x - m))) / math.sqrt(len(b))
    return med, se


def _fit_beta_t(t: np.ndarray, se: np.ndarray, dq: np.ndarray, fit_dimming: bool,
                x0: np.ndarray | None = None) -> tuple[np.ndarray, Any]:
    """Robust weighted fit of t_k = s T_k(beta); parameters (ln beta[, s])."""
    from scipy.optimize import least_squares

    def resid(x):
        s = x[1] if fit_dimming else 1.0
        return (t - s * _mean_t(math.exp(x[0]), dq)) / se

    def jac(x):
        b = math.exp(x[0])
        s = x[1] if fit_dimming else 1.0
        cols = [-s * _mean_t_dbeta(b, dq) * b / se]
        if fit_dimming:
            cols.append(-_mean_t(b, dq) / se)
        return np.stack(cols, axis=1)

    def scale_for(T):
        w = 1.0 / se ** 2
        return float(np.clip((w * T * t).sum() / max((w * T * T).sum(), 1e-30), 0.05, 2.0))

    if x0 is None:  # grid start (the cost has one minimum in beta but flat far tails)
        grid = np.linspace(math.log(BETA_GRID[0]), math.log(BETA_GRID[1]), 81)
        costs = []
        for g in grid:
            T = _mean_t(math.exp(g), dq)
            r = (t - (scale_for(T) if fit_dimming else 1.0) * T) / se
            costs.append(np.sum(np.log1p(r * r)))  # Cauchy-like: robust start
        j = int(np.argmin(costs))
        x0 = np.array([grid[j]] + ([scale_for(_mean_t(math.exp(grid[j]), dq))] if fit_dimming else []))
    lo = [math.log(BETA_GRID[0]) - 2] + ([0.01] if fit_dimming else [])
    hi = [math.log(BETA_GRID[1]) + 2] + ([3.0] if fit_dimming else [])
    x0 = np.clip(x0, np.array(lo) + 1e-9, np.array(hi) - 1e-9)
    sol = least_squares(resid, x0, jac=jac, bounds=(lo, hi), loss="soft_l1", f_scale=2.0,
                        x_scale="jac")
    return sol.x, sol


def _airlight_prior(x: np.ndarray, sat: np.ndarray, sky: np.ndarray, raw: np.ndarray,
                    space: str) -> tuple[np.ndarray, str]:
    """(A0, source): the sky's median colour (t = 0), else the dark-channel-prior estimate of
    the foggy image (:func:`fogsim.image.airlight.estimate_airlight_dcp`)."""
    use = sky & ~sat
    if use.sum() >= 20 and use.sum() >= 0.5 * sky.sum():
        return np.median(x[use], axis=0), "sky"
    if sky.sum() >= 20:  # a saturated sky: the airlight is at the top of the range
        return np.array([x[..., c][sky].max() for c in range(3)]), "sky"
    from fogsim.image.airlight import estimate_airlight_dcp

    a = np.asarray(raw)
    if np.issubdtype(a.dtype, np.floating):
        # the working image ``x``: non-finite pixels (NaN, +-inf in any channel) are 0 there, left
        # out as everywhere else (a +inf pixel must not set the scale: inf / inf is NaN)
        scale = float(x.max()) or 1.0
        est = estimate_airlight_dcp(np.clip(x / scale, 0, 1))
        return np.asarray(est.value, np.float64) * scale, "estimator"
    est = estimate_airlight_dcp(a if a.dtype == np.uint8 else (a / 65535.0))
    val = np.asarray(est.value, np.float64)
    if space == "linear":
        from fogsim.physics.color import srgb_to_linear

        val = srgb_to_linear(val)
    return val, "estimator"


#: The dark-channel prior's dark end in units of the airlight, on sRGB code values: the 2nd
#: percentile of the clear dark channel per distance bin sits at 0.04-0.33 on fogsim's streets
#: (0.09-0.3 on a real Cityscapes frame); 0.05 gives the streets' least bias (docs/estimate.md).
DARK_END_SRGB = 0.05
#: The same dark end in linear light (sRGB 0.05 decoded: 0.004).
DARK_END_LINEAR = 0.004
#: Margin (px) left out on both sides of a depth edge by the dark-channel profile.
EDGE_MARGIN_PX = 2
#: Weight of the residuals above the dark-channel profile (bins whose scene has no dark pixel:
#: bright road, facades): the fit follows the lower envelope.
ABOVE_WEIGHT = 0.1


#: A far tail of distance bins is left out (:func:`_far_tail`) when it lies this far (units of
#: the airlight) below both the fitted profile and the dark channel of a nearer bin ...
FAR_TAIL_DROP = 0.2
#: ... and holds at most this share of the profile's pixels.
FAR_TAIL_FRACTION = 0.05
#: ``airlight_off_prior``: the fitted airlight scale ``a`` lies more than this many prior
#: standard deviations from 1 (the sky's airlight, or the estimator's). On streets 0-7 (512 x
#: 256, 4 configs, beta 0.002-0.06: 192 fits) it stays within 1.6; a sky at 0.63 of the fog's
#: airlight gives 3.3 (docs/estimate.md).
AIRLIGHT_PRIOR_SD_FLAG = 3.0


def _profile_model(x: np.ndarray, dq: np.ndarray, dark_end: float | None) -> np.ndarray:
    """The dark-channel profile :math:`a (1 - T_k) + m T_k` at the fit's parameters ``x``."""
    T = _mean_t(math.exp(x[0]), dq)
    m = x[2] if dark_end is None else dark_end
    return x[1] * (1 - T) + m * T


def _far_tail(q: np.ndarray, model: np.ndarray, n: np.ndarray) -> int:
    r"""How many distance bins to keep (near to far): all, unless the farthest bins form a tail
    that lies more than :data:`FAR_TAIL_DROP` below the fitted profile *and* below the dark
    channel of a nearer bin (:math:`q_k < \max_{j<k} q_j -` :data:`FAR_TAIL_DROP`), holding at most
    :data:`FAR_TAIL_FRACTION` of the pixels and leaving :data:`MIN_BINS`.

    In fog :math:`q_k \ge a (1 - T_k)` grows with distance; far pixels that look much clearer
    than nearer ones have a wrong distance: a stereo disparity of 1-2 px (the real Cityscapes
    frame's 400-560 m, 1.5 % of its pixels, partly near objects matched wrongly: dark channel
    0.35 where the profile had reached 0.98). The lower envelope takes such a bin at full
    weight, so one of 40 pixels drove the fit.

    >>> import numpy as np
    >>> q = np.array([0.2, 0.4, 0.6, 0.8, 0.9, 0.3]); n = np.array([100, 100, 100, 100, 100, 5])
    >>> _far_tail(q, np.array([0.2, 0.4, 0.6, 0.8, 0.9, 0.95]), n)
    5
    """
    K = len(q)
    j = K
    while j > MIN_BINS:
        k = j - 1
        if q[k] - model[k] < -FAR_TAIL_DROP and q[k] < float(q[:k].max()) - FAR_TAIL_DROP:
            j = k
        else:
            break
    if j < K and n[j:].sum() <= FAR_TAIL_FRACTION * n.sum():
        return j
    return K


def _soft_l1(r: np.ndarray, f_scale: float) -> np.ndarray:
    r"""Residuals whose squares are the ``soft_l1`` loss: :math:`r' = \operatorname{sign}(r)\,
    f \sqrt{2 (\sqrt{1 + (r/f)^2} - 1)}`, so that :math:`\tfrac12 \sum r'^2` is
    ``least_squares``' soft_l1 cost of :math:`r` (:math:`r' \approx r` for :math:`|r| \ll f`,
    :math:`\sqrt{2 f |r|}` beyond). Lets a fit keep some residuals (a prior) quadratic."""
    z = (r / f_scale) ** 2
    return np.sign(r) * f_scale * np.sqrt(2.0 * (np.sqrt(1.0 + z) - 1.0))


def _fit_profile(q: np.ndarray, se: np.ndarray, dq: np.ndarray, x0: np.ndarray | None = None,
                 prior_sd: float = 0.1, dark_end: float | None = 0.0,
                 above_weight: float = ABOVE_WEIGHT) -> tuple[np.ndarray, Any]:
    r"""Fit of the dark-channel profile q_k = a (1 - T_k) + m T_k (q in units of the prior
    airlight); parameters (ln beta, a[, m]) (m fixed at ``dark_end`` unless None); residuals above
    the model weigh ``above_weight``. The bins' residuals take the ``soft_l1`` loss
    (:func:`_soft_l1`, f_scale 2); the prior :math:`a \approx 1 \pm` ``prior_sd`` stays
    quadratic, a Gaussian prior: under the robust loss its cost grew only linearly in
    :math:`|a - 1|` (a constant pull), and one far bin far below the profile (wrong depth) drove the airlight
    of the real Cityscapes frame from the sky's 0.97 to 0.50 (MOR 81 m for 300 m)."""
    from scipy.optimize import least_squares

    free_m = dark_end is None
    fs = 2.0

    def data_resid(x):
        T = _mean_t(math.exp(x[0]), dq)
        m = x[2] if free_m else dark_end
        r = (q - (x[1] * (1 - T) + m * T)) / se
        return np.where(r > 0, above_weight * r, r)

    def resid(x):
        return np.append(_soft_l1(data_resid(x), fs), (x[1] - 1.0) / prior_sd)

    if x0 is None:
        grid = np.linspace(math.log(BETA_GRID[0]), math.log(BETA_GRID[1]), 81)
        best = None
        for g in grid:
            T = _mean_t(math.exp(g), dq)
            if free_m:
                X = np.stack([1 - T, T], axis=1) / se[:, None]
                X = np.vstack([X, [1.0 / prior_sd, 0.0]])
                y = np.append(q / se, 1.0 / prior_sd)
                ab = np.linalg.lstsq(X, y, rcond=None)[0]
                cand = np.array([g, np.clip(ab[0], 0.3, 3.0), np.clip(ab[1], 0.0, 1.0)])
            else:
                X = np.append((1 - T) / se, 1.0 / prior_sd)
                y = np.append((q - dark_end * T) / se, 1.0 / prior_sd)
                cand = np.array([g, np.clip(X @ y / (X @ X), 0.3, 3.0)])
            # Cauchy-like on the bins (a robust start), the prior quadratic as in the fit
            cost = float(np.sum(np.log1p(data_resid(cand) ** 2 / 4.0))
                         + ((cand[1] - 1.0) / prior_sd) ** 2 / 4.0)
            if best is None or cost < best[0]:
                best = (cost, cand)
        x0 = best[1]
    lo = np.array([math.log(BETA_GRID[0]) - 2, 0.3] + ([0.0] if free_m else []))
    hi = np.array([math.log(BETA_GRID[1]) + 2, 3.0] + ([1.0] if free_m else []))
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    sol = least_squares(resid, x0, bounds=(lo, hi), loss="linear", x_scale="jac")
    return sol.x, sol


def _jacobian_ci(sol: Any, n_data: int) -> tuple[float, float]:
    """95 % interval of beta from the Jacobian at the solution (normal in ln beta)."""
    J = sol.jac
    dof = max(n_data - J.shape[1], 1)
    s2 = float(np.sum(sol.fun ** 2)) / dof
    try:
        cov = np.linalg.pinv(J.T @ J) * max(s2, 1e-30)
    except np.linalg.LinAlgError:  # pragma: no cover - pinv does not raise in practice
        return (math.nan, math.nan)
    sd = math.sqrt(max(cov[0, 0], 0.0))
    lb = float(sol.x[0])
    return (math.exp(lb - 1.96 * sd), math.exp(lb + 1.96 * sd))


def estimate_fog(foggy: Any, distance_m: Any, *, clear: Any = None, sky_mask: Any = None,
                 space: str = "linear", airlight: Any = None, method: str = "auto",
                 ci: str = "bootstrap", n_boot: int = 200, rng: Any = None,
                 bin_ratio: float = 1.2, min_bin_pixels: int = 30, max_bins: int = 48,
                 saturation: float | None = None, fit_dimming: bool = False,
                 percentile: float = 2.0, dark_end: float | str | None = "auto",
                 above_weight: float = ABOVE_WEIGHT, edge_margin_px: int | str = "auto",
                 far_margin_px: int | str = "auto", prior_error: float = 0.10, check_metric: bool = True) -> FogEstimate:
    r"""Estimate the fog of an image with known distances: :math:`\beta`, MOR, airlight.

    Parameters
    ----------
    foggy : ndarray (H, W, 3)
        The foggy image: uint8 / uint16 (sRGB-encoded) or float (linear radiance for
        ``space="linear"``, sRGB-encoded [0, 1] for ``space="srgb"``).
    distance_m : ndarray (H, W)
        Camera-to-point ray distance in metres (z-depth: convert it first with
        :func:`fogsim.camera.geometry.z_depth_to_distance`). NaN, values <= 0 and -inf are left
        out; +inf is sky (it shows the airlight, and is left out of the fit).
    clear : ndarray (H, W, 3), optional
        The same view without fog (same dtype conventions): selects ``clear_regression``.
    sky_mask : ndarray (H, W) bool, optional
        Sky pixels (True) beyond those with infinite distance.
    space : {"linear", "srgb"}
        Where the model is linear: ``"srgb"`` for Foggy Cityscapes / Foggy Synscapes images
        (composed on sRGB code values), ``"linear"`` for fogsim's physical mode, path-traced
        fog and real cameras.
    airlight : float or (3,), optional
        A known airlight (in ``space``); default estimated.
    method : {"auto", "clear_regression", "dark_channel_profile"}
        ``auto``: ``clear_regression`` when ``clear`` is given, else ``dark_channel_profile``.
    ci : {"bootstrap", "jacobian", "none"}
        The 95 % interval of beta: ``n_boot`` resamples of the distance bins (seeded by
        ``rng``), or the normal approximation of the fit's Jacobian in :math:`\ln\beta`.
    rng : numpy.random.Generator or int, optional
        Randomness of the bootstrap: a Generator or an int seed >= 0 (default None:
        ``default_rng(0)``, reproducible).
    bin_ratio, min_bin_pixels, max_bins :
        Distance bins (:func:`distance_bins`).
    saturation : float, optional
        Encoded/linear level from which a pixel counts as saturated (default: code 255 / 65535
        for integer images, 1.0 for sRGB floats, none for linear floats). Saturated pixels are
        left out of the regression; bins whose percentile is saturated out of the profile.
    fit_dimming : bool
        ``clear_regression``: fit :math:`t_k = s \bar T_k` with a free dimming :math:`s` (the
        surfaces' light dimmed under a thick fog layer) instead of :math:`s = 1`.
    percentile, dark_end, above_weight, edge_margin_px :
        ``dark_channel_profile``: the dark channel's lower percentile per bin (2), the prior's
        dark end :math:`m` in units of the airlight (``"auto"``: :data:`DARK_END_SRGB` 0.05 for
        ``"srgb"``, :data:`DARK_END_LINEAR` 0.004 for ``"linear"``; None fits it), the weight of
        residuals above the model (0.1), the margin around depth edges left out on both sides
        (``"auto"``: :data:`EDGE_MARGIN_PX`, 2 px: resampling mixes both surfaces there).
    far_margin_px : int or "auto"
        ``dark_channel_profile``: pixels with a nearer surface within this many pixels (the far
        side of a depth edge, :func:`far_side_of_depth_edges`) are left out (``"auto"``:
        :func:`auto_far_margin`: the reach of the Foggy Cityscapes refinements,
        :data:`REFINE_REACH_PX` = 20 px, from a larger side of 256 px up, less below: 5 px at
        128 x 64). The far margin, then the edge margin, shrink 1 px at a time until a
        quarter of the usable pixels remains.
    prior_error : float
        ``dark_channel_profile``: systematic relative error of the dark-channel prior added to
        the interval (0.10, the spread measured on fogsim's streets, ``docs/estimate.md``).
    check_metric : bool
        Refuse distance maps that look normalised or like a disparity map.

    Returns
    -------
    FogEstimate

    Raises
    ------
    FogsimInputError
        Mismatched shapes, non-metric distance, no pixel at a known distance, too few distance
        bins, bad parameters (the message names the parameter).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> d = np.tile(np.geomspace(5.0, 300.0, 64), (48, 1))
    >>> J = rng.uniform(0.0, 0.6, (48, 64, 3))
    >>> t = np.exp(-0.02 * d)[..., None]
    >>> I = J * t + 0.8 * (1 - t)
    >>> est = estimate_fog(I, d, clear=J)
    >>> round(est.beta_per_m, 4), round(est.mor_m), est.method
    (0.02, 150, 'clear_regression')
    >>> lo, hi = est.beta_ci95
    >>> bool(lo <= 0.02 <= hi)
    True
    >>> est = estimate_fog(I, d)  # no clear image: the dark-channel profile
    >>> est.method, bool(abs(est.beta_per_m / 0.02 - 1) < 0.05)
    ('dark_channel_profile', True)
    """
    if space not in SPACES:
        raise FogsimInputError(f"space={space!r}: expected one of {', '.join(SPACES)}")
    if method not in METHODS:
        raise FogsimInputError(f"method={method!r}: expected one of {', '.join(METHODS)}")
    if ci not in CI_METHODS:
        raise FogsimInputError(f"ci={ci!r}: expected one of {', '.join(CI_METHODS)}")
    percentile = real_scalar(percentile, "percentile", lo=0, hi=50, lo_open=True, hi_open=True,
                             expected="a lower percentile in (0, 50)")
    bin_ratio = real_scalar(bin_ratio, "bin_ratio", lo=1.0, hi=4.0, lo_open=True,
                            expected="a ratio in (1, 4]")
    min_bin_pixels = int_scalar(min_bin_pixels, "min_bin_pixels", lo=5, expected="an int >= 5")
    max_bins = int_scalar(max_bins, "max_bins", lo=MIN_BINS, expected=f"an int >= {MIN_BINS} (the "
                          f"fits need {MIN_BINS} distance bins)")
    if saturation is not None:
        saturation = real_scalar(saturation, "saturation", lo=0, lo_open=True, expected="None or a "
                                 "finite level > 0 (1.0: the top of the encoded range)")
    if ci == "bootstrap":
        n_boot = int_scalar(n_boot, "n_boot", lo=10, expected="an int >= 10")
    prior_error = real_scalar(prior_error, "prior_error", lo=0, hi=1, hi_open=True,
                              expected="a relative error in [0, 1)")
    above_weight = real_scalar(above_weight, "above_weight", lo=0, hi=1, lo_open=True,
                               expected="a weight in (0, 1]")
    if isinstance(dark_end, str) and dark_end == "auto":
        dark_end = DARK_END_SRGB if space == "srgb" else DARK_END_LINEAR
    elif dark_end is not None:
        dark_end = real_scalar(dark_end, "dark_end", lo=0, hi=1, hi_open=True, expected="'auto', "
                               "None (fitted) or a value in [0, 1) (units of the airlight)")
    if not (isinstance(edge_margin_px, str) and edge_margin_px == "auto"):
        edge_margin_px = int_scalar(edge_margin_px, "edge_margin_px", lo=0,
                                    expected="'auto' or an int >= 0")
    if not (isinstance(far_margin_px, str) and far_margin_px == "auto"):
        far_margin_px = int_scalar(far_margin_px, "far_margin_px", lo=0,
                                   expected="'auto' or an int >= 0")
    if airlight is not None:
        _given_airlight(airlight, space)
    rng = as_generator(rng, default_seed=0)
    if method == "auto":
        method = "clear_regression" if clear is not None else "dark_channel_profile"
    if method == "clear_regression" and clear is None:
        raise FogsimInputError("method='clear_regression' needs clear= (the image without fog)")
    fog_raw = np.asarray(foggy)
    I, sat, bad = _working_image(fog_raw, "foggy", space, saturation)
    shape = I.shape[:2]
    d = _check_distance(distance_m, shape, check_metric)
    sky = np.isposinf(d)
    sm = _sky_mask(sky_mask, shape)
    if sm is not None:
        sky |= sm
    valid = np.isfinite(d) & (d > 0) & ~bad & ~sky
    if not valid.any():
        why = " (the sky mask covers every pixel)" if sm is not None and sm.all() else ""
        raise FogsimInputError(f"distance_m: no pixel with a finite distance > 0 outside the sky{why}; "
                               "the fit needs surfaces at known distances")
    if clear is not None:
        J, sat_j, bad_j = _working_image(clear, "clear", space, saturation, shape)
        if J.dtype != I.dtype:  # pragma: no cover - both float64
            J = J.astype(np.float64)
    if not (valid & ~sat).any():
        raise FogsimInputError("foggy: no usable pixel: every pixel at a known distance is saturated "
                               "(white); the fit needs unsaturated surfaces")
    if method == "clear_regression":
        use = valid & ~sat & ~sat_j & ~bad_j
        if not use.any():
            raise FogsimInputError("clear: no usable pixel: every pixel the foggy image shows "
                                   "unsaturated is saturated (or not finite) in the clear image")
        return _estimate_with_clear(I, J, d, use, space, airlight, bin_ratio, min_bin_pixels,
                                    max_bins, fit_dimming, ci, n_boot, rng)
    margin = EDGE_MARGIN_PX if edge_margin_px == "auto" else int(edge_margin_px)
    far = auto_far_margin(shape) if far_margin_px == "auto" else int(far_margin_px)
    n_valid = int(valid.sum())
    edges: dict[int, np.ndarray] = {}
    for m, f in _margin_steps(margin, far):  # keep at least a quarter of the pixels
        if m == 0 and f == 0:
            break
        if m not in edges:
            edges[m] = depth_edges(d, m)
        away = valid & ~edges[m] & ~far_side_of_depth_edges(d, f)
        if away.sum() >= MIN_KEPT_FRACTION * n_valid:
            valid = away
            break
    return _estimate_profile(I, d, valid, sat, sky & ~bad, fog_raw, space, airlight, percentile,
                             bin_ratio, min_bin_pixels, max_bins, saturation, ci, n_boot, rng,
                             dark_end, above_weight, prior_error)


def _too_few_bins(nb: int, n: int, d: np.ndarray) -> FogsimInputError:
    rng_txt = f"{d.min():.3g}-{d.max():.3g} m" if d.size else "none"
    return FogsimInputError(f"distance_m: only {nb} distance bin(s) from {n} usable pixels "
                            f"(distances {rng_txt}); the fit needs >= {MIN_BINS} bins: more pixels "
                            "at more distances (or a smaller min_bin_pixels)")


def _bootstrap(fit, x: np.ndarray, K: int, n_boot: int, rng: np.random.Generator) -> tuple:
    """95 % percentile interval of beta over resamples of the K distance bins."""
    boots = []
    for _ in range(n_boot):
        ix = rng.integers(0, K, K)
        if np.unique(ix).size < 3:
            continue
        boots.append(math.exp(fit(ix, x.copy())[0]))
    if not boots:
        return (math.nan, math.nan)
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return (float(lo), float(hi))


#: A fitted airlight below this fraction of the image's scale (:func:`_scale_of`) counts as not
#: positive (``airlight_negative``): 0 to the fit's precision, e.g. a black foggy image's.
AIRLIGHT_ZERO = 1e-6


def _flags(beta: float, dq: np.ndarray, airlight: np.ndarray | None = None) -> tuple:
    """The fit's warnings (:attr:`FogEstimate.flags`); ``airlight``: a fitted one, in units of
    the image's scale."""
    out = []
    if beta >= 0.99 * BETA_BOUNDS[1] or beta <= 1.01 * BETA_BOUNDS[0]:
        out.append("beta_at_bound")
    T = _mean_t(beta, dq)
    if not ((T > 0.05) & (T < 0.95)).any():
        out.append("weak_signal")
    if airlight is not None and (np.asarray(airlight) < AIRLIGHT_ZERO).any():
        out.append("airlight_negative")
    return tuple(out)


def _open_at_bound(beta: float, lo_hi: tuple) -> tuple:
    """The interval of a beta at an end of the search (:data:`BETA_BOUNDS`) is open on that side,
    not the zero-width ``[bound, bound]`` of the resamples: at the lower end the fit saw no fog,
    any lighter fog explains the image as well (beta from 0, the MOR's upper end ``inf``); at
    the upper end no fog model explains the image and any denser one fits no worse (beta up to
    ``inf``, the MOR from 0). The bound itself is inside; ``beta_at_bound`` flags both."""
    lo, hi = lo_hi
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return lo_hi
    if beta <= 1.01 * BETA_BOUNDS[0]:
        return open_interval(beta, lo_hi, "lower")
    if beta >= 0.99 * BETA_BOUNDS[1]:
        return open_interval(beta, lo_hi, "upper")
    return lo_hi


def open_interval(beta: float, lo_hi: tuple, side: str) -> tuple:
    """The beta interval ``lo_hi`` opened at the ``"lower"`` end of a search (beta from 0, the
    estimate inside) or the ``"upper"`` one (beta up to ``inf``); one rule for
    :func:`estimate_fog` and :func:`~fogsim.estimate.estimate_fog_directional`."""
    lo, hi = lo_hi
    return (0.0, max(hi, beta)) if side == "lower" else (min(lo, beta), math.inf)


def _widen(beta: float, lo_hi: tuple, rel: float) -> tuple:
    """Add a systematic relative error in quadrature to an interval, in ln(beta)."""
    lo, hi = lo_hi
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return lo_hi
    s = math.log1p(rel)  # the systematic error taken as a 95 % half-width
    dl = math.sqrt(math.log(beta / max(min(lo, beta), 1e-300)) ** 2 + s ** 2)
    dh = math.sqrt(math.log(max(hi, beta) / beta) ** 2 + s ** 2)
    return (beta * math.exp(-dl), beta * math.exp(dh))


def _estimate_with_clear(I, J, d, use, space, airlight, bin_ratio, min_bin_pixels, max_bins,
                         fit_dimming, ci, n_boot, rng) -> FogEstimate:
    dv = d[use]
    if dv.size == 0:  # every surface pixel saturated in the foggy or the clear image
        raise _too_few_bins(0, 0, dv)
    # in units of the image's scale (the result does not depend on the radiance unit): the
    # 99th percentile of the foggy colours used
    Iv, Jv = I[use], J[use]
    k = _scale_of(Iv) or _scale_of(Jv) or 1.0
    Iv, Jv = Iv / k, Jv / k
    if airlight is not None:
        A, src = _given_airlight(airlight, space) / k, "given"
    else:
        _, A, _ = global_fit(Iv, Jv, dv, fit_dimming=fit_dimming)
        src = "fit"
    tp, lev = pixel_transmittance(Iv, Jv, A)
    # leverage: the clear colour must differ from the airlight (else t is 0/0)
    scale = float(np.linalg.norm(A)) or 1.0
    good = np.isfinite(tp) & (lev >= (0.1 * scale) ** 2)
    if good.sum() < MIN_BINS * min_bin_pixels:  # a dull scene: accept lower leverage
        good = np.isfinite(tp) & (lev >= (0.03 * scale) ** 2)
    dv, tp = dv[good], tp[good]
    bins = distance_bins(dv, ratio=bin_ratio, min_pixels=min_bin_pixels, max_bins=max_bins)
    if len(bins) < MIN_BINS:
        raise _too_few_bins(len(bins), int(good.sum()), dv)
    t, se_med = _bin_medians(tp, bins)
    # floor: a 1 % model error per bin keeps bins of many pixels from dominating (refinement)
    se = np.sqrt(se_med ** 2 + 0.01 ** 2)
    dq = _bin_distance_samples(dv, bins)
    x, sol = _fit_beta_t(t, se, dq, fit_dimming)
    beta = math.exp(x[0])
    s = float(x[1]) if fit_dimming else 1.0
    tpx = np.exp(-beta * d[use])[:, None]
    resid = (Iv - (s * tpx * Jv + A * (1 - tpx))) * k
    flags = _flags(beta, dq, A if src == "fit" else None)
    A = A * k
    if ci == "bootstrap":
        lo_hi = _bootstrap(lambda ix, x0: _fit_beta_t(t[ix], se[ix], dq[ix], fit_dimming, x0=x0)[0],
                           x, len(bins), n_boot, rng)
    elif ci == "jacobian":
        lo_hi = _jacobian_ci(sol, len(t))
    else:
        lo_hi = (math.nan, math.nan)
    lo_hi = _open_at_bound(beta, lo_hi)
    nk = np.array([len(b) for b in bins])
    return FogEstimate(beta_per_m=beta, mor_m=_mor(beta), airlight_rgb=tuple(float(v) for v in A),
                       beta_ci95=lo_hi, residual=float(np.sqrt(np.mean(resid ** 2))),
                       n_pixels=int(good.sum()), method="clear_regression", space=space,
                       ci_method=ci, n_bins=len(bins), distance_range_m=(float(dv.min()), float(dv.max())),
                       dimming=s, airlight_source=src, flags=flags,
                       bins={"distance_m": np.median(dq, axis=1), "n": nk, "t": t, "t_se": se})


def _estimate_profile(I, d, valid, sat, sky, fog_raw, space, airlight, percentile, bin_ratio,
                      min_bin_pixels, max_bins, saturation, ci, n_boot, rng, dark_end=0.0,
                      above_weight=ABOVE_WEIGHT, prior_error=0.0) -> FogEstimate:
    if airlight is not None:
        A0, src = _given_airlight(airlight, space), "given"
    else:
        A0, src = _airlight_prior(I, sat, sky, fog_raw, space)
    if not (A0 > 0).all():
        raise FogsimInputError(f"airlight {A0.tolist()}: the dark channel needs an airlight > 0 in "
                               "every channel")
    dv = d[valid]
    dark = (I[valid] / A0).min(axis=1)  # the dark channel in units of the airlight
    darksat = sat[valid]
    bins = distance_bins(dv, ratio=bin_ratio, min_pixels=min_bin_pixels, max_bins=max_bins)
    q = np.empty(len(bins))
    qse = np.empty(len(bins))
    p = percentile
    dp = min(p, 2.5)
    for k, b in enumerate(bins):
        qq = np.percentile(dark[b], [p - dp / 2, p, p + dp / 2])
        dens_inv = (qq[2] - qq[0]) / (dp / 100.0)  # 1 / density at the quantile
        qse[k] = dens_inv * math.sqrt(p / 100 * (1 - p / 100) / len(b))
        q[k] = qq[1]
        if darksat[b].mean() > 1 - p / 100:  # the percentile itself is saturated
            q[k] = np.nan
    ok = np.isfinite(q)
    if ok.sum() < MIN_BINS <= len(bins):
        raise FogsimInputError(f"foggy: only {int(ok.sum())} of {len(bins)} distance bins have "
                               "unsaturated dark pixels (the image is nearly white); the fit needs "
                               f">= {MIN_BINS}")
    if ok.sum() < MIN_BINS:
        raise _too_few_bins(int(ok.sum()), int(valid.sum()), dv)
    bins = [b for b, o in zip(bins, ok) if o]
    q, qse = q[ok], qse[ok]
    # floor: 1 % of the airlight per bin (quantisation, the scene's variation with distance)
    qse = np.sqrt(qse ** 2 + 0.01 ** 2)
    dq = _bin_distance_samples(dv, bins)
    prior_sd = 1e-3 if src == "given" else (0.05 if src == "sky" else 0.2)
    fit_kw = {"prior_sd": prior_sd, "dark_end": dark_end, "above_weight": above_weight}
    x, sol = _fit_profile(q, qse, dq, **fit_kw)
    nk = np.array([len(b) for b in bins])
    keep = _far_tail(q, _profile_model(x, dq, dark_end), nk)
    n_dropped = int(nk[keep:].sum())
    if keep < len(bins):  # an isolated far tail far below the profile: wrong depth there; refit
        bins, q, qse, dq, nk = bins[:keep], q[:keep], qse[:keep], dq[:keep], nk[:keep]
        x, sol = _fit_profile(q, qse, dq, **fit_kw)
    beta = math.exp(x[0])
    A = x[1] * A0
    m = float(x[2]) if dark_end is None else float(dark_end)
    r = q - _profile_model(x, dq, dark_end)
    if ci == "bootstrap":
        lo_hi = _bootstrap(lambda ix, x0: _fit_profile(q[ix], qse[ix], dq[ix], x0=x0, **fit_kw)[0],
                           x, len(bins), n_boot, rng)
    elif ci == "jacobian":
        lo_hi = _jacobian_ci(sol, len(q))
    else:
        lo_hi = (math.nan, math.nan)
    if prior_error > 0 and ci != "none":
        lo_hi = _widen(beta, lo_hi, prior_error)
    lo_hi = _open_at_bound(beta, lo_hi)
    flags = _flags(beta, dq)
    if src != "given" and abs(x[1] - 1.0) > AIRLIGHT_PRIOR_SD_FLAG * prior_sd:
        flags += ("airlight_off_prior",)
    used = np.concatenate(bins)
    return FogEstimate(beta_per_m=beta, mor_m=_mor(beta), airlight_rgb=tuple(float(v) for v in A),
                       beta_ci95=lo_hi, residual=float(np.sqrt(np.mean(r ** 2)) * float(A0.mean())),
                       n_pixels=int(valid.sum()) - n_dropped, method="dark_channel_profile", space=space,
                       ci_method=ci, n_bins=len(bins),
                       distance_range_m=(float(dv[used].min()), float(dv[used].max())),
                       airlight_source=src, flags=flags,
                       bins={"distance_m": np.median(dq, axis=1), "n": nk, "q": q, "q_se": qse,
                             "dark_end": m, "n_far_dropped": n_dropped})
