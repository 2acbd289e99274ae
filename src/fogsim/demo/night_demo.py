"""Night part of ``fogsim demo``: the street at night in fog -- plain 2-D model vs fogsim's 2.5-D
night model vs the path-traced truth, side by side.

* **Clear night frame**: the procedural street ray-cast at night (street lamps, head- and
  taillights in candela; :func:`fogsim.scene.render_camera` with ``lighting="night"``), with its
  auto exposure.
* **Plain ASM**: ``fog_image(..., PHYSICAL)`` -- ``I = J t + A (1 - t)`` with the night sky's
  radiance as the airlight: at night it only darkens and veils; lamps cast no light into the fog.
* **Night model**: ``fog_image(..., NIGHT, lights=lights_from_scene(scene))`` -- the same plus the
  single-scattering airlight of every lamp and headlight (Henyey-Greenstein phase, spot cones:
  docs/night_fog.md), at the clear frame's exposure (``NightConfig.white_nits``).
* **Path-traced truth** (when Mitsuba is installed): the same street and lights in the same fog,
  path-traced with unbounded paths at low resolution (Monte Carlo noisy at demo sample counts;
  denoised with OIDN when ``pyoidn`` is installed, a 3x3 median otherwise, both for display only),
  shown at the same exposure: day and night share one radiometric scale.

Everything is seeded. The study behind it: docs/koschmieder_study.md.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fogsim.physics.fog import Fog

#: MOR of the demo's night fog (m).
DEFAULT_MOR_M = 100.0


def night_part(out: Path, *, seed: int = 0, width: int = 512, height: int = 256,
               mor_m: float = DEFAULT_MOR_M, path_traced: bool = True, pt_width: int = 128,
               pt_height: int = 64, spp: int = 64, log: Callable[[str], None] = print
               ) -> tuple[list, list[tuple[list[np.ndarray], list[str]]]]:
    """Write the night comparison into ``out/night``; returns ``([DemoSection], [(thumbs,
    captions)])`` for the demo page and contact sheet."""
    from fogsim.demo.run import DemoSection, _save
    from fogsim.image.lights import lights_from_scene
    from fogsim.image.pipeline import NIGHT, PHYSICAL, ImageGeometry, fog_image
    from fogsim.scene import default_intrinsics, generate_street_scene, render_camera

    out = Path(out)
    t0 = time.perf_counter()
    scene = generate_street_scene(seed)
    k = default_intrinsics(width, height)
    cam = render_camera(scene, k, lighting="night")
    exposure = float(cam.exposure)
    fog = Fog.from_mor(float(mor_m))
    lights = lights_from_scene(scene)
    geo = ImageGeometry.from_distance(cam.distance_m, k)
    # the ambient airlight of both models: the night sky's own radiance (the median sky pixel of
    # the clear frame, in its encoding). The Foggy Cityscapes estimator would pick a lamp head
    # and veil the night in white.
    sky = np.isinf(cam.distance_m)
    airlight = (np.median(cam.rgb_srgb[sky], axis=0) / 255.0 if sky.any()
                else np.zeros(3))
    plain = fog_image(cam.rgb_srgb, geo, fog, PHYSICAL, airlight=airlight)
    night_cfg = NIGHT.with_(night=dataclasses.replace(NIGHT.night, white_nits=1.0 / exposure),
                            name=NIGHT.name)
    t1 = time.perf_counter()
    night = fog_image(cam.rgb_srgb, geo, fog, night_cfg, lights=lights, airlight=airlight)
    night_s = time.perf_counter() - t1
    sec = DemoSection(
        "Night fog: plain 2-D model vs the 2.5-D night model vs path-traced truth",
        f"The street at night ({len(lights)} street lamps, head- and taillights, in candela), fog "
        f"of MOR {mor_m:g} m. The plain model I = J t + A (1 - t) with the night sky's radiance as "
        "the airlight only darkens the night; the night model adds each light's in-scattered "
        "light along every pixel's ray (Sun et al. 2005 with the fog's Henyey-Greenstein phase, "
        "spot cones), so lamps and headlights glow in the fog. The path-traced truth (Mitsuba 3, "
        "unbounded paths) is the same street, lights and fog, at the same exposure. In the "
        "study against it (docs/koschmieder_study.md) the night model beats the best "
        "constant-airlight model in every cell: +5.9 dB mu-PSNR, +10.9 dB HDR PSNR.",
        numbers={"lights": len(lights), "mor_m": float(mor_m), "exposure": round(exposure, 6),
                 "night_model_s": round(night_s, 3)})
    # the density read back from the night image: with the lights in the fit, and without
    from fogsim.camera.geometry import ray_directions
    from fogsim.estimate.directional import estimate_fog_directional

    dirs = ray_directions(cam.distance_m.shape, k)
    est = {name: estimate_fog_directional(night.foggy, cam.distance_m, cam.rgb_srgb, dirs,
                                          pixel_angle_rad=1.0 / k.fx, wide_angle=False, ci="none",
                                          **kw).mor_m
           for name, kw in (("with", {"lights": lights, "intrinsics": k, "white_nits": 1.0 / exposure}),
                            ("without", {}))}
    sec.description += (f" Its density read back (fogsim.estimate.estimate_fog_directional, "
                        f"docs/estimate.md#night): MOR {est['with']:.0f} m with the lights in the fit, "
                        f"{est['without']:.0f} m without them.")
    sec.numbers.update(mor_estimated_with_lights_m=round(est["with"], 1),
                       mor_estimated_without_lights_m=round(est["without"], 1))
    thumbs, caps = [], []
    for cap, rel, img in (("night, clear (ray caster)", "night/clear.png", cam.rgb_srgb),
                          (f"plain ASM, MOR {mor_m:g} m", "night/plain_asm.png", plain.foggy),
                          (f"night model, MOR {mor_m:g} m", "night/night_model.png", night.foggy)):
        thumbs.append(_save(out, rel, img, sec, cap))
        caps.append(cap)
    if path_traced:
        try:
            from fogsim.render import HomogeneousFog, render_view, tonemap
        except ImportError as exc:  # pragma: no cover - the render package ships with the core
            log(f"      night path-traced truth skipped: {exc}")
        else:
            try:
                kp = default_intrinsics(pt_width, pt_height)
                medium = HomogeneousFog(fog, center_xy_m=scene.camera.position_m[:2])
                r = render_view(scene, kp, width=pt_width, height=pt_height, spp=spp, seed=seed,
                                lighting="night", medium=medium)
            except ImportError as exc:  # FogsimDependencyError: no Mitsuba
                log(f"      night path-traced truth skipped: {exc}")
                sec.description += f" (Path-traced truth skipped: {exc}.)"
            else:
                shown, how = _display(r)
                img = tonemap(shown, exposure=exposure)
                cap = f"path-traced truth, {spp} spp ({how}, display only)"
                thumbs.append(_save(out, "night/path_traced.png", img, sec, cap))
                caps.append(cap)
                sec.numbers["path_traced_s"] = round(r.seconds, 2)
    sec.numbers["seconds"] = round(time.perf_counter() - t0, 2)
    cam_sec, cam_thumbs = _camera_part(out, night.foggy, exposure, seed)
    return [sec, cam_sec], [(thumbs, caps), cam_thumbs]


def _camera_part(out: Path, foggy_srgb: np.ndarray, exposure: float, seed: int):
    """The night model's foggy frame (as radiance: decoded, white = 1/exposure cd/m^2) through a
    perfect camera and through the automotive and phone camera models (docs/camera.md)."""
    from fogsim.camera.camera_model import camera_preset, capture
    from fogsim.demo.run import DemoSection, _save
    from fogsim.physics.color import srgb_to_linear

    radiance = srgb_to_linear(foggy_srgb.astype(np.float32) / np.float32(255.0))
    sec = DemoSection(
        "Camera: the same foggy night frame through a perfect and a real camera",
        "The night model's frame as scene radiance (white = the exposure's white luminance), "
        "captured by fogsim.camera: the ideal camera (no optics, no noise), an automotive camera "
        "(glare and bloom around the lamps, auto exposure hits its 1/30 s limit and raises the "
        "ISO, shot and read noise, denoise and sharpening) and a phone camera (longer exposure, "
        "bilateral denoise, sharpening, JPEG). docs/camera.md.")
    thumbs, caps = [], []
    for name in ("ideal", "automotive", "phone"):
        res = capture(radiance, camera_preset(name), np.random.default_rng(seed),
                      luminance_scale_cd_m2=1.0 / exposure)
        img = np.clip(np.rint(res.srgb * 255.0), 0, 255).astype(np.uint8)
        cap = f"{name} camera ({res.exposure_s * 1e3:.0f} ms, ISO {res.iso:.0f})"
        thumbs.append(_save(out, f"night/camera_{name}.png", img, sec, cap))
        caps.append(cap)
        sec.numbers[f"{name}_iso"] = round(res.iso)
    return sec, (thumbs, caps)


def _display(r) -> tuple[np.ndarray, str]:
    """The path-traced radiance for display: OIDN-denoised when pyoidn is installed, else a 3x3
    median of the radiance (both biased; for looking at, not for comparisons)."""
    try:
        from fogsim.render.denoise import denoise

        return denoise(r.radiance_linear), "OIDN-denoised"
    except ImportError:
        import cv2

        return cv2.medianBlur(np.ascontiguousarray(r.radiance_linear, dtype=np.float32), 3), "3x3 median"
