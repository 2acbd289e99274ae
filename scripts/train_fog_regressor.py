"""Train the CNN fog-density regressor (fogsim.estimate.cnn) on fogsim-generated fog; evaluate it
on held-out path-traced frames of unseen streets.

Recipe (seeded, nothing downloaded; ``docs/estimate_cnn.md``):

* **views**: procedural streets (:func:`fogsim.scene.generate_street_scene`, seeds 0 .. N-1) ray-cast
  by :func:`fogsim.scene.render_camera` at ``--size`` (256 x 128, auto exposure), from the default
  camera and ``--poses - 1`` jittered ones (forward 0-5 m, sideways +-0.6 m, height 1.2-2.0 m,
  yaw +-0.2 rad, pitch +-0.05 rad); a view is a night view (``lighting="night"``) with
  probability ``--night-fraction``;
* **physical fog** (``--data-source physical``): each view fogged ``--fogs`` times by
  :func:`fogsim.image.fog_image`, MOR log-uniform in ``--mor-range`` (20-1000 m): by day the
  ``PHYSICAL`` config (airlight estimated, or a grey 0.65-1.0 with a +-4 % tint), 1 in 4 the
  ``FOGGY_CITYSCAPES`` config; at night ``NIGHT`` with the scene's own lamps and headlights
  (:func:`fogsim.image.lights_from_scene`) and the night sky's colour as airlight. Then, as a
  camera would, half of the frames are re-exposed on the foggy image (auto exposure,
  :func:`fogsim.render.tonemap`), and all get an exposure gain log-uniform in 0.8-1.25;
* **path-traced fog**: ``--path-traced`` frames of other streets (seeds 500 ..) rendered inside
  homogeneous fog by :func:`fogsim.render.render_view` (Mitsuba 3 volumetric path tracer, HG
  g = 0.87, albedo 1, ``--spp`` samples, OIDN-denoised, auto exposure), MOR log-uniform, 1 in 6
  at night; each counted ``--pt-weight`` times per epoch; cached in ``--cache``;
* **overlay baseline** (``--data-source overlay``): the same clear views, each with
  albumentations ``RandomFog(fog_coef_range=(c, c), alpha_coef=0.08)``, its fog coefficient
  mapped monotonically onto the same log-uniform MOR labels,
  ``c = 0.1 + 0.9 (ln 1000 - ln MOR) / (ln 1000 - ln 20)`` (MOR 1000 m -> 0.1, 20 m -> 1.0),
  and the same exposure jitter; no path-traced frames;
* **training**: the network of :mod:`fogsim.estimate.cnn` on 128 x 64 inputs (``cv2.INTER_AREA``),
  Gaussian NLL of ln(MOR), AdamW (lr ``--lr``, weight decay 1e-4), cosine schedule, random
  left-right flips, ``--epochs`` epochs, ``torch.manual_seed(--seed)``, one thread
  (``--threads``), deterministic algorithms;
* **held out**: path-traced frames of streets 1000 .. 1000 + ``--eval-scenes`` - 1 at MOR 30, 70,
  150, 350, 1000 m by day, and of ``--eval-night-scenes`` streets at 30, 100, 300 m at
  night (rendered like the training frames, other seeds); the same day streets fogged by
  fogsim's physical mode (in-domain check). Metrics: median |MOR_est / MOR - 1|, the fraction
  within 25 %, Spearman's rank correlation of the estimate with the true MOR over all frames and
  per street (its density series), the 95 % interval's coverage; and the FADE density
  (:func:`fogsim.estimate.fade_density`, Spearman only) on the same frames.

Usage::

    python scripts/train_fog_regressor.py --out src/fogsim/estimate/weights/fog_regressor.npz
    python scripts/train_fog_regressor.py --data-source overlay --out /tmp/fog_regressor_overlay.npz
    python scripts/train_fog_regressor.py --table src/fogsim/estimate/weights/fog_regressor.json \\
        /tmp/fog_regressor_overlay.json
    python scripts/train_fog_regressor.py --quick --out /tmp/q.npz     # seconds: a smoke test
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO / "src") not in sys.path:
    sys.path.insert(0, str(REPO / "src"))

#: Held-out MORs of the day and night path-traced frames (m).
EVAL_MORS_DAY = (30.0, 70.0, 150.0, 350.0, 1000.0)
EVAL_MORS_NIGHT = (30.0, 100.0, 300.0)
EVAL_SEED0 = 1000
PT_SEED0 = 500
OVERLAY_COEF = (0.1, 1.0)


def parse_size(s: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in s.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: expected WxH, e.g. 256x128") from None
    return w, h


def log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def overlay_coef(mor_m: float, mor_range: tuple[float, float]) -> float:
    """RandomFog's fog_coef for a MOR label: linear in ln MOR, 0.1 at the top of the range, 1.0 at
    the bottom (monotone: denser fog, larger coefficient)."""
    lo, hi = mor_range
    u = (math.log(hi) - math.log(mor_m)) / (math.log(hi) - math.log(lo))
    return OVERLAY_COEF[0] + (OVERLAY_COEF[1] - OVERLAY_COEF[0]) * min(max(u, 0.0), 1.0)


# -- raster views and fog ---------------------------------------------------------------------

def jittered_pose(scene, rng: np.random.Generator):
    from fogsim.scene import CameraPose

    x, y, _ = scene.camera.position_m
    return CameraPose((x + rng.uniform(0.0, 5.0), y + rng.uniform(-0.6, 0.6), rng.uniform(1.2, 2.0)),
                      yaw_rad=rng.uniform(-0.2, 0.2), pitch_rad=rng.uniform(-0.05, 0.05))


def camera_exposure(img8: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Half the frames re-exposed on the foggy image itself (auto exposure, as a camera meters the
    scene it sees), then an exposure gain log-uniform in 0.8-1.25 (clip tone curve)."""
    from fogsim.physics.color import srgb_to_linear
    from fogsim.render import tonemap
    from fogsim.render.exposure import resolve_exposure

    lin = srgb_to_linear(img8.astype(np.float64) / 255.0)
    ex = resolve_exposure("auto", lin) if rng.random() < 0.5 else 1.0
    return tonemap(lin, exposure=ex * log_uniform(rng, 0.8, 1.25))


