"""Denoising path-traced views with Intel Open Image Denoise (optional extra ``fogsim[denoise]``).

The denoiser is the ``RT`` filter of Open Image Denoise (OIDN) through the PyPI package ``pyoidn``,
imported on the first call (importing fogsim never imports it). A denoised image is **biased**: it
is a learned estimate of the converged image, not a Monte Carlo estimate, and its error is not
described by the variance map of the raw render (:attr:`fogsim.render.RenderResult.variance`).
Use it for viewing and as a training input; compare against truth with the raw radiance (or say
that the denoised one was used). ``docs/rendering.md#noise-variance-and-denoising``.

Auxiliary feature images (OIDN "RT" filter, ``doc/api.md`` of OIDN: albedo in [0, 1], shading
normal in [-1, 1] of arbitrary length, as noise-free as possible, with the same pixel
reconstruction filter as the beauty image) come from fogsim's own ray caster on the same scene,
:func:`feature_buffers`:

* surfaces: the first-hit diffuse albedo (procedural texture included) and the unit surface normal
  (world space), averaged over a fixed stratified grid of sub-pixel positions (the path tracer's
  box filter, noise-free: the same grid every time);
* sky: albedo 0 and normal 0 (no surface: the null normal is OIDN's "nothing hit here");
* fog: OIDN's documentation asks for the approximate, illumination-independent colour of what a
  pixel shows and says nothing specific about participating media. In fog a pixel shows the
  surface only through the transmittance ``T`` of the fog in front of it, and the fog itself
  elsewhere, so fogsim blends the features by transmittance along the sub-pixel ray:
  ``albedo = T * a_surface + (1 - T) * a_fog`` (``a_fog`` the fog's single-scattering albedo,
  grey) and ``normal = T * n_surface`` (the normal fades to the null "no surface" vector where
  the fog hides the surface). The features stay noise-free (``T`` is integrated, not sampled), so
  they are passed with OIDN's ``cleanAux``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError

__all__ = ["DENOISE_QUALITIES", "denoise", "feature_buffers", "fog_transmittance"]

#: Quality modes of the OIDN ``RT`` filter.
DENOISE_QUALITIES: tuple[str, ...] = ("high", "balanced", "fast")
#: Sub-pixel grid of the feature buffers (``n x n`` stratified positions per pixel).
FEATURE_SUBPIXELS = 2
#: Steps of the midpoint rule that integrates the fog's extinction along a feature ray.
TRANSMITTANCE_STEPS = 16

_INSTALL = "pip install 'fogsim[denoise]'"


def _pyoidn() -> Any:
    try:
        import pyoidn
    except ImportError:
        raise FogsimDependencyError(f"denoising needs Intel Open Image Denoise (the pyoidn package): {_INSTALL}") from None
    return pyoidn


def _image(name: str, a: Any, shape: tuple | None = None) -> np.ndarray:
    x = np.asarray(a, dtype=np.float32)
    if x.ndim != 3 or x.shape[2] != 3:
        raise FogsimInputError(f"{name}: expected an (H, W, 3) array, got {x.shape}")
    if shape is not None and x.shape != shape:
        raise FogsimInputError(f"{name}: shape {x.shape} differs from the radiance's {shape}")
    if not np.isfinite(x).all():
        raise FogsimInputError(f"{name}: expected finite values")
    return np.ascontiguousarray(x)


def denoise(radiance_linear: np.ndarray, albedo: np.ndarray | None = None,
            normal: np.ndarray | None = None, *, hdr: bool = True, quality: str = "high",
            clean_aux: bool = True) -> np.ndarray:
    """Denoised linear radiance (H, W, 3) float32 by OIDN's ``RT`` filter (CPU or what OIDN picks).

    Parameters
    ----------
    radiance_linear : numpy.ndarray
        (H, W, 3) linear radiance (a path-traced mean), >= 0; NaN/inf are not accepted.
    albedo, normal : numpy.ndarray or None
        (H, W, 3) auxiliary feature images (:func:`feature_buffers`): albedo in [0, 1], normal in
        [-1, 1]. ``normal`` needs ``albedo`` (OIDN's rule).
    hdr : bool
        The radiance is HDR (values above 1): True for fogsim's renders. OIDN's HDR mode takes
        1.0 as 100 cd/m^2 after its automatic input scale, so absolute units do not matter.
    quality : {"high", "balanced", "fast"}
        OIDN quality mode; "high" is OIDN's default for final frames.
    clean_aux : bool
        The feature images are noise-free (true for :func:`feature_buffers`, OIDN's ``cleanAux``);
        pass False for noisy features (e.g. accumulated by a path tracer).

    Returns
    -------
    numpy.ndarray
        (H, W, 3) float32. Biased (see the module doc): not a Monte Carlo estimate.
    """
    if quality not in DENOISE_QUALITIES:
        raise FogsimInputError(f"quality={quality!r}: expected one of {', '.join(DENOISE_QUALITIES)}")
    color = _image("radiance_linear", radiance_linear)
    if (color < 0).any():
        raise FogsimInputError("radiance_linear: expected values >= 0")
    if normal is not None and albedo is None:
        raise FogsimInputError("normal= needs albedo= too (OIDN denoises with albedo, or albedo and normal)")
    alb = None if albedo is None else np.clip(_image("albedo", albedo, color.shape), 0.0, 1.0)
    nrm = None if normal is None else np.clip(_image("normal", normal, color.shape), -1.0, 1.0)
    oidn = _pyoidn()
    out = oidn.denoise(color, alb, nrm, hdr=bool(hdr), quality=quality,
                       clean_aux=bool(clean_aux) and alb is not None)
    return np.maximum(np.asarray(out, dtype=np.float32), 0.0)


def _box_exit(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Distance (N,) from origins inside/outside the box [lo, hi] to where the rays leave it (0 if
    they miss it)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t0 = (lo - o) * inv
        t1 = (hi - o) * inv
    tmin = np.nanmax(np.minimum(t0, t1), axis=1)
    tmax = np.nanmin(np.maximum(t0, t1), axis=1)
    return np.where(tmax > np.maximum(tmin, 0.0), tmax, 0.0)


def fog_transmittance(medium: Any, origin_m: Any, directions: np.ndarray, distances_m: np.ndarray,
                      steps: int = TRANSMITTANCE_STEPS) -> np.ndarray:
    """Transmittance (N,) of ``medium`` from ``origin_m`` along unit ``directions`` (N, 3) to
    ``distances_m`` (N,; inf: to where the ray leaves the fog volume), midpoint rule on
    ``medium.sigma_t_at`` (exact for homogeneous fog inside its box)."""
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    o = np.broadcast_to(np.asarray(origin_m, np.float64).reshape(1, 3), d.shape)
    lo = np.asarray(medium.bounds_min_m, np.float64)
    hi = np.asarray(medium.bounds_max_m, np.float64)
    t_end = np.minimum(np.asarray(distances_m, np.float64).reshape(-1), _box_exit(o, d, lo, hi))
    from fogsim.render.media import HomogeneousFog

    if isinstance(medium, HomogeneousFog) and np.all((o[0] >= lo) & (o[0] <= hi)):
        return np.exp(-medium.fog.sigma_t_per_m * t_end)  # from inside the box: exact
    tau = np.zeros(d.shape[0])
    for i in range(int(steps)):
        t = t_end * ((i + 0.5) / steps)
        tau += medium.sigma_t_at(o + d * t[:, None]) * (t_end / steps)
    return np.exp(-tau)


def _fog_albedo(medium: Any) -> float:
    fog = getattr(medium, "fog", None)
    a = getattr(fog, "albedo", None)
    if a is None:
        a = getattr(medium, "albedo", 1.0)
    return float(min(max(float(a), 0.0), 1.0))


def feature_buffers(scene: Any, intrinsics: Any, pose: Any, width: int, height: int, *,
                    medium: Any = None, subpixels: int = FEATURE_SUBPIXELS
                    ) -> tuple[np.ndarray, np.ndarray]:
    """OIDN feature images of a view: albedo and shading normal (H, W, 3) float32 each.

    From fogsim's ray caster (:func:`fogsim.scene.cast_rays`) on ``scene``, averaged over
    ``subpixels x subpixels`` stratified positions in each pixel (the path tracer's box pixel
    filter); sky albedo and normal 0; in a fog ``medium`` (a :class:`~fogsim.render.HomogeneousFog`
    or ``GridFog``, as for :func:`~fogsim.render.render_view`) blended by the fog's transmittance
    (see the module doc). Deterministic: a function of the arguments only.
    """
    from dataclasses import replace

    from fogsim.render.media import check_medium
    from fogsim.render.render import unexported_hits
    from fogsim.scene.model import _check_intrinsics, _check_view, _image_size, _int
    from fogsim.scene.raycast import cast_rays

    pose = _check_view(scene, _check_intrinsics(intrinsics), pose)
    width, height = _image_size(width, height)
    medium = check_medium(medium)
    n = _int(subpixels, "subpixels", 1)
    origin = np.asarray(pose.position_m, np.float64)
    alb = np.zeros((height * width, 3), np.float64)
    nrm = np.zeros((height * width, 3), np.float64)
    a_fog = _fog_albedo(medium) if medium is not None else 0.0
    for sy in range(n):
        for sx in range(n):
            ox, oy = (sx + 0.5) / n - 0.5, (sy + 0.5) / n - 0.5
            k = replace(intrinsics, cx=intrinsics.cx - ox, cy=intrinsics.cy - oy)
            dirs, _ = pose.pixel_rays(k, width, height)
            dirs = dirs.reshape(-1, 3)
            hits = cast_rays(scene, origin, dirs)
            # sky as the path-traced image shows it (no ground beyond the exported square)
            sky = ~np.isfinite(hits.distance_m) | unexported_hits(hits, pose, dirs)
            dist = np.where(sky, np.inf, hits.distance_m)
            a = np.where(sky[:, None], 0.0, hits.albedo.astype(np.float64))
            nv = np.where(sky[:, None], 0.0, hits.normal.astype(np.float64))
            if medium is not None:
                t = fog_transmittance(medium, origin, dirs, dist)[:, None]
                a = t * a + (1.0 - t) * a_fog
                nv = t * nv
            alb += a
            nrm += nv
    scale = 1.0 / (n * n)
    alb = np.clip(alb * scale, 0.0, 1.0).reshape(height, width, 3).astype(np.float32)
    nrm = np.clip(nrm * scale, -1.0, 1.0).reshape(height, width, 3).astype(np.float32)
    return alb, nrm
