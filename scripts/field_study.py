#!/usr/bin/env python
"""Heterogeneous fog, 2.5-D model vs unbiased path-traced truth of the same 3-D field.

For procedural streets (day), every field type of :mod:`fogsim.physics.field_spec` that fits a
flat street (ground fog with a top, fBm banks, Worley patches, a visibility gradient) plus the
homogeneous control, at several reference densities, this script

1. path-traces the clear view and the view inside the field (Mitsuba 3 ``volpath``, unbounded
   paths with Russian roulette: unbiased; the field exported as a ``gridvolume``, the very grid
   the image plan integrates), at a high sample count, with its per-pixel standard error;
2. applies the 2.5-D model to the clear render with the rendered ray distance ``D``: per-pixel
   optical depth through the field up to the surface by fogsim's image plan
   (:func:`fogsim.image.fog_image`, the field's exact cell-by-cell integrator), then
   ``I = J t + A (1 - t)`` in linear HDR with one airlight ``A`` per channel fitted by least squares
   to the truth (the best any constant airlight can do);
3. applies what a user has without fields: homogeneous fog (a) of the field's mean extinction
   over the part of the box the view sees (the rays' mean extinction up to the surface, capped at
   300 m) and (b) of the best homogeneous extinction (1-D search, ``A`` fitted for each); and, to
   separate the fog's *shape* from its overall strength, the field model with the best scale of
   its optical depth (the same 1-D oracle search);
4. scores each against the truth: relative RMSE in linear HDR (with the truth's own Monte Carlo
   standard error as the floor: a model cannot be told apart from the truth below it) and PSNR /
   SSIM on the display image (the same exposure for all, from the clear frame); the linear error
   is also given against the *expected* truth, with the render's own variance subtracted.

Results: ``--out``/field_study.json, a figure per field type. Usage::

    python scripts/field_study.py --out docs/figures --scenes 3 --size 96x48 --spp 1024
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

#: Field specs that fit a flat street (the valley follows terrain the street does not have).
FIELDS = {
    "homogeneous": None,
    "ground": "ground:scale_height_m=6,top_m=25,extent_m=600",
    "banks": "banks:coverage=0.5,bank_size_m=40,extent_m=600,top_m=60",
    "patches": "patches:patch_size_m=30,coverage=0.35,extent_m=400",
    "gradient": "gradient:far_mor_m=1000,start_m=10,end_m=120,extent_m=600",
}


def fitted_airlight(clear: np.ndarray, foggy: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Least-squares A per channel: argmin_A sum (foggy - clear t - A (1 - t))^2."""
    w = (1.0 - t)[..., None]
    num = (w * (foggy - clear * t[..., None])).sum(axis=(0, 1))
    den = (w * w).sum(axis=(0, 1))
    return num / np.maximum(den, 1e-12)


def compose(clear: np.ndarray, t: np.ndarray, a: np.ndarray) -> np.ndarray:
    return clear * t[..., None] + a[None, None, :] * (1.0 - t[..., None])


def rel_rmse(model: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean((model - truth) ** 2)) / max(float(truth.mean()), 1e-12))


def fit_err(clear: np.ndarray, truth: np.ndarray, t: np.ndarray) -> float:
    """Relative RMSE of the 2-D model with transmittance ``t`` and its best airlight."""
    return rel_rmse(compose(clear, t, fitted_airlight(clear, truth, t)), truth)


def golden_min(f, lo: float, hi: float, iters: int = 40) -> float:
    """Golden-section search of a unimodal ``f`` on [lo, hi]."""
    g = (math.sqrt(5) - 1) / 2
    c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    fc, fd = f(c), f(d)
    for _ in range(iters):
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - g * (hi - lo)
            fc = f(c)
        else:
            lo, c, fc = c, d, fd
            d = lo + g * (hi - lo)
            fd = f(d)
    return (lo + hi) / 2


def rel_rmse_noise_corrected(model: np.ndarray, truth: np.ndarray, se2: np.ndarray) -> float:
    """Relative RMSE against the *expected* truth: the squared error to one Monte Carlo estimate
    exceeds the error to its mean by the estimate's variance, ``E[(m - X)^2] = (m - mu)^2 +
    se^2``, so subtracting the per-pixel squared standard error removes the render noise (an
    unbiased estimate of the model's own error; clipped at 0)."""
    mse = float(np.mean((model - truth) ** 2 - se2))
    return math.sqrt(max(mse, 0.0)) / max(float(truth.mean()), 1e-12)


