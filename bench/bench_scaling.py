"""Benchmark: cost per frame of each dataset command through its real runner and engine.

For `cityscapes` (2048x1024, 3 betas x guided + DBF, stereoscopic completion), `folders`
(2048x1024 image + metric depth, 3 MORs, linear light) and `render` (path-traced, clear + 1 MOR):
seconds per frame with the local engine (1 and 2 workers) and with Ray (a private one-node Ray
with 2 CPUs, the same code path as a cluster: preflight, runtime environment, per-task
scheduling), plus the engine's fixed costs (input hashing per frame, Ray start + preflight,
Ray per-task overhead). Frames are the real Cityscapes frame of ../shared/data replicated under
distinct ids (symlinks in a temporary folder); without the data it prints "skipped" and exits 0.
No baseline: a cost curve over engines and worker counts.
The numbers feed docs/scaling.md. Run: ``.venv/bin/python bench/bench_scaling.py [--repeat 3]``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SRC = REPO.parent / "shared" / "data" / "cityscapes" / "hamburg_000000_046078"
FRAME = "hamburg_000000_046078"
SUFFIXES = (("leftImg8bit", "leftImg8bit.png"), ("rightImg8bit", "rightImg8bit.png"),
            ("disparity", "disparity.png"), ("camera", "camera.json"), ("gtFine", "gtFine_instanceIds.png"))


def build_tree(root: Path, n: int) -> None:
    for i in range(n):
        fid = f"hamburg_{i:06d}_046078"
        for folder, suffix in SUFFIXES:
            d = root / folder / "train" / "hamburg"
            d.mkdir(parents=True, exist_ok=True)
            (d / f"{fid}_{suffix}").symlink_to(SRC / f"{FRAME}_{suffix}")


def build_folders(root: Path, n: int) -> Path:
    from fogsim.io.depth import read_camera_json, read_cityscapes_disparity
    from fogsim.image.depth_fill import fill_invalid_nearest

    cam = read_camera_json(SRC / f"{FRAME}_camera.json")
    depth = fill_invalid_nearest(read_cityscapes_disparity(SRC / f"{FRAME}_disparity.png", cam).depth_m)
    (root / "img").mkdir(parents=True)
    (root / "dep").mkdir()
    for i in range(n):
        (root / "img" / f"{i:04d}.png").symlink_to(SRC / f"{FRAME}_leftImg8bit.png")
        np.save(root / "dep" / f"{i:04d}.npy", depth.astype(np.float32))
    cfile = root / "cam.json"
    cfile.symlink_to(SRC / f"{FRAME}_camera.json")
    return cfile


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def per_frame(run, out: Path, frames: int, workers: int, repeat: int) -> tuple[float, float, float]:
    """Medians over ``repeat`` fresh runs of ``run(out)``: wall seconds per frame, seconds per frame
    inside a worker (the manifest's ``timings_s.total``) and the run's fixed cost (wall time not
    explained by the frames: pool or Ray start, preflight, imports and JIT compilation in fresh
    workers)."""
    import json

    wall, inner, fixed = [], [], []
    for _ in range(repeat):
        shutil.rmtree(out, ignore_errors=True)
        w = timed(lambda: run(out))
        recs = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines() if x.strip()]
        f = float(np.median([r["timings_s"]["total"] for r in recs]))
        wall.append(w / frames)
        inner.append(f)
        fixed.append(w - frames * f / workers)
    return float(np.median(wall)), float(np.median(inner)), float(np.median(fixed))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--frames", type=int, default=4, help="frames per run (default 4)")
    ap.add_argument("--no-render", action="store_true")
    ap.add_argument("--no-ray", action="store_true")
    args = ap.parse_args()
    if not SRC.exists():
        print(f"skipped: {SRC} not available (needs the licensed reference frame)")
        return 0
    warnings.simplefilter("ignore")
    from fogsim.cpuinfo import cpu_name
    from fogsim.datasets.cityscapes import discover_frames, frame_input_files, run_cityscapes
    from fogsim.datasets.fingerprint import inputs_record
    from fogsim.datasets.folders import run_folders

    have_ray = not args.no_ray
    if have_ray:
        try:
            import ray  # noqa: F401
        except ImportError:
            have_ray = False
    n = args.frames
    rows: list[tuple[str, str, float, float, float]] = []
    engines = [("local, 1 worker", "local", 1), ("local, 2 workers", "local", 2)]
    if have_ray:
        engines.append(("ray (one node, 2 CPUs)", "ray", 2))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        root = tmp / "cs"
        build_tree(root, n)
        frames = discover_frames(root, ("train",))
        files = [frame_input_files(root, f, "stereoscopic", ["guided", "dbf"]) for f in frames]
        hash_s = float(np.median([timed(lambda: [inputs_record(x) for x in files]) / n
                                  for _ in range(args.repeat)]))
        # warm-up: numba compilation in this process
        run_cityscapes(root, tmp / "warm", betas=[0.01], refinements=["guided", "dbf"], progress=False, limit=1)
        for label, engine, w in engines:
            rows.append(("cityscapes (3 betas x guided+DBF)", label, *per_frame(
                lambda out: run_cityscapes(root, out, betas=[0.005, 0.01, 0.02],
                                           refinements=["guided", "dbf"], workers=w, engine=engine,
                                           progress=False), tmp / "out_cs", n, w, args.repeat)))
        cam = build_folders(tmp / "fo", n)
        for label, engine, w in engines:
            rows.append(("folders (3 MORs, linear)", label, *per_frame(
                lambda out: run_folders(tmp / "fo" / "img", tmp / "fo" / "dep", out,
                                        mors=[600, 300, 150], camera=str(cam), workers=w,
                                        engine=engine, progress=False), tmp / "out_fo", n, w, args.repeat)))
        variant = None
        if not args.no_render:
            try:
                from fogsim.render._mitsuba import mitsuba_variant
                from fogsim.datasets.render import run_render_dataset

                variant = mitsuba_variant().variant()
            except Exception:  # noqa: BLE001 - no mitsuba: no render rows
                variant = None
        if variant:
            scenes = max(1, n // 2)
            for label, engine, w in engines:
                rows.append((f"render 256x128 16 spp clear+1 MOR ({variant})", label, *per_frame(
                    lambda out: run_render_dataset(out, scenes=scenes, lightings=["day", "night"],
                                                   mors=[150], spp=16, width=256, height=128,
                                                   workers=w, engine=engine, progress=False),
                    tmp / "out_r", 2 * scenes, w, args.repeat)))
        ray_fixed = ray_task = None
        if have_ray:
            import ray

            from fogsim.datasets.ray_engine import ray_preflight

            t0 = time.perf_counter()
            ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
            ray_preflight(ray, {"input root": (str(root), False), "output root": (str(tmp), True)})
            ray_fixed = time.perf_counter() - t0

            @ray.remote(num_cpus=1)
            def noop(x):
                return x

            ray.get([noop.remote(i) for i in range(20)])
            m = 400
            ray_task = timed(lambda: ray.get([noop.remote(i) for i in range(m)])) / m
            ray.shutdown()
    print(f"\nDataset commands ({cpu_name()}), {n} frames per run, medians of {args.repeat} runs")
    print(f"{'command':46s} {'engine':24s} {'wall s/frame':>12s} {'in-worker s/frame':>18s} "
          f"{'fixed s/run':>11s}")
    for cmd, label, wall, inner, fixed in rows:
        print(f"{cmd:46s} {label:24s} {wall:12.2f} {inner:18.2f} {fixed:11.1f}")
    print(f"input hashing (5 Cityscapes files, BLAKE2b): {hash_s * 1000:.1f} ms per frame")
    if ray_fixed is not None:
        print(f"ray start + preflight (private one-node Ray): {ray_fixed:.1f} s; "
              f"per-task overhead: {ray_task * 1000:.2f} ms (no-op tasks, 2 CPUs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
