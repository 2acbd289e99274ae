"""Exact splat fog against the path-traced truth of the same street and fog (docs/splatting.md).

The path-traced views are those of the Koschmieder study (scripts/koschmieder_study.py: 6
streets, day, homogeneous fog at MOR 300 / 100 / 50 m, albedo 1, HG g = 0.87, unbiased Mitsuba
volpath; cached in --cache, rendered there when missing). For each view the street is built as
splats at --super times the resolution (one splat per pixel of the build view), each splat
coloured with the path-traced *clear* radiance of the pixel it projects to (so the splats carry
the path tracer's own lighting, not the ray caster's), and rendered in the same fog:

* ``splat exact``: fogsim.splat's exact form through the splats;
* ``splat per-splat``: one transmittance per splat (to its centre) folded into its colour;
* ``splat screen-space``: the screen-space exponential blend on the expected depth (clamp 1000 m);
* ``2-D model``: I = J t + A (1 - t) on the path-traced clear image and distance (Koschmieder).

The airlight of every model is the least-squares one against the truth (the same oracle for all,
so the table compares the fog's geometry, not an airlight estimate). Scores as in the Koschmieder
study: HDR PSNR (noise-corrected), mu-PSNR, SSIM of the tone-mapped images; the splats' clear
render against the path-traced clear view shows what the splat representation itself loses.

Run: python scripts/splat_fog_study.py [--cache DIR] [--spp 4096] [--scenes 6]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _area(a: np.ndarray, s: int) -> np.ndarray:
    h, w = a.shape[0] // s, a.shape[1] // s
    return a[:h * s, :w * s].reshape(h, s, w, s, -1).mean(axis=(1, 3))


def main() -> None:
    import koschmieder_study as ks

    from fogsim.physics.fog import Fog
    from fogsim.scene import default_intrinsics
    from fogsim.splat import render_fog, splats_from_scene
    from fogsim.splat.model import rgb_to_sh_dc

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cache", default="/tmp/studies/kos_cache", help="render cache of the Koschmieder study")
    ap.add_argument("--spp", type=int, default=4096)
    ap.add_argument("--size", type=int, nargs=2, default=(48, 24))
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--mor", type=float, nargs="+", default=[300.0, 100.0, 50.0])
    ap.add_argument("--super", type=int, default=4, help="splat build/render resolution factor")
    args = ap.parse_args()
    t0 = time.perf_counter()
    views = ks.render_views(SimpleNamespace(size=tuple(args.size), spp=args.spp, scenes=args.scenes,
                                            lighting=["day"], mor=args.mor, cache=args.cache))
    w, h = args.size
    S = args.super
    kh = default_intrinsics(w * S, h * S)
    rows = []
    built_cache: dict = {}
    for v in views:
        scene, J, I, D = v["scene_obj"], v["clear"], v["truth"], v["distance_m"]
        se2 = np.asarray(v["se"], np.float64) ** 2
        exposure = ks.exposure_of(J)
        if v["scene"] not in built_cache:
            b = splats_from_scene(scene, scene.camera, kh, width=w * S, height=h * S, stride=1, exposure=1.0)
            # recolour: each splat takes the path-traced clear radiance of the pixel its centre projects to
            pose = b.poses[0]
            rel = (b.splats.positions_m - np.asarray(pose.position_m)) @ pose.rotation()
            k = v["intrinsics"]
            u = np.clip(np.rint(k.fx * rel[:, 0] / rel[:, 2] + k.cx - k.pixel_origin).astype(int), 0, w - 1)
            r = np.clip(np.rint(k.fy * rel[:, 1] / rel[:, 2] + k.cy - k.pixel_origin).astype(int), 0, h - 1)
            sh = np.array(b.splats.sh, copy=True)
            sh[:, 0, :] = rgb_to_sh_dc(J[r, u])
            sh[:, 1:, :] = 0.0
            import dataclasses

            spl = dataclasses.replace(b.splats, sh=sh)
            bg = np.repeat(np.repeat(np.where(np.isinf(D)[..., None], J, 0.0), S, 0), S, 1)
            clear_splat = _area(render_fog(spl, Fog(sigma_t_per_m=0.0), kh, pose, airlight=0.0,
                                           width=w * S, height=h * S, background=bg,
                                           method="exact").rgb_linear, S)
            built_cache[v["scene"]] = (spl, pose, bg, clear_splat)
        spl, pose, bg, clear_splat = built_cache[v["scene"]]
        fog = Fog.from_mor(float(v["mor_m"]))
        t = np.exp(-fog.sigma_t_per_m * D)
        models = {}
        # the 2-D model with the oracle airlight
        A = ks.fitted_airlight(J, I, t)
        models["2-D model (path-traced J, true distance)"] = J * t[..., None] + A * (1 - t[..., None])
        for method in ("exact", "per_splat", "screen_space"):
            # unit airlight renders give the airlight's weight (1 - sum w e^-tau); fit A on it
            r1 = render_fog(spl, fog, kh, pose, airlight=1.0, width=w * S, height=h * S, background=bg,
                            method=method)
            r0 = render_fog(spl, fog, kh, pose, airlight=0.0, width=w * S, height=h * S, background=bg,
                            method=method)
            f0, f1 = _area(r0.foggy_rgb_linear, S), _area(r1.foggy_rgb_linear, S)
            wA = f1 - f0  # per channel the weight of the airlight
            a = (wA * (I - f0)).sum((0, 1)) / np.maximum((wA * wA).sum((0, 1)), 1e-12)
            models[f"splat {method.replace('_', '-')}"] = f0 + wA * a
        sc = {m: ks.scores(np.asarray(x, np.float64), I, se2, exposure) for m, x in models.items()}
        clear_sc = ks.scores(clear_splat, J, np.full_like(J, 1e-30), exposure)
        rows.append({"scene": v["scene"], "mor_m": v["mor_m"], "scores": sc, "clear_splat": clear_sc})
    names = list(rows[0]["scores"])
    print(f"# exact splat fog vs path-traced truth: {len(rows)} views ({args.scenes} streets x MOR "
          f"{', '.join(f'{m:g}' for m in args.mor)} m, day), {w}x{h}, {args.spp} spp; splats at {S}x\n")
    print("| MOR | model | HDR PSNR (dB, capped at the noise floor) | mu-PSNR (dB) | SSIM |")
    print("|---|---|---|---|---|")
    for mor in args.mor:
        sel = [r for r in rows if r["mor_m"] == mor]
        for m in names:
            hp = np.mean([min(r["scores"][m]["hdr_psnr_db"], r["scores"][m]["hdr_floor_db"]) for r in sel])
            mp = np.mean([r["scores"][m]["mu_psnr_db"] for r in sel])
            ss = np.mean([r["scores"][m]["ssim"] for r in sel])
            print(f"| {mor:g} | {m} | {hp:.1f} | {mp:.1f} | {ss:.3f} |")
    cs = [r["clear_splat"] for r in rows if r["mor_m"] == args.mor[0]]
    print(f"\nclear splat render vs path-traced clear view: HDR PSNR {np.mean([c['hdr_psnr_db'] for c in cs]):.1f} dB, "
          f"mu-PSNR {np.mean([c['mu_psnr_db'] for c in cs]):.1f} dB, SSIM {np.mean([c['ssim'] for c in cs]):.3f}")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
