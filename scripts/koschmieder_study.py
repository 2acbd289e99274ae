#!/usr/bin/env python
"""Where Koschmieder breaks: the 2-D fog model against path-traced fog (Mitsuba 3).

For several procedural streets, day and night, and MOR 600/300/150/50 m this script

1. path-traces the clear view and the same view inside homogeneous fog (volumetric path tracer,
   sigma_t = ln20/MOR, albedo 1, HG g = 0.87, multiple scattering);
2. applies the 2-D model to the clear render, with the rendered ray distance D and
   t = exp(-sigma_t D):

   * ``linear``  -- linear-light Koschmieder ``I = J t + A (1 - t)`` on the HDR radiance, with the
     airlight ``A`` (per channel) *fitted* by least squares to the path-traced foggy image (the
     best case the 2-D model can reach), then tone-mapped like the renders;
   * ``reference`` -- fogsim's Foggy Cityscapes reference mode on the clear 8-bit PNG (sRGB
     compositing, guided-filter transmittance, airlight *estimated* from the clear image);

3. compares each with the path-traced foggy PNG: PSNR, SSIM (scikit-image), mean absolute error
   by region (sky, surfaces nearer / farther than the MOR), and a per-pixel error map.

A Monte Carlo noise floor (two renders of the same foggy view with different seeds) says how much
of the difference is sampling noise. Results go to ``--out`` (JSON + figures).

Usage::

    python scripts/koschmieder_study.py --out docs/figures --scenes 3 --size 160x80 --spp 64
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np


def fitted_airlight(clear: np.ndarray, foggy: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Least-squares A per channel: argmin_A sum (foggy - clear t - A (1 - t))^2."""
    w = (1.0 - t)[..., None]
    num = (w * (foggy - clear * t[..., None])).sum(axis=(0, 1))
    den = (w * w).sum(axis=(0, 1))
    return num / np.maximum(den, 1e-12)


def metrics(ref8: np.ndarray, test8: np.ndarray) -> dict:
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    return {"psnr_db": float(peak_signal_noise_ratio(ref8, test8, data_range=255)),
            "ssim": float(structural_similarity(ref8, test8, channel_axis=2, data_range=255))}


def heat(err: np.ndarray, vmax: float) -> np.ndarray:
    import cv2

    v = np.clip(err / vmax * 255.0, 0, 255).astype(np.uint8)
    return cv2.applyColorMap(v, cv2.COLORMAP_INFERNO)[..., ::-1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/figures")
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--size", default="160x80")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--mor", type=float, nargs="+", default=[600.0, 300.0, 150.0, 50.0])
    ap.add_argument("--lighting", nargs="+", default=["day", "night"])
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))

    from fogsim.image.pipeline import fog_image
    from fogsim.io.images import write_image
    from fogsim.physics.fog import Fog
    from fogsim.render import HomogeneousFog, render_view, tonemap
    from fogsim.scene import default_intrinsics, generate_street_scene

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    k = default_intrinsics(w, h)
    rows: list[dict] = []
    figs: dict[str, list[np.ndarray]] = {}
    t_start = time.perf_counter()
    for si in range(args.scenes):
        scene = generate_street_scene(si)
        cam_xy = scene.camera.position_m[:2]
        for light in args.lighting:
            tone = {"curve": "clip"} if light == "day" else {"curve": "reinhard", "exposure": 2.0}
            clear = render_view(scene, k, width=w, height=h, spp=args.spp, lighting=light, seed=si)
            J = clear.radiance_linear.astype(np.float64)
            clear8 = tonemap(J, **tone)
            D = clear.distance_m
            sky = np.isinf(D)
            for mor in args.mor:
                fog = Fog.from_mor(mor)
                medium = HomogeneousFog(fog, center_xy_m=cam_xy)
                pt = render_view(scene, k, width=w, height=h, spp=args.spp, lighting=light,
                                 seed=si, medium=medium)
                I = pt.radiance_linear.astype(np.float64)
                pt8 = tonemap(I, **tone)
                t = np.exp(-fog.sigma_t_per_m * np.where(sky, np.inf, D))
                A = fitted_airlight(J, I, t)
                lin = J * t[..., None] + A * (1 - t[..., None])
                lin8 = tonemap(lin, **tone)
                ref = fog_image(clear8, distance_m=np.where(sky, np.inf, D), fog=fog,
                                mode="reference").foggy
                err = np.abs(lin8.astype(float) - pt8.astype(float)).mean(axis=2)
                near = ~sky & (D < mor)
                far = ~sky & (D >= mor)
                row = {"scene": si, "lighting": light, "mor_m": mor,
                       "airlight_fitted": [round(float(a), 4) for a in A],
                       "linear": metrics(pt8, lin8), "reference": metrics(pt8, ref),
                       "mae8_linear": {"sky": float(err[sky].mean()) if sky.any() else None,
                                       "near": float(err[near].mean()) if near.any() else None,
                                       "far": float(err[far].mean()) if far.any() else None},
                       "mean_radiance": {"clear": float(J.mean()), "path_traced": float(I.mean()),
                                         "linear_model": float(lin.mean())}}
                if si == 0 and mor in (150.0, args.mor[-1]) or (si == 0 and mor == args.mor[0]):
                    figs.setdefault(f"{light}", []).append(np.concatenate(
                        [clear8, pt8, lin8, ref, heat(err, 40.0)], axis=1))
                if si == 0 and mor == 150.0:  # Monte Carlo noise floor
                    pt2 = render_view(scene, k, width=w, height=h, spp=args.spp, lighting=light,
                                      seed=si + 1000, medium=medium)
                    row["noise_floor"] = metrics(pt8, tonemap(pt2.radiance_linear, **tone))
                rows.append(row)
                print(f"scene {si} {light:5s} MOR {mor:5g}: linear PSNR {row['linear']['psnr_db']:.1f} dB "
                      f"SSIM {row['linear']['ssim']:.3f} | reference PSNR {row['reference']['psnr_db']:.1f} "
                      f"SSIM {row['reference']['ssim']:.3f}"
                      + (f" | noise floor {row['noise_floor']['psnr_db']:.1f} dB" if "noise_floor" in row else ""),
                      flush=True)
    for light, strips in figs.items():
        write_image(out / f"koschmieder_{light}.png", np.concatenate(strips, axis=0))
    summary: dict = {}
    for light in args.lighting:
        for mor in args.mor:
            sel = [r for r in rows if r["lighting"] == light and r["mor_m"] == mor]
            summary[f"{light}_mor{mor:g}"] = {
                m: {k2: round(float(np.mean([r[m][k2] for r in sel])), 3) for k2 in ("psnr_db", "ssim")}
                for m in ("linear", "reference")}
    res = {"size": [w, h], "spp": args.spp, "scenes": args.scenes, "mors": args.mor,
           "seconds": round(time.perf_counter() - t_start, 1), "summary": summary, "rows": rows}
    (out / "koschmieder_study.json").write_text(json.dumps(res, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
