"""The embedded demo: everything it needs ships with fogsim or its dependencies (no download).

Parts:

1. **Procedural street** -- fogsim's own street scene, ray-cast to RGB + metric depth + Cityscapes
   labels, fogged at several MOR in linear light (and once in the reference mode for comparison).
2. **Middlebury motorcycle** -- the real stereo pair bundled in scikit-image, its ground-truth
   disparity turned into metric depth with the documented calibration of the 4x down-sampled
   images (f = 994.978 px, baseline 193.001 mm, doffs = 31.086 px: z = B f / (d + doffs)).
   The scene is 2-5 m deep, so it is fogged with indoor-scale MORs.
3. **LiDAR** -- a synthetic HDL-64-like scan of the same street, fogged (when the LiDAR domain
   is installed).
4. **Path-traced pair** -- the street path-traced with Mitsuba 3, clear and in fog, at low
   resolution and spp (skipped with a note when Mitsuba is not installed).
5. **Patchy fog** -- one seeded 3-D fog field (fBm banks) seen by the camera, the LiDAR and the
   path tracer beside the homogeneous fog of its mean density, then drifting with the wind (an
   animated GIF and a contact strip); :mod:`fogsim.demo.field_demo`.
6. **Night fog** -- the street at night in fog: the plain 2-D model, the 2.5-D night model with
   the street's lamps and headlights, and (with Mitsuba) the path-traced truth at the same
   exposure; :mod:`fogsim.demo.night_demo`.

Writes PNGs, a contact sheet, ``index.html`` and ``manifest.json`` into the output folder.
"""

from __future__ import annotations

import html
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fogsim import __version__
from fogsim.camera.geometry import middlebury_disparity_to_depth
from fogsim.image.airlight import estimate_airlight_reference
from fogsim.image.depth_fill import fill_invalid_nearest
from fogsim.image.pipeline import fog_image
from fogsim.io.atomic import atomic_write_text, make_output_folder
from fogsim.io.images import write_image, write_npy
from fogsim.physics.fog import Fog
from fogsim.viz.pictures import colorize_depth, colorize_scalar, contact_sheet

#: Calibration of scikit-image's down-sampled Middlebury 2014 motorcycle pair (its docstring).
MOTORCYCLE_F_PX = 994.978
MOTORCYCLE_BASELINE_M = 0.193001
MOTORCYCLE_DOFFS_PX = 31.086
MOTORCYCLE_CX, MOTORCYCLE_CY = 311.193, 254.877


@dataclass
class DemoSection:
    title: str
    description: str
    images: list[tuple[str, str]] = field(default_factory=list)  # (caption, relative path)
    numbers: dict = field(default_factory=dict)


def _save(out: Path, rel: str, img: np.ndarray, section: DemoSection, caption: str) -> np.ndarray:
    write_image(out / rel, img)
    section.images.append((caption, rel))
    return img


