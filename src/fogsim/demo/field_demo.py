"""Patchy-fog part of ``fogsim demo``: one 3-D fog field seen by the camera, the LiDAR and the
path tracer, next to the homogeneous fog of the same mean density, then drifting with the wind.

1. **Patchy frame** -- a seeded field (fBm banks by default, :func:`fogsim.physics.field.fbm_banks`)
   centred on the street camera's (x, y), ``+-300 m`` wide and 40 m high: the camera image
   (:func:`fogsim.image.fog_image` with the scene camera's pose in the field's world frame), the
   LiDAR bird's-eye views before/after (:func:`fogsim.lidar.fog_points` with the sensor at the
   camera's (x, y) and 1.73 m, axes aligned with the world's, as
   :func:`fogsim.demo.lidar_demo.synthetic_scan` casts them) and, when Mitsuba is installed, the
   path-traced image of the very same field -- each beside the homogeneous model of the field's
   mean extinction (:meth:`FogField.mean_fog`; for the path tracer a constant fog in the field's
   box).
2. **Drifting sequence** -- :class:`fogsim.physics.field.FieldSequence`: the field moved by a
   uniform wind, one camera image per frame (static scene and camera), written as an animated GIF
   (Pillow) and a contact strip PNG.

Everything is seeded: the same seed writes the same bytes. See ``docs/heterogeneous.md``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from fogsim.io.atomic import atomic_path, make_output_folder
from fogsim.io.images import write_image
from fogsim.physics.fog import Fog

#: The demo's field: fBm banks ~60 m across over half the volume, a 600 m x 600 m box 40 m high.
DEFAULT_SPEC = "banks:coverage=0.5,bank_size_m=60,extent_m=300,top_m=40"
#: MOR inside a bank (the field's reference fog, relative density 1).
DEFAULT_MOR_M = 60.0
#: Wind of the drifting sequence (m/s, world x forward along the street, y left, z up).
DEFAULT_WIND_M_PER_S = (5.0, 2.0, 0.0)
DEFAULT_FRAMES = 8
#: Time between frames of the sequence (s); the GIF plays them every GIF_FRAME_MS.
DEFAULT_FRAME_DT_S = 2.0
GIF_FRAME_MS = 250
#: LiDAR mounting height (KITTI), as in :mod:`fogsim.demo.lidar_demo`.
SENSOR_HEIGHT_M = 1.73


def build_field(spec: str, fog: Fog, seed: int, center_xy_m: tuple[float, float]):
    """The field of ``spec`` (:func:`fogsim.physics.field_spec.field_from_spec`) centred on
    ``center_xy_m``.

    ``banks`` and ``patches`` get the same density grid as ``field_from_spec(spec, fog, seed)``
    (the same generator and ``default_rng(seed)``), with the box moved to ``center_xy_m`` (a spec
    cannot state a centre); other specs are built as they are.
    """
    from fogsim.physics.field import fbm_banks, worley_patches
    from fogsim.physics.field_spec import field_from_spec, parse_field_spec

    kind, kw = parse_field_spec(spec)
    gen = {"banks": fbm_banks, "patches": worley_patches}.get(kind)
    if gen is None or "center_xy_m" in kw:
        return field_from_spec(spec, fog, seed)
    return gen(fog, np.random.default_rng(int(seed)), center_xy_m=tuple(float(v) for v in center_xy_m),
               **kw)


def sensor_to_world(scene) -> np.ndarray:
    """The synthetic LiDAR's pose in the world (= the field's) frame: at the camera's (x, y),
    1.73 m up, axes aligned with the world's (the scan's x forward is world x)."""
    cam = np.asarray(scene.camera.position_m, dtype=np.float64)
    t = np.eye(4)
    t[:3, 3] = (cam[0], cam[1], SENSOR_HEIGHT_M)
    return t


def fog_camera(clear: np.ndarray, distance_m: np.ndarray, intrinsics, scene, medium, airlight):
    """Fog the scene camera's image with ``medium`` (a field: rays placed with the camera's pose)."""
    from fogsim.image import ImageGeometry
    from fogsim.image.pipeline import fog_image

    geo = ImageGeometry.from_distance(distance_m, intrinsics, camera_to_world=scene.camera.to_world())
    return fog_image(clear, geo, medium, airlight=airlight)


def density_map(field, z_m: float = 2.0, size: int = 256) -> np.ndarray:
    """Top view (RGB, turbo) of the relative density at height ``z_m``: x (forward) up the picture,
    y (left) to the left, the box's full extent."""
    from fogsim.viz.pictures import colorize_scalar

    lo, hi = field.bounds_min_m, field.bounds_max_m
    xs = np.linspace(hi[0], lo[0], size)  # rows: far (top) .. near
    ys = np.linspace(hi[1], lo[1], size)  # columns: left .. right
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx, gy, np.full_like(gx, z_m)], axis=-1).reshape(-1, 3)
    rho = field.density_at(pts).reshape(size, size)
    return colorize_scalar(rho, 0.0, max(float(field.density.max()), 1e-6))


