#!/usr/bin/env python
"""Does fogsim's fog help a segmentation model? Train on procedural streets, test on path-traced fog.

A small U-Net (from scratch, nothing downloaded) learns semantic segmentation of fogsim's
procedural street scenes (:func:`fogsim.scene.generate_street_scene`, ray-cast by
:func:`fogsim.scene.render_camera`, day and night) at low resolution under four training
conditions:

``clear``
    clear frames only;
``fogsim``
    clear frames, and with probability ``--p-fog`` the frame in fogsim's physical fog
    (:func:`fogsim.image.fog_image`; by day :data:`~fogsim.image.PHYSICAL`, at night
    :data:`~fogsim.image.NIGHT` with the scene's lamps and headlights,
    :func:`fogsim.image.lights_from_scene`, and the night sky as ambient airlight), the
    extinction drawn from :class:`fogsim.augment.LogUniformBeta` over MOR ``--train-mor``;
``cmada``
    the same fog, in a CMAda curriculum (Sakaridis et al. 2018; :class:`fogsim.augment.Curriculum`):
    the training steps are split in three stages of increasing density, each a third of the same
    log-uniform range (light, then medium, then dense fog), the model of one stage going on to
    the next, so only the order differs from ``fogsim``;
``randomfog``
    the overlay baseline: albumentations' ``RandomFog`` (default settings) with the same
    probability.

Test frames are **path-traced** (:func:`fogsim.render.render_view`, Mitsuba 3, volumetric path
tracer with unbounded paths; homogeneous fog, albedo 1, HG g = 0.87) views of **unseen streets**
(other scene seeds) by day and at night, clear and at MOR ``--test-mor``, denoised with Open
Image Denoise (the raw renders at a modest spp are dominated by the fog's fireflies; see
:func:`noise_check`) and displayed with the frame's own auto exposure (a camera's), plus the
ray-cast clear views of the same streets.
Scores: mIoU and per-class IoU with the Cityscapes conventions (:mod:`fogsim.metrics.segmentation`:
one confusion matrix per test cell summed over its frames, NaN classes left out), on a reduced
class set (:data:`CLASSES`), mean and standard deviation over ``--seeds`` training seeds.

Everything expensive (training frames, fog banks, path-traced test frames, trained models and
their scores) is cached under ``--cache`` keyed by its settings, so an interrupted run resumes.
Outputs in ``--out``: ``results.json``, ``table.md`` and the figures ``miou_vs_mor.png`` and
``examples.png``.

Usage::

    python scripts/study_augmentation.py --out docs/figures/study --cache .cache/study_augmentation
    python scripts/study_augmentation.py --quick --out /tmp/q --cache /tmp/q/cache   # < 30 s
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

#: The reduced class set (the procedural streets produce 15 Cityscapes classes, several of them
#: a few pixels wide at 128 x 64): name -> the Cityscapes train ids merged into it.
CLASSES: dict[str, tuple[int, ...]] = {
    "road": (0,),                   # road
    "sidewalk": (1,),               # sidewalk
    "building": (2, 3, 4),          # building, wall, fence
    "pole+sign": (5, 6, 7),         # pole, traffic light, traffic sign
    "vegetation": (8, 9),           # vegetation, terrain
    "sky": (10,),
    "person": (11, 12),             # person, rider
    "vehicle": (13, 14, 15, 16, 17, 18),  # car, truck, bus (train, motorcycle, bicycle: absent)
}
#: Display colours of :data:`CLASSES` (the Cityscapes colour of the first merged class).
CLASS_COLOURS = np.array([(128, 64, 128), (244, 35, 232), (70, 70, 70), (153, 153, 153),
                          (107, 142, 35), (70, 130, 180), (220, 20, 60), (0, 0, 142)], np.uint8)
IGNORE = 255
CONDITIONS = ("clear", "fogsim", "cmada", "randomfog")
LIGHTINGS = ("day", "night")
#: First scene seed of the test streets (training streets are 0 .. --train-scenes - 1).
TEST_SCENE_OFFSET = 100_000


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _key(obj) -> str:
    """Short digest of a JSON-able settings object (cache keys)."""
    return hashlib.sha1(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:10]


def _train_id_lut() -> np.ndarray:
    lut = np.full(256, IGNORE, np.uint8)
    for c, tids in enumerate(CLASSES.values()):
        for t in tids:
            lut[t] = c
    return lut


_LUT = _train_id_lut()


def reduced_labels(label_ids: np.ndarray) -> np.ndarray:
    """Cityscapes label ids -> train ids (:func:`fogsim.metrics.label_id_to_train_id`) -> the
    reduced classes of :data:`CLASSES`; void -> 255."""
    from fogsim.metrics.segmentation import label_id_to_train_id

    return _LUT[label_id_to_train_id(label_ids)]


def _save_npz(path: Path, **arrays) -> None:
    from fogsim.io.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)


def _save_json(path: Path, obj) -> None:
    from fogsim.io.atomic import atomic_write_text

    atomic_write_text(path, json.dumps(obj, indent=1, allow_nan=True) + "\n")


# -- training data ----------------------------------------------------------------------------

def night_airlight(rgb_srgb: np.ndarray, distance_m: np.ndarray) -> np.ndarray:
    """Ambient airlight of a night frame: the median sky pixel (sRGB in [0, 1]), as fogsim's
    night demo does (the Foggy Cityscapes estimator would pick a lamp head)."""
    sky = np.isinf(distance_m)
    return np.median(rgb_srgb[sky], axis=0) / 255.0 if sky.any() else np.zeros(3)


def fogsim_fog(scene, view, beta_per_m: float, lighting: str) -> np.ndarray:
    """One frame in fogsim's physical fog of extinction ``beta_per_m`` (uint8 sRGB)."""
    from fogsim.image.lights import lights_from_scene
    from fogsim.image.pipeline import NIGHT, PHYSICAL, ImageGeometry, fog_image
    from fogsim.physics.fog import Fog

    geo = ImageGeometry.from_distance(view["distance_m"], view["intrinsics"])
    fog = Fog.from_beta(float(beta_per_m))
    if lighting == "day":
        return fog_image(view["rgb"], geo, fog, PHYSICAL).foggy
    cfg = NIGHT.with_(night=dataclasses.replace(NIGHT.night, white_nits=1.0 / view["exposure"]),
                      name=NIGHT.name)
    return fog_image(view["rgb"], geo, fog, cfg, lights=lights_from_scene(scene),
                     airlight=night_airlight(view["rgb"], view["distance_m"])).foggy


