#!/usr/bin/env python
"""Where Koschmieder breaks: 2-D fog models against an unbiased path-traced truth (Mitsuba 3).

For several procedural streets, day and night, and homogeneous fog at several MORs this script

1. path-traces the clear view and the same view inside the fog (volumetric path tracer with
   unbounded paths and Russian roulette: unbiased at any optical thickness; sigma_t = ln20/MOR,
   albedo 1, HG g = 0.87, a 200 m deep layer) at a high sample count, keeping each pixel's Monte
   Carlo standard error. Renders are cached (``--cache``), so models can be re-scored without
   re-rendering;
2. applies each 2-D (or 2.5-D) model to the clear render with its rendered ray distance ``D``:

   * ``asm_fitted``: linear-light ``I = J t + A (1 - t)`` with ``t = exp(-sigma_t D)`` and the
     airlight ``A`` per channel fitted to the truth by least squares (the best any constant
     airlight can do: an oracle);
   * ``physical``: fogsim's physical mode as a user runs it (``fog_image`` with ``PHYSICAL``,
     airlight estimated from the clear image, no oracle);
   * ``reference``: the Foggy Cityscapes mode on the clear display image (sRGB compositing, guided
     transmittance, estimated airlight);
   * ``night``, ``dense``: fogsim's 2.5-D light-source model and the dense-fog blur/dimming model,
     when the installed fogsim has them (``fogsim.image.night``): the lights' airlight, the lamps'
     heads (attenuated by their own distance, emitting as point lights), the small-angle
     multiple-scattering halo;

3. scores every model against the truth in **linear HDR** -- RMSE with the truth's own variance
   subtracted (the error against the *expected* truth, not against one noisy estimate), given as
   PSNR over a robust peak (the truth's 99.5th luminance percentile; the same peak for all models
   of a view, so differences in dB are RMSE ratios), the mu-law PSNR (mu = 5000 over the same
   peak, noise-corrected to first order: robust to the few lamp and glare pixels that dominate a
   linear MSE at night), the median relative error of 4x4 block
   means (robust to fireflies, 4x less noise) -- and SSIM on the display image (auto exposure
   of the foggy truth for all; the truth's noise lowers it for every model alike). Each view also
   gets its **noise floor** ``hdr_floor_db``: the HDR PSNR at which the noise-corrected MSE equals
   twice its own standard error for a perfect model (``sqrt(sum 2 se^4) / N``); a model above it
   is indistinguishable from the truth, so gains are also summarised with every PSNR capped there.

Usage::

    python scripts/koschmieder_study.py --out docs/figures --scenes 6 --size 96x48 --spp 1024
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from fogsim.render.cache import read_entry, warn_mixed_variants, write_entry

LUMA = np.array([0.2126, 0.7152, 0.0722])
#: Top of the homogeneous fog layer of every view (m): the renderer's default.
LAYER_TOP_M = 200.0
#: Luminance of a lamp head's pixels in the clear render (``light_heads`` threshold), as a fraction
#: of the luminance the clear frame's auto exposure maps to display white: what the 8-bit
#: pipeline's ``NightConfig.head_threshold`` (0.9 of linear 1.0) sees.
HEAD_THRESHOLD_WHITE = 0.9


# -- models ----------------------------------------------------------------------------------

def fitted_airlight(clear: np.ndarray, foggy: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Least-squares A per channel: argmin_A sum (foggy - clear t - A (1 - t))^2."""
    w = (1.0 - t)[..., None]
    num = (w * (foggy - clear * t[..., None])).sum(axis=(0, 1))
    den = (w * w).sum(axis=(0, 1))
    return num / np.maximum(den, 1e-12)


def display_to_linear(img8: np.ndarray, exposure: float) -> np.ndarray:
    """Invert the clip tone curve of the display image (sRGB decode / exposure)."""
    from fogsim.physics.color import srgb_to_linear

    return srgb_to_linear(img8.astype(np.float64) / 255.0) / exposure


def model_outputs(v: dict, exposure: float) -> dict[str, np.ndarray]:
    """Linear-HDR prediction of every available model for one cached view ``v``."""
    from fogsim.image.pipeline import (
        FOGGY_CITYSCAPES,
        PHYSICAL,
        ImageGeometry,
        fog_image,
    )
    from fogsim.physics.fog import Fog
    from fogsim.render import tonemap

    J, I, D = v["clear"], v["truth"], v["distance_m"]
    fog = Fog.from_mor(float(v["mor_m"]))
    t = np.exp(-fog.sigma_t_per_m * D)
    out = {"asm_fitted": J * t[..., None] + fitted_airlight(J, I, t) * (1 - t[..., None])}
    clear8 = tonemap(J, exposure=exposure)
    geo = ImageGeometry.from_distance(D)
    out["physical"] = display_to_linear(fog_image(clear8, geo, fog, PHYSICAL).foggy, exposure)
    out["reference"] = display_to_linear(fog_image(clear8, geo, fog, FOGGY_CITYSCAPES).foggy, exposure)
    out.update(light_and_dense_models(v, fog, t, exposure))
    return out


