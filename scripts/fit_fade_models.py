"""Fit the FADE fog-free and foggy Gaussians on fogsim's own data and write them as a module.

Recipe (seeded, nothing downloaded; ``docs/estimate.md#the-fade-models-recipe``):

* fog-free corpus: ``--train`` procedural streets (:func:`fogsim.scene.generate_street_scene`,
  seeds 0 .. N-1) ray-cast by :func:`fogsim.scene.render_camera` at ``--size`` (day, auto
  exposure), and each view mirrored left-right;
* foggy corpus: the same views fogged by :func:`fogsim.image.fog_image` with
  ``--foggy-per-scene`` (3) dense fogs each, MOR log-uniform in ``--foggy-mor`` (5-80 m), drawn
  by ``default_rng([seed, scene])``, the physical and the Foggy Cityscapes configs in turn
  (``(scene + k) % 2``), mirrored as well. Until 2026-12 one fog of 25-80 m per scene: images
  denser than that corpus moved away from it and the density ``D_f / (D_ff + 1)`` fell again
  (7 of 12 held-out series within MOR 20-70 m at 512 x 256);
* each corpus: the 12 features of every 8x8 patch (:func:`fogsim.estimate.fade.fade_features`),
  one Gaussian (mean, covariance) over all patches;
* held out: ``--test`` streets (seeds 1000 ..), clear and fogged at MOR 1000 / 300 / 100 / 50 m
  (physical and Foggy Cityscapes configs): the Spearman rank correlation of the density with the
  fog (clear < 1000 < 300 < 100 < 50) per scene and config; and the dense series MOR 300 / 200 /
  100 / 70 / 50 / 30 / 20 m, whether the density rises at every step; with ``../shared/data``
  present, the same on the real Cityscapes frame (printed, never stored: the data's licence;
  ``--json`` leaves it out).

``--write`` and ``--json`` are checked before any work (a missing folder is created, a file in the
way or a read-only folder is refused) and written atomically.

Usage::

    python scripts/fit_fade_models.py --write src/fogsim/estimate/_fade_models.py
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from fogsim import Fog, __version__
from fogsim.estimate.fade import FEATURE_NAMES, FadeModel, fade_features, fade_score
from fogsim.image.pipeline import FOGGY_CITYSCAPES, PHYSICAL, ImageGeometry, fog_image
from fogsim.scene import generate_street_scene, render_camera

TEST_MORS = (1000.0, 300.0, 100.0, 50.0)
#: The dense held-out series: the density must rise at every step.
DENSE_MORS = (300.0, 200.0, 100.0, 70.0, 50.0, 30.0, 20.0)
TEST_SEED0 = 1000


def view(seed: int, size: tuple[int, int]):
    return render_camera(generate_street_scene(seed), width=size[0], height=size[1])


def fogged(v, mor: float, config) -> np.ndarray:
    geo = ImageGeometry.from_depth(v.z_depth_m, v.intrinsics)
    return fog_image(v.rgb_srgb, geo, Fog.from_mor(mor), config).foggy


def corpus_features(images: list[np.ndarray]) -> np.ndarray:
    return np.concatenate([fade_features(im) for im in images])


def spearman(x, y) -> float:
    from scipy.stats import spearmanr

    return float(spearmanr(x, y).statistic)


def evaluate(models, seeds, size) -> dict:
    """Per held-out scene and config: densities at clear + TEST_MORS and their Spearman with
    the fog's rank."""
    rows = []
    for s in seeds:
        v = view(s, size)
        for cname, cfg in (("physical", PHYSICAL), ("foggy_cityscapes", FOGGY_CITYSCAPES)):
            dens = [fade_score(v.rgb_srgb, models=models).density]
            dens += [fade_score(fogged(v, m, cfg), models=models).density for m in TEST_MORS]
            dense = [fade_score(fogged(v, m, cfg), models=models).density for m in DENSE_MORS]
            rows.append({"scene": s, "config": cname, "density": [round(x, 4) for x in dens],
                         "spearman": spearman(range(len(dens)), dens),
                         "dense_density": [round(x, 4) for x in dense],
                         "dense_rising": bool(all(b > a for a, b in zip(dense, dense[1:])))})
    rho = [r["spearman"] for r in rows]
    return {"scenes": list(seeds), "mors_m": list(TEST_MORS), "dense_mors_m": list(DENSE_MORS),
            "views": rows, "spearman_mean": float(np.mean(rho)), "spearman_min": float(np.min(rho)),
            "fraction_spearman_1": float(np.mean([abs(r - 1.0) < 1e-9 for r in rho])),
            "fraction_dense_rising": float(np.mean([r["dense_rising"] for r in rows]))}