def physical_fog(v, scene, pose, night: bool, mor: float, rng: np.random.Generator) -> np.ndarray:
    """One view fogged by fogsim's image pipeline (see the module docstring)."""
    from fogsim import Fog
    from fogsim.image import (
        FOGGY_CITYSCAPES,
        NIGHT,
        PHYSICAL,
        ImageGeometry,
        fog_image,
        lights_from_scene,
    )

    geo = ImageGeometry.from_depth(v.z_depth_m, v.intrinsics)
    fog = Fog.from_mor(mor)
    if night:
        sky = ~np.isfinite(v.distance_m)
        a = (np.median(v.rgb_srgb[sky], axis=0) / 255.0 if sky.sum() > 20 else np.full(3, 0.05))
        a = np.clip(a * rng.uniform(0.8, 1.5), 0.01, 1.0)
        cfg = NIGHT.with_(airlight=tuple(float(c) for c in a))
        return fog_image(v.rgb_srgb, geo, fog, cfg, lights=lights_from_scene(scene, pose)).foggy
    r = rng.random()
    if r < 0.25:
        cfg = FOGGY_CITYSCAPES
    elif r < 0.6:
        g = rng.uniform(0.65, 1.0)
        cfg = PHYSICAL.with_(airlight=tuple(float(np.clip(g * (1 + rng.uniform(-0.04, 0.04)), 0, 1))
                                            for _ in range(3)))
    else:
        cfg = PHYSICAL
    return fog_image(v.rgb_srgb, geo, fog, cfg).foggy