def street_part(out: Path, *, seed: int, width: int, height: int,
                mors: Sequence[float]) -> tuple[DemoSection, list[np.ndarray], list[str]]:
    from fogsim.scene import colorize_labels, default_intrinsics, generate_street_scene, render_camera

    t0 = time.perf_counter()
    scene = generate_street_scene(seed)
    k = default_intrinsics(width, height)
    r = render_camera(scene, k, width=width, height=height)
    t_render = time.perf_counter() - t0
    sec = DemoSection("Procedural street scene",
                      f"fogsim's own street (seed {seed}), ray-cast at {width}x{height}: RGB, metric "
                      "depth and Cityscapes label ids; fogged in linear light (physical mode) from "
                      "the exact ray distance, no refinement.")
    thumbs, caps = [], []
    for cap, rel, img in (("clear", "street/clear.png", r.rgb_srgb),
                          ("depth (inverse)", "street/depth.png", colorize_depth(r.distance_m, 4.0)),
                          ("labels", "street/labels.png", colorize_labels(r.label_ids))):
        thumbs.append(_save(out, rel, img, sec, cap))
        caps.append(cap)
    write_npy(out / "street" / "distance_m.npy", r.distance_m.astype(np.float32))
    L = estimate_airlight_reference(r.rgb_srgb)
    timings = []
    for mor in mors:
        t1 = time.perf_counter()
        res = fog_image(r.rgb_srgb, distance_m=r.distance_m, fog=Fog.from_mor(mor), mode="physical",
                        airlight=L)
        timings.append(time.perf_counter() - t1)
        cap = f"MOR {mor:g} m"
        thumbs.append(_save(out, f"street/foggy_mor{mor:g}.png", res.foggy, sec, cap))
        caps.append(cap)
        _save(out, f"street/transmittance_mor{mor:g}.png", res.transmittance_uint8(), sec,
              f"t, MOR {mor:g} m")
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    hf = ExponentialHeightFog.from_mor(40.0, 6.0)
    ground = fog_image(r.rgb_srgb, distance_m=r.distance_m, height_fog=hf, intrinsics=k,
                       camera_height_m=float(r.pose.position_m[2]), airlight=L)
    cap = "ground fog: MOR 40 m at the ground, scale height 6 m"
    thumbs.append(_save(out, "street/foggy_ground_fog.png", ground.foggy, sec, cap))
    caps.append("ground fog (H = 6 m)")
    ref = fog_image(r.rgb_srgb, distance_m=r.distance_m, fog=Fog.from_mor(mors[-1]),
                    mode="reference", refine="guided", airlight=L)
    cap = f"MOR {mors[-1]:g} m, reference mode"
    thumbs.append(_save(out, f"street/foggy_mor{mors[-1]:g}_reference.png", ref.foggy, sec, cap))
    caps.append(cap)
    sec.numbers = {"render_s": round(t_render, 3), "fog_s_per_image": round(float(np.median(timings)), 4),
                   "airlight": [round(float(v), 4) for v in L.value],
                   "depth_range_m": [round(float(np.min(r.distance_m)), 2),
                                     round(float(np.max(r.distance_m[np.isfinite(r.distance_m)])), 1)],
                   "sky_fraction": round(float(np.isinf(r.distance_m).mean()), 3)}
    return sec, thumbs, caps


def motorcycle_part(out: Path, *, mors: Sequence[float]) -> tuple[DemoSection, list[np.ndarray], list[str]]:
    from skimage import data

    left, _right, disp = data.stereo_motorcycle()
    z = middlebury_disparity_to_depth(disp, MOTORCYCLE_BASELINE_M, MOTORCYCLE_F_PX, MOTORCYCLE_DOFFS_PX)
    invalid = np.isnan(z)
    z = fill_invalid_nearest(z)
    from fogsim.camera.intrinsics import Intrinsics

    k = Intrinsics(fx=MOTORCYCLE_F_PX, fy=MOTORCYCLE_F_PX, cx=MOTORCYCLE_CX, cy=MOTORCYCLE_CY)
    sec = DemoSection("Middlebury motorcycle (real stereo, scikit-image)",
                      "Real images with ground-truth disparity; depth z = B f / (d + doffs) "
                      f"({invalid.mean() * 100:.1f} % pixels without ground truth filled from the "
                      "nearest valid pixel). The scene is 2-5 m deep, so indoor-scale MORs are "
                      "used. Linear-light mode, airlight from the Foggy Cityscapes estimator.")
    thumbs, caps = [], []
    for cap, rel, img in (("clear", "motorcycle/clear.png", left),
                          ("depth (inverse)", "motorcycle/depth.png", colorize_depth(z, 1.5))):
        thumbs.append(_save(out, rel, img, sec, cap))
        caps.append(cap)
    for mor in mors:
        res = fog_image(left, z, fog=Fog.from_mor(mor), intrinsics=k, mode="physical")
        cap = f"MOR {mor:g} m"
        thumbs.append(_save(out, f"motorcycle/foggy_mor{mor:g}.png", res.foggy, sec, cap))
        caps.append(cap)
        _save(out, f"motorcycle/transmittance_mor{mor:g}.png",
              colorize_scalar(res.transmittance), sec, f"t, MOR {mor:g} m")
    sec.numbers = {"depth_range_m": [round(float(z.min()), 2), round(float(z.max()), 2)],
                   "invalid_fraction": round(float(invalid.mean()), 4)}
    return sec, thumbs, caps