def evaluate_cityscapes(models) -> dict | None:
    root = REPO.parent / "shared" / "data" / "cityscapes" / "hamburg_000000_046078"
    if not root.is_dir():
        return None
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_rgb

    clear = read_rgb(root / "hamburg_000000_046078_leftImg8bit.png")
    k = read_camera_json(root / "hamburg_000000_046078_camera.json")
    depth = np.load(root / "reference" / "hamburg_000000_046078_depth_stereoscopic_float64.npz")["depth_map"]
    geo = ImageGeometry.from_depth(depth, k)
    dens = [fade_score(clear, models=models).density]
    for m in TEST_MORS:
        dens.append(fade_score(fog_image(clear, geo, Fog.from_mor(m), FOGGY_CITYSCAPES).foggy, models=models).density)
    return {"density": [round(x, 4) for x in dens], "spearman": spearman(range(len(dens)), dens)}


def _lit(a: np.ndarray) -> str:
    """A float array as a nested Python list literal (repr: round-trips exactly)."""
    if a.ndim == 1:
        return "[" + ", ".join(repr(float(v)) for v in a) + "]"
    return "[\n" + "".join(f"    {_lit(r)},\n" for r in a) + "]"


def write_module(path: Path, ff: FadeModel, fg: FadeModel, recipe: dict, held_out: dict) -> None:
    held = {k: (round(v, 6) if isinstance(v, float) else v) for k, v in held_out.items() if k != "views"}
    text = f'''"""FADE Gaussians fitted by ``scripts/fit_fade_models.py`` -- generated, do not edit.

Recipe: {json.dumps(recipe, sort_keys=True)}
Features: {", ".join(FEATURE_NAMES)}.
"""

# fmt: off
RECIPE = {recipe!r}
HELD_OUT = {held!r}
FOGFREE_N_IMAGES = {ff.n_images}
FOGFREE_N_PATCHES = {ff.n_patches}
FOGFREE_MEAN = {_lit(ff.mean)}
FOGFREE_COV = {_lit(ff.cov)}
FOGGY_N_IMAGES = {fg.n_images}
FOGGY_N_PATCHES = {fg.n_patches}
FOGGY_MEAN = {_lit(fg.mean)}
FOGGY_COV = {_lit(fg.cov)}
# fmt: on
'''
    from fogsim.io.atomic import atomic_write_text

    atomic_write_text(path, text)