def overlay_fog(img8: np.ndarray, mor: float, mor_range, seed: int) -> np.ndarray:
    import albumentations as A

    c = overlay_coef(mor, mor_range)
    aug = A.Compose([A.RandomFog(fog_coef_range=(c, c), alpha_coef=0.08, p=1.0)], seed=seed)
    return aug(image=img8)["image"]


def raster_dataset(args, rng_seed: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """The raster training set: (N, 64, 128, 3) uint8 network inputs and ln(MOR) labels."""
    from fogsim.scene import generate_street_scene, render_camera

    w, h = args.size
    xs, ys, counts = [], [], {"views": 0, "night_views": 0, "images": 0}
    for s in range(args.train_scenes):
        scene = generate_street_scene(s)
        for p in range(args.poses):
            rng = np.random.default_rng([rng_seed, s, p])
            pose = scene.camera if p == 0 else jittered_pose(scene, rng)
            night = bool(rng.random() < args.night_fraction)
            v = render_camera(scene, pose=pose, width=w, height=h, lighting="night" if night else "day")
            counts["views"] += 1
            counts["night_views"] += int(night)
            for k in range(args.fogs):
                mor = log_uniform(rng, *args.mor_range)
                if args.data_source == "overlay":
                    img = overlay_fog(v.rgb_srgb, mor, args.mor_range, int(rng.integers(2**31)))
                else:
                    img = physical_fog(v, scene, pose, night, mor, rng)
                img = camera_exposure(img, rng)
                xs.append(to_input8(img))
                ys.append(math.log(mor))
        if not args.quiet and (s + 1) % 16 == 0:
            print(f"  {s + 1}/{args.train_scenes} streets, {len(xs)} images", flush=True)
    counts["images"] = len(xs)
    return np.stack(xs), np.asarray(ys, np.float32), counts


def to_input8(img8: np.ndarray) -> np.ndarray:
    """An sRGB uint8 image resized to the network's input (as :func:`preprocess` does), kept uint8."""
    import cv2

    from fogsim.estimate.cnn import INPUT_SIZE

    if img8.shape[:2] == (INPUT_SIZE[1], INPUT_SIZE[0]):
        return img8
    return cv2.resize(img8, INPUT_SIZE, interpolation=cv2.INTER_AREA)


# -- path-traced frames ----------------------------------------------------------------------

def path_traced(scene_seed: int, mor: float, lighting: str, args) -> np.ndarray:
    """A foggy frame by the Mitsuba path tracer (OIDN-denoised, auto exposure), cached as uint8."""
    w, h = args.size
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    key = cache / f"pt_s{scene_seed}_{lighting}_mor{mor:.6g}_{w}x{h}_spp{args.spp}.npz"
    if key.is_file():
        with np.load(key) as z:
            return z["image"]
    from fogsim import Fog
    from fogsim.io.atomic import atomic_path
    from fogsim.render import HomogeneousFog, render_view, tonemap
    from fogsim.scene import default_intrinsics, generate_street_scene

    scene = generate_street_scene(scene_seed)
    medium = HomogeneousFog(Fog.from_mor(mor), center_xy_m=scene.camera.position_m[:2])
    t0 = time.perf_counter()
    r = render_view(scene, default_intrinsics(w, h), width=w, height=h, spp=args.spp, lighting=lighting,
                    seed=scene_seed + 7919, medium=medium, denoise=True, threads=args.render_threads)
    img = tonemap(np.asarray(r.radiance_denoised, np.float64), exposure="auto")
    with atomic_path(key) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, image=img, mor_m=mor, seconds=time.perf_counter() - t0)
    print(f"  rendered street {scene_seed} {lighting} MOR {mor:g} m: {time.perf_counter() - t0:.1f} s",
          flush=True)
    return img