def path_traced_part(out: Path, *, seed: int, width: int = 128, height: int = 64, spp: int = 128,
                     mor: float = 150.0) -> tuple[DemoSection, list[np.ndarray], list[str]]:
    """A small path-traced clear/foggy pair (Mitsuba 3, optional extra ``fogsim[mitsuba]``)."""
    from fogsim.render import HomogeneousFog, render_view, tonemap
    from fogsim.scene import default_intrinsics, generate_street_scene

    from fogsim.scene import render_camera

    scene = generate_street_scene(seed)
    k = default_intrinsics(width, height)
    # one exposure for both renders: the ray-cast clear frame's auto exposure (radiance is in
    # cd/m^2, docs/rendering.md#light-levels-and-exposure), so the pictures share the 2-D
    # section's scale and the fog's brightness reads against the clear scene
    exposure = float(render_camera(scene, k, width=width, height=height).exposure)
    t0 = time.perf_counter()
    clear = render_view(scene, k, width=width, height=height, spp=spp, seed=seed)
    foggy = render_view(scene, k, width=width, height=height, spp=spp, seed=seed,
                        medium=HomogeneousFog(Fog.from_mor(mor), center_xy_m=scene.camera.position_m[:2]))
    sec = DemoSection("Path-traced fog (Mitsuba 3)",
                      f"The same street path-traced at {width}x{height}, {spp} spp: clear air and a "
                      f"homogeneous fog of MOR {mor:g} m (extinction ln20/MOR, albedo 1, HG g 0.87), "
                      "multiple scattering included; compare with the 2-D model above. At demo spp "
                      "the foggy render is Monte Carlo noisy (bright specks are long scattering "
                      "paths that reach the sky or the sun); the last picture is the same render "
                      "with a 3x3 median filter, for display only.")
    thumbs, caps = [], []
    for cap, rel, r in (("path-traced clear", "path_traced/clear.png", clear),
                        (f"path-traced MOR {mor:g} m", f"path_traced/foggy_mor{mor:g}.png", foggy)):
        thumbs.append(_save(out, rel, tonemap(r.radiance_linear, exposure=exposure), sec, cap))
        caps.append(cap)
    import cv2

    cap = f"path-traced MOR {mor:g} m, 3x3 median (display only)"
    thumbs.append(_save(out, f"path_traced/foggy_mor{mor:g}_median3.png",
                        cv2.medianBlur(np.ascontiguousarray(tonemap(foggy.radiance_linear, exposure=exposure)), 3),
                        sec, cap))
    caps.append("3x3 median (display only)")
    sec.numbers = {"render_s": round(time.perf_counter() - t0, 2), "variant": clear.variant,
                   "spp": spp, "exposure": round(exposure, 8)}
    return sec, thumbs, caps


