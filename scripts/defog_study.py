"""Evidence for ``fogsim defog`` (docs/defog.md): fitted density and airlight, dehazed PSNR.

Sequences of a procedural street (3 views 6 m apart along the street, 256 x 128) in
(a) fogsim's own fog (ray-cast clear views, I = J t + A (1 - t), Gaussian noise of 0.3 % of the
airlight), homogeneous MOR 40 / 100 / 300 m and exponential height fog (ground MOR 60 m, scale
height 8 m), 4 streets; the single-image route (one view, no clear image) beside it;
(b) path-traced fog (Mitsuba volpath, --pt-size 192x96, --spp, homogeneous fog of --pt-mor,
default MOR 100 m, HG g = 0.87, day), 2 streets, where the constant-airlight model is only an
approximation: the fits with and without the sky, the constant and the directional airlight, on
the views as rendered and on their same-surface 3 x 3 means (``denoise_px=1``).

Run: python scripts/defog_study.py [--quick] [--spp 4096] [--pt-size 192x96] [--pt-mor 100 ...] [--pt-views 5]
[--pt-seeds 4] [--cache /tmp/fogsim_defog_cache] [--out docs/figures/defog]
Prints markdown tables; --out writes a picture (foggy / dehazed / truth). The path-traced views are
cached in ``--cache`` (written atomically; an unreadable entry is rendered again, with a warning;
each entry records the Mitsuba variant that rendered it, and a run that mixes variants warns).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from fogsim.render.cache import read_entry, warn_mixed_variants, write_entry

A_TRUE = np.array([0.80, 0.83, 0.88])
#: the path-traced views (render once, reuse): the default of ``--cache``
CACHE = Path("/tmp/fogsim_defog_cache")


def _psnr_srgb(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    from fogsim.physics.color import linear_to_srgb

    x = linear_to_srgb(np.clip(np.nan_to_num(a), 0, 1))[mask]
    y = linear_to_srgb(np.clip(b, 0, 1))[mask]
    mse = float(np.mean((x - y) ** 2))
    return 10 * math.log10(1.0 / max(mse, 1e-12))


def _poses(scene, n=3, step=6.0):
    base = scene.camera
    return [dataclasses.replace(base, position_m=(base.position_m[0] + step * k, *base.position_m[1:]))
            for k in range(n)]


def raycast_rows(streets, size, noise, seed=0):
    from fogsim.estimate.disentangle import View, defog, fit_medium, view_transmittance
    from fogsim.physics.fog import Fog
    from fogsim.physics.heterogeneous import ExponentialHeightFog
    from fogsim.scene import generate_street_scene, render_camera

    rows = []
    g = np.random.default_rng(seed)
    cases = [("homogeneous", Fog.from_mor(m)) for m in (40.0, 100.0, 300.0)]
    cases.append(("height", ExponentialHeightFog(Fog.from_mor(60.0), scale_height_m=8.0)))
    for si in streets:
        scene = generate_street_scene(si)
        clear = [render_camera(scene, pose=p, width=size[0], height=size[1], exposure=1.0) for p in _poses(scene)]
        s = 0.18 / float(np.exp(np.mean(np.log(clear[0].rgb_linear.mean(-1) + 1e-4))))
        for kind, med in cases:
            views = []
            for r in clear:
                lin = r.rgb_linear * s
                t = view_transmittance(View(lin, r.distance_m, r.intrinsics, r.pose), med)[..., None]
                img = lin * t + A_TRUE * (1 - t) + g.normal(0, noise * A_TRUE.mean(), lin.shape)
                views.append(View(np.maximum(img, 0), r.distance_m, r.intrinsics, r.pose))
            beta_true = med.sigma_t_per_m if kind == "homogeneous" else med.sigma_t_ground_per_m
            t0 = time.perf_counter()
            fit = fit_medium(views, medium=kind)
            secs = time.perf_counter() - t0
            res = defog(views[1], fit)
            truth = clear[1].rgb_linear * s
            m = res.valid
            row = {"street": si, "case": kind if kind == "height" else f"MOR {med.mor_m:.0f}",
                   "route": "multi-view", "beta_err_pct": 100 * (fit.beta_per_m / beta_true - 1),
                   "airlight_err": float(np.max(np.abs(np.asarray(fit.airlight_rgb) - A_TRUE))),
                   "H_err_pct": (100 * (fit.scale_height_m / 8.0 - 1)) if kind == "height" else None,
                   "psnr_dehazed": _psnr_srgb(res.clear_linear, truth, m),
                   "psnr_foggy": _psnr_srgb(np.asarray(views[1].image), truth, m),
                   "valid": float(m.mean()), "seconds": secs}
            rows.append(row)
            if kind == "homogeneous":  # one image, no clear image: fogsim estimate's prior
                f1 = fit_medium(views[1:2])
                r1 = defog(views[1], f1)
                rows.append({**row, "route": "single image", "beta_err_pct": 100 * (f1.beta_per_m / beta_true - 1),
                             "airlight_err": float(np.max(np.abs(np.asarray(f1.airlight_rgb) - A_TRUE))),
                             "psnr_dehazed": _psnr_srgb(r1.clear_linear, truth, r1.valid & m),
                             "valid": float(r1.valid.mean()), "seconds": float("nan")})
    return rows


def _view_indices(n_views):
    """Pose indices k (offset 6 k m from the street's camera) of an n-view path-traced sequence:
    0, 1, 2 (the cached three views, the middle one defogged), then -1, 3, -2, 4, ... around them."""
    ks = [0, 1, 2]
    j = 1
    while len(ks) < n_views:
        ks.append(-j) if len(ks) % 2 else ks.append(2 + j)
        if len(ks) % 2:
            j += 1
    return sorted(ks[:n_views])


def path_traced_rows(streets, spp, size=(192, 96), mor=100.0, n_views=3, cache=CACHE):
    from fogsim.estimate.disentangle import View, defog, fit_medium
    from fogsim.physics.fog import Fog
    from fogsim.render import render_view
    from fogsim.render.media import HomogeneousFog
    from fogsim.scene import default_intrinsics, generate_street_scene

    cache = Path(cache)
    rows, pics, variants = [], [], set()
    fog = Fog.from_mor(mor)
    tag = "" if mor == 100.0 else f"_mor{mor:g}"  # MOR 100 m: the original cache names
    for si in streets:
        scene = generate_street_scene(si)
        k = default_intrinsics(*size)
        base = scene.camera
        ks = _view_indices(n_views)
        poses = [dataclasses.replace(base, position_m=(base.position_m[0] + 6.0 * j, *base.position_m[1:]))
                 for j in ks]
        mid = ks.index(1)                  # the view that is defogged (the fog is centred on it)
        med = HomogeneousFog(fog, center_xy_m=tuple(poses[mid].position_m[:2]))
        clear, foggy, dist = [], [], []
        for j, p in zip(ks, poses):
            key = cache / f"s{si}{tag}_v{j}_{size[0]}x{size[1]}_spp{spp}.npz"
            # seeds: si * 10 + j (+5 foggy) for the first three views, 1000 + ... for the others
            seed = si * 10 + j if 0 <= j <= 2 else 1000 + si * 10 + (j + 2)
            z = read_entry(key, ("clear", "foggy", "distance_m"))
            if z is not None:  # renders are deterministic for their seeds (per variant): cached
                c_rad, f_rad, d = z["clear"], z["foggy"], z["distance_m"]
                variants.add(z["variant"])
            else:
                c = render_view(scene, k, p, width=size[0], height=size[1], spp=spp, seed=seed)
                f = render_view(scene, k, p, width=size[0], height=size[1], spp=spp, seed=seed + 5,
                                medium=med)
                c_rad, f_rad, d = c.radiance_linear, f.radiance_linear, c.distance_m
                write_entry(key, clear=c_rad, foggy=f_rad, distance_m=d, variant=np.array(f.variant))
                variants.add(f.variant)
            clear.append(c_rad)
            foggy.append(f_rad)
            dist.append(d)
        s = 0.18 / float(np.exp(np.mean(np.log(clear[ks.index(0)].mean(-1) + 1e-4))))
        views = [View(f * s, d, k, p) for f, d, p in zip(foggy, dist, poses)]
        truth = clear[mid] * s
        variants = [("constant", None, None, 0), ("constant", None, False, 0), ("constant", 0.87, None, 0),
                    ("directional", None, True, 0), ("directional", None, None, 0),
                    ("directional", None, None, 1), ("directional", None, None, 2),
                    ("directional", 0.87, None, 1), ("constant", None, False, 1)]
        for model, g, sky, dn in variants:
            fit = fit_medium(views, n_points=6000, colour_tolerance=None,  # Monte Carlo noise
                             airlight_model=model, phase_g=g, use_sky=sky, denoise_px=dn)
            res = defog(views[mid], fit)
            if (model, g, sky, dn) == ("directional", None, None, 1):
                shown = res  # the picture: the directional fit without the sky, denoised
            m = res.valid
            route = (f"multi-view, {model} airlight, sky {'on' if fit.info['use_sky'] else 'off'}"
                     + ("" if g is None else f", wide-angle g {g}") + (f", denoise {dn} px" if dn else ""))
            rows.append({"street": si, "case": f"MOR {mor:g} path-traced, {n_views} views", "route": route,
                         "beta_err_pct": 100 * (fit.beta_per_m / fog.sigma_t_per_m - 1),
                         "airlight_err": float("nan"), "H_err_pct": None,
                         "psnr_dehazed": _psnr_srgb(res.clear_linear, truth, m),
                         "psnr_foggy": _psnr_srgb(np.asarray(views[mid].image), truth, m),
                         "valid": float(m.mean()), "seconds": float("nan"),
                         "airlight_fit": list(fit.airlight_rgb)})
        pics.append((np.asarray(views[mid].image), shown.clear_linear, truth))
    warn_mixed_variants(variants, cache)
    return rows, pics


#: seed offsets of the independent foggy renders of ``--pt-seeds`` (the first: the cached views)
SEED_OFFSETS = (0, 7919, 15401, 27103, 39113, 51421)
#: the fits compared across seeds: (airlight model, denoise_px); the sky is off (the default)
SEED_VARIANTS = (("directional", 1), ("directional", 2), ("directional", 0), ("constant", 1))


def seed_rows(streets, spp, size=(192, 96), n_seeds=2, cache=CACHE):
    """The multi-view fit on ``n_seeds`` independent renders of the same foggy views (MOR 100 m, 3
    views) and on their mean (``n_seeds`` x ``spp`` samples): the spread between seeds is the
    estimate's Monte Carlo error, the pooled mean its convergence in spp."""
    from fogsim.estimate.disentangle import View, fit_medium
    from fogsim.physics.fog import Fog
    from fogsim.render import render_view
    from fogsim.render.media import HomogeneousFog
    from fogsim.scene import default_intrinsics, generate_street_scene

    if not 2 <= n_seeds <= len(SEED_OFFSETS):
        raise SystemExit(f"--pt-seeds {n_seeds}: expected 2 .. {len(SEED_OFFSETS)}")
    cache = Path(cache)
    path_traced_rows(streets, spp, size, 100.0, 3, cache)  # renders (or reads) the clear views and seed 0
    fog = Fog.from_mor(100.0)
    rows, variants = [], set()
    for si in streets:
        scene = generate_street_scene(si)
        k = default_intrinsics(*size)
        base = scene.camera
        poses = [dataclasses.replace(base, position_m=(base.position_m[0] + 6.0 * j, *base.position_m[1:]))
                 for j in (0, 1, 2)]
        med = HomogeneousFog(fog, center_xy_m=tuple(poses[1].position_m[:2]))
        first = [read_entry(cache / f"s{si}_v{j}_{size[0]}x{size[1]}_spp{spp}.npz",
                            ("clear", "foggy", "distance_m")) for j in (0, 1, 2)]
        variants.update(z["variant"] for z in first)
        renders = [[z["foggy"] for z in first]]
        for n in range(1, n_seeds):
            views = []
            for j, p in zip((0, 1, 2), poses):
                key = cache / f"s{si}_v{j}_{size[0]}x{size[1]}_spp{spp}_seed{n}.npz"
                z = read_entry(key, ("foggy",))
                if z is None:
                    f = render_view(scene, k, p, width=size[0], height=size[1], spp=spp,
                                    seed=si * 10 + j + 5 + SEED_OFFSETS[n], medium=med)
                    z = {"foggy": f.radiance_linear, "variant": f.variant}
                    write_entry(key, foggy=f.radiance_linear, variant=np.array(f.variant))
                variants.add(z["variant"])
                views.append(z["foggy"])
            renders.append(views)
        s = 0.18 / float(np.exp(np.mean(np.log(first[0]["clear"].mean(-1) + 1e-4))))
        sets = [(f"seed {n}", r) for n, r in enumerate(renders)]
        for a in range(0, n_seeds - 1 if n_seeds > 2 else 0, 2):  # pairs: 2 x spp
            sets.append((f"mean of seeds {a}, {a + 1} ({2 * spp} spp)",
                         [(renders[a][j] + renders[a + 1][j]) / 2 for j in range(3)]))
        sets.append((f"mean of {n_seeds} ({n_seeds * spp} spp)",
                     [np.mean([r[j] for r in renders], axis=0) for j in range(3)]))
        for name, imgs in sets:
            views = [View(f * s, z["distance_m"], k, p) for f, z, p in zip(imgs, first, poses)]
            row = {"street": si, "render": name}
            for model, dn in SEED_VARIANTS:
                first_variant = (model, dn) == SEED_VARIANTS[0]  # with its bootstrap interval
                fit = fit_medium(views, n_points=6000, colour_tolerance=None, airlight_model=model,
                                 denoise_px=dn, use_sky=False, ci="bootstrap" if first_variant else "none")
                row[(model, dn)] = 100 * (fit.beta_per_m / fog.sigma_t_per_m - 1)
                if first_variant:
                    row["ci"] = [100 * (b / fog.sigma_t_per_m - 1) for b in fit.info["beta_ci95"]]
            rows.append(row)
    warn_mixed_variants(variants, cache)
    return rows


def _seed_table(rows):
    names = [f"{m}, {'no mean' if dn == 0 else f'{2 * dn + 1} x {2 * dn + 1} mean'}" for m, dn in SEED_VARIANTS]
    head = f"| street | render | {names[0]} | its 95 % interval | " + " | ".join(names[1:]) + " |"
    out = [head, "|" + "---|" * (3 + len(SEED_VARIANTS))]
    for r in rows:
        out.append(f"| {r['street']} | {r['render']} | {r[SEED_VARIANTS[0]]:+.1f} % | "
                   f"{r['ci'][0]:+.1f} .. {r['ci'][1]:+.1f} % | " +
                   " | ".join(f"{r[v]:+.1f} %" for v in SEED_VARIANTS[1:]) + " |")
    return "\n".join(out)


def _table(rows):
    head = "| street | case | route | beta error | airlight error | H error | PSNR foggy | PSNR dehazed | valid |"
    out = [head, "|" + "---|" * 9]
    for r in rows:
        h = "" if r.get("H_err_pct") is None else f"{r['H_err_pct']:+.1f} %"
        a = "" if not math.isfinite(r["airlight_err"]) else f"{r['airlight_err']:.4f}"
        out.append(f"| {r['street']} | {r['case']} | {r['route']} | {r['beta_err_pct']:+.1f} % | {a} | {h} | "
                   f"{r['psnr_foggy']:.1f} dB | {r['psnr_dehazed']:.1f} dB | {100 * r['valid']:.0f} % |")
    return "\n".join(out)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one street, small images, no path tracing")
    ap.add_argument("--spp", type=int, default=1024, help="samples per pixel of the path-traced views")
    ap.add_argument("--pt-size", default="192x96", help="size of the path-traced views (WxH)")
    ap.add_argument("--pt-mor", type=float, action="append", default=None,
                    help="MOR (m) of the path-traced fog (repeatable; default 100)")
    ap.add_argument("--pt-views", type=int, default=3, help="views of each path-traced sequence, 6 m "
                    "apart (3: the cached ones; more add views before and after them)")
    ap.add_argument("--pt-seeds", type=int, default=1, help="independent renders of each foggy view "
                    "(MOR 100 m, 3 views; >= 2: the fit per render and on their mean, the estimate's "
                    "Monte Carlo spread and its convergence in spp)")
    ap.add_argument("--no-path-traced", action="store_true")
    ap.add_argument("--cache", type=Path, default=CACHE, help="render cache of the path-traced views "
                    f"(resumable; default {CACHE})")
    ap.add_argument("--out", type=Path, help="folder for a picture of the path-traced case")
    return ap


def main(argv=None) -> None:
    args = build_parser().parse_args(argv)
    streets = [0] if args.quick else [0, 1, 2, 3]
    size = (128, 64) if args.quick else (256, 128)
    t0 = time.perf_counter()
    rows = raycast_rows(streets, size, noise=0.003)
    print("## fogsim fog (ray-cast views, noise 0.3 % of the airlight)\n")
    print(_table(rows))
    mv = [r for r in rows if r["route"] == "multi-view"]
    print(f"\nmulti-view: |beta error| median {np.median([abs(r['beta_err_pct']) for r in mv]):.2f} %, "
          f"max {max(abs(r['beta_err_pct']) for r in mv):.2f} %; airlight error max "
          f"{max(r['airlight_err'] for r in mv):.4f}; fit {np.median([r['seconds'] for r in mv]):.1f} s median")
    if not (args.quick or args.no_path_traced):
        pt_size = tuple(int(v) for v in args.pt_size.lower().split("x"))
        prow, pics = [], []
        for mor in args.pt_mor or [100.0]:
            r, p = path_traced_rows([0, 1], args.spp, pt_size, mor, args.pt_views, args.cache)
            prow += r
            pics += p
        print(f"\n## path-traced fog (Mitsuba volpath, {pt_size[0]} x {pt_size[1]}, {args.spp} spp)\n")
        print(_table(prow))
        if args.pt_seeds > 1:
            print(f"\n## beta error per independent render (MOR 100 m, sky off, {args.spp} spp each)\n")
            print(_seed_table(seed_rows([0, 1], args.spp, pt_size, args.pt_seeds, args.cache)))
        for r in prow:
            print(f"street {r['street']}: fitted airlight {np.round(r['airlight_fit'], 3).tolist()}")
        if args.out:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            from fogsim.physics.color import linear_to_srgb

            args.out.mkdir(parents=True, exist_ok=True)
            fig, axes = plt.subplots(len(pics), 3, figsize=(9, 1.6 * len(pics)))
            for i, trip in enumerate(pics):
                for j, (im, name) in enumerate(zip(trip, ("path-traced fog", "defogged", "clear truth"))):
                    axes[i, j].imshow(linear_to_srgb(np.clip(np.nan_to_num(im), 0, 1)))
                    axes[i, j].set_axis_off()
                    axes[i, j].set_title(name, fontsize=8)
            fig.tight_layout()
            fig.savefig(args.out / "defog_path_traced.png", dpi=110)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
