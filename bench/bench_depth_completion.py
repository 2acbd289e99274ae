"""Benchmark: stereoscopic depth completion on a 2048x1024 Cityscapes frame, one core.

Prints a median-of-N table of the stages (SLIC, photo-consistency mask, RANSAC planes, descriptors +
greedy assignment, plane application, total) next to the ``nearest`` baseline timed in the same
run, and the measured GNU Octave time of the reference implementation (105-193 s per frame on
2 contended cores; 136-193 s for the demo frames; docs/reference_algorithms.md#reference-timings).

Uses the hamburg_000000_046078 frame from ../shared/data when present (licensed data, read in
place), else a synthetic 2048x1024 stereo scene.

Usage::

    .venv/bin/python bench/bench_depth_completion.py [--repeat 3] [--synthetic]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FRAME = "hamburg_000000_046078"
OCTAVE_S = "136-193"


def _load_frame():
    root = Path(os.environ.get("FOGSIM_SHARED_DATA", REPO.parent / "shared" / "data")) / "cityscapes" / FRAME
    if not root.exists():
        return None
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_image_raw, read_rgb

    return (read_rgb(root / f"{FRAME}_leftImg8bit.png"), read_rgb(root / f"{FRAME}_rightImg8bit.png"),
            read_image_raw(root / f"{FRAME}_disparity.png"), read_camera_json(root / f"{FRAME}_camera.json"),
            FRAME)


def _synthetic():
    sys.path.insert(0, str(REPO))
    from tests.image.test_depth_completion import make_scene

    s = make_scene(1024, 2048)
    return s["left"], s["right"], s["p"], s["cam"], "synthetic 2048x1024 (two walls + sky)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--synthetic", action="store_true", help="ignore ../shared/data")
    args = ap.parse_args(argv)

    from fogsim.image.depth_completion import complete_depth_nearest, complete_depth_stereoscopic

    data = None if args.synthetic else _load_frame()
    if data is None:
        data = _synthetic()
    left, right, p, cam, name = data

    # warm-up: numba compilation / cache load
    complete_depth_stereoscopic(left, right, p, cam, rng=0)
    stages = ("slic", "mask", "ransac", "assignment", "apply", "total")
    wall: dict[str, list[float]] = {k: [] for k in (*stages, "nearest")}
    cpu: dict[str, list[float]] = {k: [] for k in (*stages, "nearest")}
    info = {}
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    for i in range(args.repeat):
        res = complete_depth_stereoscopic(left, right, p, cam, rng=i)
        info = res.info
        for k in stages:
            wall[k].append(res.info["timings_s"][k])
            cpu[k].append(res.info["cpu_s"][k])
        t, c = time.perf_counter(), time.process_time()
        complete_depth_nearest(p, cam)
        wall["nearest"].append(time.perf_counter() - t)
        cpu["nearest"].append(time.process_time() - c)

    print(f"frame: {name}  ({left.shape[1]}x{left.shape[0]}), {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, one thread, median of {args.repeat}, load average {load0:.2f}")
    print(f"K={info['K']} visible={info['visible_segments']} invisible={info['invisible_segments']} "
          f"|M_L|={info['n_unreliable']} RANSAC iterations={info['ransac_iterations']}")
    print(f"{'stage':<28}{'wall s':>9}{'(min)':>9}{'CPU s':>9}{'(min)':>9}")
    labels = {"slic": "SLIC", "mask": "photo-consistency mask", "ransac": "RANSAC planes",
              "assignment": "descriptors + assignment", "apply": "apply planes",
              "total": "total (stereoscopic)", "nearest": "'nearest' baseline"}
    for k in (*stages, "nearest"):
        print(f"{labels[k]:<28}{statistics.median(wall[k]):>9.3f}{min(wall[k]):>9.3f}"
              f"{statistics.median(cpu[k]):>9.3f}{min(cpu[k]):>9.3f}")
    print(f"{'Octave reference (measured)':<28}{OCTAVE_S:>9}  (2 contended cores)")
    print("CPU s is process time: the honest figure when other jobs share the cores.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