def check_outputs(ap: argparse.ArgumentParser, a: argparse.Namespace) -> None:
    """Refuse, before any work, a ``--write`` / ``--json`` path that cannot be written (a folder, a
    file in the way of its folder, a read-only folder) or that both name; a missing folder is fine
    (the atomic write creates it)."""
    from fogsim.errors import FogsimInputError
    from fogsim.io.atomic import check_output_path

    try:
        for opt, p in (("--write", a.write), ("--json", a.json)):
            if p:
                check_output_path(p, opt)
    except FogsimInputError as exc:
        ap.error(str(exc))
    if a.write and a.json and Path(a.write).resolve() == Path(a.json).resolve():
        ap.error(f"--write {a.write} and --json {a.json}: the same file; expected two names")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", type=int, default=32, help="training streets (seeds 0 .. N-1)")
    ap.add_argument("--test", type=int, default=12, help="held-out streets (seeds 1000 ..)")
    ap.add_argument("--size", default="512x256", help="render size WxH (default 512x256)")
    ap.add_argument("--foggy-mor", type=float, nargs=2, default=(5.0, 80.0), metavar=("LO", "HI"),
                    help="MOR range of the foggy corpus in metres (log-uniform; default 5-80)")
    ap.add_argument("--foggy-per-scene", type=int, default=3, metavar="K",
                    help="foggy images per training scene (default 3)")
    ap.add_argument("--seed", type=int, default=16, help="run seed of the foggy corpus' draws")
    ap.add_argument("--write", metavar="PY", help="write the models as this Python module")
    ap.add_argument("--json", metavar="J", help="write the held-out evaluation as JSON")
    a = ap.parse_args(argv)
    check_outputs(ap, a)
    size = tuple(int(v) for v in a.size.lower().split("x"))
    t0 = time.perf_counter()
    clear_imgs, foggy_imgs, mors = [], [], []
    if a.foggy_per_scene < 1:
        ap.error(f"--foggy-per-scene {a.foggy_per_scene}: expected an int >= 1")
    for s in range(a.train):
        v = view(s, size)
        rng = np.random.default_rng([a.seed, s])
        clear_imgs += [v.rgb_srgb, v.rgb_srgb[:, ::-1]]
        for k in range(a.foggy_per_scene):
            mor = float(math.exp(rng.uniform(math.log(a.foggy_mor[0]), math.log(a.foggy_mor[1]))))
            cfg = PHYSICAL if (s + k) % 2 == 0 else FOGGY_CITYSCAPES
            f = fogged(v, mor, cfg)
            foggy_imgs += [f, f[:, ::-1]]
            mors.append(round(mor, 2))
    ff = FadeModel.fit(corpus_features(clear_imgs), n_images=len(clear_imgs))
    fg = FadeModel.fit(corpus_features(foggy_imgs), n_images=len(foggy_imgs))
    t_fit = time.perf_counter() - t0
    held = evaluate((ff, fg), range(TEST_SEED0, TEST_SEED0 + a.test), size)
    recipe = {"train_scenes": [0, a.train - 1], "size": list(size), "mirrored": True,
              "foggy_mor_m": list(a.foggy_mor), "foggy_per_scene": a.foggy_per_scene, "seed": a.seed,
              "configs": ["physical", "foggy_cityscapes"],
              "patch": 8, "fogsim_version": __version__}
    print(f"fitted on {ff.n_images} + {fg.n_images} images ({ff.n_patches} + {fg.n_patches} patches) "
          f"in {t_fit:.1f} s; foggy MORs {mors}")
    for r in held["views"]:
        print(f"  held-out scene {r['scene']} {r['config']:16s} density clear,1000,300,100,50 m: "
              f"{r['density']}  spearman {r['spearman']:.2f}; MOR 300..20 m {r['dense_density']}"
              f"{'' if r['dense_rising'] else '  NOT RISING'}")
    print(f"held-out Spearman: mean {held['spearman_mean']:.3f}, min {held['spearman_min']:.3f}, "
          f"{100 * held['fraction_spearman_1']:.0f} % of views exactly 1; density rising over MOR "
          f"300..20 m in {100 * held['fraction_dense_rising']:.0f} % of the series")
    cs = evaluate_cityscapes((ff, fg))
    if cs is not None:
        print(f"real Cityscapes frame (Foggy Cityscapes config): density {cs['density']} spearman {cs['spearman']:.2f}")
    if a.write:
        write_module(Path(a.write), ff, fg, recipe, held)
        print(f"wrote {a.write}")
    if a.json:
        from fogsim.io.atomic import atomic_write_text

        # the Cityscapes frame's numbers stay out: the data's licence forbids redistributing it
        atomic_write_text(a.json, json.dumps({"recipe": recipe, "held_out": held}, indent=1) + "\n")
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
