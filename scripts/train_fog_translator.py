#!/usr/bin/env python
"""Train fogsim's learned fog translators (``fogsim.learn``) and score them on held-out frames.

Data (all fogsim's own, cached as npz in ``--cache``; the same seed gives the same data):

* **ray-cast pairs**: procedural streets ``generate_street_scene(1000 + i)`` seen from a jittered
  camera (x 0-25 m along the street, yaw +-7 deg, pitch +-1.7 deg), ``render_camera`` at
  ``--size`` (sRGB, ray distance); each time a view is drawn it is fogged anew with fogsim's
  physical mode (``fog_image(..., PHYSICAL)``: linear light, exact ray distance, airlight
  estimated from the clear image) at a MOR drawn log-uniformly in 30-1000 m;
* **path-traced pairs**: streets ``2000 + i`` (jittered cameras) path-traced with Mitsuba
  (``render_view``, day, ``--pt-spp`` samples, OIDN-denoised), clear and inside homogeneous fog
  at three MORs drawn log-uniformly in 30-1000 m per street; both tone-mapped with the clear
  frame's auto exposure (what a camera that keeps its exposure would record);
* **held-out** (never trained on): streets ``9000 + i`` from their default camera, path-traced at
  ``--eval-spp`` (two independent renders of each foggy view: their PSNR is the truth's noise
  floor) at MOR 300/100/50 m, and ray-cast pairs of streets ``9000 + i`` fogged by the physical
  mode at the same MORs.

Losses: L1 on the foggy sRGB image, plus for the structured translator a weak L1 (weight
``--w-distance``) on the log ray distance, whose truth every fogsim pair has (ray-cast and
path-traced alike; sky = the distance head's upper bound). ``--unpaired DIR`` adds, for a folder
of real clear images without fog, a PatchGAN discriminator (LSGAN) that compares their
translations with fogsim's foggy images at the same density, and (structured translator) a cycle
loss: the 8-bit output, inverted analytically (``defog_with``), must give the clear image back.

Usage (the shipped weights and docs/learned_fog.md; 1 CPU thread)::

    python scripts/train_fog_translator.py --model both --seed 0 --out src/fogsim/learn/weights \\
        --figures docs/figures/learned

``--quick`` runs a few steps on a tiny data set (tests). Seeded, a run that reaches ``--steps``
gives the same losses and weights on a rerun; ``--max-minutes`` (default: no limit) stops a model's
training early on the wall clock, so a stopped run depends on the machine's load: its record says
``"truncated": true`` and the script exits with status 3.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

EVAL_MORS = (300.0, 100.0, 50.0)
RAYCAST_SEED0, PT_SEED0, HELDOUT_SEED0 = 1000, 2000, 9000
#: Exit status of a run whose training stopped at ``--max-minutes`` before ``--steps``.
EXIT_TRUNCATED = 3


def _size(s: str) -> tuple[int, int]:
    w, h = (int(v) for v in s.lower().split("x"))
    if w % 8 or h % 8 or w < 8 or h < 8:
        raise argparse.ArgumentTypeError(f"--size {s}: expected WxH, multiples of 8")
    return w, h


# -- data ---------------------------------------------------------------------------------------

def read_entry(path: Path, names: tuple[str, ...]) -> dict | None:
    """The arrays ``names`` of one cache entry, or ``None`` (:func:`fogsim.render.cache.read_entry`)."""
    from fogsim.render.cache import read_entry as _read

    return _read(path, names, variant=False)


def write_entry(path: Path, **arrays) -> None:
    """Write one cache entry atomically (:func:`fogsim.render.cache.write_entry`)."""
    from fogsim.render.cache import write_entry as _write

    _write(path, **arrays)


def jittered_pose(scene, rng: np.random.Generator):
    from fogsim.scene import CameraPose

    x, y, z = scene.camera.position_m
    return CameraPose(position_m=(x + rng.uniform(0.0, 25.0), y, z), yaw_rad=rng.uniform(-0.12, 0.12),
                      pitch_rad=rng.uniform(-0.03, 0.03))


def raycast_views(seeds, size, cache: Path, *, jitter: bool, tag: str) -> list[dict]:
    """Clear sRGB and ray distance of each street (cached per street)."""
    from fogsim.scene import generate_street_scene, render_camera

    w, h = size
    out = []
    for s in seeds:
        f = cache / f"rc_{tag}_s{s}_{w}x{h}.npz"
        z = read_entry(f, ("clear", "distance_m"))
        if z is None:
            scene = generate_street_scene(int(s))
            pose = jittered_pose(scene, np.random.default_rng([int(s), 1])) if jitter else None
            v = render_camera(scene, pose=pose, width=w, height=h)
            z = {"clear": v.rgb_srgb, "distance_m": v.distance_m}
            write_entry(f, **z)
        out.append({"seed": int(s), "clear": z["clear"], "distance_m": z["distance_m"]})
    return out


def _pt(scene, pose, size, spp, seed, mor=None):
    from fogsim.physics.fog import Fog
    from fogsim.render import HomogeneousFog, render_view

    w, h = size
    cam = pose if pose is not None else scene.camera
    medium = None if mor is None else HomogeneousFog(Fog.from_mor(float(mor)), center_xy_m=cam.position_m[:2])
    r = render_view(scene, pose=pose, width=w, height=h, spp=spp, seed=seed, threads=1,
                    medium=medium, denoise=True)
    return np.asarray(r.radiance_denoised, np.float64), np.asarray(r.distance_m, np.float64)


def pt_views(seeds, size, spp, cache: Path, *, mors_of, jitter: bool, tag: str, repeats: int = 1,
             log=print) -> list[dict]:
    """Path-traced clear / foggy pairs (denoised), 8-bit under the clear frame's auto exposure."""
    from fogsim.render import auto_exposure, tonemap
    from fogsim.scene import generate_street_scene

    w, h = size
    out = []
    for s in seeds:
        mors = [float(m) for m in mors_of(s)]
        f = cache / (f"pt_{tag}_s{s}_{w}x{h}_spp{spp}_r{repeats}_" + "_".join(f"{m:.1f}" for m in mors) + ".npz")
        z = read_entry(f, ("clear", "distance_m", "foggy", "mors"))
        if z is None:
            t0 = time.perf_counter()
            scene = generate_street_scene(int(s))
            pose = jittered_pose(scene, np.random.default_rng([int(s), 1])) if jitter else None
            J, D = _pt(scene, pose, size, spp, int(s))
            ex = auto_exposure(J)
            foggy = np.stack([np.stack([tonemap(_pt(scene, pose, size, spp, int(s) + 7919 * (1 + k) + 31 * j, m)[0],
                                                exposure=ex) for k in range(repeats)])
                              for j, m in enumerate(mors)])  # (M, repeats, H, W, 3)
            z = {"clear": tonemap(J, exposure=ex), "distance_m": D, "foggy": foggy, "mors": np.array(mors)}
            write_entry(f, **z, exposure=ex)
            log(f"path-traced {tag} street {s}: {time.perf_counter() - t0:.0f} s")
        out.append({"seed": int(s), "clear": z["clear"], "distance_m": z["distance_m"],
                    "foggy": z["foggy"], "mors": z["mors"]})
    return out