def fit_residual_airlight(residual: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Least-squares constant A of ``residual ~ A (1 - t)`` per channel."""
    w = (1.0 - t)[..., None]
    return (w * residual).sum(axis=(0, 1)) / np.maximum((w * w).sum(axis=(0, 1)), 1e-12)


def light_and_dense_models(v: dict, fog, t: np.ndarray, exposure: float) -> dict[str, np.ndarray]:
    """fogsim's 2.5-D models (:mod:`fogsim.image.night`) in linear HDR, each with its constant
    airlight fitted to the truth like ``asm_fitted`` (so any gain is the model's, not the fit's):

    * night, with the scene's own lamps and headlights (:func:`fogsim.image.lights.lights_from_scene`,
      candela): ``night_iso`` / ``night_hg``: ``J t + A (1 - t) + sum_k L_a,k``, the single-
      scattering airlight of each light (isotropic Sun et al. 2005 closed form, or the fog's HG
      phase by quadrature); ``night_hg_att``: the lights' illumination of the surfaces attenuated
      on its way (``J t rho``); ``night_hg_glow_blur``: plus the APSF glow, then the multiple-
      scattering blur; ``night_heads``: ``night_hg`` with the lamps' heads (the scene's lights and
      emitters, :func:`emitter_lights`) found in the clear render, attenuated by their own distance
      and emitting the light the render shows of them as isotropic point lights
      (:func:`fogsim.image.night.light_heads`); ``night_heads_ms``: plus the heads' small-angle
      multiple-scattering halo (:func:`fogsim.image.night.forward_halo_image`; the ``NIGHT`` preset's
      terms);
    * day: ``dense_dim``: ``s J t + A (1 - t)`` with ``s`` the delta-Eddington transmittance of the
      200 m fog layer for the sun's elevation; ``dense_dim_blur``: then the multiple-scattering blur;
      ``day_heads``, ``day_heads_ms``: ``dense_dim`` with the night model's head terms (the
      emitters' heads; by day the lamps' spots are off), to check that they do not lose by day.
    The heads' threshold is :data:`HEAD_THRESHOLD_WHITE` of the clear frame's display white.
    """
    from fogsim.image.lights import emitter_lights, lights_from_scene
    from fogsim.image.night import (
        forward_halo_image,
        glow_image,
        head_light_sources,
        light_airlight_image,
        light_heads,
        light_heads_direct,
        multiple_scattering_blur,
        surface_attenuation,
    )
    from fogsim.physics.slab import slab_transmittance

    J, I, D = v["clear"], v["truth"], v["distance_m"]
    k, scene = v["intrinsics"], v["scene_obj"]
    beta = fog.sigma_t_per_m
    f_px = 0.5 * (k.fx + k.fy)
    tau = np.where(np.isfinite(D), beta * D, np.inf)
    out: dict[str, np.ndarray] = {}

    def fit(base: np.ndarray) -> np.ndarray:
        return base + fit_residual_airlight(I - base, t) * (1 - t[..., None])

    Jt = J * t[..., None]

    def _head_models(prefix: str, every: list, base0: np.ndarray, la0) -> dict[str, np.ndarray]:
        """``<prefix>_heads`` (the heads attenuated by their own distance and emitting as point
        lights) and ``<prefix>_heads_ms`` (plus their small-angle halo) on top of ``base0 + la0``."""
        heads = light_heads(J, D, k, every, threshold=HEAD_THRESHOLD_WHITE / exposure)
        srcs = head_light_sources(heads, every)
        la_heads = light_airlight_image(J.shape[:2], k, D, srcs, beta, albedo=fog.albedo, g=fog.hg_g,
                                        stride=4) if srcs else 0.0
        base = base0 + light_heads_direct(heads, t, beta) + la0 + la_heads
        pos = np.array([li.position_m for li in every]).reshape(-1, 3)
        halo = forward_halo_image(J.shape[:2], k, pos, heads.irradiance, beta, g=fog.hg_g,
                                  albedo=fog.albedo, downsample=1)
        return {f"{prefix}_heads": fit(base), f"{prefix}_heads_ms": fit(base + halo)}

    if v["lighting"] == "night":
        lights = lights_from_scene(scene, scene.camera)
        la = {g: light_airlight_image(J.shape[:2], k, D, lights, beta, albedo=fog.albedo, g=g, stride=4)
              for g in (0.0, fog.hg_g)}
        glow = glow_image(J.shape[:2], k, D, lights, beta, albedo=fog.albedo, q=fog.hg_g)
        rho = surface_attenuation(D, k, lights, beta)[..., None]
        out["night_iso"] = fit(Jt + la[0.0])
        out["night_hg"] = fit(Jt + la[fog.hg_g])
        out["night_hg_att"] = fit(Jt * rho + la[fog.hg_g])
        out["night_hg_glow_blur"] = multiple_scattering_blur(fit(Jt + la[fog.hg_g] + glow), tau, f_px,
                                                             albedo=fog.albedo, g=fog.hg_g)
        out.update(_head_models("night", lights + emitter_lights(scene, scene.camera), Jt, la[fog.hg_g]))
    else:
        mu0 = max(float(scene.sun.direction[2]), 0.05)
        s = slab_transmittance(beta * LAYER_TOP_M, fog.albedo, fog.hg_g, mu0=mu0)
        out["dense_dim"] = fit(s * Jt)
        out["dense_dim_blur"] = multiple_scattering_blur(out["dense_dim"], tau, f_px,
                                                         albedo=fog.albedo, g=fog.hg_g)
        # the night model's terms by day: the lamps are off, their heads (emitters) still glow
        out.update(_head_models("day", emitter_lights(scene, scene.camera), s * Jt, 0.0))
    return out


# -- metrics ---------------------------------------------------------------------------------

def scores(model: np.ndarray, truth: np.ndarray, se2: np.ndarray, exposure: float) -> dict:
    from skimage.metrics import structural_similarity

    from fogsim.render import tonemap

    peak = float(np.percentile(truth @ LUMA, 99.5))
    mse = float(np.mean((model - truth) ** 2 - se2))
    rmse = math.sqrt(max(mse, 1e-30))
    # 4x4 block means: the truth's noise drops 4x, edges and glows survive
    h4, w4 = truth.shape[0] // 4 * 4, truth.shape[1] // 4 * 4
    blk = lambda a: a[:h4, :w4].reshape(h4 // 4, 4, w4 // 4, 4, 3).mean(axis=(1, 3))
    rel = np.abs(blk(model) - blk(truth)).mean(axis=2) / np.maximum(blk(truth).mean(axis=2), 1e-6)
    ssim = structural_similarity(tonemap(truth, exposure=exposure), tonemap(model, exposure=exposure),
                                 channel_axis=2, data_range=255)
    # mu-law PSNR (Kalantari & Ramamoorthi 2017): T(H) = log(1 + mu H) / log(1 + mu) of the
    # radiance over the same peak, mu = 5000; robust to the few pixels (lamp heads seen directly,
    # glare) that dominate a linear MSE. Noise-corrected by the delta method: var T(X) ~ T'(X)^2 se^2
    mu = 5000.0
    tm = lambda x: np.log1p(mu * np.maximum(x, 0.0) / peak) / math.log1p(mu)
    dt = mu / (peak * math.log1p(mu)) / (1.0 + mu * np.maximum(truth, 0.0) / peak)
    mse_mu = float(np.mean((tm(model) - tm(truth)) ** 2 - dt ** 2 * se2))
    hdr, floor = 20 * math.log10(peak / rmse), noise_floor_db(truth, se2)
    return {"hdr_psnr_db": round(hdr, 2), "hdr_floor_db": round(floor, 2),
            "hdr_psnr_db_capped": round(min(hdr, floor), 2),
            "mu_psnr_db": round(-10 * math.log10(max(mse_mu, 1e-12)), 2),
            "block_rel_err": round(float(np.median(rel)), 4), "ssim": round(float(ssim), 3)}


def noise_floor_db(truth: np.ndarray, se2: np.ndarray) -> float:
    """HDR PSNR at which the noise-corrected MSE of a perfect model equals twice its standard error:
    per value, (m - X)^2 - se^2 has variance ~ 2 se^4 for Gaussian noise and m = E[X], so the MSE
    estimate's standard error is sqrt(sum 2 se^4) / N; above this PSNR the truth cannot tell a
    model from itself."""
    peak = float(np.percentile(truth @ LUMA, 99.5))
    sd = math.sqrt(float(np.sum(2.0 * se2 ** 2))) / se2.size
    return 20 * math.log10(peak / math.sqrt(2.0 * sd))


def gains(rows: list[dict], lighting: str, base: str = "asm_fitted") -> dict:
    """Per model, the gain over ``base`` in every cell of ``lighting``: HDR PSNR raw and with both
    PSNRs capped at the view's noise floor, and mu-PSNR: mean, min, max, cells won, cells >= 3 dB."""
    sel = [r for r in rows if r["lighting"] == lighting]
    out: dict = {}
    for m in sel[0]["models"]:
        if m == base:
            continue
        res = {}
        for q, cap in (("hdr_psnr_db", False), ("hdr_psnr_db_capped", True), ("mu_psnr_db", False)):
            key = "hdr_psnr_db" if q.startswith("hdr") else q
            d = []
            for r in sel:
                a, b = r["models"][m][key], r["models"][base][key]
                if cap:
                    f = r["models"][m]["hdr_floor_db"]
                    a, b = min(a, f), min(b, f)
                d.append(a - b)
            d = np.asarray(d)
            res[q] = {"mean": round(float(d.mean()), 2), "min": round(float(d.min()), 2),
                      "max": round(float(d.max()), 2), "won": int((d > 0).sum()),
                      "ge3": int((d >= 3).sum()), "cells": len(d), "per_cell": [round(float(x), 2) for x in d]}
        out[m] = res
    return out


