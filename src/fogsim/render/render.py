"""Path-traced views of procedural street scenes (Mitsuba 3 ``volpath``) and their outputs.

Outputs of a view (:class:`RenderResult`, :func:`write_view`):

* linear HDR radiance (H, W, 3) float32 -> OpenEXR (``R``, ``G``, ``B``, half the size of float32 is
  not worth the banding, so float32);
* a display-referred 8-bit PNG, :func:`tonemap`: ``v = round(255 * srgb_oetf(curve(exposure * L)))``
  with ``curve = clip(x, 0, 1)`` (default, the same encoding as the ray caster's PNGs) or the
  extended Reinhard curve ``x (1 + x / w^2) / (1 + x)`` (``w`` the white point) for night scenes;
  ``srgb_oetf`` is IEC 61966-2-1 (docs/physics.md#srgb-and-linear-light), per channel;
* ray distance (m) from the camera to the first real surface, ``inf`` for sky -- the fog volume's
  interface is not a surface. It comes from fogsim's ray caster on the same scene, at the pixel
  centres (the tests check it against Mitsuba's own ``aov`` integrator, :func:`mitsuba_aovs`);
* Cityscapes label ids and instance ids, from the scene's own ``label_id`` / ``instance_id``;
* the camera intrinsics as a Cityscapes-style JSON (:func:`camera_json`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimDependencyError, FogsimError, FogsimInputError
from fogsim.io.atomic import atomic_path, atomic_write_text
from fogsim.io.images import write_image
from fogsim.physics.color import linear_to_srgb
from fogsim.render.mitsuba_scene import (ALBEDO_LEVELS, DEFAULT_MAX_DEPTH, DEFAULT_RR_DEPTH, ExportedScene,
                                         check_albedo_levels, check_depths, check_size, check_spp,
                                         export_scene)
from fogsim.scene import labels as L
from fogsim.scene.model import CameraPose, StreetScene, _check_intrinsics, _check_view, _image_size, _int

#: Tone curves of :func:`tonemap`.
TONE_CURVES: tuple[str, ...] = ("clip", "reinhard")
#: Cityscapes classes with ``hasInstances`` that the street scene produces.
CITYSCAPES_INSTANCE_LABELS: frozenset[int] = frozenset({L.PERSON, L.CAR, L.TRUCK, L.BUS})
#: At most this many samples are traced at once (memory of the vectorised LLVM variant);
#: larger renders are split into passes with their own seeds and averaged.
SAMPLES_PER_PASS = 1 << 21
#: The scalar variant renders in at most this many independently seeded batches, whose means
#: give its variance estimate (:func:`_render_scalar`).
SCALAR_VARIANCE_BATCHES = 8


@dataclass
class RenderResult:
    """One path-traced view.

    Attributes
    ----------
    radiance_linear : numpy.ndarray
        (H, W, 3) float32 linear-RGB radiance (the scene's units), not clipped.
    distance_m : numpy.ndarray
        (H, W) float64 ray distance to the first real surface; ``inf`` for sky.
    label_ids : numpy.ndarray
        (H, W) uint8 Cityscapes label ids.
    instance_ids : numpy.ndarray
        (H, W) int32 scene instance ids (0 for stuff and sky).
    intrinsics : Intrinsics
    pose : CameraPose
    lighting : str
    spp : int
    seed : int
    variant : str
        The Mitsuba variant that rendered it.
    seconds : float
        Wall time of the Mitsuba render (scene loading excluded).
    medium : object or None
        The fog medium (None: clear).
    variance : numpy.ndarray or None
        (H, W, 3) float32 unbiased (``n - 1``) variance of the per-sample radiance of each pixel;
        the variance of the pixel's mean is ``variance / spp`` (:attr:`standard_error`). Vectorised
        variants: from every sample (``variance_dof = spp - 1``); ``scalar_rgb``: estimated from
        the means of ``k`` independently seeded batches (``variance_dof = k - 1``, a noisier
        estimate). NaN where ``variance_dof`` is 0 (spp 1). ``docs/rendering.md#noise-variance-and-denoising``.
    variance_dof : int
        Degrees of freedom of the variance estimate (see ``variance``).
    albedo, normal : numpy.ndarray or None
        (H, W, 3) float32 denoiser feature images (:func:`fogsim.render.denoise.feature_buffers`),
        set by ``render_view(..., denoise=True)``.
    radiance_denoised : numpy.ndarray or None
        (H, W, 3) float32 OIDN-denoised radiance (``render_view(..., denoise=True)``). Biased: for
        viewing and training inputs, not for comparisons with truth.
    rr_depth : int
        The path length from which Russian roulette could end paths (``rr_depth`` resolved by
        :func:`~fogsim.render.mitsuba_scene.resolve_rr_depth`).
    """

    radiance_linear: np.ndarray
    distance_m: np.ndarray
    label_ids: np.ndarray
    instance_ids: np.ndarray
    intrinsics: Intrinsics
    pose: CameraPose
    lighting: str
    spp: int
    seed: int
    variant: str
    seconds: float
    medium: Any = None
    variance: np.ndarray | None = None
    variance_dof: int = 0
    albedo: np.ndarray | None = None
    normal: np.ndarray | None = None
    radiance_denoised: np.ndarray | None = None
    rr_depth: int = 0

    @property
    def standard_error(self) -> np.ndarray | None:
        """(H, W, 3) float32 standard error of each pixel's mean radiance, ``sqrt(variance / spp)``
        (None without a variance)."""
        if self.variance is None:
            return None
        return np.sqrt(np.asarray(self.variance, np.float64) / self.spp).astype(np.float32)

    @property
    def mean_relative_standard_error(self) -> float:
        """Mean of ``standard_error / radiance`` over the pixels and channels with radiance > 0
        (at most 1 per entry for non-negative samples); NaN without a variance."""
        return relative_standard_error(self.radiance_linear, self.standard_error)

    @property
    def samples_per_second(self) -> float:
        h, w = self.radiance_linear.shape[:2]
        return h * w * self.spp / max(self.seconds, 1e-9)


def _pass_plan(width: int, height: int, spp: int, samples_per_pass: int) -> list[int]:
    """Samples per pixel of each pass: as few passes as keep ``width * height * spp_k`` under
    ``samples_per_pass``, the same spp (+- 1) each. A function of the arguments only."""
    n = max(1, math.ceil(width * height * spp / samples_per_pass))
    n = min(n, spp)
    base, extra = divmod(spp, n)
    return [base + (1 if i < extra else 0) for i in range(n)]


def _pass_seed(seed: int, k: int) -> int:
    """32-bit sampler seed of pass ``k`` of a render with ``seed`` (a function of both only)."""
    return (int(seed) * 0x9E3779B1 + k * 0x85EBCA77 + k) & 0xFFFFFFFF


def _render_scalar(mi: Any, loaded: Any, spp: int, seed: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean radiance (H, W, 3), per-sample variance (H, W, 3) and its degrees of freedom, of the
    scalar variant: ``k = min(spp, SCALAR_VARIANCE_BATCHES)`` ``mi.render`` calls (batches of
    ``spp / k`` samples, +- 1, seeded by :func:`_pass_seed`).

    Mitsuba's film gives each batch's mean only, so the variance comes from the batch means
    ``m_i`` (``n_i`` samples each, ``m = sum n_i m_i / spp``): ``sum n_i (m_i - m)^2 / (k - 1)`` is
    an unbiased estimate of the per-sample variance (``k - 1`` degrees of freedom; NaN for spp 1).

    Deterministic for any thread count: each pixel's sampler is seeded from the seed, its block's
    index and its place in the block, with the block size fixed by the exporter
    (:data:`~fogsim.render.mitsuba_scene.SCALAR_BLOCK_SIZE`); a block is rendered by one thread,
    its pixels' samples are accumulated in order, and the box filter puts each sample in one pixel
    of one block, so the film only ever adds a block to zeros. The batches are added in order.
    """
    k = min(int(spp), SCALAR_VARIANCE_BATCHES)
    base, extra = divmod(int(spp), k)
    sizes = [base + (1 if i < extra else 0) for i in range(k)]
    means = [np.asarray(mi.render(loaded, seed=_pass_seed(seed, i), spp=n), dtype=np.float64)[..., :3]
             for i, n in enumerate(sizes)]
    if k == 1:
        return means[0], np.full(means[0].shape, np.nan), 0
    mean = np.zeros_like(means[0])
    for n, m in zip(sizes, means):
        mean += n * m
    mean /= spp
    ss = np.zeros_like(mean)
    for n, m in zip(sizes, means):
        ss += n * (m - mean) ** 2
    return mean, ss / (k - 1), k - 1


def _render_jit_pass(mi: Any, loaded: Any, width: int, height: int, n: int, seed: int,
                     diff_scale: float) -> np.ndarray:
    """Radiance of every sample of one pass of a vectorised variant, (H, W, n, 3) float32.

    What ``SamplingIntegrator::render`` does per sample (camera sample, ray, ``volpath``), but the
    samples come back one by one instead of being scatter-added into the film: Dr.Jit's
    scatter-add (atomics, or per-thread copies of the film summed at the end) adds the samples of a
    pixel in an order that depends on how the kernel was split over the threads. Lane ``i`` is
    sample ``i % n`` of pixel ``i // n`` and its random numbers depend on ``(seed, i)`` only.
    """
    import drjit as dr

    sensor = loaded.sensors()[0]
    integrator = loaded.integrator()
    sampler = sensor.sampler()
    size = width * height * n
    sampler.set_sample_count(n)
    sampler.set_samples_per_wavefront(n)
    sampler.seed(seed, size)
    idx = dr.arange(mi.UInt32, size) // dr.opaque(mi.UInt32, n)  # opaque: one kernel for any n
    py = idx // width
    px = idx - py * width
    pos = mi.Vector2f(mi.Float(px), mi.Float(py)) + sampler.next_2d()
    adjusted = pos * mi.ScalarVector2f(1.0 / width, 1.0 / height)
    aperture = sampler.next_2d() if sensor.needs_aperture_sample() else mi.Point2f(0.5)
    t = mi.Float(sensor.shutter_open())
    if sensor.shutter_open_time() > 0:
        t += sampler.next_1d() * sensor.shutter_open_time()
    # RGB variants: no wavelength sample (Mitsuba passes 0)
    ray, weight = sensor.sample_ray_differential(time=t, sample1=0.0, sample2=adjusted,
                                                 sample3=aperture)
    ray.scale_differential(diff_scale)
    spec, _valid, _aovs = integrator.sample(loaded, sampler, ray, sensor.get_medium())
    rgb = weight * spec
    dr.eval(rgb)
    out = np.empty((height, width, n, 3), np.float32)
    for c in range(3):
        out[..., c] = np.asarray(rgb[c], dtype=np.float32).reshape(height, width, n)
    return out


def _render_jit(mi: Any, loaded: Any, width: int, height: int, spp: int, seed: int,
                samples_per_pass: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean radiance (H, W, 3), unbiased per-sample variance (H, W, 3; NaN for spp 1) and its
    degrees of freedom (``spp - 1``) of a vectorised variant (``llvm_ad_rgb``, ``cuda_ad_rgb``).

    Passes of :func:`_pass_plan`, seeded by :func:`_pass_seed`; every sample is added to a float64
    sum in a fixed order (pass, then sample of the pass), so the image does not depend on the
    thread count or the kernel's split.
    """
    acc = np.zeros((height, width, 3), np.float64)
    # variance: sums of the samples minus a per-pixel shift (the first sample), in the same fixed
    # order; exact 0 where every sample is equal, no cancellation where the mean is large
    shift = None
    dsum = np.zeros_like(acc)
    dsq = np.zeros_like(acc)
    diff_scale = 1.0 / math.sqrt(spp)
    for k, n in enumerate(_pass_plan(width, height, spp, samples_per_pass)):
        samples = _render_jit_pass(mi, loaded, width, height, n, _pass_seed(seed, k), diff_scale)
        if shift is None:
            shift = samples[:, :, 0, :].astype(np.float64)
        for j in range(n):
            x = samples[:, :, j, :]
            acc += x
            d = x - shift
            dsum += d
            dsq += d * d
    if spp < 2:
        var = np.full(acc.shape, np.nan)
    else:
        var = np.maximum(dsq - dsum * dsum / spp, 0.0) / (spp - 1)
    return acc / spp, var, max(int(spp) - 1, 0)


def unexported_hits(hits: Any, pose: CameraPose, directions: np.ndarray) -> np.ndarray:
    """Rays (N,) whose ray-caster hit the path-traced image shows as sky: hits on the ground plane
    (an infinite plane in the ray caster) outside the exporter's ground square
    (:data:`~fogsim.render.mitsuba_scene.GROUND_EXTENT_M` around the camera), and hits beyond the
    sensor's far clip (planar depth :data:`~fogsim.render.mitsuba_scene.SENSOR_FAR_CLIP_M`).

    ``hits`` is :func:`fogsim.scene.cast_rays` of the (N, 3) ``directions`` from the camera.
    """
    from fogsim.render.mitsuba_scene import GROUND_EXTENT_M, SENSOR_FAR_CLIP_M
    from fogsim.scene.raycast import GROUND_HIT

    o = np.asarray(pose.position_m, np.float64)
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    t = np.asarray(hits.distance_m, np.float64)
    out = np.zeros(t.shape, bool)
    hit = np.isfinite(t)
    th = t[hit]
    planar = th * (d[hit] @ pose.rotation()[:, 2])
    xy = o[:2] + d[hit, :2] * th[:, None]
    off_ground = (hits.primitive_index[hit] == GROUND_HIT) & (
        np.max(np.abs(xy - o[:2]), axis=1) >= GROUND_EXTENT_M)
    out[hit] = off_ground | (planar >= SENSOR_FAR_CLIP_M)
    return out


def surface_aovs(scene: StreetScene, intrinsics: Intrinsics, pose: CameraPose, width: int,
                 height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray distance (m, inf = sky), label ids and instance ids at the pixel centres, from
    fogsim's ray caster (:func:`fogsim.scene.cast_rays`), with the ground beyond the exported
    ground square and anything beyond the far clip as sky (:func:`unexported_hits`): what the
    path-traced image shows."""
    from fogsim.scene.raycast import cast_rays

    pose = _check_view(scene, _check_intrinsics(intrinsics), pose)
    width, height = _image_size(width, height)
    dirs, _ = pose.pixel_rays(intrinsics, width, height)
    dirs = dirs.reshape(-1, 3)
    hits = cast_rays(scene, np.asarray(pose.position_m), dirs)
    sky = unexported_hits(hits, pose, dirs)
    dist = np.where(sky, np.inf, hits.distance_m)
    lab = np.where(sky, L.SKY, hits.label_id).astype(hits.label_id.dtype)
    inst = np.where(sky, 0, hits.instance_id).astype(hits.instance_id.dtype)
    return dist.reshape(height, width), lab.reshape(height, width), inst.reshape(height, width)


def render_view(scene: StreetScene, intrinsics: Intrinsics | None = None,
                pose: CameraPose | None = None, *, width: int = 1024, height: int = 512,
                medium: Any = None, lighting: str = "day", spp: int = 64, seed: int = 0,
                max_depth: int = DEFAULT_MAX_DEPTH, rr_depth: int | str | None = DEFAULT_RR_DEPTH,
                variant: str | None = None, threads: int | None = None, samples_per_pass: int = SAMPLES_PER_PASS,
                denoise: bool = False, denoise_quality: str = "high",
                albedo_levels: int | None = ALBEDO_LEVELS) -> RenderResult:
    """Path-trace one view of ``scene`` (clear, or inside a fog ``medium``) with Mitsuba 3.

    Radiance is the Monte Carlo estimate of the radiative transfer equation (docs/physics.md
    #atmospheric-scattering-model-koschmieder) with the volumetric path tracer: surfaces, sun/sky or lamps, and in the fog
    extinction ``sigma_t``, scattering ``albedo * sigma_t`` and the HG phase function, multiple
    scattering to any order (``max_depth=-1``, the default: paths end when they leave the scene,
    or by Russian roulette from ``rr_depth`` events on; unbiased).

    Parameters
    ----------
    scene : StreetScene
    intrinsics : Intrinsics or None
        Default :func:`fogsim.scene.default_intrinsics` for ``width`` x ``height``.
    pose : CameraPose or None
        Default ``scene.camera``.
    width, height : int
        Image size in pixels (2 .. 16384).
    medium : HomogeneousFog, GridFog or None
        A fog volume from :mod:`fogsim.render.media`; None: clear air. A bare
        :class:`~fogsim.physics.Fog` is refused (it has no volume): wrap it in
        ``HomogeneousFog(fog)`` (the volume centred on ``center_xy_m``).
    lighting : {"day", "night"}
    spp : int
        Samples per pixel.
    seed : int
        Sampler seed: the same seed, scene and parameters give the bit-identical image, whatever
        the thread count, the process or the machine's load (per variant; see "Determinism" in
        ``docs/rendering.md``).
    max_depth : int
        Longest path (scattering events and bounces); -1: unlimited.
    rr_depth : int, "auto" or None
        Path length (an int >= 1) from which Russian roulette may stop paths (unbiased); None or
        ``"auto"`` (default): as late as the fog needs
        (:func:`~fogsim.render.mitsuba_scene.resolve_rr_depth`: 2 in clear air, 19 at MOR 150 m,
        4098 at MOR 10 m in the default fog volume). Mitsuba's roulette ends 5 % of the paths at
        every event in fog of albedo 1, so an early start (the old fixed 2) renders dense fog far
        too dark at any practical spp (docs/rendering.md#russian-roulette-rr_depth); a
        given int that is too small for the fog warns.
    variant : str or None
        Mitsuba variant; default the fastest available (:func:`fogsim.render.mitsuba_variant`).
    threads : int or None
        Render threads (default: all cores, or what the last call set); the image does not
        depend on it.
    samples_per_pass : int
        Vectorised variants: split the render into passes of at most this many samples (memory);
        part of what fixes the sample sequence, like ``seed``. Not used by ``scalar_rgb``.
    denoise : bool
        Also compute the denoiser's feature images (``albedo``, ``normal``) and the OIDN-denoised
        radiance (``radiance_denoised``, biased; :mod:`fogsim.render.denoise`, needs
        ``pip install 'fogsim[denoise]'``). The raw radiance is unchanged.
    denoise_quality : {"high", "balanced", "fast"}
        OIDN quality mode when ``denoise``.
    albedo_levels : int or None
        None (default): the scene's albedos exactly. ``N``: snap each channel to ``N`` sRGB levels
        (faster in the vectorised variants, at the albedo errors of
        :func:`~fogsim.render.mitsuba_scene.albedo_quantisation_error`; see
        :func:`~fogsim.render.mitsuba_scene.export_scene`).

    Returns
    -------
    RenderResult

    Raises
    ------
    FogsimInputError
        Bad arguments; a fog whose extinction exceeds
        :data:`~fogsim.render.media.MAX_RENDER_SIGMA_T_PER_M`; a light beyond
        :data:`~fogsim.render.mitsuba_scene.MAX_RENDER_LIGHT`; a camera within the near clip of
        the fog volume's surface.
    FogsimError
        The rendered radiance is not finite (NaN or inf) somewhere.
    """
    from fogsim.render._mitsuba import mitsuba_variant
    from fogsim.render.media import check_medium
    from fogsim.scene.raycast import default_intrinsics

    pose = _check_view(scene, intrinsics, pose)
    check_size(width, height)
    check_spp(spp)
    seed = _int(seed, "seed", 0)
    if threads is not None:
        threads = _int(threads, "threads", 1)
    check_depths(max_depth, rr_depth)
    albedo_levels = check_albedo_levels(albedo_levels)
    medium = check_medium(medium)
    if intrinsics is None:
        intrinsics = default_intrinsics(width, height)
    intrinsics.check_shape((height, width), "render size")
    samples_per_pass = _int(samples_per_pass, "samples_per_pass", 1)
    if denoise:
        from fogsim.render.denoise import DENOISE_QUALITIES, _pyoidn

        if denoise_quality not in DENOISE_QUALITIES:
            raise FogsimInputError(f"denoise_quality={denoise_quality!r}: expected one of {', '.join(DENOISE_QUALITIES)}")
        _pyoidn()  # fail before the render when the denoiser is missing
    mi = mitsuba_variant(variant)
    ex = export_scene(scene, intrinsics, pose, width=width, height=height, spp=spp,
                      lighting=lighting, medium=medium, max_depth=max_depth,
                      rr_depth=rr_depth, albedo_levels=albedo_levels, merge_meshes=True, mi=mi)
    if threads is not None:
        import drjit as dr

        dr.set_thread_count(threads)
    # optimize=False: Mitsuba's mesh merging orders shapes and emitters by object address
    # (the exporter merged the meshes already, reproducibly)
    loaded = mi.load_dict(ex.scene_dict, optimize=False)
    t0 = time.perf_counter()
    if mi.variant().startswith("scalar"):
        mean, var, dof = _render_scalar(mi, loaded, spp, seed)
    else:
        mean, var, dof = _render_jit(mi, loaded, width, height, spp, seed, int(samples_per_pass))
    seconds = time.perf_counter() - t0
    rad = mean.astype(np.float32)
    n_bad = int(np.count_nonzero(~np.isfinite(rad)))
    if n_bad:  # NaN or inf samples (Mitsuba only warns): never an image, never an "ok" frame
        raise FogsimError(f"render: {n_bad} of {rad.size} radiance values are not finite (NaN or "
                          f"inf; variant {mi.variant()}, medium {type(medium).__name__})")
    dist, lab, inst = surface_aovs(scene, intrinsics, pose, width, height)
    res = RenderResult(radiance_linear=rad, distance_m=dist, label_ids=lab, instance_ids=inst,
                       intrinsics=intrinsics, pose=pose, lighting=lighting, spp=int(spp),
                       seed=int(seed), variant=mi.variant(), seconds=seconds, medium=medium,
                       variance=var.astype(np.float32), variance_dof=int(dof), rr_depth=ex.rr_depth)
    if denoise:
        from fogsim.render.denoise import denoise as _denoise, feature_buffers

        res.albedo, res.normal = feature_buffers(scene, intrinsics, pose, width, height, medium=medium)
        res.radiance_denoised = _denoise(rad, res.albedo, res.normal, quality=denoise_quality)
    return res


def mitsuba_aovs(scene: StreetScene, intrinsics: Intrinsics, pose: CameraPose | None = None, *,
                 width: int, height: int, variant: str | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth and labels from Mitsuba itself: ``Scene.ray_intersect`` of the clear exported scene
    with one ray through each pixel centre (the rays of :meth:`CameraPose.pixel_rays`).

    The hit shape's ``id()`` (vectorised variants: its registry index, mapped to the ``id()`` of
    each shape of the loaded scene) is the exporter's explicit id, mapped to
    ``(label_id, instance_id)`` by :attr:`ExportedScene.shape_labels` -- Mitsuba's shape order
    (which parallel loading does not even keep) is never assumed.

    Returns
    -------
    distance_m, label_ids, instance_ids : numpy.ndarray
        (H, W) float64 (inf = sky), uint8 (23 = sky), int32.
    """
    from fogsim.render._mitsuba import mitsuba_variant

    pose = _check_view(scene, _check_intrinsics(intrinsics), pose)
    check_size(width, height)
    mi = mitsuba_variant(variant)
    ex: ExportedScene = export_scene(scene, intrinsics, pose, width=width, height=height, spp=1, mi=mi)
    loaded = mi.load_dict(ex.scene_dict, optimize=False)
    dirs, _ = pose.pixel_rays(intrinsics, width, height)
    dirs = dirs.reshape(-1, 3)
    o = [float(v) for v in pose.position_m]
    n = dirs.shape[0]
    dist = np.full(n, np.inf)
    sid: list[str] = [""] * n
    if mi.variant().startswith("scalar"):
        for j in range(n):
            si = loaded.ray_intersect(mi.Ray3f(o, [float(v) for v in dirs[j]]))
            if si.is_valid():
                dist[j] = float(si.t)
                sid[j] = si.shape.id()
    else:
        import drjit as dr

        reg = {int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))[0]): s.id() for s in loaded.shapes()}
        ray = mi.Ray3f(mi.Point3f(*[np.full(n, v, np.float32) for v in o]),
                       mi.Vector3f(*[np.ascontiguousarray(dirs[:, c], np.float32) for c in range(3)]))
        si = loaded.ray_intersect(ray)
        valid = np.asarray(si.is_valid(), bool)
        t = np.asarray(si.t, np.float64)
        ids = np.asarray(dr.reinterpret_array(mi.UInt32, si.shape), np.int64)
        dist[valid] = t[valid]
        for j in np.flatnonzero(valid):
            sid[j] = reg.get(int(ids[j]), "")
    lab = np.array([ex.shape_labels.get(x, (L.SKY, 0))[0] for x in sid], np.uint8)
    inst = np.array([ex.shape_labels.get(x, (L.SKY, 0))[1] for x in sid], np.int32)
    return dist.reshape(height, width), lab.reshape(height, width), inst.reshape(height, width)


def tonemap(radiance_linear: np.ndarray, *, exposure: float | str = 1.0, curve: str = "clip",
            white: float = 4.0) -> np.ndarray:
    """Display-referred 8-bit sRGB image from linear radiance.

    ``v = floor(255 * srgb_oetf(c(exposure * L)) + 0.5)`` per channel, with ``c(x) = clip(x, 0, 1)``
    (``curve="clip"``, the ray caster's encoding) or the extended Reinhard curve
    ``c(x) = x (1 + x / w^2) / (1 + x)`` (``curve="reinhard"``, ``w = white`` maps to 1) and the
    IEC 61966-2-1 sRGB OETF (docs/physics.md#srgb-and-linear-light).

    Parameters
    ----------
    radiance_linear : numpy.ndarray
        (H, W, 3) float linear radiance.
    exposure : float or "auto"
        Scale applied first (> 0); ``"auto"``: :func:`fogsim.render.exposure.auto_exposure` of
        this image (its log-average luminance maps to 0.18). Radiance is photometric (cd/m^2,
        docs/rendering.md#light-levels-and-exposure), so 1.0 fits only an already exposed image.
    curve : {"clip", "reinhard"}
    white : float
        Reinhard white point (> 0).

    Returns
    -------
    numpy.ndarray
        (H, W, 3) uint8.
    """
    a = np.asarray(radiance_linear, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 3:
        raise FogsimInputError(f"radiance_linear: expected an (H, W, 3) array, got {a.shape}")
    from fogsim.render.exposure import resolve_exposure

    exposure = resolve_exposure(exposure, a, curve)
    if curve not in TONE_CURVES:
        raise FogsimInputError(f"curve={curve!r}: expected one of {', '.join(TONE_CURVES)}")
    x = np.maximum(np.nan_to_num(a, nan=0.0, posinf=1e6) * exposure, 0.0)
    if curve == "reinhard":
        if not (math.isfinite(white) and white > 0):
            raise FogsimInputError(f"white={white!r}: expected a white point > 0")
        x = x * (1.0 + x / white ** 2) / (1.0 + x)
    x = np.clip(x, 0.0, 1.0)
    return np.floor(linear_to_srgb(x) * 255.0 + 0.5).astype(np.uint8)


def cityscapes_instance_ids(label_ids: np.ndarray, instance_ids: np.ndarray) -> np.ndarray:
    """Cityscapes ``*_instanceIds.png`` values (uint16): ``label_id * 1000 + instance`` on classes
    with instances (:data:`CITYSCAPES_INSTANCE_LABELS`), the label id elsewhere. ``label_ids`` and
    ``instance_ids`` are integer maps of the same shape (no broadcasting).

    >>> cityscapes_instance_ids(np.array([[26, 7]]), np.array([[3, 0]])).tolist()
    [[26003, 7]]
    """
    lab0, inst0 = np.asarray(label_ids), np.asarray(instance_ids)
    if lab0.shape != inst0.shape:
        raise FogsimInputError(f"instance_ids: shape {inst0.shape} differs from label_ids' {lab0.shape}; "
                               "expected two maps of the same shape")
    for n, a in (("label_ids", lab0), ("instance_ids", inst0)):
        if a.dtype.kind not in "ui":
            raise FogsimInputError(f"{n}: expected an integer array, got dtype {a.dtype}")
    lab = lab0.astype(np.int64)
    inst = inst0.astype(np.int64)
    if inst.max(initial=0) >= 1000:
        raise FogsimInputError("instance_ids: Cityscapes encoding holds instance ids < 1000 per image")
    has = np.isin(lab, list(CITYSCAPES_INSTANCE_LABELS)) & (inst > 0)
    return np.where(has, lab * 1000 + inst, lab).astype(np.uint16)


def camera_json(intrinsics: Intrinsics, pose: CameraPose, width: int, height: int) -> dict:
    """Cityscapes-style camera JSON (``intrinsic.u0/v0`` 1-based, as Cityscapes stores them;
    ``extrinsic.pitch`` with Cityscapes' sign, positive tilting the view *down*, so that
    :func:`fogsim.datasets.cityscapes.camera_mount` reads back fogsim's pitch), plus fogsim's
    exact intrinsics and pose (its own signs) under ``"fogsim"``. Readable by
    :func:`fogsim.io.depth.read_camera_json`."""
    k = intrinsics
    shift = 1 - k.pixel_origin
    return {
        "extrinsic": {"x": pose.position_m[0], "y": pose.position_m[1], "z": pose.position_m[2],
                      "yaw": pose.yaw_rad, "pitch": -pose.pitch_rad, "roll": pose.roll_rad},
        "intrinsic": {"fx": k.fx, "fy": k.fy, "u0": k.cx + shift, "v0": k.cy + shift},
        "fogsim": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "pixel_origin": k.pixel_origin,
                   "width": int(width), "height": int(height),
                   "position_m": [float(v) for v in pose.position_m], "yaw_rad": pose.yaw_rad,
                   "pitch_rad": pose.pitch_rad, "roll_rad": pose.roll_rad,
                   "frame": "world x forward, y left, z up (m); camera OpenCV x right, y down, z forward"},
    }


def relative_standard_error(radiance_linear: np.ndarray, standard_error: np.ndarray | None) -> float:
    """Mean of ``standard_error / radiance`` over the pixels and channels with radiance > 0 (NaN
    when there are none, or no standard error). For non-negative samples each term is <= 1."""
    if standard_error is None:
        return float("nan")
    m = np.asarray(radiance_linear, np.float64)
    se = np.asarray(standard_error, np.float64)
    ok = (m > 0) & np.isfinite(se)
    return float(np.mean(se[ok] / m[ok])) if ok.any() else float("nan")


def write_exr_rgb(path: str | Path, rgb: np.ndarray) -> Path:
    """Write (H, W, 3) float32 linear RGB as an OpenEXR file (channels R, G, B; ZIP), atomically."""
    try:
        import OpenEXR
    except ImportError:
        raise FogsimDependencyError("writing EXR needs the OpenEXR package: pip install 'fogsim[exr]'") from None
    a = np.ascontiguousarray(rgb, dtype=np.float32)
    if a.ndim != 3 or a.shape[2] != 3:
        raise FogsimInputError(f"{path}: expected an (H, W, 3) image, got {a.shape}")
    with atomic_path(path) as tmp:
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        chans = {c: np.ascontiguousarray(a[..., i]) for i, c in enumerate("RGB")}
        with OpenEXR.File(header, chans) as f:
            f.write(str(tmp))
    return Path(path)


def write_view(result: RenderResult, out_dir: str | Path, stem: str = "view", *,
               exposure: float | str = "auto", curve: str = "clip") -> dict[str, Path]:
    """Write every output of a view into ``out_dir`` (atomic writes).

    Files: ``{stem}_radiance.exr`` (linear HDR), ``{stem}.png`` (:func:`tonemap`),
    ``{stem}_distance.exr`` (ray distance, channel ``distance``, m, inf = sky), ``{stem}_labelIds.png``,
    ``{stem}_instanceIds.png`` (:func:`cityscapes_instance_ids`), ``{stem}_camera.json``; with
    a variance, ``{stem}_stderr.exr`` (:attr:`RenderResult.standard_error` of each pixel's mean,
    linear RGB, the radiance's units); when denoised, ``{stem}_denoised_radiance.exr`` and
    ``{stem}_denoised.png`` beside the raw ones (biased, see :mod:`fogsim.render.denoise`).
    """
    from fogsim.io.depth import write_exr_depth

    out = Path(out_dir)
    h, w = result.radiance_linear.shape[:2]
    paths = {"radiance": out / f"{stem}_radiance.exr", "png": out / f"{stem}.png",
             "distance": out / f"{stem}_distance.exr", "labels": out / f"{stem}_labelIds.png",
             "instances": out / f"{stem}_instanceIds.png", "camera": out / f"{stem}_camera.json"}
    write_exr_rgb(paths["radiance"], result.radiance_linear)
    write_image(paths["png"], tonemap(result.radiance_linear, exposure=exposure, curve=curve))
    write_exr_depth(paths["distance"], result.distance_m.astype(np.float32), channel="distance")
    write_image(paths["labels"], result.label_ids.astype(np.uint8))
    write_image(paths["instances"], cityscapes_instance_ids(result.label_ids, result.instance_ids))
    atomic_write_text(paths["camera"], json.dumps(camera_json(result.intrinsics, result.pose, w, h), indent=1))
    if result.variance is not None:
        paths["stderr"] = out / f"{stem}_stderr.exr"
        write_exr_rgb(paths["stderr"], result.standard_error)
    if result.radiance_denoised is not None:
        paths["denoised_radiance"] = out / f"{stem}_denoised_radiance.exr"
        paths["denoised_png"] = out / f"{stem}_denoised.png"
        write_exr_rgb(paths["denoised_radiance"], result.radiance_denoised)
        write_image(paths["denoised_png"], tonemap(result.radiance_denoised, exposure=exposure, curve=curve))
    return paths