def fog_physical(clear8: np.ndarray, distance_m: np.ndarray, mor_m: float, airlight=None) -> np.ndarray:
    """fogsim's physical mode with the true ray distance (airlight estimated unless given)."""
    from fogsim.image.pipeline import PHYSICAL, ImageGeometry, fog_image
    from fogsim.physics.fog import Fog

    kw = {} if airlight is None else {"airlight": np.asarray(airlight, np.float64)}
    return fog_image(clear8, ImageGeometry.from_distance(distance_m), Fog.from_mor(float(mor_m)),
                     PHYSICAL, **kw).foggy


def log_uniform_mor(rng: np.random.Generator, lo: float = 30.0, hi: float = 1000.0) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


class Sampler:
    """Training batches: ray-cast views fogged at a fresh MOR, or path-traced pairs."""

    def __init__(self, rc: list[dict], pt: list[dict], rng: np.random.Generator, pt_fraction: float):
        self.rc, self.pt, self.rng = rc, pt, rng
        self.pt_fraction = pt_fraction if pt else 0.0

    def sample(self, n: int):
        from fogsim.learn.translator import DISTANCE_BOUNDS_M
        from fogsim.physics.visibility import mor_to_extinction

        clear, foggy, dist, beta = [], [], [], []
        for _ in range(n):
            if self.rng.random() < self.pt_fraction:
                v = self.pt[self.rng.integers(len(self.pt))]
                j = int(self.rng.integers(len(v["mors"])))
                c, d, mor = v["clear"], v["distance_m"], float(v["mors"][j])
                f = v["foggy"][j, 0]
            else:
                v = self.rc[self.rng.integers(len(self.rc))]
                c, d, mor = v["clear"], v["distance_m"], log_uniform_mor(self.rng)
                f = fog_physical(c, d, mor)
            if self.rng.random() < 0.5:
                c, f, d = c[:, ::-1], f[:, ::-1], d[:, ::-1]
            clear.append(c)
            foggy.append(f)
            dist.append(np.clip(d, *DISTANCE_BOUNDS_M))  # sky (inf) -> the upper bound
            beta.append(mor_to_extinction(mor))
        return clear, foggy, dist, beta