def build_training_data(args) -> dict:
    """Ray-cast clear frames of the training streets (day and night) and their fog banks: per
    frame ``--bank`` fogsim variants at stratified draws of the training density (variant j at
    ``u = (j + U) / bank`` of the sampler's quantile function, so the bank is a stratified sample
    of it and every curriculum stage owns ``bank / 3`` of them) and ``--bank`` RandomFog draws.
    Cached per street."""
    import albumentations as A

    from fogsim.scene import default_intrinsics, generate_street_scene, render_camera

    w, h = args.size
    k = default_intrinsics(w, h)
    sampler = train_sampler(args)
    cache = Path(args.cache) / "train"
    cache.mkdir(parents=True, exist_ok=True)
    tag = _key({"size": [w, h], "bank": args.bank, "sampler": sampler.config(), "seed": args.seed, "v": 1})
    imgs, labs, fogsim_bank, betas, rf_bank, light_of = [], [], [], [], [], []
    t0 = time.perf_counter()
    for si in range(args.train_scenes):
        f = cache / f"street{si}_{w}x{h}_{tag}.npz"
        if f.is_file():
            z = np.load(f)
        else:
            scene = generate_street_scene(si)
            out: dict[str, list] = {"rgb": [], "labels": [], "fogsim": [], "betas": [], "randomfog": []}
            for li, light in enumerate(LIGHTINGS):
                cam = render_camera(scene, k, lighting=light)
                view = {"rgb": cam.rgb_srgb, "distance_m": cam.distance_m, "intrinsics": k,
                        "exposure": float(cam.exposure)}
                rng = np.random.default_rng([args.seed, si, li])
                u = (np.arange(args.bank) + rng.random(args.bank)) / args.bank
                bs = np.asarray(sampler.quantile_beta(u), np.float64)
                out["rgb"].append(cam.rgb_srgb)
                out["labels"].append(reduced_labels(cam.label_ids))
                out["fogsim"].append(np.stack([fogsim_fog(scene, view, b, light) for b in bs]))
                out["betas"].append(bs)
                rf = A.Compose([A.RandomFog(p=1.0)], seed=int(rng.integers(2**31)))
                out["randomfog"].append(np.stack([rf(image=cam.rgb_srgb)["image"] for _ in range(args.bank)]))
            _save_npz(f, **{n: np.stack(v) for n, v in out.items()})
            z = np.load(f)
        imgs.append(z["rgb"])
        labs.append(z["labels"])
        fogsim_bank.append(z["fogsim"])
        betas.append(z["betas"])
        rf_bank.append(z["randomfog"])
        light_of += list(LIGHTINGS)
        if si % 50 == 49:
            log(f"training streets {si + 1}/{args.train_scenes} ({time.perf_counter() - t0:.0f} s)")
    data = {"rgb": np.concatenate(imgs), "labels": np.concatenate(labs),
            "fogsim": np.concatenate(fogsim_bank), "betas": np.concatenate(betas),
            "randomfog": np.concatenate(rf_bank), "lighting": np.array(light_of),
            "seconds": time.perf_counter() - t0}
    log(f"training data: {len(data['rgb'])} frames ({data['seconds']:.0f} s)")
    return data