def write_gif(path: Path, frames: Sequence[np.ndarray], duration_ms: int = GIF_FRAME_MS) -> Path:
    """An animated, looping GIF of RGB uint8 frames (Pillow), written atomically."""
    from PIL import Image

    ims = [Image.fromarray(np.ascontiguousarray(f)) for f in frames]
    with atomic_path(path) as tmp:
        ims[0].save(tmp, format="GIF", save_all=True, append_images=ims[1:], duration=int(duration_ms),
                    loop=0)
    return Path(path)


def _mor(fog: Fog) -> str:
    return f"{fog.mor_m:.0f} m"


def field_part(out: Path, *, seed: int = 0, spec: str = DEFAULT_SPEC, mor_m: float = DEFAULT_MOR_M,
               width: int = 512, height: int = 256, frames: int = DEFAULT_FRAMES,
               frame_dt_s: float = DEFAULT_FRAME_DT_S,
               wind_m_per_s: Sequence[float] = DEFAULT_WIND_M_PER_S, lidar: bool = True,
               path_traced: bool = True, pt_width: int = 256, pt_height: int = 128, spp: int = 8,
               variant: str | None = None, field=None, airlight=None,
               log: Callable[[str], None] = print) -> tuple[list, list[tuple[list[np.ndarray], list[str]]]]:
    """Write the patchy-fog frame and the drifting sequence into ``out/field``.

    Parameters
    ----------
    out : Path
        The demo folder (pictures go to ``out/field/``).
    seed : int
        Street scene and field seed.
    spec, mor_m : str, float
        The field (:func:`build_field`) and its reference fog's MOR (inside a bank).
    width, height : int
        Camera size of the frame and of the sequence.
    frames, frame_dt_s, wind_m_per_s :
        The sequence: ``frames`` frames ``frame_dt_s`` apart, a uniform wind (m/s, world frame).
    lidar, path_traced : bool
        Include the LiDAR and the Mitsuba parts (each skipped with a note when not installed).
    pt_width, pt_height, spp, variant :
        The path-traced pair (``variant`` None: the fastest installed, as the rest of the demo).
    field : FogField, optional
        Use this field instead of building ``spec`` (the tests' controlled case).
    airlight : optional
        Airlight of the camera images (default: the Foggy Cityscapes estimate of the clear image).

    Returns
    -------
    sections, sheet rows
        ``[DemoSection, DemoSection]`` (frame, sequence) and ``[(thumbs, captions), ...]`` for the
        demo's contact sheet.
    """
    from fogsim.demo.run import DemoSection
    from fogsim.image.airlight import estimate_airlight_reference
    from fogsim.physics.field import FieldSequence
    from fogsim.scene import default_intrinsics, generate_street_scene, render_camera
    from fogsim.viz.pictures import colorize_scalar, contact_sheet

    out = Path(out)
    fdir = out / "field"
    make_output_folder(fdir)
    t0 = time.perf_counter()
    scene = generate_street_scene(seed)
    cam_xy = tuple(float(v) for v in scene.camera.position_m[:2])
    ref_fog = Fog.from_mor(float(mor_m))
    if field is None:
        field = build_field(spec, ref_fog, seed, cam_xy)
        what = f"field spec '{spec}', seed {seed}"
    else:
        spec = f"custom {field.kind} field"
        what = spec
    mean_fog = field.mean_fog()
    wind = tuple(float(v) for v in wind_m_per_s)
    speed = float(np.hypot(wind[0], wind[1]))
    lo, hi = field.bounds_min_m, field.bounds_max_m
    fog_words = (f"{what}: MOR {_mor(field.fog)} inside a bank (relative density 1), box "
                 f"x {lo[0]:g}..{hi[0]:g} m, y {lo[1]:g}..{hi[1]:g} m, z {lo[2]:g}..{hi[2]:g} m "
                 f"(centred on the camera), grid {field.shape[::-1]} (x, y, z); volume-mean "
                 f"extinction {mean_fog.sigma_t_per_m:.4g}/m = MOR {_mor(mean_fog)}")

    k = default_intrinsics(width, height)
    r = render_camera(scene, k, width=width, height=height)
    L = airlight if airlight is not None else estimate_airlight_reference(r.rgb_srgb)
    res_f = fog_camera(r.rgb_srgb, r.distance_m, k, scene, field, L)
    res_h = fog_camera(r.rgb_srgb, r.distance_m, k, scene, mean_fog, L)
    t_cam = time.perf_counter() - t0

    sec = DemoSection(
        "Patchy fog: one 3-D field for camera, LiDAR and path tracer",
        f"{fog_words}. Each sensor sees the same field in the same world frame (camera: the "
        "scene camera's pose; LiDAR: sensor at the camera's (x, y), 1.73 m up, axes along the "
        "world's; path tracer: the field exported as a Mitsuba grid volume), beside the homogeneous "
        f"model of the field's mean density (MOR {_mor(mean_fog)}). Camera: physical mode, exact "
        "cell-by-cell optical depth, the same airlight for both. Inside a bank the image is closer "
        "to the airlight than the homogeneous mean predicts, between banks it is clearer.")
    thumbs: list[np.ndarray] = []
    caps: list[str] = []

    def add(rel: str, img: np.ndarray, cap: str, short: str, thumb: bool = True) -> None:
        write_image(out / rel, img)
        sec.images.append((cap, rel))
        if thumb:
            thumbs.append(img)
            caps.append(short)

    add("field/camera_clear.png", r.rgb_srgb, "clear", "clear")
    add("field/camera_field.png", res_f.foggy, f"camera, patchy field ({spec}, seed {seed}, "
        f"MOR {_mor(field.fog)} in banks)", "patchy field")
    add("field/camera_mean.png", res_h.foggy, f"camera, homogeneous fog of the field's mean density "
        f"(MOR {_mor(mean_fog)})", f"homogeneous MOR {_mor(mean_fog)}")
    add("field/transmittance_field.png", colorize_scalar(res_f.transmittance),
        "transmittance t along each pixel's ray, patchy field (turbo, 0..1)", "t, field", thumb=False)
    add("field/transmittance_mean.png", colorize_scalar(res_h.transmittance),
        f"transmittance t, homogeneous MOR {_mor(mean_fog)} (turbo, 0..1)", "t, mean", thumb=False)
    add("field/density_z2m.png", density_map(field),
        "relative density 2 m above the road, top view of the whole box (x forward up, y left to "
        "the left; the camera at the centre)", "density, z = 2 m", thumb=False)
    numbers: dict = {"spec": spec, "seed": seed, "mor_in_bank_m": round(field.fog.mor_m, 2),
                     "mean_mor_m": round(mean_fog.mor_m, 2), "mean_density": round(field.mean_density, 4),
                     "digest": field.digest(), "camera_size": [width, height],
                     "mean_t_field": round(float(np.mean(res_f.transmittance)), 4),
                     "mean_t_homogeneous": round(float(np.mean(res_h.transmittance)), 4),
                     "camera_s": round(t_cam, 3)}

    if lidar:
        try:
            from fogsim.demo.lidar_demo import synthetic_scan
            from fogsim.lidar import fog_points
            from fogsim.lidar.plots import plot_fog_result
        except ImportError as exc:
            log(f"      LiDAR skipped: LiDAR domain not available ({exc})")
        else:
            t1 = time.perf_counter()
            pts, _labels = synthetic_scan(scene)
            lres_f = fog_points(pts, field, "hdl64", sensor_to_world=sensor_to_world(scene),
                                intensity_scale="unit", rng=np.random.default_rng(seed))
            lres_h = fog_points(pts, mean_fog, "hdl64", intensity_scale="unit",
                                rng=np.random.default_rng(seed))
            for name, res, title, cap in (
                    ("lidar_field.png", lres_f, f"HDL-64 scan, patchy field ({spec}, seed {seed})",
                     "LiDAR before/after, patchy field (BEV by label, fog-return ranges)"),
                    ("lidar_mean.png", lres_h,
                     f"HDL-64 scan, homogeneous MOR {_mor(mean_fog)} (the field's mean)",
                     f"LiDAR before/after, homogeneous MOR {_mor(mean_fog)}")):
                plot_fog_result(fdir / name, pts, res, title=title)
                sec.images.append((cap, f"field/{name}"))
            numbers["lidar_field"] = lres_f.counts()
            numbers["lidar_homogeneous"] = lres_h.counts()
            numbers["lidar_s"] = round(time.perf_counter() - t1, 3)

    if path_traced:
        try:
            from fogsim.render import HomogeneousFog, render_view, tonemap

            t1 = time.perf_counter()
            kp = default_intrinsics(pt_width, pt_height)
            pt_f = render_view(scene, kp, width=pt_width, height=pt_height, spp=spp, seed=seed,
                               medium=field, variant=variant)
        except ImportError as exc:  # FogsimDependencyError is an ImportError
            log(f"      path tracer skipped: {exc}")
            sec.description += f" Path-traced truth skipped: {exc}."
        else:
            box = HomogeneousFog(mean_fog, top_m=float(hi[2]),
                                 extent_m=float(hi[0] - lo[0]) / 2.0,
                                 center_xy_m=((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0))
            pt_h = render_view(scene, kp, width=pt_width, height=pt_height, spp=spp, seed=seed,
                               medium=box, variant=variant)
            import cv2

            for tag, pt, words, short in (
                    ("field", pt_f, "the same patchy field", "path-traced field"),
                    ("mean", pt_h, f"homogeneous MOR {_mor(mean_fog)} in the field's box",
                     f"path-traced MOR {_mor(mean_fog)}")):
                img = np.ascontiguousarray(tonemap(pt.radiance_linear, exposure=float(r.exposure)))
                add(f"field/path_traced_{tag}.png", img, f"path-traced, {words} ({pt_width}x{pt_height}, "
                    f"{spp} spp, {pt.variant}; Monte Carlo noisy)", short, thumb=False)
                add(f"field/path_traced_{tag}_median3.png", cv2.medianBlur(img, 3),
                    f"path-traced, {words}, 3x3 median (display only)", short)
            numbers["path_traced"] = {"size": [pt_width, pt_height], "spp": spp, "variant": pt_f.variant,
                                      "seconds": round(time.perf_counter() - t1, 2)}
    sec.numbers = numbers

    # -- drifting sequence ----------------------------------------------------------------------
    t1 = time.perf_counter()
    seq = FieldSequence(field, wind_m_per_s=wind)
    times = [i * float(frame_dt_s) for i in range(int(frames))]
    imgs = [fog_camera(r.rgb_srgb, r.distance_m, k, scene, f, L).foggy for f in seq.frames(times)]
    drift = seq.displacement_m(times[-1])
    wind_words = (f"wind ({wind[0]:g}, {wind[1]:g}, {wind[2]:g}) m/s ({speed:.1f} m/s horizontal)")
    write_gif(fdir / "drift.gif", imgs)
    strip_caps = [f"t = {t:g} s" for t in times]
    strip = contact_sheet(imgs, strip_caps, ncols=len(imgs), thumb_width=min(width, 240))
    write_image(fdir / "drift_strip.png", strip)
    seq_sec = DemoSection(
        "Drifting patchy fog (FieldSequence)",
        f"The field above ({what}, MOR {_mor(field.fog)} in banks) carried by a uniform "
        f"{wind_words}: {frames} frames {frame_dt_s:g} s apart, the fog moved "
        f"{float(np.hypot(drift[0], drift[1])):.1f} m by the last one; static scene and camera, "
        "each frame's field is the initial one shifted in one semi-Lagrangian step. The GIF plays "
        f"a frame every {GIF_FRAME_MS} ms (time-lapse).",
        [((f"animated GIF: {spec}, seed {seed}, MOR {_mor(field.fog)} in banks, {wind_words}, "
           f"{frames} frames {frame_dt_s:g} s apart"), "field/drift.gif"),
         (f"the {frames} frames (t = 0 .. {times[-1]:g} s)", "field/drift_strip.png")],
        {"frames": int(frames), "frame_dt_s": float(frame_dt_s), "wind_m_per_s": list(wind),
         "drift_m": [round(float(v), 3) for v in drift], "sequence_s": round(time.perf_counter() - t1, 3)})
    rows = [(thumbs, caps), (imgs[:: max(1, len(imgs) // 4)][:4],
                             [f"drift t = {t:g} s" for t in times[:: max(1, len(imgs) // 4)][:4]])]
    return [sec, seq_sec], rows


__all__ = ["DEFAULT_SPEC", "build_field", "density_map", "field_part", "fog_camera", "sensor_to_world",
           "write_gif"]