def path_traced_training(args, rng_seed: int) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for i in range(args.path_traced):
        rng = np.random.default_rng([rng_seed, 77, i])
        mor = round(log_uniform(rng, *args.mor_range), 2)
        light = "night" if i % 6 == 5 else "day"
        xs.append(to_input8(path_traced(PT_SEED0 + i, mor, light, args)))
        ys.append(math.log(mor))
    if not xs:
        return np.zeros((0, 64, 128, 3), np.uint8), np.zeros(0, np.float32)
    return np.stack(xs), np.asarray(ys, np.float32)


def held_out_frames(args) -> dict[str, list[dict]]:
    """Held-out sets: path-traced day / night frames, and the day streets in fogsim's physical fog."""
    from fogsim import Fog
    from fogsim.image import PHYSICAL, ImageGeometry, fog_image
    from fogsim.scene import generate_street_scene, render_camera

    sets: dict[str, list[dict]] = {"pt_day": [], "pt_night": [], "raster_day": []}
    day_mors = EVAL_MORS_DAY if not args.quick else (30.0, 100.0, 300.0, 1000.0)
    for s in range(EVAL_SEED0, EVAL_SEED0 + args.eval_scenes):
        if args.eval_path_traced:
            for m in day_mors:
                sets["pt_day"].append({"scene": s, "mor_m": m, "image": path_traced(s, m, "day", args)})
        v = render_camera(generate_street_scene(s), width=args.size[0], height=args.size[1])
        geo = ImageGeometry.from_depth(v.z_depth_m, v.intrinsics)
        for m in day_mors:
            sets["raster_day"].append({"scene": s, "mor_m": m,
                                       "image": fog_image(v.rgb_srgb, geo, Fog.from_mor(m), PHYSICAL).foggy})
    if args.eval_path_traced:
        for s in range(EVAL_SEED0, EVAL_SEED0 + args.eval_night_scenes):
            for m in EVAL_MORS_NIGHT:
                sets["pt_night"].append({"scene": s, "mor_m": m, "image": path_traced(s, m, "night", args)})
    return {k: v for k, v in sets.items() if v}


# -- training ----------------------------------------------------------------------------------

def train(x8: np.ndarray, y: np.ndarray, weight: np.ndarray, args):
    import torch

    from fogsim.estimate.cnn import build_network, gaussian_nll

    torch.manual_seed(args.seed)
    model = build_network()
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    # an epoch draws len(x) samples with probability ~ weight (with replacement, seeded)
    n = len(x8)
    steps_per_epoch = max(1, n // args.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=args.epochs * steps_per_epoch,
                                                pct_start=0.15)
    g = torch.Generator().manual_seed(args.seed)
    xt = torch.from_numpy(x8)  # (N, H, W, 3) uint8
    yt = torch.from_numpy(y)
    wt = torch.from_numpy(weight.astype(np.float64))
    log = []
    for ep in range(args.epochs):
        model.train()
        idx = torch.multinomial(wt, steps_per_epoch * args.batch, replacement=True, generator=g)
        flips = torch.rand(len(idx), generator=g) < 0.5
        tot = 0.0
        for b in range(steps_per_epoch):
            sel = idx[b * args.batch:(b + 1) * args.batch]
            xb = xt[sel].permute(0, 3, 1, 2).float() / 255.0
            fb = flips[b * args.batch:(b + 1) * args.batch]
            xb[fb] = xb[fb].flip(-1)
            loss = gaussian_nll(model(xb), yt[sel])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += float(loss.detach())
        log.append(round(tot / steps_per_epoch, 4))
        if not args.quiet:
            print(f"  epoch {ep + 1}/{args.epochs}: NLL {log[-1]:.4f}", flush=True)
    model.eval()
    return model, log


# -- evaluation --------------------------------------------------------------------------------

def spearman(a, b) -> float:
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