def train_sampler(args):
    """The training fog density: beta log-uniform between the betas of the MOR range."""
    from fogsim.augment import LogUniformBeta

    lo_m, hi_m = args.train_mor
    c = -math.log(0.05)
    return LogUniformBeta(c / hi_m, c / lo_m)


def cmada_schedule(args, steps: int):
    """The CMAda curriculum: three stages (light, medium, dense), each a third of the training
    density's log range; stage s from step ``s * steps / 3`` (``milestones``)."""
    from fogsim.augment import Curriculum, LogUniformBeta

    s = train_sampler(args)
    lo, hi = s.low_per_m, s.high_per_m
    edges = [lo * (hi / lo) ** (i / 3) for i in range(4)]
    return Curriculum([LogUniformBeta(a, b) for a, b in itertools.pairwise(edges)],
                      milestones=[steps // 3, 2 * steps // 3])


# -- test data --------------------------------------------------------------------------------

def display_image(radiance: np.ndarray) -> np.ndarray:
    """A path-traced frame as a camera shows it: its own auto exposure (log-average to 0.18, at
    most the 99th-percentile luminance to 1, as the ray caster's ``exposure="auto"``), clipped,
    sRGB-encoded."""
    from fogsim.render import auto_exposure, tonemap

    return tonemap(radiance, exposure=auto_exposure(radiance, white_percentile=99.0))


def render_test(args, scene_seed: int, lighting: str, mor_m: float | None, spp: int) -> dict:
    """One path-traced test frame (cached): the OIDN-denoised display image (``image``; fogsim's
    noise-free feature buffers, :mod:`fogsim.render.denoise`), the raw render's display image
    (``raw_image``), the labels and the raw radiance with its standard error."""
    from fogsim.physics.fog import Fog
    from fogsim.render import HomogeneousFog, render_view
    from fogsim.scene import default_intrinsics, generate_street_scene

    w, h = args.size
    cache = Path(args.cache) / "test"
    cache.mkdir(parents=True, exist_ok=True)
    name = "clear" if mor_m is None else f"mor{mor_m:g}"
    f = cache / f"street{scene_seed}_{lighting}_{name}_{w}x{h}_spp{spp}_dn.npz"
    if not f.is_file():
        scene = generate_street_scene(scene_seed)
        medium = None if mor_m is None else HomogeneousFog(Fog.from_mor(mor_m),
                                                           center_xy_m=scene.camera.position_m[:2])
        t0 = time.perf_counter()
        r = render_view(scene, default_intrinsics(w, h), width=w, height=h, spp=spp, lighting=lighting,
                        seed=scene_seed % 65536 + (0 if mor_m is None else int(mor_m)), medium=medium,
                        threads=args.render_threads, denoise=True)
        rad = r.radiance_linear.astype(np.float64)
        se = np.sqrt(np.nan_to_num(r.variance.astype(np.float64)) / spp)
        _save_npz(f, image=display_image(r.radiance_denoised.astype(np.float64)),
                  raw_image=display_image(rad), labels=reduced_labels(r.label_ids),
                  radiance=rad.astype(np.float32), standard_error=se.astype(np.float32),
                  seconds=time.perf_counter() - t0)
    z = np.load(f)
    return {k: z[k] for k in z.files}


def build_test_data(args) -> dict:
    """Every test cell: ``<lighting>/clear_raycast``, ``<lighting>/clear``, ``<lighting>/mor<M>``
    -> stacked display images and labels of the test streets."""
    from fogsim.scene import default_intrinsics, generate_street_scene, render_camera

    w, h = args.size
    k = default_intrinsics(w, h)
    cells: dict[str, dict[str, list]] = {}
    t0 = time.perf_counter()
    render_s = 0.0
    seeds = [TEST_SCENE_OFFSET + i for i in range(args.test_scenes)]
    for n, ss in enumerate(seeds):
        scene = generate_street_scene(ss)
        for light in LIGHTINGS:
            cam = render_camera(scene, k, lighting=light)
            c = cells.setdefault(f"{light}/clear_raycast", {"image": [], "labels": []})
            c["image"].append(cam.rgb_srgb)
            c["labels"].append(reduced_labels(cam.label_ids))
            for mor in [None, *args.test_mor]:
                v = render_test(args, ss, light, mor, args.spp)
                render_s += float(v["seconds"])
                c = cells.setdefault(f"{light}/{'clear' if mor is None else f'mor{mor:g}'}",
                                     {"image": [], "labels": []})
                c["image"].append(v["image"])
                c["labels"].append(v["labels"])
        log(f"test streets {n + 1}/{len(seeds)} ({time.perf_counter() - t0:.0f} s)")
    out = {name: {"image": np.stack(c["image"]), "labels": np.stack(c["labels"])} for name, c in cells.items()}
    return {"cells": out, "seconds": time.perf_counter() - t0, "render_seconds": render_s,
            "scene_seeds": seeds}


# -- the network ------------------------------------------------------------------------------

def make_unet(num_classes: int, widths=(16, 32, 64, 128)):
    """A small U-Net (Ronneberger et al. 2015) with a stride-2 stem (CPU budget): conv-BN-ReLU
    blocks, 3 down-samplings after the stem, bilinear up-sampling with skip concatenation, logits
    up-sampled to the input size."""
    import torch
    import torch.nn.functional as F
    from torch import nn

    def cbr(i: int, o: int, s: int = 1) -> list:
        return [nn.Conv2d(i, o, 3, stride=s, padding=1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True)]

    class UNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            c = widths
            self.stem = nn.Sequential(*cbr(3, c[0], 2))
            self.enc = nn.ModuleList([nn.Sequential(*cbr(c[0], c[0]))] +
                                     [nn.Sequential(*cbr(c[i - 1], c[i], 2), *cbr(c[i], c[i]))
                                      for i in range(1, len(c))])
            self.dec = nn.ModuleList([nn.Sequential(*cbr(c[i + 1] + c[i], c[i]))
                                      for i in reversed(range(len(c) - 1))])
            self.head = nn.Conv2d(c[0], num_classes, 1)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            size = x.shape[-2:]
            x = self.stem(x)
            skips = []
            for e in self.enc:
                x = e(x)
                skips.append(x)
            for d, s in zip(self.dec, reversed(skips[:-1])):
                x = F.interpolate(x, size=s.shape[-2:], mode="bilinear", align_corners=False)
                x = d(torch.cat([x, s], 1))
            return F.interpolate(self.head(x), size=size, mode="bilinear", align_corners=False)

    return UNet()


def _to_tensor(images: np.ndarray):
    import torch

    return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().div_(255.0).sub_(0.5)


def train_one(args, data: dict, condition: str, seed: int) -> tuple:
    """Train one model; returns (model, record). The batch composition, the fog variant, the
    flips and the initialisation all come from ``seed``."""
    import torch
    import torch.nn.functional as F

    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, CONDITIONS.index(condition)])
    model = make_unet(len(CLASSES))
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    steps, warm = args.steps, max(1, args.steps // 20)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda i: min(1.0, (i + 1) / warm) * 0.5 * (1 + math.cos(math.pi * min(i, steps) / steps)))
    cur = cmada_schedule(args, steps) if condition == "cmada" else None
    n, nb = len(data["rgb"]), data["fogsim"].shape[1]
    betas = data["betas"]
    losses, stage_steps = [], {}
    t0 = time.perf_counter()
    model.train()
    for step in range(steps):
        idx = rng.integers(0, n, args.batch)
        img = data["rgb"][idx].copy()
        if condition != "clear":
            fogged = rng.random(args.batch) < args.p_fog
            for b in np.flatnonzero(fogged):
                i = idx[b]
                if condition == "randomfog":
                    img[b] = data["randomfog"][i, rng.integers(nb)]
                    continue
                if cur is not None:
                    cur.set_epoch(step)
                    st = cur.current  # the bank variants whose beta lies in this stage's range
                    ok = np.flatnonzero((betas[i] >= st.low_per_m * (1 - 1e-9)) & (betas[i] <= st.high_per_m * (1 + 1e-9)))
                    stage_steps[cur.stage] = stage_steps.get(cur.stage, 0) + 1
                else:
                    ok = np.arange(nb)
                img[b] = data["fogsim"][i, ok[rng.integers(len(ok))]]
        lab = data["labels"][idx].copy()
        flip = rng.random(args.batch) < 0.5
        img[flip] = img[flip][:, :, ::-1]
        lab[flip] = lab[flip][:, :, ::-1]
        x = _to_tensor(img)
        y = torch.from_numpy(np.ascontiguousarray(lab)).long()
        loss = F.cross_entropy(model(x), y, ignore_index=IGNORE)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(loss.item())
        if args.log_every and (step + 1) % args.log_every == 0:
            log(f"  {condition} seed {seed} step {step + 1}/{steps} loss {np.mean(losses[-args.log_every:]):.3f}")
    rec = {"train_s": round(time.perf_counter() - t0, 1), "final_loss": round(float(np.mean(losses[-20:])), 4),
           "loss_curve": [round(float(np.mean(losses[i:i + 50])), 4) for i in range(0, steps, 50)]}
    if cur is not None:
        rec["curriculum"] = cur.config() | {"fogged_samples_per_stage": stage_steps}
    return model, rec


def predict(model, images: np.ndarray, batch: int = 32) -> np.ndarray:
    import torch

    model.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            out.append(model(_to_tensor(images[i:i + batch])).argmax(1).numpy().astype(np.uint8))
    return np.concatenate(out)


def score(pred: np.ndarray, labels: np.ndarray) -> dict:
    """Cityscapes-convention scores of one test cell: one confusion matrix over all its frames."""
    from fogsim.metrics.segmentation import (
        class_iou,
        confusion_matrix,
        miou,
        pixel_accuracy,
    )

    conf = confusion_matrix(pred, labels, len(CLASSES), ignore_index=IGNORE)
    return {"miou": miou(conf), "pixel_acc": pixel_accuracy(conf),
            "class_iou": class_iou(conf, list(CLASSES)), "conf": conf.tolist()}


def chance_miou(train_labels: np.ndarray, cells: dict) -> dict:
    """mIoU of image-blind predictors on the ray-cast clear test frames (both lightings): the
    expected confusion of drawing each pixel from the training class prior, and predicting the
    most frequent training class everywhere; ``max`` of the two is the bar to beat."""
    from fogsim.metrics.segmentation import miou

    k = len(CLASSES)
    tl = train_labels[train_labels != IGNORE]
    prior = np.bincount(tl, minlength=k) / tl.size
    gt = np.concatenate([cells[f"{li}/clear_raycast"]["labels"].ravel() for li in LIGHTINGS])
    gt = gt[gt != IGNORE]
    n = np.bincount(gt, minlength=k).astype(np.float64)
    prior_draw = miou(np.outer(n, prior))
    major = np.zeros((k, k))
    major[:, int(prior.argmax())] = n
    return {"prior_draw": prior_draw, "majority": miou(major), "max": max(prior_draw, miou(major)),
            "train_class_prior": dict(zip(CLASSES, np.round(prior, 4).tolist()))}


def run_condition(args, data: dict, test: dict, condition: str, seed: int) -> dict:
    """Train (or load) one model and score it on every test cell; cached as JSON + weights."""
    import torch

    cfg = {"condition": condition, "seed": seed, "size": list(args.size), "steps": args.steps,
           "batch": args.batch, "lr": args.lr, "p_fog": args.p_fog, "train_scenes": args.train_scenes,
           "bank": args.bank, "train_mor": list(args.train_mor), "data_seed": args.seed, "v": 1}
    tag = _key(cfg)
    runs = Path(args.cache) / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    wf = runs / f"{condition}_seed{seed}_{tag}.pt"
    ttag = _key({"test": test["scene_seeds"], "spp": args.spp, "mor": list(args.test_mor)})
    sf = runs / f"{condition}_seed{seed}_{tag}_test{ttag}.json"
    if sf.is_file():
        return json.loads(sf.read_text())
    rec_f = runs / f"{condition}_seed{seed}_{tag}.json"
    model = make_unet(len(CLASSES))
    if wf.is_file() and rec_f.is_file():
        model.load_state_dict(torch.load(wf, map_location="cpu"))
        rec = json.loads(rec_f.read_text())
        log(f"{condition} seed {seed}: loaded the trained model")
    else:
        log(f"{condition} seed {seed}: training {args.steps} steps")
        model, rec = train_one(args, data, condition, seed)
        from fogsim.io.atomic import atomic_path

        with atomic_path(wf) as tmp:
            torch.save(model.state_dict(), tmp)
        _save_json(rec_f, rec)
        log(f"{condition} seed {seed}: trained in {rec['train_s']} s, final loss {rec['final_loss']}")
    t0 = time.perf_counter()
    rec = rec | {"condition": condition, "seed": seed, "config": cfg,
                 "test": {name: score(predict(model, c["image"]), c["labels"]) for name, c in test["cells"].items()}}
    rec["eval_s"] = round(time.perf_counter() - t0, 1)
    _save_json(sf, rec)
    return rec


# -- the render noise check -------------------------------------------------------------------

def noise_check(args, test: dict, model, lightings=LIGHTINGS) -> dict:
    """Are the test frames noise-dominated? Renders the first test street at the densest test
    MOR, day and night, at 4x the spp, and compares: display-image RMSE (8-bit codes) between the
    two sample counts (denoised, and raw), the relative standard error of the radiance, and the
    clear model's mIoU and pixel agreement on the two (and its mIoU on the raw frames)."""
    out = {}
    ss = test["scene_seeds"][0]
    mor = min(args.test_mor)
    for light in lightings:
        a = render_test(args, ss, light, mor, args.spp)
        b = render_test(args, ss, light, mor, 4 * args.spp)
        pa, pb = predict(model, a["image"][None])[0], predict(model, b["image"][None])[0]
        ra, rb = predict(model, a["raw_image"][None])[0], predict(model, b["raw_image"][None])[0]
        diff = a["image"].astype(np.float64) - b["image"].astype(np.float64)
        raw_diff = a["raw_image"].astype(np.float64) - b["raw_image"].astype(np.float64)
        rel = a["standard_error"] / np.maximum(a["radiance"], 1e-12)
        out[f"{light}/mor{mor:g}"] = {
            "spp": [args.spp, 4 * args.spp],
            "display_rmse_8bit": round(float(np.sqrt(np.mean(diff ** 2))), 2),
            "raw_display_rmse_8bit": round(float(np.sqrt(np.mean(raw_diff ** 2))), 2),
            "display_mean_8bit": round(float(b["image"].mean()), 1),
            "median_rel_standard_error": [round(float(np.median(rel)), 4),
                                          round(float(np.median(b["standard_error"] / np.maximum(b["radiance"], 1e-12))), 4)],
            "miou": [round(score(pa[None], a["labels"][None])["miou"], 4),
                     round(score(pb[None], b["labels"][None])["miou"], 4)],
            "pixel_agreement": round(float(np.mean(pa == pb)), 4),
            "raw_miou": [round(score(ra[None], a["labels"][None])["miou"], 4),
                         round(score(rb[None], b["labels"][None])["miou"], 4)],
            "render_s": [round(float(a["seconds"]), 1), round(float(b["seconds"]), 1)]}
        log(f"noise check {light}: {out[f'{light}/mor{mor:g}']}")
    return out


# -- summary, table, figures ------------------------------------------------------------------

def _nanmean(v) -> float:
    v = np.asarray(v, np.float64)
    return float(v[~np.isnan(v)].mean()) if (~np.isnan(v)).any() else float("nan")


def summarise(runs: list[dict], cells: list[str]) -> dict:
    """Per condition and cell: mean, sample std and the per-seed mIoU; per condition the
    per-class IoU pooled over the foggy cells (one confusion matrix per seed)."""
    from fogsim.metrics.segmentation import class_iou, miou

    out: dict = {}
    for cond in CONDITIONS:
        rs = [r for r in runs if r["condition"] == cond]
        if not rs:
            continue
        s: dict = {"seeds": [r["seed"] for r in rs], "cells": {}}
        for cell in cells:
            v = np.array([r["test"][cell]["miou"] for r in rs])
            s["cells"][cell] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                                "per_seed": v.round(4).tolist()}
        for light in LIGHTINGS:
            fog_cells = [c for c in cells if c.startswith(light + "/mor")]
            per_seed = [np.sum([np.asarray(r["test"][c]["conf"]) for c in fog_cells], axis=0) for r in rs]
            s[f"{light}/fog_pooled"] = {
                "miou_mean": float(np.mean([miou(c) for c in per_seed])),
                "class_iou_mean": {k: _nanmean([class_iou(c, list(CLASSES))[k] for c in per_seed])
                                   for k in CLASSES}}
        out[cond] = s
    return out


