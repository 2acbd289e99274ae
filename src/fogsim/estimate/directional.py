r"""Fog density of real-looking (forward-scattering, sunlit) fog with the clear image, depth and
the camera's ray directions: a directional airlight, a directional surface dimming and the
wide-angle extinction of extended surfaces (``docs/estimate.md#path-traced-fog``).

:func:`fogsim.estimate.estimate_fog` fits Koschmieder's :math:`I = J t + A (1 - t)`,
:math:`t = e^{-\beta d}`, with one airlight: exact for fogsim's 2-D fog and Foggy Cityscapes, but
a path-traced (or real) sunlit fog with a forward-peaked phase breaks it three ways: the
airlight depends on the viewing direction (the sun's forward peak, the bright zenith), the fog
changes how the surfaces are lit (the direct sun is extinguished, shadows fade), and a surface
larger than the phase function's forward lobe keeps the light scattered by small angles, so
its image fades with a smaller, *wide-angle* extinction. This fit models all three,

.. math::

   I_c(p) = s(\omega_p)\, J_c(p)\, e^{-\beta \eta_p d_p}
          + A_c(\omega_p)\,\bigl(1 - e^{-\beta \eta_p d_p}\bigr),

with :math:`A_c` and :math:`s` real spherical harmonics of degree 2 in the world ray direction
:math:`\omega_p` (:func:`fogsim.estimate.disentangle.airlight_basis`: 9 coefficients per channel and 9
for the dimming, shared by the channels), :math:`\eta_p` the wide-angle factor
(:func:`fogsim.physics.multiple_scattering.wide_angle_factor`) of the surface's angular extent
around the pixel -- its distance to the nearest depth edge (:func:`surface_extent_rad`) -- for a
phase function HG ``phase_g``. For each :math:`\beta` the coefficients are linear (variable
projection: solved by least squares); :math:`\beta` minimises the residual on a log grid,
refined by a bounded scalar search, then once more without the worst-fitting ``trim`` of the
pixels (outliers). Sky pixels (infinite distance) give :math:`I = A(\omega)`.

**At night** (``lights=``) the lights' light scattered by the fog,
:math:`g\,L_c(p; \beta)` (:func:`fogsim.image.night.lights_scattered_image`: the ``NIGHT``
model's single-scattered airlight of the lights and their heads, and the heads' small-angle
halo), joins the model for each :math:`\beta`, with :math:`g = 1` (known intensities) or
fitted; the heads' pixels are left out.

**The 95 % interval** (``ci="bootstrap"``) is a block bootstrap over image tiles (the residuals
are correlated in space) with the model's own error, ``MODEL_ERROR`` = 0.15 in
:math:`\ln\beta`, in quadrature: it holds the true beta in 67 of the render cache's 72 path-traced
views (the bootstrap alone: 38).

Measured on the path-traced render cache (6 streets x MOR 300 / 100 / 50 m, HG 0.87, 4096 spp,
``docs/estimate.md#path-traced-fog``): by day (sunlit 200 m layer) median
:math:`|\beta/\beta_{true} - 1|` 13.0 %, 16 of 18 within 25 % at 96 x 48 (constant-airlight
``estimate_fog``: 50 %, 5 of 18); at night with the scene's lamps and headlights 11.7 %, 17 of 18
(without the lights 31.6 %, 8 of 18).

References
----------
.. [1] H. Koschmieder, "Theorie der horizontalen Sichtweite", 1924.
.. [2] E. P. Zege, A. P. Ivanov, I. L. Katsev, *Image Transfer Through a Scattering Medium*,
       Springer 1991, ch. 2 (small-angle scattering and the image of extended objects).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fogsim.physics.checks import as_generator, int_scalar, real_scalar
from fogsim.errors import FogsimInputError
from fogsim.physics.fog import CONTRAST_MOR
from fogsim.physics.visibility import check_contrast

#: Log-spaced beta grid of the fit (then a bounded search between the best node's neighbours);
#: with lights, whose scattered light is evaluated at each beta, a coarser one.
GRID, GRID_LIGHTS = 48, 20
#: Local minima of the grid's cost searched between their neighbours (the lowest ones).
BRACKETS = 3
#: Block bootstrap of ``ci="bootstrap"``: tiles per side, nodes of its beta grid (fewer with
#: lights, whose scattered light is evaluated at each node) and the grid's span around the
#: estimate (a factor each way).
CI_BLOCKS, CI_NODES, CI_NODES_LIGHTS, CI_SPAN = 8, 25, 17, 8.0
#: The model's systematic error in ln beta (standard deviation) in the interval: fitted to the day
#: views of the path-traced render cache at 48 x 24 (docs/estimate.md).
MODEL_ERROR = 0.15

__all__ = ["DirectionalFogEstimate", "estimate_fog_directional", "surface_extent_rad"]


@dataclass(frozen=True)
class DirectionalFogEstimate:
    """What :func:`estimate_fog_directional` found.

    Attributes
    ----------
    beta_per_m, mor_m : float
        The fog's (transmissometer) extinction and MOR ``ln(20) / beta``.
    wide_angle_beta_per_m : float
        ``beta`` times the median wide-angle factor of the pixels used: the apparent extinction.
    airlight_coeffs : numpy.ndarray
        (9, 3) spherical-harmonic coefficients of the airlight per channel (``airlight_basis``).
    dimming_coeffs : numpy.ndarray
        (9,) coefficients of the surface dimming ``s(omega)``.
    residual : float
        RMS residual of the fit (the images' units).
    n_pixels : int
        Pixels used (after the ``max_pixels`` subsample).
    at_bound : bool
        The fit's beta sits at an end of ``beta_range_per_m``.
    phase_g : float or None
        The wide-angle factor's HG asymmetry (None: none).
    view_airlight_rgb : tuple or None
        The fitted airlight averaged over the pixels used (the view's ray directions), each
        weighted by its fog veil ``1 - t`` (where the image shows the airlight), linear.
    weak_signal : bool
        No surface pixel used has a transmittance between 0.05 and 0.95 at the fitted beta: the
        image barely constrains the density.
    n_lights : int
        Lights whose scattered light the fit modelled (``lights=``; 0: none).
    light_gain : float or None
        The fitted factor on the lights' scattered light (``light_gain="fit"``; 1 for known
        intensities, None without lights).
    n_heads : int
        Lights whose heads were found in the clear image (their pixels are left out of the fit).
    beta_ci95, mor_ci95 : (float, float)
        95 % block-bootstrap interval of beta and of the MOR (``ci="bootstrap"``; NaN with
        ``ci="none"``). With ``at_bound`` it is open on the bound's side: at the lower end of
        ``beta_range_per_m`` beta from 0 (the MOR up to ``inf``: no fog seen), at the upper end
        beta up to ``inf`` (the MOR from 0), not the resamples' interval clipped at the bound.
    """

    beta_per_m: float
    mor_m: float
    wide_angle_beta_per_m: float
    airlight_coeffs: np.ndarray
    dimming_coeffs: np.ndarray
    residual: float
    n_pixels: int
    at_bound: bool
    phase_g: float | None = None
    view_airlight_rgb: tuple[float, float, float] | None = None
    weak_signal: bool = False
    n_lights: int = 0
    light_gain: float | None = None
    n_heads: int = 0
    beta_ci95: tuple[float, float] = (math.nan, math.nan)
    mor_ci95: tuple[float, float] = (math.nan, math.nan)

    @property
    def airlight_rgb(self) -> tuple[float, float, float]:
        """The airlight averaged over the view's ray directions (the pixels used), linear; the
        harmonics' constant term (the average over all directions, an extrapolation for a narrow
        camera) where that is not known."""
        a = self.view_airlight_rgb if self.view_airlight_rgb is not None else self.airlight_coeffs[0]
        return (float(a[0]), float(a[1]), float(a[2]))

    @property
    def flags(self) -> tuple[str, ...]:
        """``beta_at_bound``, ``weak_signal`` and ``airlight_negative`` (the fitted airlight
        below 0 in some channel: the model does not explain the image, e.g. lights given too
        bright) where they apply (as :class:`FogEstimate`)."""
        neg = any(a < 0 for a in self.airlight_rgb)
        return tuple(f for f, on in (("beta_at_bound", self.at_bound), ("weak_signal", self.weak_signal),
                                     ("airlight_negative", neg)) if on)

    def to_dict(self) -> dict:
        """JSON-friendly fields, with the keys of :meth:`FogEstimate.to_dict` that apply
        (``method`` "directional", ``space`` "linear"; the intervals NaN with ``ci="none"``)."""
        return {"beta_per_m": self.beta_per_m, "mor_m": self.mor_m,
                "wide_angle_beta_per_m": self.wide_angle_beta_per_m,
                "airlight_rgb": list(self.airlight_rgb), "airlight_coeffs": self.airlight_coeffs.tolist(),
                "dimming_coeffs": self.dimming_coeffs.tolist(), "residual": self.residual,
                "n_pixels": self.n_pixels, "beta_ci95": list(self.beta_ci95),
                "mor_ci95": list(self.mor_ci95),
                "flags": list(self.flags), "method": "directional",
                "space": "linear", "phase_g": self.phase_g, "n_lights": self.n_lights,
                "light_gain": self.light_gain, "n_heads": self.n_heads}


def _light_stride(shape: tuple[int, ...]) -> int:
    """Coarse-grid spacing of the lights' airlight for an image of ``shape``: about 24 table rays
    across its long side, between 2 and ``NightConfig``'s 16 pixels."""
    return int(min(16, max(2, max(shape[:2]) // 24)))


def surface_extent_rad(distance_m: Any, pixel_angle_rad: float, jump: float | None = None) -> np.ndarray:
    r"""Angular half-extent of the surface around each pixel: its distance (pixels, Euclidean) to
    the nearest depth edge (:func:`fogsim.estimate.density.depth_edges`: a step of more than
    ``jump`` in :math:`\ln d` between neighbours, the sky's edge included) plus half a pixel,
    times ``pixel_angle_rad``.

    >>> d = np.full((9, 9), 20.0); d[:, :3] = 5.0
    >>> ext = surface_extent_rad(d, 0.01)
    >>> bool(ext[4, 8] > ext[4, 4] > ext[4, 3])
    True
    """
    import cv2

    from fogsim.estimate.density import DEPTH_JUMP, depth_edges

    d = np.asarray(distance_m, np.float64)
    if d.ndim != 2:
        raise FogsimInputError(f"distance_m: expected an (H, W) distance map, got shape {d.shape}")
    if not (math.isfinite(pixel_angle_rad) and pixel_angle_rad > 0):
        raise FogsimInputError(f"pixel_angle_rad={pixel_angle_rad!r}: expected an angle > 0 rad")
    edge = depth_edges(d, 0, DEPTH_JUMP if jump is None else float(jump))
    if not edge.any():
        px = np.full(d.shape, float(max(d.shape)))
    else:
        px = cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, 3).astype(np.float64)
    return (px + 0.5) * float(pixel_angle_rad)


def _profile_linear(Y: np.ndarray, Jt: np.ndarray, veil: np.ndarray, y: np.ndarray,
                    extra: np.ndarray | None) -> np.ndarray:
    r"""Least-squares coefficients of :math:`y_c = (Y a) J_c t + (Y b_c)(1 - t) + g\,x_c` for
    the channels c: ``a`` (k,) the dimming, ``b_c`` (k,) the airlight per channel and, with
    ``extra`` (3, n), the factor ``g`` on it; returned as ``[a, b_0, b_1, b_2(, g)]``.

    The block structure of the design (the dimming shared by the channels, the airlight one block
    per channel) gives its normal equations from (n, k) products; they are solved with unit
    column norms and a pseudo-inverse that drops directions below 1e-13 of the largest
    eigenvalue (as ``lstsq`` drops a rank-deficient design's null space), in a fraction of a
    dense ``lstsq``'s time.
    """
    n, k = Y.shape
    m = 4 * k + (extra is not None)

    def gram(wv: np.ndarray) -> np.ndarray:
        return (Y * wv[:, None]).T @ Y

    G = np.zeros((m, m))
    rhs = np.zeros(m)
    aa = gram(veil * veil)
    for c in range(3):
        jt = Jt[:, c]
        G[:k, :k] += gram(jt * jt)
        da = gram(jt * veil)
        G[:k, k + c * k:k + (c + 1) * k] = da
        G[k + c * k:k + (c + 1) * k, :k] = da.T
        G[k + c * k:k + (c + 1) * k, k + c * k:k + (c + 1) * k] = aa
        rhs[:k] += Y.T @ (jt * y[c])
        rhs[k + c * k:k + (c + 1) * k] = Y.T @ (veil * y[c])
        if extra is not None:
            x = extra[c]
            dl = Y.T @ (jt * x)
            G[:k, -1] += dl
            G[-1, :k] += dl
            al = Y.T @ (veil * x)
            G[k + c * k:k + (c + 1) * k, -1] = al
            G[-1, k + c * k:k + (c + 1) * k] = al
            G[-1, -1] += x @ x
            rhs[-1] += x @ y[c]
    return _solve_normal(G, rhs)


def _design_rows(Y: np.ndarray, Jt: np.ndarray, veil: np.ndarray, extra: np.ndarray | None) -> np.ndarray:
    """The dense design of :func:`_profile_linear`'s model, one block of rows per channel:
    (3, n, 4k (+1)) -- columns the dimming (k), the airlight of each channel (3k) and ``extra``'s
    factor."""
    n, k = Y.shape
    X = np.zeros((3, n, 4 * k + (extra is not None)))
    for c in range(3):
        X[c, :, :k] = Y * Jt[:, c][:, None]
        X[c, :, k + c * k:k + (c + 1) * k] = Y * veil[:, None]
        if extra is not None:
            X[c, :, -1] = extra[c]
    return X


def _solve_normal(G: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solution of the normal equations ``G x = rhs`` (``G`` (..., m, m) symmetric): unit column
    norms, then a pseudo-inverse that drops the directions below 1e-13 of the largest
    eigenvalue (a rank-deficient design's null space, as ``lstsq`` drops it)."""
    d = np.sqrt(np.diagonal(G, axis1=-2, axis2=-1)).copy()
    d[~(d > 0)] = 1.0
    w, V = np.linalg.eigh(G / d[..., :, None] / d[..., None, :])
    top = np.maximum(w[..., -1:], 1e-300)
    inv = np.where(w > 1e-13 * top, 1.0 / np.where(w > 0, w, 1.0), 0.0)
    z = np.einsum("...ji,...j->...i", V, rhs / d)
    return np.einsum("...ij,...j->...i", V, inv * z) / d


def _block_bootstrap(design: Any, block: np.ndarray, nodes: np.ndarray, n_boot: int,
                     rng: np.random.Generator) -> tuple[float, float]:
    """2.5th and 97.5th percentiles of beta / beta_hat over resampled image tiles (``ci="bootstrap"``
    of :func:`estimate_fog_directional`).

    ``design(b)`` gives the linear model's rows at beta ``b`` (X (3, n, m), targets (3, n)), the
    pixels in the order of ``block`` (n,), their tiles, sorted. Each tile's normal equations are
    formed once per node, so a resample (tile counts from a multinomial draw) costs a weighted
    sum of them and one solve per node, not a refit of the pixels."""
    bounds = np.flatnonzero(np.r_[True, block[1:] != block[:-1], True])
    nb, nn = bounds.size - 1, nodes.size
    G = R = Q = None
    for j, b in enumerate(nodes):
        X, yy = design(float(b))
        if G is None:
            m = X.shape[-1]
            G, R, Q = np.zeros((nn, nb, m, m)), np.zeros((nn, nb, m)), np.zeros((nn, nb))
        for i in range(nb):
            xb = X[:, bounds[i]:bounds[i + 1]].reshape(-1, m)
            tb = yy[:, bounds[i]:bounds[i + 1]].ravel()
            G[j, i] = xb.T @ xb
            R[j, i] = xb.T @ tb
            Q[j, i] = tb @ tb
    ln = np.log(nodes)
    G2, R2, Q2 = G.transpose(1, 0, 2, 3).reshape(nb, -1), R.transpose(1, 0, 2).reshape(nb, -1), Q.T
    ridge = 1e-12 * m * np.eye(m)

    def best(weights: np.ndarray) -> float:
        """Beta of the least cost for tile weights: the lowest node, refined by a parabola in
        ln beta through it and its neighbours. (Each node's normal equations with unit column
        norms and a ridge of 1e-12 of their trace: a Cholesky-speed stand-in for the fit's
        pseudo-inverse, which differs from it only along directions the data do not fix.)"""
        g = (weights @ G2).reshape(nn, m, m)
        r = (weights @ R2).reshape(nn, m)
        sc = np.sqrt(np.diagonal(g, axis1=1, axis2=2)).copy()
        sc[~(sc > 0)] = 1.0
        sol = np.linalg.solve(g / sc[:, :, None] / sc[:, None, :] + ridge, (r / sc)[..., None])[..., 0] / sc
        gs = np.matmul(g, sol[..., None])[..., 0]
        cost = weights @ Q2 - 2.0 * np.einsum("jp,jp->j", sol, r) + np.einsum("jp,jp->j", sol, gs)
        i = int(np.argmin(cost))
        if 0 < i < nn - 1:
            c0, c1, c2 = cost[i - 1], cost[i], cost[i + 1]
            den = c0 - 2.0 * c1 + c2
            if den > 0:
                h = ln[i + 1] - ln[i]
                return float(math.exp(ln[i] + 0.5 * h * (c0 - c2) / den))
        return float(nodes[i])

    ref = best(np.ones(nb))
    ratios = np.array([best(rng.multinomial(nb, np.full(nb, 1.0 / nb)).astype(np.float64)) / ref
                       for _ in range(int(n_boot))])
    q_lo, q_hi = np.quantile(ratios, [0.025, 0.975])
    return float(q_lo), float(q_hi)


def _predict(Y: np.ndarray, Jt: np.ndarray, veil: np.ndarray, sol: np.ndarray,
             extra: np.ndarray | None) -> np.ndarray:
    """The model of :func:`_profile_linear` at its coefficients ``sol``, (3, n)."""
    k = Y.shape[1]
    s = Y @ sol[:k]
    out = (Jt * s[:, None]).T + (Y @ sol[k:4 * k].reshape(3, k).T).T * veil[None, :]
    if extra is not None:
        out = out + sol[-1] * extra
    return out


def estimate_fog_directional(foggy: Any, distance_m: Any, clear: Any, directions: Any, *,
                             pixel_angle_rad: float, phase_g: float | None = 0.87,
                             albedo: float = 1.0, beta_range_per_m: tuple[float, float] = (1e-4, 0.5),
                             max_pixels: int = 20000, rng: np.random.Generator | int | None = None,
                             contrast: float = CONTRAST_MOR, wide_angle: bool = True,
                             lights: list | None = None, intrinsics: Any = None,
                             white_nits: float = 1.0, light_gain: str = "known",
                             head_threshold: float | None = None, head_margin_px: int = 1,
                             trim: float = 0.005, ci: str = "bootstrap", n_boot: int = 200,
                             model_error: float = MODEL_ERROR) -> DirectionalFogEstimate:
    r"""Fit :math:`\beta` (and the directional airlight and dimming) of a foggy image with its
    clear image, ray distance and world ray directions (module docstring).

    Parameters
    ----------
    foggy, clear : array_like
        (H, W, 3): float **linear** radiance (any positive scale, the same for both), or 8/16-bit
        sRGB-encoded images (decoded to linear light); saturated pixels are left out.
    distance_m : array_like
        (H, W) metric ray distance; ``inf`` for the sky; NaN or <= 0 pixels are left out.
    directions : array_like
        (H, W, 3) unit ray directions, in the world (``CameraPose.pixel_rays``) or the camera's
        frame (``fogsim.camera.geometry.ray_directions``): the degree-2 harmonics span the same
        functions in any rotated frame, so the fit is the same.
    pixel_angle_rad : float
        Angular size of one pixel (``1 / fx`` for a pinhole).
    phase_g : float or None
        HG asymmetry of the fog's phase function for the wide-angle factor (0.87: fog droplets in
        the visible); None: no wide-angle factor (:math:`\eta = 1`, plain Koschmieder).
    albedo : float
        Single-scattering albedo (1 for water fog).
    beta_range_per_m : (low, high)
        Search range of beta.
    max_pixels : int
        At most this many pixels (a seeded random subsample) enter the fit.
    rng : numpy.random.Generator, int or None
        The subsample's and the bootstrap's generator, or an int seed >= 0 (default None:
        ``default_rng(0)``, reproducible).
    contrast : float
        The MOR's contrast threshold, in (0, 1) (0.05).
    wide_angle : bool
        Apply the wide-angle factor of ``phase_g`` (default); False: :math:`\eta = 1` with the
        lights' phase still ``phase_g`` (fogsim's own ``NIGHT`` images, whose surfaces fade with
        the full beta).
    lights : list of LightSource or None
        **At night**: the scene's lights (camera frame, candela: ``read_lights_json``,
        ``lights_from_scene``, ``detect_lights``). Their light scattered by the fog is added to
        the model for each beta (:func:`fogsim.image.night.lights_scattered_image`: the
        single-scattered airlight of the lights and of their heads, HG ``phase_g`` or isotropic
        when it is None, and the heads' small-angle halo; ``docs/estimate.md#night``), and the
        heads' pixels (:func:`fogsim.image.night.light_heads`, in the clear image) are left out.
    intrinsics : Intrinsics or None
        The camera (needed with ``lights``).
    white_nits : float
        Luminance (cd/m^2) of the images' linear 1.0 (1: radiance in cd/m^2, a path tracer's;
        10: ``fogsim image --night``'s 8-bit output).
    light_gain : {"known", "fit"}
        The lights' intensities are known (default) or right up to one common factor, fitted
        with the airlight (detected lights, whose intensities rest on an assumed luminance).
    head_threshold : float or None
        Linear luminance of a head's pixels in the clear image (its linear units); None: 0.9 of
        the display white, 1.0 for 8/16-bit images (``NightConfig.head_threshold``), for float
        radiance that of the clear image's auto exposure
        (:func:`fogsim.render.exposure.auto_exposure`).
    head_margin_px : int
        With ``lights``: the pixels within this many pixels of a head are left out as well (a
        head's border pixels show part of it; 0: only the heads' own pixels).
    trim : float
        Fraction of the pixels (the worst-fitting ones after a first fit) left out of a second
        fit: a trimmed least squares against outliers such as a path tracer's fireflies (0: one
        fit).
    ci : {"bootstrap", "none"}
        95 % interval of beta: a **block bootstrap** (default) -- the image cut into
        ``CI_BLOCKS`` x ``CI_BLOCKS`` tiles, ``n_boot`` resamples of the tiles with replacement
        (``rng``), each refitted on a log grid of beta around the estimate (``CI_SPAN``; the
        coefficients by least squares from the tiles' normal equations, the minimum by a
        parabola through the lowest node and its neighbours), the 2.5th and 97.5th percentiles
        of the refitted beta relative to the all-tiles grid fit, times the estimate. Tiles, not
        pixels: the residuals of a path-traced or real image are correlated in space (the
        model's error is a region's, not a pixel's), which a pixel bootstrap would ignore.
        The model's own error, ``model_error`` (a standard deviation in :math:`\ln\beta`), is added
        in quadrature to each half of the interval (in :math:`\ln\beta`). ``"none"``: NaN.
    n_boot : int
        Bootstrap resamples (at least 10).
    model_error : float
        Systematic error of the model in :math:`\ln\beta` (standard deviation): ``MODEL_ERROR`` =
        0.15, fitted to the 18 day views of the path-traced render cache at 48 x 24 (95 %
        coverage there; on the day views at 96 x 48 and the night views at 48 x 24 and 96 x 48:
        89, 89 and 100 %; ``docs/estimate.md#uncertainty-of-the-directional-fit``). 0 for fog the
        model holds exactly (fogsim's own ``NIGHT`` images): the bootstrap's statistical
        interval alone.

    Returns
    -------
    DirectionalFogEstimate
    """
    from scipy.optimize import minimize_scalar

    from fogsim.estimate.disentangle import airlight_basis
    from fogsim.estimate.density import _working_image
    from fogsim.physics.multiple_scattering import wide_angle_factor

    fa, ca = np.asarray(foggy), np.asarray(clear)
    if fa.ndim != 3 or fa.shape[-1] != 3 or ca.shape != fa.shape:
        raise FogsimInputError(f"foggy, clear: expected two (H, W, 3) images of one shape, got "
                               f"{fa.shape} and {ca.shape}")
    if np.issubdtype(fa.dtype, np.floating) and not (np.isfinite(fa).all() and np.isfinite(ca).all()):
        raise FogsimInputError("foggy, clear: expected finite linear radiance >= 0 (NaN or inf found)")
    I, sat_i, _ = _working_image(fa, "foggy", "linear", None)
    J, sat_j, _ = _working_image(ca, "clear", "linear", None)
    d = np.asarray(distance_m, np.float64)
    w = np.asarray(directions, np.float64)
    if d.shape != I.shape[:2] or w.shape != I.shape:
        raise FogsimInputError(f"distance_m {d.shape}, directions {w.shape}: expected {I.shape[:2]} and "
                               f"{I.shape}")
    if not np.isfinite(w).all() or np.abs(np.linalg.norm(w, axis=-1) - 1).max() > 1e-6:
        raise FogsimInputError("directions: expected unit world ray directions")
    lo, hi = float(beta_range_per_m[0]), float(beta_range_per_m[1])
    if not (0 < lo < hi and math.isfinite(hi)):
        raise FogsimInputError(f"beta_range_per_m={beta_range_per_m!r}: expected 0 < low < high")
    trim = real_scalar(trim, "trim", lo=0.0, hi=0.5, hi_open=True,
                       expected="a fraction of the pixels in [0, 0.5)")
    max_pixels = int_scalar(max_pixels, "max_pixels", lo=64, expected="an int >= 64")
    head_margin_px = int_scalar(head_margin_px, "head_margin_px", lo=0, hi=16,
                                expected="an int in [0, 16]")
    if ci not in ("bootstrap", "none"):
        raise FogsimInputError(f"ci={ci!r}: expected 'bootstrap' or 'none'")
    if ci == "bootstrap":
        n_boot = int_scalar(n_boot, "n_boot", lo=10, expected="an int >= 10")
    model_error = real_scalar(model_error, "model_error", lo=0.0, hi=2.0,
                              expected="a standard deviation in ln beta in [0, 2]")
    if light_gain not in ("known", "fit"):
        raise FogsimInputError(f"light_gain={light_gain!r}: expected 'known' or 'fit'")
    white_nits = real_scalar(white_nits, "white_nits", lo=0.0, lo_open=True,
                             expected="a luminance > 0 cd/m^2")
    contrast = check_contrast(contrast)
    rng = as_generator(rng, default_seed=0)
    lights = list(lights) if lights else []
    heads = None
    if lights:
        from fogsim.camera.intrinsics import Intrinsics
        from fogsim.image.night import light_heads

        if not isinstance(intrinsics, Intrinsics):
            raise FogsimInputError("intrinsics: lights= needs the camera's Intrinsics (the lights' rays)")
        if head_threshold is None:  # 0.9 of the display white: 1.0 for 8/16-bit images
            from fogsim.render.exposure import auto_exposure

            head_threshold = 0.9 if np.issubdtype(ca.dtype, np.integer) else 0.9 / auto_exposure(J)
        head_threshold = real_scalar(head_threshold, "head_threshold", lo=0.0, lo_open=True,
                                     expected="a linear luminance > 0")
        d_lights = np.where(np.isfinite(d) & (d > 0), d, np.inf)  # the lights' ray lengths
        heads = light_heads(J, d_lights, intrinsics, lights, threshold=float(head_threshold))
    if phase_g is None or not wide_angle:
        eta = np.ones(d.shape)
    else:
        eta = wide_angle_factor(surface_extent_rad(d, pixel_angle_rad), float(phase_g), albedo)
    sky = np.isposinf(d)
    use = ((np.isfinite(d) & (d > 0)) | sky) & ~sat_i & ~sat_j
    if heads is not None and heads.rows.size:
        import cv2

        hm = np.zeros(d.shape, np.uint8)
        hm[heads.rows, heads.cols] = 1
        if head_margin_px > 0:  # a head's border pixels show part of it: not at their depth either
            r = int(head_margin_px)
            hm = cv2.dilate(hm, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
        use &= hm == 0
    idx = np.flatnonzero(use.ravel())
    n_surf = int((use & ~sky).sum())
    if n_surf < 64:
        raise FogsimInputError(f"distance_m: {n_surf} usable surface pixels (finite distance > 0, not "
                               "saturated); expected at least 64")
    if idx.size > max_pixels:
        idx = np.sort(rng.choice(idx, max_pixels, replace=False))
    Y = airlight_basis(w.reshape(-1, 3)[idx], "directional")          # (n, 9)
    Jn = J.reshape(-1, 3)[idx]
    In = I.reshape(-1, 3)[idx]
    od = np.where(sky.ravel()[idx], np.inf, (eta * np.where(np.isfinite(d), d, 0.0)).ravel()[idx])
    n, k = Y.shape
    y = In.T.ravel()                                                    # channel-major (3n,)
    fit_gain = bool(lights) and light_gain == "fit"
    light_cache: dict[float, np.ndarray] = {}

    def light_term(beta: float) -> np.ndarray:
        """The lights' scattered light at the pixels used, channel-major (3n,)."""
        if beta not in light_cache:
            from fogsim.image.night import lights_scattered_image

            img = lights_scattered_image(d.shape, intrinsics, d_lights, lights, beta, heads=heads,
                                         albedo=albedo, g=0.0 if phase_g is None else float(phase_g),
                                         white_nits=float(white_nits), stride=_light_stride(d.shape))
            light_cache[beta] = img.reshape(-1, 3)[idx].T.ravel()
        return light_cache[beta]

    def at_beta(beta: float, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The pixels ``sel`` at beta: transmittance, targets (3, n) (known lights' light taken
        off) and the fitted-gain light column (3, n) or None."""
        t = np.exp(-beta * od[sel])                                     # sky: 0
        yy = y.reshape(3, n)[:, sel]
        lt = light_term(beta).reshape(3, n)[:, sel] if lights else None
        if lights and not fit_gain:
            yy, lt = yy - lt, None
        return t, yy, lt

    def solve(beta: float, sel: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """Cost, coefficients and per-pixel squared residual of the pixels ``sel`` at beta."""
        t, yy, lt = at_beta(beta, sel)
        Ys, Jt = Y[sel], Jn[sel] * t[:, None]
        sol = _profile_linear(Ys, Jt, 1.0 - t, yy, lt)
        r = yy - _predict(Ys, Jt, 1.0 - t, sol, lt)
        r2 = (r * r).sum(axis=0)
        return float(r2.sum()), sol, r2

    def fit(sel: np.ndarray) -> tuple[float, int, np.ndarray, float, np.ndarray]:
        """The grid, then a bounded search around each of its BRACKETS lowest local minima (a
        known light term makes the cost narrow around the truth: between two nodes it can be
        lower than at either)."""
        costs = np.array([solve(b, sel)[0] for b in grid])
        m = grid.size
        local = [i for i in range(m) if (i == 0 or costs[i] <= costs[i - 1]) and
                 (i == m - 1 or costs[i] <= costs[i + 1])]
        best_beta, best_cost, j = float(grid[int(np.argmin(costs))]), float(costs.min()), int(np.argmin(costs))
        for i in sorted(local, key=lambda i: costs[i])[:BRACKETS]:
            a, b = grid[max(i - 1, 0)], grid[min(i + 1, m - 1)]
            res = minimize_scalar(lambda x: solve(math.exp(x), sel)[0], bounds=(math.log(a), math.log(b)),
                                  method="bounded", options={"xatol": 1e-4})
            if res.fun < best_cost:
                best_beta, best_cost, j = float(math.exp(res.x)), float(res.fun), i
        cost, sol, r2 = solve(best_beta, sel)
        return best_beta, j, sol, cost, r2

    grid = np.geomspace(lo, hi, GRID_LIGHTS if lights else GRID)  # the lights' terms cost most
    keep = np.ones(n, bool)
    beta, j, sol, cost, r2 = fit(keep)
    if trim > 0:  # leave out the worst-fitting pixels (outliers: fireflies, moving things) and refit
        keep = r2 <= np.quantile(r2, 1.0 - trim)
        beta, j, sol, cost, _ = fit(keep)
    n_fit = int(keep.sum())
    if n_fit == 0 or not math.isfinite(cost):
        raise FogsimInputError("estimate_fog_directional: the model is not finite at any pixel "
                               "(lights=: intensities far too large?)")
    ci95 = (math.nan, math.nan)
    if ci == "bootstrap":
        rows, cols = np.divmod(idx, d.shape[1])
        tile = (rows * CI_BLOCKS // d.shape[0]) * CI_BLOCKS + cols * CI_BLOCKS // d.shape[1]
        kept = np.flatnonzero(keep)
        kept = kept[np.argsort(tile[kept], kind="stable")]              # tile by tile

        def design(b: float) -> tuple[np.ndarray, np.ndarray]:
            """The kept pixels' rows of the linear model at beta b (tile by tile): X (3, n, m),
            targets (3, n)."""
            t, yy, lt = at_beta(b, kept)
            return _design_rows(Y[kept], Jn[kept] * t[:, None], 1.0 - t, lt), yy

        nodes = np.geomspace(max(lo, beta / CI_SPAN), min(hi, beta * CI_SPAN),
                             CI_NODES_LIGHTS if lights else CI_NODES)
        q_lo, q_hi = _block_bootstrap(design, tile[kept], nodes, n_boot, rng)
        z = 1.959964 * float(model_error)        # the model's error, in quadrature in ln beta
        half_lo = math.sqrt(math.log(min(q_lo, 1.0)) ** 2 + z * z)
        half_hi = math.sqrt(math.log(max(q_hi, 1.0)) ** 2 + z * z)
        ci95 = (beta * math.exp(-half_lo), beta * math.exp(half_hi))
    at_bound = bool(j in (0, grid.size - 1) and abs(math.log(beta / grid[j])) < 1e-3)
    if at_bound and ci == "bootstrap":  # open on the bound's side (as estimate_fog's interval)
        from fogsim.estimate.density import open_interval

        ci95 = open_interval(beta, ci95, "lower" if j == 0 else "upper")
    ln_c = -math.log(contrast)
    mor_ci95 = tuple(math.nan if math.isnan(b) else (math.inf if b == 0 else ln_c / b)
                     for b in (ci95[1], ci95[0]))
    od_fit = od[keep]
    surf = np.isfinite(od_fit)
    eta_med = float(np.median(eta.ravel()[idx][np.isfinite(od)])) if surf.any() else 1.0
    air = Y[keep] @ sol[k:4 * k].reshape(3, k).T                        # (n, 3) A(omega) per pixel
    w_air = 1.0 - np.exp(-beta * od_fit)                                # where the fog shows it
    t_surf = np.exp(-beta * od_fit[surf])
    return DirectionalFogEstimate(
        beta_per_m=beta, mor_m=-math.log(contrast) / beta, wide_angle_beta_per_m=beta * eta_med,
        airlight_coeffs=sol[k:4 * k].reshape(3, k).T.copy(), dimming_coeffs=sol[:k].copy(),
        residual=math.sqrt(cost / (3 * n_fit)), n_pixels=n_fit,
        beta_ci95=ci95, mor_ci95=mor_ci95, at_bound=at_bound,
        phase_g=None if phase_g is None else float(phase_g),
        view_airlight_rgb=tuple(float(v) for v in (w_air @ air) / max(float(w_air.sum()), 1e-300)),
        weak_signal=not bool(((t_surf > 0.05) & (t_surf < 0.95)).any()), n_lights=len(lights),
        light_gain=(float(sol[-1]) if fit_gain else 1.0) if lights else None,
        n_heads=0 if heads is None else int((heads.irradiance > 0).any(axis=1).sum()))