def exposure_of(clear: np.ndarray) -> float:
    try:
        from fogsim.render.exposure import auto_exposure

        return float(auto_exposure(clear))
    except ImportError:
        y = clear @ LUMA
        return 0.18 / float(np.exp(np.mean(np.log(np.maximum(y, 1e-6)))))


# -- renders ---------------------------------------------------------------------------------

def render_views(args) -> list[dict]:
    """Every (scene, lighting, MOR) view: clear and foggy radiance, distance, standard error;
    cached in ``args.cache`` (one npz per view, keyed by the render settings, written atomically;
    an unreadable entry is rendered again). Each entry records the Mitsuba variant that rendered
    it (``variant``); views that mix variants warn (:func:`warn_mixed_variants`)."""
    from fogsim.physics.fog import Fog
    from fogsim.render import HomogeneousFog, render_view
    from fogsim.scene import default_intrinsics, generate_street_scene

    w, h = args.size
    k = default_intrinsics(w, h)
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    views, variants = [], set()
    for si in range(args.scenes):
        scene = generate_street_scene(si)
        cam_xy = scene.camera.position_m[:2]
        for light in args.lighting:
            ck = cache / f"clear_s{si}_{light}_{w}x{h}_spp{args.spp}.npz"
            z = read_entry(ck, ("radiance", "distance_m"))
            if z is not None:
                J, D, clear_variant = z["radiance"], z["distance_m"], z["variant"]
            else:
                r = render_view(scene, k, width=w, height=h, spp=args.spp, lighting=light, seed=si)
                J, D, clear_variant = r.radiance_linear.astype(np.float64), r.distance_m, r.variant
                write_entry(ck, radiance=J, distance_m=D, variant=np.array(r.variant))
            variants.add(clear_variant)
            for mor in args.mor:
                fk = cache / f"fog_s{si}_{light}_mor{mor:g}_{w}x{h}_spp{args.spp}.npz"
                t0 = time.perf_counter()
                z = read_entry(fk, ("radiance", "standard_error", "seconds"))
                if z is not None:
                    I, se = z["radiance"], z["standard_error"]
                    secs, variant = float(z["seconds"]), z["variant"]
                else:
                    medium = HomogeneousFog(Fog.from_mor(mor), center_xy_m=cam_xy)
                    r = render_view(scene, k, width=w, height=h, spp=args.spp, lighting=light,
                                    seed=si + 7919, medium=medium)
                    I = r.radiance_linear.astype(np.float64)
                    se = np.asarray(r.standard_error, np.float64)
                    secs, variant = time.perf_counter() - t0, r.variant
                    write_entry(fk, radiance=I, standard_error=se, seconds=secs, variant=np.array(variant))
                variants.add(variant)
                views.append({"scene": si, "lighting": light, "mor_m": mor, "clear": J, "truth": I,
                              "se": se, "distance_m": D, "render_s": secs, "scene_obj": scene,
                              "intrinsics": k, "variants": sorted({v or "unrecorded"
                                                                   for v in (clear_variant, variant)})})
                print(f"view scene {si} {light} MOR {mor:g}: {secs:.1f} s", flush=True)
    warn_mixed_variants(variants, cache)
    return views


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--out", default="docs/figures", help="figures and the results table")
    ap.add_argument("--cache", default="/tmp/fogsim_koschmieder_cache",
                    help="render cache (resumable: entries are written atomically, an unreadable one is "
                    "rendered again; delete it to render everything again)")
    ap.add_argument("--scenes", type=int, default=6, help="procedural streets")
    ap.add_argument("--size", type=lambda s: tuple(int(v) for v in s.lower().split("x")), default="96x48",
                    help="WIDTHxHEIGHT")
    ap.add_argument("--spp", type=int, default=1024, help="path-tracer samples per pixel")
    ap.add_argument("--mor", type=float, nargs="+", default=[300.0, 100.0, 50.0], help="fog MORs (m)")
    ap.add_argument("--lighting", nargs="+", default=["day", "night"], choices=("day", "night"),
                    help="lightings to render")
    args = ap.parse_args(argv)

    from fogsim.io.images import write_image
    from fogsim.render import tonemap

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    views = render_views(args)
    rows, figs, columns = [], {}, {}
    for v in views:
        ex = exposure_of(v["clear"])  # what a user's pipeline sees: the clear frame's exposure
        ex_show = exposure_of(v["truth"])  # displays and SSIM: the foggy truth's own exposure
        preds = model_outputs(v, ex)
        se2 = v["se"] ** 2
        row = {"scene": v["scene"], "lighting": v["lighting"], "mor_m": v["mor_m"],
               "render_s": round(v["render_s"], 1),
               "truth_noise_rel": round(float(np.sqrt(se2.mean()) / v["truth"].mean()), 4),
               "mean_radiance": {"clear": round(float(v["clear"].mean()), 5),
                                 "truth": round(float(v["truth"].mean()), 5)},
               "models": {m: scores(p, v["truth"], se2, ex_show) for m, p in preds.items()}}
        rows.append(row)
        print(json.dumps({k: row[k] for k in ("scene", "lighting", "mor_m", "truth_noise_rel")}
                         | {m: s["hdr_psnr_db"] for m, s in row["models"].items()}), flush=True)
        if v["scene"] == 0:
            tiles = [tonemap(v["clear"], exposure=ex), tonemap(v["truth"], exposure=ex_show)]
            tiles += [tonemap(preds[m], exposure=ex_show) for m in preds]
            figs.setdefault(v["lighting"], []).append(np.concatenate(tiles, axis=1))
            columns[v["lighting"]] = ["clear", "path-traced truth", *preds]
    for light, strips in figs.items():
        write_image(out / f"koschmieder_{light}.png", np.concatenate(strips, axis=0))
    summary: dict = {}
    for light in args.lighting:
        for mor in args.mor:
            sel = [r for r in rows if r["lighting"] == light and r["mor_m"] == mor]
            models = sel[0]["models"].keys()
            summary[f"{light}_mor{mor:g}"] = {
                "truth_noise_rel": round(float(np.mean([r["truth_noise_rel"] for r in sel])), 4),
                "mean_radiance_clear_truth": [round(float(np.mean([r["mean_radiance"][q] for r in sel])), 5)
                                              for q in ("clear", "truth")],
                "hdr_floor_db": round(float(np.mean([r["models"]["asm_fitted"]["hdr_floor_db"] for r in sel])), 2),
                **{m: {q: round(float(np.mean([r["models"][m][q] for r in sel])), 3)
                       for q in ("hdr_psnr_db", "hdr_psnr_db_capped", "mu_psnr_db", "block_rel_err", "ssim")}
                   for m in models}}
    res = {"size": list(args.size), "spp": args.spp, "scenes": args.scenes, "mors": args.mor,
           "seconds": round(time.perf_counter() - t_start, 1), "summary": summary,
           "gains": {light: gains(rows, light) for light in args.lighting}, "rows": rows,
           "figure_columns": columns,
           "mitsuba_variants": sorted({x for v in views for x in v["variants"]})}
    from fogsim.io.atomic import atomic_write_text

    atomic_write_text(out / "koschmieder_study.json", json.dumps(res, indent=1))
    print(json.dumps(summary, indent=1))
    for light, gm in res["gains"].items():
        for m, gq in gm.items():
            print(f"{light} {m:20s} " + "  ".join(f"{q} {x['mean']:+.2f} ({x['min']:+.2f}..{x['max']:+.2f}) "
                                                  f"won {x['won']}/{x['cells']} >=3dB {x['ge3']}"
                                                  for q, x in gq.items()))


if __name__ == "__main__":
    main()