def display_metrics(model8: np.ndarray, truth8: np.ndarray) -> dict:
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    return {"psnr_db": round(float(peak_signal_noise_ratio(truth8, model8, data_range=255)), 2),
            "ssim": round(float(structural_similarity(truth8, model8, channel_axis=2, data_range=255)), 3)}


def make_field(kind: str, fog, seed: int):
    from fogsim.physics.field import FogField
    from fogsim.physics.field_spec import field_from_spec

    if FIELDS[kind] is None:
        return FogField.constant(fog, (-600.0, -600.0, -1.0), (600.0, 600.0, 60.0), kind="homogeneous")
    return field_from_spec(FIELDS[kind], fog, seed=seed)


def transmittance_of(medium, clear8: np.ndarray, dist: np.ndarray, k, pose) -> np.ndarray:
    """Per-pixel transmittance to the surface through ``medium`` by fogsim's image plan."""
    from fogsim.image.pipeline import PHYSICAL, ImageGeometry, fog_image

    m = np.eye(4)
    m[:3, :3] = pose.rotation()
    m[:3, 3] = pose.position_m
    geo = ImageGeometry(distance_m=dist, intrinsics=k, camera_to_world=m)
    t = np.asarray(fog_image(clear8, geo, medium, PHYSICAL).transmittance, np.float64)
    return t if t.ndim == 2 else t[..., 1]


def exposure_of(clear: np.ndarray) -> float:
    """One display exposure for every image of a view, from the clear frame."""
    try:
        from fogsim.render.exposure import (
            auto_exposure,  # the scene's own exposure, if present
        )

        return float(auto_exposure(clear))
    except ImportError:
        y = clear @ np.array([0.2126, 0.7152, 0.0722])
        return 0.18 / float(np.exp(np.mean(np.log(np.maximum(y, 1e-6)))))