def evaluate(model, sets: dict[str, list[dict]], fade: bool) -> dict:
    out = {}
    for name, frames in sets.items():
        imgs = np.stack([to_input8(f["image"]) for f in frames])
        true = np.array([f["mor_m"] for f in frames])
        scenes = np.array([f["scene"] for f in frames])
        est = _estimate_with(model, imgs)
        rel = est.mor_m / true - 1.0
        per_scene = [spearman(true[scenes == s], est.mor_m[scenes == s]) for s in np.unique(scenes)]
        cover = float(np.mean((est.mor_ci95[0] <= true) & (true <= est.mor_ci95[1])))
        res = {"frames": len(frames), "scenes": [int(scenes.min()), int(scenes.max())],
               "mors_m": sorted(set(true.tolist())),
               "median_rel_error": float(np.median(np.abs(rel))),
               "median_signed_error": float(np.median(rel)),
               "within_25pct": float(np.mean(np.abs(rel) <= 0.25)),
               "spearman": spearman(true, est.mor_m),
               "spearman_per_scene_mean": float(np.mean(per_scene)),
               "spearman_per_scene_min": float(np.min(per_scene)),
               "ci95_coverage": cover,
               "per_frame": [{"scene": int(s), "mor_m": float(t), "mor_est_m": round(float(e), 2)}
                             for s, t, e in zip(scenes, true, est.mor_m)]}
        if fade:
            from fogsim.estimate.fade import fade_density

            d = np.array([fade_density(f["image"]) for f in frames])
            ps = [spearman(1.0 / true[scenes == s], d[scenes == s]) for s in np.unique(scenes)]
            res["fade"] = {"spearman": spearman(1.0 / true, d), "spearman_per_scene_mean": float(np.mean(ps)),
                           "spearman_per_scene_min": float(np.min(ps))}
        out[name] = res
    return out


def _estimate_with(model, imgs):
    """estimate_mor_cnn's arithmetic with an in-memory model."""
    from scipy.stats import norm

    from fogsim.estimate.cnn import CnnEstimate, predict_log_mor

    mu, sigma = predict_log_mor(imgs, model=model)
    z = float(norm.ppf(0.975))
    mor = np.exp(mu)
    return CnnEstimate(mor, (np.exp(mu - z * sigma), np.exp(mu + z * sigma)), math.log(20) / mor, sigma)


# -- output ------------------------------------------------------------------------------------

def check_out(ap: argparse.ArgumentParser, out: str) -> None:
    """Refuse, before any work, an ``--out`` that is not a writable ``.npz`` file name: the record
    goes beside it with the suffix ``.json``, so any other suffix (``w.json``) would make the
    record overwrite the weights."""
    from fogsim.errors import FogsimInputError
    from fogsim.io.atomic import check_output_path

    if Path(out).suffix.lower() != ".npz":
        ap.error(f"--out {out}: expected a .npz file name (the weights; the record is written beside "
                 "it as .json)")
    try:
        check_output_path(out, "--out")
    except FogsimInputError as exc:
        ap.error(str(exc))


def save(model, path: Path, meta: dict) -> None:
    from fogsim.errors import FogsimInputError
    from fogsim.estimate.cnn import file_sha256, state_to_arrays
    from fogsim.io.atomic import atomic_path, atomic_write_text

    if path.suffix.lower() != ".npz":  # the record's path would be the weights' own
        raise FogsimInputError(f"--out {path}: expected a .npz file name (the weights; the record is "
                               "written beside it as .json)")
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = state_to_arrays(model)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    meta = dict(meta, weights_file=path.name, weights_sha256=file_sha256(path),
                weights_bytes=path.stat().st_size,
                n_parameters=int(sum(a.size for k, a in arrays.items() if "running" not in k
                                     and "num_batches" not in k)))
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=1) + "\n")