def _html(sections: list[DemoSection], sheet: str, seconds: float) -> str:
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>fogsim demo</title>",
             "<style>body{font-family:sans-serif;margin:2em;max-width:1400px}"
             "figure{display:inline-block;margin:4px;text-align:center}"
             "img{max-width:330px;border:1px solid #ccc}figcaption{font-size:12px}"
             "table{border-collapse:collapse}td{border:1px solid #ddd;padding:2px 6px;font-size:13px}"
             "</style></head><body>",
             f"<h1>fogsim {html.escape(__version__)} demo</h1>",
             f"<p>Made in {seconds:.1f} s. Contact sheet: <a href='{sheet}'>{sheet}</a></p>"]
    for s in sections:
        parts.append(f"<h2>{html.escape(s.title)}</h2><p>{html.escape(s.description)}</p>")
        if s.numbers:
            parts.append("<table>" + "".join(
                f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(json.dumps(v))}</td></tr>"
                for k, v in s.numbers.items()) + "</table>")
        for cap, rel in s.images:
            parts.append(f"<figure><a href='{rel}'><img src='{rel}' loading='lazy'></a>"
                         f"<figcaption>{html.escape(cap)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)


def run_demo(out_dir: str | Path = "demo_out", *, seed: int = 0, width: int = 1024,
             height: int = 512, street_mors: Sequence[float] = (600.0, 300.0, 150.0, 60.0),
             motorcycle_mors: Sequence[float] = (40.0, 15.0, 6.0), lidar: bool = True,
             path_traced: bool = True, fog_field: bool = True, night: bool = True,
             log: Callable[[str], None] = print) -> dict:
    """Run the demo into ``out_dir`` and return its manifest (also written as manifest.json)."""
    out = Path(out_dir)
    make_output_folder(out)
    t0 = time.perf_counter()
    sections: list[DemoSection] = []
    skipped: dict[str, str] = {}  # parts asked for but not run: why
    sheets: list[tuple[list[np.ndarray], list[str]]] = []

    log("[1/3] procedural street scene ...")
    s, th, ca = street_part(out, seed=seed, width=width, height=height, mors=street_mors)
    sections.append(s)
    sheets.append((th, ca))
    log("[2/3] Middlebury motorcycle (real stereo pair from scikit-image) ...")
    s, th, ca = motorcycle_part(out, mors=motorcycle_mors)
    sections.append(s)
    sheets.append((th, ca))
    if lidar:
        log("[3/3] synthetic LiDAR scan ...")
        try:
            from fogsim.demo.lidar_demo import run_lidar_demo
        except ImportError as exc:
            log(f"      skipped: LiDAR domain not available ({exc})")
            skipped["lidar"] = str(exc)
        else:
            from fogsim.scene import generate_street_scene

            info = run_lidar_demo(out / "lidar", seed=seed, scene=generate_street_scene(seed))
            sec = DemoSection("Synthetic LiDAR (HDL-64-like) of the same street",
                              "A 64-beam scan ray-cast against the same geometry as the camera "
                              "image (labels and a Lambertian intensity), fogged with the "
                              "received-signal LiDAR model (fogsim's waveform mode: the pulse's echo and the "
                              "fog's backscatter on one time axis, after Hahner et al. 2021): "
                              "bird's-eye views coloured by label (unchanged, attenuated, fog "
                              "return, lost), fog-return range histograms, received power.",
                              [(cap, f"lidar/{rel}") for cap, rel in info.get("pictures", {}).items()],
                              info.get("summary", {}))
            sections.append(sec)
    if path_traced:
        log("[+] small path-traced pair (Mitsuba 3) ...")
        try:
            s, th, ca = path_traced_part(out, seed=seed)
        except ImportError as exc:  # FogsimDependencyError is an ImportError
            log(f"      skipped: {exc}")
            skipped["path_traced"] = str(exc)
        else:
            sections.append(s)
            sheets.append((th, ca))
    if fog_field:
        log("[+] patchy fog field: camera, LiDAR, path tracer; drifting sequence ...")
        from fogsim.demo.field_demo import field_part

        secs, field_rows = field_part(out, seed=seed, width=max(64, width // 2),
                                      height=max(32, height // 2), lidar=lidar,
                                      path_traced=path_traced, pt_width=max(64, width // 4),
                                      pt_height=max(32, height // 4), log=log)
        sections.extend(secs)
        sheets.extend(field_rows)
    if night:
        log("[+] night fog: plain 2-D model, night model with the street's lights, path tracer ...")
        from fogsim.demo.night_demo import night_part

        secs, night_rows = night_part(out, seed=seed, width=max(64, width // 2),
                                      height=max(32, height // 2), path_traced=path_traced,
                                      pt_width=max(64, width // 8), pt_height=max(32, height // 8),
                                      log=log)
        sections.extend(secs)
        sheets.extend(night_rows)
    rows = []
    for th, ca in sheets:
        rows.append(contact_sheet(th, ca, ncols=len(th), thumb_width=300))
    width_max = max(r.shape[1] for r in rows)
    padded = [np.pad(r, ((0, 8), (0, width_max - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    write_image(out / "contact_sheet.png", np.concatenate(padded, axis=0))
    seconds = time.perf_counter() - t0
    atomic_write_text(out / "index.html", _html(sections, "contact_sheet.png", seconds))
    manifest = {"fogsim_version": __version__, "seed": seed, "width": int(width), "height": int(height),
                "parts": {"lidar": bool(lidar) and "lidar" not in skipped,
                          "path_traced": bool(path_traced) and "path_traced" not in skipped,
                          "fog_field": bool(fog_field), "night": bool(night)},
                "skipped": skipped,
                "seconds": round(seconds, 2),
                "sections": [{"title": s.title, "images": [rel for _, rel in s.images],
                              "numbers": s.numbers} for s in sections]}
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1))
    log(f"done in {seconds:.1f} s:")
    log(f"  open {out.resolve() / 'index.html'}")
    log(f"  contact sheet {out.resolve() / 'contact_sheet.png'}")
    return manifest