def run(args: argparse.Namespace) -> dict:
    from fogsim.physics.fog import Fog
    from fogsim.render import render_view, tonemap
    from fogsim.scene import default_intrinsics, generate_street_scene

    w, h = args.size
    k = default_intrinsics(w, h)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, figs = [], {}
    t_start = time.perf_counter()
    for s in range(args.scenes):
        scene = generate_street_scene(s)
        pose = scene.camera
        clear_r = render_view(scene, k, width=w, height=h, spp=args.spp, seed=1000 + s, lighting="day")
        clear = clear_r.radiance_linear.astype(np.float64)
        dist = clear_r.distance_m
        ex = exposure_of(clear)
        clear8 = tonemap(clear, exposure=ex)
        for kind in args.fields:
            for mor in args.mor:
                fog = Fog.from_mor(mor)
                field = make_field(kind, fog, seed=s)
                t0 = time.perf_counter()
                truth_r = render_view(scene, k, width=w, height=h, medium=field, spp=args.spp,
                                      seed=2000 + s, lighting="day")
                secs = time.perf_counter() - t0
                truth = truth_r.radiance_linear.astype(np.float64)
                se = getattr(truth_r, "standard_error", None)
                floor = (float(np.sqrt(np.mean(np.asarray(se, np.float64) ** 2)) / truth.mean())
                         if se is not None else None)
                truth8 = tonemap(truth, exposure=ex)
                # the 2.5-D model: optical depth through the field to the surface
                t_field = transmittance_of(field, clear8, dist, k, pose)
                a_field = fitted_airlight(clear, truth, t_field)
                m_field = compose(clear, t_field, a_field)
                # homogeneous (a): the rays' mean extinction (capped at 300 m of each ray)
                dcap = np.minimum(dist, 300.0)
                t_cap = transmittance_of(field, clear8, dcap, k, pose)
                beta_mean = float(np.mean(-np.log(np.maximum(t_cap, 1e-300)) / dcap))
                t_mean = np.exp(-beta_mean * dist)
                a_mean = fitted_airlight(clear, truth, t_mean)
                m_mean = compose(clear, t_mean, a_mean)
                # homogeneous (b): the best single extinction; field (b): the best scale of the
                # field's optical depth (both oracles: fitted to the truth, like the airlight)
                beta_best = math.exp(golden_min(lambda lb: fit_err(clear, truth, np.exp(-math.exp(lb) * dist)),
                                                math.log(1e-4), math.log(0.3)))
                t_best = np.exp(-beta_best * dist)
                m_best = compose(clear, t_best, fitted_airlight(clear, truth, t_best))
                tau_field = -np.log(np.maximum(t_field, 1e-300))
                scale = math.exp(golden_min(lambda ls: fit_err(clear, truth, np.exp(-math.exp(ls) * tau_field)),
                                            math.log(0.05), math.log(5.0)))
                t_fs = np.exp(-scale * tau_field)
                m_fs = compose(clear, t_fs, fitted_airlight(clear, truth, t_fs))
                row = {"scene": s, "field": kind, "mor_m": mor, "render_s": round(secs, 1),
                       "truth_noise_rel": None if floor is None else round(floor, 4),
                       "mean_truth": round(float(truth.mean()), 4),
                       "beta_ref_per_m": round(fog.sigma_t_per_m, 5),
                       "beta_mean_per_m": round(beta_mean, 5), "beta_best_per_m": round(beta_best, 5),
                       "field_scale_best": round(scale, 3)}
                se2 = None if se is None else np.asarray(se, np.float64) ** 2
                for name, m in (("model_field", m_field), ("field_best", m_fs), ("homog_mean", m_mean),
                                ("homog_best", m_best)):
                    row[name] = {"rel_rmse": round(rel_rmse(m, truth), 4),
                                 "rel_rmse_denoised": (None if se2 is None else
                                                       round(rel_rmse_noise_corrected(m, truth, se2), 4)),
                                 **display_metrics(tonemap(m, exposure=ex), truth8)}
                rows.append(row)
                print(json.dumps(row), flush=True)
                if s == 0:
                    figs.setdefault(kind, []).append(
                        (clear8, truth8, tonemap(m_field, exposure=ex), tonemap(m_mean, exposure=ex)))
    summary = summarise(rows, args)
    summary["seconds"] = round(time.perf_counter() - t_start, 1)
    (out / "field_study.json").write_text(json.dumps({"args": {**vars(args), "size": list(args.size)},
                                                      "rows": rows, "summary": summary}, indent=1))
    write_figures(figs, out)
    return summary


def summarise(rows: list[dict], args) -> dict:
    """Mean over scenes per (field, MOR)."""
    out: dict = {}
    for kind in args.fields:
        for mor in args.mor:
            sel = [r for r in rows if r["field"] == kind and r["mor_m"] == mor]
            if not sel:
                continue
            cell = {"truth_noise_rel": (None if sel[0]["truth_noise_rel"] is None else
                                        round(float(np.mean([r["truth_noise_rel"] for r in sel])), 4))}
            for m in ("model_field", "field_best", "homog_mean", "homog_best"):
                cell[m] = {q: (None if sel[0][m][q] is None else
                               round(float(np.mean([r[m][q] for r in sel])), 4 if "rmse" in q else 3))
                           for q in ("rel_rmse", "rel_rmse_denoised", "psnr_db", "ssim")}
            out[f"{kind}@{mor:g}"] = cell
    return out


def write_figures(figs: dict, out: Path) -> None:
    """Per field type: rows = densities; columns = clear, truth, 2.5-D field model, homogeneous
    of the mean extinction."""
    from fogsim.io.images import write_image

    for kind, rows in figs.items():
        grid = np.concatenate([np.concatenate(r, axis=1) for r in rows], axis=0)
        write_image(out / f"field_study_{kind}.png", grid)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="docs/figures")
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--size", type=lambda s: tuple(int(v) for v in s.lower().split("x")), default=(96, 48))
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--mor", type=float, nargs="+", default=[300.0, 120.0, 50.0])
    ap.add_argument("--fields", nargs="+", default=list(FIELDS), choices=list(FIELDS))
    args = ap.parse_args()
    print(json.dumps(run(args), indent=1))


if __name__ == "__main__":
    main()
