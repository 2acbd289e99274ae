"""Benchmark: one Foggy Cityscapes(-DBF) frame end to end (the dataset generator's per-frame
function), one core: stereoscopic depth completion, 3 betas x {guided, DBF}, PNG writes.

Reports seconds per frame (fresh and with the depth cache), frames per hour per core, and the
speed-up over the reference Octave pipeline, whose per-frame time is assembled from its measured
stages (docs/reference_algorithms.md#reference-timings: depth completion 136-193 s, guided filter
1.4-6.5 s and DBF 6.4-34.5 s per beta): fixed constants, no baseline measured in the run. Needs
the real frame (left and right images, disparity, camera) in ../shared/data: without it, it
prints "skipped" and exits 0 (the stereoscopic completion needs a real stereo pair).
Run: ``.venv/bin/python bench/bench_cityscapes.py [--repeat 3]``.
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
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

REPO = Path(__file__).resolve().parents[1]
SRC = REPO.parent / "shared" / "data" / "cityscapes" / "hamburg_000000_046078"
FRAME = "hamburg_000000_046078"
OCTAVE_LO = 136 + 3 * 1.4 + 3 * 6.4
OCTAVE_HI = 193 + 3 * 6.5 + 3 * 34.5


def build_tree(root: Path) -> None:
    for folder, suffix in (("leftImg8bit", "leftImg8bit.png"), ("rightImg8bit", "rightImg8bit.png"),
                           ("disparity", "disparity.png"), ("camera", "camera.json"),
                           ("gtFine", "gtFine_instanceIds.png")):
        d = root / folder / "train" / "hamburg"
        d.mkdir(parents=True)
        (d / f"{FRAME}_{suffix}").symlink_to(SRC / f"{FRAME}_{suffix}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if not SRC.exists():
        print(f"skipped: {SRC} not available (needs the licensed reference frame)")
        return 0
    from fogsim.cpuinfo import cpu_name
    from fogsim.datasets.cityscapes import discover_frames, make_tasks, process_frame

    with tempfile.TemporaryDirectory() as tmp:
        root, out = Path(tmp) / "cs", Path(tmp) / "out"
        build_tree(root)
        frames = discover_frames(root, ("train",))
        (task,) = make_tasks(root, out, frames, betas=[0.005, 0.01, 0.02], refinements=["guided", "dbf"],
                             depth_method="stereoscopic", seed=0)
        process_frame(task)  # warm-up: numba compilation
        fresh, cached, depth_s, fog_s = [], [], [], []
        for _ in range(args.repeat):
            shutil.rmtree(out)
            t = time.perf_counter()
            rec = process_frame(task)
            fresh.append(time.perf_counter() - t)
            depth_s.append(rec["timings_s"]["depth"])
            fog_s.append(rec["timings_s"]["fog"])
            t = time.perf_counter()
            process_frame(task)
            cached.append(time.perf_counter() - t)
    med = lambda v: float(np.median(v))  # noqa: E731
    f = med(fresh)
    print(f"\nFoggy Cityscapes(-DBF) per frame, 2048x1024, 3 betas x (guided + DBF), one core "
          f"({cpu_name()}), median of {args.repeat}")
    print(f"{'stage':48s} {'fogsim s':>9s} {'Octave ref s':>14s}")
    print(f"{'depth completion (stereoscopic)':48s} {med(depth_s):9.2f} {'136-193':>14s}")
    print(f"{'6 transmittance maps + 6 foggy images + PNGs':48s} {med(fog_s):9.2f} "
          f"{'24-123':>14s}")
    print(f"{'whole frame, fresh':48s} {f:9.2f} {f'{OCTAVE_LO:.0f}-{OCTAVE_HI:.0f}':>14s}")
    print(f"{'whole frame, depth cached':48s} {med(cached):9.2f}")
    print(f"frames per hour per core: {3600 / f:.0f} (reference: {3600 / OCTAVE_HI:.0f}-{3600 / OCTAVE_LO:.0f}); "
          f"speed-up {OCTAVE_LO / f:.0f}-{OCTAVE_HI / f:.0f}x")
    print(f"whole Foggy Cityscapes-DBF refined (550 frames): {550 * f / 3600:.2f} core-hours; "
          f"trainvaltest (5000 frames): {5000 * f / 3600:.1f} core-hours")
    return 0


if __name__ == "__main__":
    sys.exit(main())