def table_md(res: dict) -> str:
    cells = res["cells"]
    heads = [c.replace("/", " ").replace("clear_raycast", "clear (ray-cast)").replace("mor", "MOR ") for c in cells]
    lines = ["| condition | " + " | ".join(heads) + " |", "|---|" + "---|" * len(cells)]
    for cond, s in res["summary"].items():
        lines.append(f"| {cond} | " + " | ".join(f"{100 * s['cells'][c]['mean']:.1f} ± {100 * s['cells'][c]['std']:.1f}"
                                                  for c in cells) + " |")
    lines += ["", (f"mIoU in % (mean ± sample std over seeds {res['seeds']}); chance (image-blind "
                   f"predictor) {100 * res['chance_miou']['max']:.1f} %."), "",
              "Per-class IoU (%), pooled over the foggy test cells, mean over seeds:", "",
              "| condition | lighting | " + " | ".join(CLASSES) + " |", "|---|---|" + "---|" * len(CLASSES)]
    for cond, s in res["summary"].items():
        for light in LIGHTINGS:
            ci = s[f"{light}/fog_pooled"]["class_iou_mean"]
            lines.append(f"| {cond} | {light} | " + " | ".join(
                "–" if not math.isfinite(ci[k]) else f"{100 * ci[k]:.1f}" for k in CLASSES) + " |")
    return "\n".join(lines) + "\n"