def table(paths: list[str]) -> str:
    """A markdown table of held-out metrics of several runs' JSON records (+ FADE from the first)."""
    runs = [json.loads(Path(p).read_text()) for p in paths]
    head = ("| held-out set | estimator | median \\|error\\| | within 25 % | Spearman (all) | "
            "Spearman per street (mean / min) | 95 % covers |")
    lines = [head, "|---|---|---|---|---|---|---|"]
    for name in runs[0]["held_out"]:
        for r in runs:
            e = r["held_out"].get(name)
            if e is None:
                continue
            lines.append(f"| {name} ({e['frames']} frames) | CNN, {r['recipe']['data_source']} | "
                         f"{100 * e['median_rel_error']:.1f} % | {100 * e['within_25pct']:.0f} % | "
                         f"{e['spearman']:.3f} | {e['spearman_per_scene_mean']:.3f} / "
                         f"{e['spearman_per_scene_min']:.3f} | {100 * e['ci95_coverage']:.0f} % |")
        f = runs[0]["held_out"][name].get("fade")
        if f:
            lines.append(f"| {name} | FADE density | - | - | {f['spearman']:.3f} | "
                         f"{f['spearman_per_scene_mean']:.3f} / {f['spearman_per_scene_min']:.3f} | - |")
    return "\n".join(lines)


