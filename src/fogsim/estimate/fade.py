r"""A no-reference fog density in the spirit of FADE (Choi, You & Bovik, IEEE TIP 24(11), 2015,
"Referenceless prediction of perceptual fog density and perceptual image defogging").

An image is cut into ``P x P`` patches (8); each patch gets twelve fog-aware statistics
(``docs/estimate.md#without-depth-fade``), all computed on 8-bit sRGB values (0..255), each
mapped by :math:`\log(1 + f)`:

====  ======================================================================================
f1    variance of the MSCN coefficients :math:`(I - \mu)/(\sigma + 1)` (Gaussian 7x7, sigma 7/6)
f2    variance of the negative products of vertically adjacent MSCN coefficients
f3    variance of the positive products of vertically adjacent MSCN coefficients
f4    sharpness: mean local standard deviation :math:`\sigma`
f5    coefficient of variation of sharpness: mean :math:`\sigma / \mu`
f6-8  contrast energy (Groen et al. 2012) of the grey, yellow-blue and red-green channels
f9    entropy of the grey levels (bits)
f10   mean dark channel :math:`\min_c I_c / 255`
f11   mean HSV saturation
f12   colourfulness (Hasler & Suesstrunk 2003)
====  ======================================================================================

Two multivariate Gaussians (mean, covariance over the patches of a corpus) describe fog-free
and foggy images; a test image's own Gaussian (its patches) is compared with each by the
Mahalanobis-like distance

.. math:: D = \sqrt{(\nu_1 - \nu_2)^T \left(\frac{\Sigma_1 + \Sigma_2}{2}\right)^{-1} (\nu_1 - \nu_2)}

giving :math:`D_f` (to fog-free) and :math:`D_{ff}` (to foggy), and the density
:math:`D = D_f / (D_{ff} + 1)`: larger is foggier. The two Gaussians shipped in
:mod:`fogsim.estimate._fade_models` were fitted by ``scripts/fit_fade_models.py`` on fogsim's
procedural streets (the recipe is in the module and in ``docs/estimate.md``), not on the
paper's 500 + 500 photographs, so the scale of :math:`D` is fogsim's own. The foggy corpus spans
MOR 5-80 m (three fogs per street), and the density rises with the fog from MOR 1000 to 20 m on
the held-out streets; an image far from both corpora -- fog denser than about MOR 10 m, or a
featureless frame (flat white: 0.92) -- moves away from both and :math:`D` falls back towards 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import native

#: Names of the twelve features, in order.
FEATURE_NAMES = (
    "mscn_variance", "mscn_vertical_negative_variance", "mscn_vertical_positive_variance",
    "sharpness", "sharpness_cv", "contrast_energy_gray", "contrast_energy_yb",
    "contrast_energy_rg", "entropy", "dark_channel", "saturation", "colourfulness",
)
#: Patch size of the features (pixels).
PATCH = 8
# contrast energy (Groen et al. 2012, as FADE uses it): Gaussian second derivative of sigma
# 3.25 px cut at 3 sigma, semi-saturation 0.1, noise thresholds of the grey/yb/rg channels
_CE_SIGMA = 3.25
_CE_SEMISAT = 0.1
_CE_THRESH = (0.2353, 0.2287, 0.0528)


@dataclass(frozen=True)
class FadeModel:
    """A multivariate Gaussian of patch features: ``mean`` (12,), ``cov`` (12, 12)."""

    mean: np.ndarray
    cov: np.ndarray
    n_patches: int = 0
    n_images: int = 0

    def __post_init__(self) -> None:
        m = np.asarray(self.mean, np.float64)
        c = np.asarray(self.cov, np.float64)
        n = len(FEATURE_NAMES)
        if m.shape != (n,) or c.shape != (n, n) or not (np.isfinite(m).all() and np.isfinite(c).all()):
            raise FogsimInputError(f"FadeModel: expected a finite mean ({n},) and covariance ({n}, {n})")
        object.__setattr__(self, "mean", m)
        object.__setattr__(self, "cov", c)

    @classmethod
    def fit(cls, features: np.ndarray, n_images: int = 0) -> FadeModel:
        """The Gaussian of a (patches, 12) feature array."""
        f = np.asarray(features, np.float64)
        f = f[np.isfinite(f).all(axis=1)]
        if f.shape[0] < 2 * len(FEATURE_NAMES):
            raise FogsimInputError(f"features: {f.shape[0]} finite patches are too few for a "
                                   f"{len(FEATURE_NAMES)}-D Gaussian")
        return cls(f.mean(axis=0), np.cov(f, rowvar=False), int(f.shape[0]), int(n_images))


@dataclass(frozen=True)
class FadeResult:
    """:func:`fade` of one image: ``density`` = ``d_fogfree / (d_foggy + 1)``."""

    density: float
    d_fogfree: float
    d_foggy: float
    n_patches: int


def _gauss_kernel(size: int, sigma: float) -> np.ndarray:
    r = (size - 1) / 2.0
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    h = np.exp(-(x * x + y * y) / (2 * sigma * sigma))
    return h / h.sum()


def _as_rgb255(image: Any, name: str = "image") -> np.ndarray:
    a = native(np.asarray(image))
    if a.ndim != 3 or a.shape[2] != 3:
        raise FogsimInputError(f"{name}: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if a.dtype == np.uint8:
        return a.astype(np.float64)
    if a.dtype == np.uint16:
        return a.astype(np.float64) / 257.0
    if np.issubdtype(a.dtype, np.floating):
        x = a.astype(np.float64)
        if not np.isfinite(x).all():
            raise FogsimInputError(f"{name}: NaN or infinite values; float images must be "
                                   "sRGB-encoded values in [0, 1]")
        if x.size and (x.min() < 0 or x.max() > 1 + 1e-6):
            raise FogsimInputError(f"{name}: float values in [{x.min():.3g}, {x.max():.3g}]; float "
                                   "images must be sRGB-encoded values in [0, 1] (tone-map HDR "
                                   "radiance first, e.g. fogsim.render.tonemap)")
        return x * 255.0
    raise FogsimInputError(f"{name}: expected uint8, uint16 or float sRGB values, got {a.dtype}")


def _patch_view(x: np.ndarray, ps: int) -> np.ndarray:
    """(H, W) -> (nr * nc, ps * ps) patches of the top-left nr*ps x nc*ps crop."""
    nr, nc = x.shape[0] // ps, x.shape[1] // ps
    v = x[:nr * ps, :nc * ps].reshape(nr, ps, nc, ps).transpose(0, 2, 1, 3)
    return v.reshape(nr * nc, ps * ps)


def _contrast_energy(ch: np.ndarray, thresh: float) -> np.ndarray:
    from scipy.ndimage import correlate1d

    s = _CE_SIGMA
    x = np.arange(-math.floor(3 * s), math.floor(3 * s) + 1, dtype=np.float64)
    g = np.exp(-x * x / (2 * s * s))
    g /= g.sum()
    gx = (x * x / s ** 4 - 1 / s ** 2) * g  # second derivative of the Gaussian
    gx -= gx.mean()
    gx /= np.sum(0.5 * x * x * gx)
    cx = correlate1d(ch, gx, axis=1, mode="nearest")
    cy = correlate1d(ch, gx, axis=0, mode="nearest")
    z = np.sqrt(cx * cx + cy * cy)
    zmax = float(z.max())
    if zmax <= 0:
        return np.zeros_like(z)
    r = z * zmax / (z + zmax * _CE_SEMISAT)
    return np.maximum(r - thresh, 0.0)


def fade_features(image: Any, *, patch: int = PATCH) -> np.ndarray:
    """The twelve FADE features (after ``log(1 + f)``) of every ``patch x patch`` patch.

    Parameters
    ----------
    image : ndarray (H, W, 3)
        uint8 / uint16 or float in [0, 1], sRGB-encoded (what a display shows).
    patch : int
        Patch size (8).

    Returns
    -------
    ndarray (n_patches, 12) float64, columns :data:`FEATURE_NAMES`.

    >>> import numpy as np
    >>> img = np.random.default_rng(0).integers(0, 256, (32, 48, 3), dtype=np.uint8)
    >>> fade_features(img).shape
    (24, 12)
    """
    from scipy.ndimage import correlate

    rgb = _as_rgb255(image)
    if not (isinstance(patch, (int, np.integer)) and patch >= 4):
        raise FogsimInputError(f"patch={patch!r}: expected an int >= 4")
    h, w = rgb.shape[:2]
    if h < patch or w < patch:
        raise FogsimInputError(f"image: {w}x{h} px is smaller than one {patch}x{patch} patch")
    R, G, B = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    gray = 0.2989 * R + 0.5870 * G + 0.1140 * B
    k = _gauss_kernel(7, 7.0 / 6.0)
    mu = correlate(gray, k, mode="nearest")
    sigma = np.sqrt(np.abs(correlate(gray * gray, k, mode="nearest") - mu * mu))
    mscn = (gray - mu) / (sigma + 1.0)
    pair = mscn * np.vstack([mscn[:1], mscn[:-1]])  # with the pixel above (replicated border)
    P = lambda x: _patch_view(x, patch)
    feats = []
    feats.append(P(mscn).var(axis=1, ddof=1))
    pp = P(pair)
    for sel in (pp < 0, pp > 0):
        n = sel.sum(axis=1)
        s1 = np.where(sel, pp, 0.0).sum(axis=1)
        s2 = np.where(sel, pp * pp, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            var = (s2 - s1 * s1 / np.maximum(n, 1)) / np.maximum(n - 1, 1)
        feats.append(np.where(n >= 2, np.maximum(var, 0.0), 0.0))
    feats.append(P(sigma).mean(axis=1))
    feats.append(P(sigma / np.maximum(mu, 1.0)).mean(axis=1))
    yb = 0.5 * (R + G) - B
    rg = R - G
    for ch, th in zip((0.299 * R + 0.587 * G + 0.114 * B, yb, rg), _CE_THRESH):
        feats.append(P(_contrast_energy(ch, th)).mean(axis=1))
    gi = np.clip(np.rint(gray), 0, 255).astype(np.int64)
    gp = P(gi)
    n_p = gp.shape[0]
    counts = np.bincount((np.arange(n_p)[:, None] * 256 + gp).ravel(), minlength=n_p * 256)
    prob = counts.reshape(n_p, 256) / gp.shape[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ent = -np.where(prob > 0, prob * np.log2(prob), 0.0).sum(axis=1)
    feats.append(ent)
    mx = rgb.max(axis=2)
    mn = rgb.min(axis=2)
    feats.append(P(mn / 255.0).mean(axis=1))
    feats.append(P(np.where(mx > 0, (mx - mn) / np.maximum(mx, 1e-12), 0.0)).mean(axis=1))
    rgp, ybp = P(rg), P(yb)
    cf = np.sqrt(rgp.std(axis=1, ddof=1) ** 2 + ybp.std(axis=1, ddof=1) ** 2) + \
        0.3 * np.sqrt(rgp.mean(axis=1) ** 2 + ybp.mean(axis=1) ** 2)
    feats.append(cf)
    return np.log1p(np.stack(feats, axis=1))


def mvg_distance(mean_a: np.ndarray, cov_a: np.ndarray, mean_b: np.ndarray, cov_b: np.ndarray) -> float:
    r""":math:`\sqrt{(\nu_a - \nu_b)^T ((\Sigma_a + \Sigma_b)/2)^{+} (\nu_a - \nu_b)}` (pseudo-inverse)."""
    dm = np.asarray(mean_a, np.float64) - np.asarray(mean_b, np.float64)
    c = (np.asarray(cov_a, np.float64) + np.asarray(cov_b, np.float64)) / 2.0
    return float(math.sqrt(max(float(dm @ np.linalg.pinv(c) @ dm), 0.0)))


def default_models() -> tuple[FadeModel, FadeModel]:
    """(fog-free, foggy) Gaussians shipped in :mod:`fogsim.estimate._fade_models`."""
    from fogsim.estimate import _fade_models as m

    return (FadeModel(np.array(m.FOGFREE_MEAN), np.array(m.FOGFREE_COV), m.FOGFREE_N_PATCHES, m.FOGFREE_N_IMAGES),
            FadeModel(np.array(m.FOGGY_MEAN), np.array(m.FOGGY_COV), m.FOGGY_N_PATCHES, m.FOGGY_N_IMAGES))


def _describe_models(models: Any) -> str:
    if isinstance(models, Sequence) and not isinstance(models, (str, bytes)):
        return f"{len(models)} item(s): " + ", ".join(type(m).__name__ for m in models[:4]) + \
            (", ..." if len(models) > 4 else "")
    return type(models).__name__


def fade_score(image: Any, *, models: tuple[FadeModel, FadeModel] | None = None, patch: int = PATCH) -> FadeResult:
    """FADE-style fog density of one image (no depth, no reference): see the module docstring.

    Parameters
    ----------
    image : ndarray (H, W, 3)
        uint8 / uint16 or float in [0, 1] sRGB (a display image; tone-map HDR first).
    models : (fog-free, foggy) FadeModel, optional
        Default :func:`default_models`.
    patch : int
        Patch size (8); must match the models'.
    """
    if models is None:
        models = default_models()
    if isinstance(models, (str, bytes, dict)) or not isinstance(models, Sequence) or len(models) != 2 \
            or not all(isinstance(m, FadeModel) for m in models):
        raise FogsimInputError(f"models: expected a (fog-free, foggy) pair of FadeModel Gaussians, got "
                               f"{_describe_models(models)}")
    ff, fg = models
    f = fade_features(image, patch=patch)
    f = f[np.isfinite(f).all(axis=1)]
    if f.shape[0] < 2:
        raise FogsimInputError(f"image: {f.shape[0]} usable {patch}x{patch} patch(es); FADE needs "
                               "at least 2 (a larger image)")
    mu = f.mean(axis=0)
    cov = np.cov(f, rowvar=False)
    d_f = mvg_distance(ff.mean, ff.cov, mu, cov)
    d_ff = mvg_distance(fg.mean, fg.cov, mu, cov)
    return FadeResult(density=d_f / (d_ff + 1.0), d_fogfree=d_f, d_foggy=d_ff, n_patches=int(f.shape[0]))


def fade_density(image: Any, **kw: Any) -> float:
    """The fog density :math:`D = D_f / (D_{ff} + 1)` of :func:`fade` (larger is foggier).

    >>> import numpy as np
    >>> from fogsim.estimate import fade_density
    >>> img = np.random.default_rng(0).integers(0, 256, (64, 96, 3), dtype=np.uint8)
    >>> fog = (0.3 * img + 0.7 * 230).astype(np.uint8)   # a flat grey veil
    >>> fade_density(fog) > fade_density(img)
    True
    """
    return fade_score(image, **kw).density