def to_tensors(clear, foggy, dist, beta):
    import torch

    c = torch.from_numpy(np.stack(clear).transpose(0, 3, 1, 2).astype(np.float32) / 255.0)
    f = torch.from_numpy(np.stack(foggy).transpose(0, 3, 1, 2).astype(np.float32) / 255.0)
    d = torch.from_numpy(np.stack(dist)[:, None].astype(np.float32))
    return c, f, d, torch.tensor(beta, dtype=torch.float32)


def load_unpaired(folder: str, size) -> np.ndarray:
    import cv2

    from fogsim.errors import FogsimInputError
    from fogsim.io.images import read_rgb

    p = Path(folder)
    if not p.is_dir():
        raise FogsimInputError(f"--unpaired {folder}: not a folder")
    files = sorted(f for f in p.iterdir() if f.suffix.lower() in (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp"))
    if not files:
        raise FogsimInputError(f"--unpaired {folder}: no images (.png, .jpg, ...) in the folder")
    return np.stack([cv2.resize(read_rgb(f), size, interpolation=cv2.INTER_AREA) for f in files])


# -- training -----------------------------------------------------------------------------------

def train(kind: str, sampler: Sampler, args, log=print, unpaired: np.ndarray | None = None) -> tuple:
    import torch

    from fogsim.learn import _nets
    from fogsim.learn.translator import (
        beta_feature,
        build_translator,
        defog_with,
        parameter_count,
        run_model,
        run_structured,
    )
    from fogsim.physics.visibility import mor_to_extinction
    from fogsim.torch.functional import linear_to_srgb, srgb_to_linear

    torch.manual_seed(args.seed)
    model = build_translator(kind)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(args.steps, 1), eta_min=args.lr * 0.05)
    disc = d_opt = None
    if unpaired is not None:
        disc = _nets.PatchDiscriminator()
        d_opt = torch.optim.Adam(disc.parameters(), lr=args.lr, betas=(0.5, 0.999))
    urng = np.random.default_rng([args.seed, 7])
    losses, t0, steps_done = [], time.perf_counter(), 0
    for step in range(args.steps):
        if args.max_minutes and time.perf_counter() - t0 > 60.0 * args.max_minutes:
            log(f"warning: {kind}: --max-minutes {args.max_minutes:g} reached after {step} of {args.steps} "
                "steps; the weights are TRUNCATED (recorded as truncated; the run exits with status "
                f"{EXIT_TRUNCATED}) and depend on the machine's load, not only on the seed")
            break
        c, f, d, b = to_tensors(*sampler.sample(args.batch))
        extra = {}
        if kind == "structured":
            out = run_structured(model, c, b)
            pred = out.foggy_srgb
            extra["distance"] = (torch.log(out.distance_m) - torch.log(d)).abs().mean()
            loss = (pred - f).abs().mean() + args.w_distance * extra["distance"]
        else:
            pred = run_model(model, c, b)
            loss = (pred - f).abs().mean()
        extra["l1"] = (pred - f).abs().mean()
        if disc is not None:
            idx = urng.integers(len(unpaired), size=args.batch)
            uc = torch.from_numpy(unpaired[idx].transpose(0, 3, 1, 2).astype(np.float32) / 255.0)
            ub = torch.tensor([mor_to_extinction(log_uniform_mor(urng)) for _ in idx], dtype=torch.float32)
            if kind == "structured":
                uo = run_structured(model, uc, ub)
                ufog = uo.foggy_srgb
                q = ufog + (torch.round(ufog * 255.0) / 255.0 - ufog).detach()  # 8-bit, straight through
                back = linear_to_srgb(defog_with(uo, srgb_to_linear(q)))
                extra["cycle"] = (back - uc).abs().mean()
                loss = loss + args.w_cycle * extra["cycle"]
            else:
                ufog = run_model(model, uc, ub)
            # discriminator: fogsim's foggy images (real) vs translations of real clear images
            d_real = disc(f, beta_feature(b))
            d_fake = disc(ufog.detach(), beta_feature(ub))
            d_loss = ((d_real - 1.0) ** 2).mean() + (d_fake ** 2).mean()
            d_opt.zero_grad()
            d_loss.backward()
            d_opt.step()
            extra["adv"] = ((disc(ufog, beta_feature(ub)) - 1.0) ** 2).mean()
            extra["disc"] = d_loss.detach()
            loss = loss + args.w_adv * extra["adv"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        steps_done = step + 1
        losses.append(float(loss.detach()))
        if step % args.log_every == 0 or step == args.steps - 1:
            log(f"{kind} step {step:5d} loss {losses[-1]:.5f} " +
                " ".join(f"{k} {float(v.detach()):.4f}" for k, v in extra.items()) +
                f" ({time.perf_counter() - t0:.0f} s)")
    info = {"kind": kind, "parameters": parameter_count(model), "steps": steps_done,
            "steps_requested": args.steps, "truncated": steps_done < args.steps,
            "train_seconds": round(time.perf_counter() - t0, 1),
            "final_loss_mean_last50": round(float(np.mean(losses[-50:])), 5) if losses else None}
    return model, losses, info


# -- evaluation ---------------------------------------------------------------------------------

def _scores(pred: np.ndarray, truth: np.ndarray) -> dict:
    from fogsim.metrics.image import psnr, ssim

    return {"psnr_db": round(psnr(pred, truth), 3), "ssim": round(ssim(pred, truth), 4)}


def sky_airlight_srgb(truth8: np.ndarray, distance_m: np.ndarray) -> np.ndarray | None:
    """The path-traced foggy sky's mean (linear light), sRGB-encoded: the 'given' airlight."""
    from fogsim.physics.color import linear_to_srgb, srgb_to_linear

    sky = ~np.isfinite(distance_m)
    if sky.sum() < 3:
        return None
    return linear_to_srgb(srgb_to_linear(truth8[sky].astype(np.float64) / 255.0).mean(axis=0))


def _distance_err(pred_d: np.ndarray, true_d: np.ndarray) -> dict:
    from fogsim.learn.translator import DISTANCE_BOUNDS_M

    ground = np.isfinite(true_d)
    e = np.abs(np.log(pred_d[ground]) - np.log(np.clip(true_d[ground], *DISTANCE_BOUNDS_M)))
    sky_pred = pred_d[~ground]
    return {"median_abs_log_err": round(float(np.median(e)), 4),
            "sky_median_pred_m": round(float(np.median(sky_pred)), 1) if sky_pred.size else None}


def evaluate(models: dict, heldout_pt: list[dict], heldout_rc: list[dict], figures: Path | None,
             log=print) -> dict:
    """Scores of every model on the held-out frames; figures of the path-traced ones."""
    from fogsim.learn.translator import translate

    rows_pt, rows_rc, strips, fails = [], [], [], []
    for v in heldout_pt:
        for j, mor in enumerate(v["mors"]):
            truth, second = v["foggy"][j, 0], v["foggy"][j, -1]
            preds = {"identity_clear": v["clear"],
                     "physical_true_depth": fog_physical(v["clear"], v["distance_m"], mor)}
            sky = sky_airlight_srgb(truth, v["distance_m"])
            if sky is not None:
                preds["physical_true_depth_sky_airlight"] = fog_physical(v["clear"], v["distance_m"], mor, sky)
            tr = {}
            for name, m in models.items():
                tr[name] = translate(v["clear"], float(mor), model=m)
                preds[name] = tr[name].foggy
            row = {"scene": v["seed"], "mor_m": float(mor),
                   "models": {k: _scores(p, truth) for k, p in preds.items()}}
            if v["foggy"].shape[1] > 1:
                row["noise_floor"] = _scores(second, truth)
            if "structured" in tr:
                row["distance"] = _distance_err(tr["structured"].distance_m, v["distance_m"])
            rows_pt.append(row)
            log(json.dumps({"scene": v["seed"], "mor": float(mor)} |
                           {k: s["psnr_db"] for k, s in row["models"].items()}))
            tiles = [v["clear"], truth, preds["physical_true_depth"]] + [preds[k] for k in models]
            if "structured" in tr:
                tiles += [_distance_tile(tr["structured"].distance_m), _gray_tile(tr["structured"].transmittance),
                          _distance_tile(v["distance_m"])]
            strips.append((row, np.concatenate(tiles, axis=1)))
    for v in heldout_rc:
        for mor in EVAL_MORS:
            truth = fog_physical(v["clear"], v["distance_m"], mor)
            preds = {"identity_clear": v["clear"]}
            tr = {}
            for name, m in models.items():
                tr[name] = translate(v["clear"], mor, model=m)
                preds[name] = tr[name].foggy
            row = {"scene": v["seed"], "mor_m": mor, "models": {k: _scores(p, truth) for k, p in preds.items()}}
            if "structured" in tr:
                row["distance"] = _distance_err(tr["structured"].distance_m, v["distance_m"])
            rows_rc.append(row)
    res = {"path_traced": {"rows": rows_pt, "summary": _summary(rows_pt)},
           "ray_cast": {"rows": rows_rc, "summary": _summary(rows_rc)}}
    if figures is not None and strips:
        from fogsim.io.images import write_image

        figures.mkdir(parents=True, exist_ok=True)
        first = [s for r, s in strips if r["scene"] == strips[0][0]["scene"]]
        write_image(figures / "heldout_path_traced.png", np.concatenate(first, axis=0))
        if "structured" in models:  # the three worst structured views (PSNR gap to the physical model)
            gap = sorted(strips, key=lambda rs: rs[0]["models"]["structured"]["psnr_db"]
                         - rs[0]["models"]["physical_true_depth"]["psnr_db"])[:3]
            write_image(figures / "worst_path_traced.png", np.concatenate([s for _, s in gap], axis=0))
            fails = [{"scene": r["scene"], "mor_m": r["mor_m"],
                      "structured_psnr_db": r["models"]["structured"]["psnr_db"],
                      "physical_true_depth_psnr_db": r["models"]["physical_true_depth"]["psnr_db"]}
                     for r, _ in gap]
        cols = ["clear", "path-traced truth", "physical, true depth"] + list(models)
        if "structured" in models:
            cols += ["predicted distance", "predicted t", "true distance"]
        res["figure_columns"] = cols
        res["worst_structured"] = fails
    return res


def _summary(rows: list[dict]) -> dict:
    out: dict = {}
    if not rows:
        return out
    for mor in sorted({r["mor_m"] for r in rows}, reverse=True):
        sel = [r for r in rows if r["mor_m"] == mor]
        cell = {m: {q: round(float(np.mean([r["models"][m][q] for r in sel])), 3) for q in ("psnr_db", "ssim")}
                for m in sel[0]["models"]}
        if "noise_floor" in sel[0]:
            cell["noise_floor"] = {q: round(float(np.mean([r["noise_floor"][q] for r in sel])), 3)
                                   for q in ("psnr_db", "ssim")}
        if "distance" in sel[0]:
            cell["distance_median_abs_log_err"] = round(float(np.mean(
                [r["distance"]["median_abs_log_err"] for r in sel])), 4)
        cell["views"] = len(sel)
        out[f"mor{mor:g}"] = cell
    return out


def _distance_tile(d: np.ndarray) -> np.ndarray:
    import matplotlib

    x = np.clip((np.log(np.clip(np.nan_to_num(d, posinf=3000.0), 1.0, 3000.0))) / math.log(3000.0), 0, 1)
    return (matplotlib.colormaps["viridis"](x)[..., :3] * 255 + 0.5).astype(np.uint8)


def _gray_tile(t: np.ndarray) -> np.ndarray:
    g = (np.clip(t, 0, 1) * 255 + 0.5).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=2)


# -- main ---------------------------------------------------------------------------------------

#: What ``--quick`` sets: each value only where the option is not given explicitly.
QUICK = {"size": (32, 16), "raycast_scenes": 2, "pt_scenes": 0, "steps": 3, "batch": 2, "no_eval": True,
         "log_every": 1, "eval_pt_scenes": 0, "eval_rc_scenes": 0}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", choices=("structured", "baseline", "both"), default="both")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=_size, default=(96, 48), help="training / held-out size WxH (multiples of 8)")
    ap.add_argument("--raycast-scenes", type=int, default=240)
    ap.add_argument("--pt-scenes", type=int, default=8, help="path-traced training streets (3 MORs each)")
    ap.add_argument("--pt-spp", type=int, default=32)
    ap.add_argument("--pt-fraction", type=float, default=0.25, help="share of path-traced pairs in a batch")
    ap.add_argument("--eval-pt-scenes", type=int, default=4)
    ap.add_argument("--eval-rc-scenes", type=int, default=40)
    ap.add_argument("--eval-spp", type=int, default=128)
    ap.add_argument("--steps", type=int, default=1200)
    ap.add_argument("--max-minutes", type=float, default=0.0,
                    help="stop a model's training after this many minutes (default 0: no limit); a "
                    f"stopped run is recorded as truncated and exits with status {EXIT_TRUNCATED}")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--w-distance", type=float, default=0.05)
    ap.add_argument("--w-adv", type=float, default=0.05)
    ap.add_argument("--w-cycle", type=float, default=0.1)
    ap.add_argument("--unpaired", metavar="DIR", help="folder of real clear images (PatchGAN + cycle)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cache", default="/tmp/fogsim_learn_cache")
    ap.add_argument("--out", default=None, help="folder for the weights (.npz) and translator.json")
    ap.add_argument("--figures", default=None, help="folder for the held-out figures and JSON")
    ap.add_argument("--prepare-only", action="store_true", help="render and cache the data, then stop")
    ap.add_argument("--eval-only", action="store_true", help="score the weights in --out, no training")
    ap.add_argument("--no-eval", action="store_true")
    ap.add_argument("--log-every", type=int, default=50)
    ap.add_argument("--quick", action="store_true",
                    help="tiny run: 2 ray-cast streets at 32x16, no path tracing, 3 steps, batch 2, no "
                    "evaluation; an option given explicitly keeps its value")
    return ap


def exit_status(result: dict) -> int:
    """The script's exit status for a :func:`main` result: :data:`EXIT_TRUNCATED` when a model's
    training stopped at ``--max-minutes`` before ``--steps``, else 0."""
    return EXIT_TRUNCATED if any(i.get("truncated") for i in result.get("training", {}).values()) else 0


def main(argv=None, log=print) -> dict:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.max_minutes < 0:
        ap.error(f"--max-minutes {args.max_minutes:g}: expected >= 0 (0: no limit)")
    if args.eval_only and not args.out:
        ap.error("--eval-only: expected --out, the folder of the weights to score")
    if args.out:
        from fogsim.errors import FogsimInputError
        from fogsim.io.atomic import check_output_folder

        try:  # before any work: a file in the way would fail only after training
            check_output_folder(args.out, f"--out {args.out}")
        except FogsimInputError as exc:
            ap.error(str(exc))
    import torch

    torch.set_num_threads(args.threads)
    if args.quick:
        from fogsim.cli.common import apply_quick

        apply_quick(ap, argv, args, QUICK)
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    rc = raycast_views(range(RAYCAST_SEED0, RAYCAST_SEED0 + args.raycast_scenes), args.size, cache,
                       jitter=True, tag="train")
    pt = pt_views(range(PT_SEED0, PT_SEED0 + args.pt_scenes), args.size, args.pt_spp, cache, jitter=True,
                  tag="train", log=log,
                  mors_of=lambda s: [log_uniform_mor(np.random.default_rng([s, 2, k])) for k in range(3)])
    need_eval = not args.no_eval
    heldout_pt = heldout_rc = []
    if need_eval:
        heldout_pt = pt_views(range(HELDOUT_SEED0, HELDOUT_SEED0 + args.eval_pt_scenes), args.size, args.eval_spp,
                              cache, jitter=False, tag="heldout", repeats=2, log=log, mors_of=lambda s: EVAL_MORS)
        heldout_rc = raycast_views(range(HELDOUT_SEED0, HELDOUT_SEED0 + args.eval_rc_scenes), args.size, cache,
                                   jitter=False, tag="heldout")
    data_s = round(time.perf_counter() - t_start, 1)
    log(f"data: {len(rc)} ray-cast views, {len(pt)} path-traced streets, held-out {len(heldout_pt)} "
        f"path-traced / {len(heldout_rc)} ray-cast streets ({data_s} s)")
    if args.prepare_only:
        return {"data_seconds": data_s}
    unpaired = load_unpaired(args.unpaired, args.size) if args.unpaired else None
    kinds = ["structured", "baseline"] if args.model == "both" else [args.model]
    out = Path(args.out) if args.out else None
    models, infos, losses = {}, {}, {}
    from fogsim.learn.translator import load_translator, save_translator

    command = "python scripts/train_fog_translator.py " + " ".join(sys.argv[1:] if argv is None else argv)
    recipe = {"size": list(args.size), "raycast_scenes": [RAYCAST_SEED0, RAYCAST_SEED0 + args.raycast_scenes],
              "pt_scenes": [PT_SEED0, PT_SEED0 + args.pt_scenes], "pt_spp": args.pt_spp,
              "pt_fraction": args.pt_fraction, "mor_range_m": [30.0, 1000.0], "batch": args.batch,
              "lr": args.lr, "w_distance": args.w_distance, "unpaired": bool(args.unpaired),
              "threads": args.threads}
    for kind in kinds:
        if args.eval_only:
            models[kind] = load_translator(out / f"translator_{kind}.npz")
            continue
        # every model sees the same batches: one sampler per model, the same seed
        sampler = Sampler(rc, pt, np.random.default_rng([args.seed, 3]), args.pt_fraction)
        model, losses[kind], infos[kind] = train(kind, sampler, args, log, unpaired)
        model.eval()
        if out is not None:
            path = save_translator(model, out / f"translator_{kind}.npz",
                                   {"seed": args.seed, "work_width": args.size[0], **infos[kind]})
            models[kind] = load_translator(path)  # score what ships (float16 weights)
        else:
            models[kind] = model
    result: dict = {"command": command, "seed": args.seed, "data_recipe": recipe, "data_seconds": data_s,
                    "training": infos, "losses": {k: [round(x, 6) for x in v] for k, v in losses.items()}}
    if need_eval:
        with torch.no_grad():
            result["heldout"] = evaluate(models, heldout_pt, heldout_rc,
                                         Path(args.figures) if args.figures else None, log)
        log(json.dumps({k: result["heldout"][k]["summary"] for k in ("path_traced", "ray_cast")}, indent=1))
    if out is not None and not args.quick:
        from fogsim.io.atomic import atomic_write_text

        old = out / "translator.json"  # one record for both models: each run updates its own
        meta = json.loads(old.read_text()) if old.is_file() else {}
        meta["rebuild"] = ("python scripts/train_fog_translator.py --model both --seed 0 "
                           "--out src/fogsim/learn/weights --figures docs/figures/learned")
        for kind in infos:
            meta.setdefault("models", {})[kind] = {"command": command, "seed": args.seed,
                                                   "data_recipe": recipe, "training": infos[kind]}
        if args.eval_only:
            meta["command_eval"] = command
        if "heldout" in result:
            meta["heldout_summary"] = {k: result["heldout"][k]["summary"] for k in ("path_traced", "ray_cast")}
        atomic_write_text(out / "translator.json", json.dumps(meta, indent=1) + "\n")
    if args.figures and "heldout" in result:
        from fogsim.io.atomic import atomic_write_text

        atomic_write_text(Path(args.figures) / "learned_fog.json", json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    sys.exit(exit_status(main()))