def figure_miou(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mors = sorted(res["test_mor"])
    xs = list(range(len(mors) + 1))
    labels = [f"{m:g}" for m in mors] + ["clear"]
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.2), sharey=True, dpi=100)
    for ax, light in zip(axes, LIGHTINGS):
        for j, (cond, s) in enumerate(res["summary"].items()):
            cs = [f"{light}/mor{m:g}" for m in mors] + [f"{light}/clear"]
            m = np.array([s["cells"][c]["mean"] for c in cs]) * 100
            e = np.array([s["cells"][c]["std"] for c in cs]) * 100
            ax.errorbar(np.array(xs) + (j - 1.5) * 0.06, m, yerr=e, marker="o", ms=4, capsize=2, label=cond)
        ax.axhline(100 * res["chance_miou"]["max"], color="grey", ls=":", lw=1)
        ax.set_xticks(xs, labels)
        ax.set_xlabel("test MOR (m), path-traced")
        ax.set_title(light)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("mIoU (%)")
    axes[1].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    from fogsim.io.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def figure_examples(res: dict, test: dict, models: dict, path: Path) -> None:
    """First test street: path-traced frames (rows) clear .. densest, with ground truth and the
    predictions of one model per condition (columns), day then night."""
    from fogsim.io.images import write_image

    rows = []
    for light in LIGHTINGS:
        for cell in [f"{light}/clear"] + [f"{light}/mor{m:g}" for m in sorted(res["test_mor"], reverse=True)]:
            c = test["cells"][cell]
            img, lab = c["image"][0], c["labels"][0]
            gt = np.where(lab[..., None] == IGNORE, 0, CLASS_COLOURS[np.minimum(lab, len(CLASSES) - 1)])
            tiles = [img, gt] + [CLASS_COLOURS[predict(m, img[None])[0]] for m in models.values()]
            rows.append(np.concatenate(tiles, axis=1))
    write_image(path, np.concatenate(rows, axis=0).astype(np.uint8))