#: What ``--quick`` sets: each value only where the option is not given explicitly.
QUICK = {"train_scenes": 4, "poses": 1, "fogs": 2, "size": (128, 64), "epochs": 2, "batch": 8,
         "night_fraction": 0.0, "path_traced": 0, "eval_scenes": 1, "eval_night_scenes": 0,
         "eval_path_traced": False, "fade": False}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-source", choices=("physical", "overlay"), default="physical",
                    help="fogsim physical fog (+ path-traced frames) or albumentations RandomFog overlays")
    ap.add_argument("--seed", type=int, default=16, help="run seed (data draws and torch)")
    ap.add_argument("--train-scenes", type=int, default=64, help="training streets (seeds 0 .. N-1)")
    ap.add_argument("--poses", type=int, default=4, help="camera poses per street (1 = default only)")
    ap.add_argument("--fogs", type=int, default=3, help="fogged copies per view")
    ap.add_argument("--night-fraction", type=float, default=0.15, help="fraction of night views")
    ap.add_argument("--mor-range", type=float, nargs=2, default=(20.0, 1000.0), metavar=("LO", "HI"),
                    help="MOR range of the labels (m, log-uniform)")
    ap.add_argument("--size", type=parse_size, default=(256, 128), help="render size WxH (256x128)")
    ap.add_argument("--path-traced", type=int, default=24, help="path-traced training frames "
                    "(physical source only)")
    ap.add_argument("--pt-weight", type=float, default=4.0, help="sampling weight of a path-traced frame")
    ap.add_argument("--spp", type=int, default=32, help="path tracer samples per pixel (OIDN-denoised)")
    ap.add_argument("--render-threads", type=int, default=2, help="Mitsuba threads (the image does "
                    "not depend on it)")
    ap.add_argument("--eval-scenes", type=int, default=6, help="held-out day streets (seeds 1000 ..)")
    ap.add_argument("--eval-night-scenes", type=int, default=2, help="held-out night streets")
    ap.add_argument("--no-eval-path-traced", dest="eval_path_traced", action="store_false",
                    help="held out: fogsim's raster fog only (no Mitsuba)")
    ap.add_argument("--no-fade", dest="fade", action="store_false", help="skip the FADE comparison")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1 keeps runs reproducible "
                    "and leaves a core to other jobs)")
    ap.add_argument("--cache", default="/tmp/fogsim_cnn_cache", help="path-traced render cache")
    ap.add_argument("--out", metavar="NPZ", help="write the weights (.npz) and the record (.json beside)")
    ap.add_argument("--render-only", action="store_true", help="render (cache) the path-traced frames, "
                    "then stop")
    ap.add_argument("--quick", action="store_true", help="a tiny run (seconds): 4 day streets at 128x64, "
                    "2 epochs, one raster held-out street; an option given explicitly keeps its value")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--table", nargs="+", metavar="JSON", help="print the comparison table of runs' "
                    "JSON records and exit")
    a = ap.parse_args(argv)
    if a.table:
        print(table(a.table))
        return 0
    if a.quick:
        from fogsim.cli.common import apply_quick

        apply_quick(ap, argv, a, QUICK)
    if a.data_source == "overlay":
        a.path_traced = 0
    for n in ("train_scenes", "poses", "fogs", "epochs", "batch", "threads", "spp", "render_threads"):
        if getattr(a, n) < 1:
            ap.error(f"--{n.replace('_', '-')} must be >= 1")
    if not 0 <= a.night_fraction <= 1:
        ap.error("--night-fraction must be in [0, 1]")
    lo, hi = a.mor_range
    if not 0 < lo < hi:
        ap.error("--mor-range: expected 0 < LO < HI")
    if a.out:
        check_out(ap, a.out)

    import torch

    torch.set_num_threads(a.threads)
    torch.use_deterministic_algorithms(True)
    t0 = time.perf_counter()
    if a.render_only:
        path_traced_training(a, a.seed)
        held_out_frames(a)
        print(f"rendered/cached in {time.perf_counter() - t0:.1f} s")
        return 0
    x, y, counts = raster_dataset(a, a.seed)
    w = np.ones(len(x))
    xp, yp = path_traced_training(a, a.seed)
    if len(xp):
        x, y = np.concatenate([x, xp]), np.concatenate([y, yp])
        w = np.concatenate([w, np.full(len(xp), a.pt_weight)])
    t_data = time.perf_counter() - t0
    print(f"data: {counts['images']} {a.data_source} images from {counts['views']} views "
          f"({counts['night_views']} night) + {len(xp)} path-traced, {t_data:.1f} s", flush=True)
    model, nll = train(x, y, w, a)
    t_train = time.perf_counter() - t0 - t_data
    print(f"trained {a.epochs} epochs in {t_train:.1f} s", flush=True)
    sets = held_out_frames(a)
    held = evaluate(model, sets, a.fade)
    for name, r in held.items():
        fade = f", FADE Spearman {r['fade']['spearman']:.3f}" if "fade" in r else ""
        print(f"held out {name} ({r['frames']} frames): median |error| {100 * r['median_rel_error']:.1f} %, "
              f"within 25 % {100 * r['within_25pct']:.0f} %, Spearman {r['spearman']:.3f} "
              f"(per street {r['spearman_per_scene_mean']:.3f}), 95 % covers {100 * r['ci95_coverage']:.0f} %"
              f"{fade}")
    from fogsim import __version__
    from fogsim.estimate.cnn import HIDDEN, INPUT_SIZE, WIDTHS

    recipe = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(a).items()
              if k not in ("out", "table", "quiet", "render_only", "cache")}
    meta = {"command": "python scripts/train_fog_regressor.py " + " ".join(shlex.quote(s) for s in
                                                                           (argv if argv is not None else sys.argv[1:])),
            "fogsim_version": __version__, "torch_version": torch.__version__,
            "architecture": {"input_size": list(INPUT_SIZE), "widths": list(WIDTHS), "hidden": HIDDEN,
                             "output": "mean and log standard deviation of ln(MOR / 1 m)",
                             "loss": "Gaussian NLL"},
            "recipe": dict(recipe, train_scene_seeds=[0, a.train_scenes - 1],
                           path_traced_seeds=[PT_SEED0, PT_SEED0 + a.path_traced - 1] if a.path_traced else [],
                           eval_scene_seeds=[EVAL_SEED0, EVAL_SEED0 + a.eval_scenes - 1],
                           overlay_coef_mapping=("c = 0.1 + 0.9 (ln HI - ln MOR) / (ln HI - ln LO)"
                                                 if a.data_source == "overlay" else None)),
            "data": counts | {"path_traced": len(xp)},
            "train_nll_per_epoch": nll,
            "seconds": {"data": round(t_data, 1), "train": round(t_train, 1),
                        "total": round(time.perf_counter() - t0, 1)},
            "held_out": held}
    if a.out:
        save(model, Path(a.out), meta)
        print(f"wrote {a.out} and {Path(a.out).with_suffix('.json')}")
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