# -- main -------------------------------------------------------------------------------------

def _size(s: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in s.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: expected WIDTHxHEIGHT, e.g. 128x64") from None
    if w < 16 or h < 16 or w % 8 or h % 8:
        raise argparse.ArgumentTypeError(f"{s!r}: expected width and height >= 16, multiples of 8")
    return w, h


#: What ``--quick`` sets: each value only where the option is not given explicitly.
QUICK = {"size": (64, 32), "train_scenes": 3, "test_scenes": 1, "steps": 60, "batch": 8, "spp": 4,
         "seeds": 2, "bank": 3, "log_every": 0, "test_mor": [150.0]}


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--out", default="docs/figures/study", help="results.json, table.md, figures")
    ap.add_argument("--cache", default=".cache/study_augmentation", help="cache folder (resumable)")
    ap.add_argument("--quick", action="store_true", help="tiny end-to-end run (< 30 s), for tests: "
                    "64x32, 3 training streets, 1 test street, 60 steps, batch 8, 4 spp, 2 seeds, bank 3, "
                    "test MOR 150 m; an option given explicitly keeps its value")
    ap.add_argument("--seed", type=int, default=0, help="seed of the fog banks")
    ap.add_argument("--seeds", type=int, default=3, help="training seeds per condition")
    ap.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS,
                    help="training conditions to run")
    ap.add_argument("--size", type=_size, default="128x64", help="WIDTHxHEIGHT")
    ap.add_argument("--train-scenes", type=int, default=120, help="procedural training streets")
    ap.add_argument("--test-scenes", type=int, default=6, help="held-out path-traced test streets")
    ap.add_argument("--bank", type=int, default=6, help="fog variants per training frame (multiple of 3)")
    ap.add_argument("--train-mor", type=float, nargs=2, default=(60.0, 900.0), metavar=("LO", "HI"),
                    help="training fog: MOR range (m), log-uniform in beta")
    ap.add_argument("--test-mor", type=float, nargs="+", default=[600.0, 300.0, 150.0, 75.0],
                    help="MORs (m) of the path-traced test fog")
    ap.add_argument("--p-fog", type=float, default=0.5, help="probability that a training sample is fogged")
    ap.add_argument("--steps", type=int, default=600, help="training steps per seed")
    ap.add_argument("--batch", type=int, default=16, help="batch size")
    ap.add_argument("--lr", type=float, default=2e-3, help="learning rate (Adam)")
    ap.add_argument("--spp", type=int, default=64, help="samples per pixel of the test renders")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--render-threads", type=int, default=2, help="Mitsuba threads (the image does not depend on it)")
    ap.add_argument("--no-noise-check", action="store_true", help="skip the 4x-spp noise check")
    ap.add_argument("--log-every", type=int, default=200, help="log the loss every N steps (0: never)")
    args = ap.parse_args(argv)
    if args.quick:
        from fogsim.cli.common import apply_quick

        apply_quick(ap, argv, args, QUICK)
    for name in ("seeds", "train_scenes", "test_scenes", "steps", "batch", "spp", "threads", "render_threads"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')}={getattr(args, name)}: expected an integer >= 1")
    if args.bank < 3 or args.bank % 3:
        ap.error(f"--bank={args.bank}: expected a multiple of 3 (three curriculum stages)")
    if not 0.0 <= args.p_fog <= 1.0:
        ap.error(f"--p-fog={args.p_fog}: expected a probability in [0, 1]")
    lo, hi = args.train_mor
    if not 0 < lo < hi:
        ap.error(f"--train-mor={lo:g} {hi:g}: expected 0 < LO < HI (m)")
    if any(not m > 0 for m in args.test_mor):
        ap.error(f"--test-mor={args.test_mor}: expected MORs > 0 (m)")
    return args


def load_model(args, rec: dict):
    import torch

    m = make_unet(len(CLASSES))
    wf = Path(args.cache) / "runs" / f"{rec['condition']}_seed{rec['seed']}_{_key(rec['config'])}.pt"
    m.load_state_dict(torch.load(wf, map_location="cpu"))
    return m


def write_outputs(args, out: Path, data: dict, test: dict, runs: list[dict], nc: dict, timing: dict,
                  models: dict | None = None) -> dict:
    """results.json, table.md and the figures from the runs so far (written after every run, so
    an interrupted study leaves its partial results)."""
    import torch

    from fogsim.io.atomic import atomic_write_text

    cells = list(test["cells"])
    seeds = sorted({r["seed"] for r in runs})
    res = {
        "settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(args).items()},
        "complete": len(runs) == args.seeds * len(args.conditions),
        "classes": {k: list(v) for k, v in CLASSES.items()},
        "class_note": "reduced classes: Cityscapes train ids merged as listed; void -> 255 (ignored)",
        "seeds": seeds, "cells": cells, "test_mor": list(args.test_mor),
        "test_scene_seeds": test["scene_seeds"], "train_scene_seeds": [0, args.train_scenes - 1],
        "train_sampler": train_sampler(args).config(),
        "cmada_curriculum": cmada_schedule(args, args.steps).config(),
        "chance_miou": chance_miou(data["labels"], test["cells"]), "noise_check": nc,
        "runs": runs, "summary": summarise(runs, cells), "timing_s": timing,
        "versions": {"python": sys.version.split()[0], "torch": torch.__version__, "numpy": np.__version__},
    }
    _save_json(out / "results.json", res)
    atomic_write_text(out / "table.md", table_md(res))
    figure_miou(res, out / "miou_vs_mor.png")
    if models:
        figure_examples(res, test, models, out / "examples.png")
    return res


def main(argv=None) -> int:
    args = parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    t_start = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    Path(args.cache).mkdir(parents=True, exist_ok=True)
    from fogsim.io.atomic import remove_stale_temporaries

    remove_stale_temporaries(args.cache)
    log(f"settings: {json.dumps({k: v for k, v in vars(args).items()})}")
    data = build_training_data(args)
    test = build_test_data(args)
    cells = list(test["cells"])
    log(f"test data: {len(cells)} cells x {args.test_scenes} streets ({test['seconds']:.0f} s, "
        f"path tracing {test['render_seconds']:.0f} s)")
    timing = {"training_data": round(data["seconds"], 1), "test_data": round(test["seconds"], 1),
              "path_tracing_incl_cached": round(test["render_seconds"], 1)}
    t_train = time.perf_counter()
    runs: list[dict] = []
    nc: dict = {}
    for seed in range(args.seeds):
        for cond in args.conditions:
            r = run_condition(args, data, test, cond, seed)
            runs.append(r)
            log(f"{cond} seed {seed}: " + ", ".join(f"{c} {100 * r['test'][c]['miou']:.1f}" for c in cells))
            timing["training_incl_cached"] = round(sum(x["train_s"] for x in runs), 1)
            timing["elapsed_this_run"] = round(time.perf_counter() - t_start, 1)
            write_outputs(args, out, data, test, runs, nc, timing)
        if seed == 0 and not args.no_noise_check:  # the render noise check, with the clear model
            t_nc = time.perf_counter()
            ref = next((x for x in runs if x["condition"] == "clear"), runs[0])
            nc = noise_check(args, test, load_model(args, ref), LIGHTINGS[:1] if args.quick else LIGHTINGS)
            timing["noise_check"] = round(time.perf_counter() - t_nc, 1)
    timing["train_and_eval_this_run"] = round(time.perf_counter() - t_train, 1)
    timing["total_this_run"] = round(time.perf_counter() - t_start, 1)
    models = {r["condition"]: load_model(args, r) for r in runs if r["seed"] == 0}
    res = write_outputs(args, out, data, test, runs, nc, timing, models)
    log(f"wrote {out}/results.json, table.md, miou_vs_mor.png, examples.png "
        f"({time.perf_counter() - t_start:.0f} s)")
    print(table_md(res))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
