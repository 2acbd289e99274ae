"""Benchmark of the camera capture pipeline against euler-preprocess's (median of several runs).

Not a test; run: python bench/bench_capture.py [--reps 5]. euler-preprocess (MIT) is installed
from the package registry into ~/.cache/fogsim-bench/euler-preprocess on the first run (about
100 MB with its dependencies) and imported from there; nothing is installed into the environment.
Both pipelines run on the same 2048x1024 frame, interleaved (fogsim, euler, fogsim, ...), one
thread each.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

EULER_DIR = Path.home() / ".cache" / "fogsim-bench" / "euler-preprocess"
EULER_VERSION = "3.17.0"


def _euler():
    if not (EULER_DIR / "euler_preprocess").is_dir():
        print(f"# installing euler-preprocess=={EULER_VERSION} into {EULER_DIR} ...", flush=True)
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--target", str(EULER_DIR),
                        f"euler-preprocess=={EULER_VERSION}"], check=True)
    sys.path.insert(0, str(EULER_DIR))
    from euler_preprocess.fog.capture import CaptureArtifactPipeline, CaptureContext

    return CaptureArtifactPipeline.from_config({"capture": True}), CaptureContext


def _frame() -> np.ndarray:
    p = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cityscapes" / \
        "hamburg_000000_046078" / "hamburg_000000_046078_leftImg8bit.png"
    if p.is_file():
        import cv2

        return cv2.imread(str(p))[..., ::-1].astype(np.float32) / 255.0
    y, x = np.mgrid[0:1024, 0:2048].astype(np.float32)
    return np.stack([0.5 + 0.4 * np.sin(x / 50), 0.5 + 0.4 * np.cos(y / 40), 0.5 + 0.3 * np.sin((x + y) / 70)], -1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--no-euler", action="store_true", help="skip the peer")
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    from fogsim.camera.camera_model import camera_preset, capture, sample_camera
    from fogsim.camera.isp import apply_ccm
    from fogsim.camera.unprocess import unprocess_to_linear

    srgb = _frame()
    cams = ["ideal", "automotive", "cityscapes", "phone"]
    radiance = {}
    for c in cams:
        cam = camera_preset(c)
        lin = unprocess_to_linear(srgb, cam.isp)
        radiance[c] = np.maximum(apply_ccm(lin, np.asarray(cam.isp.ccm_cam_to_srgb)), 0).astype(np.float32)
    peer = None if args.no_euler else _euler()
    times: dict[str, list[float]] = {c: [] for c in cams}
    times["automotive, a sampled camera per call (augmentation)"] = []
    times["unprocess (automotive ISP)"] = []
    if peer:
        times["euler-preprocess capture ('camera' preset)"] = []
    cpu: dict[str, list[float]] = {k: [] for k in times}  # process CPU time: robust to other jobs

    def timed(key, fn):
        t, c = time.perf_counter(), time.process_time()
        fn()
        times[key].append(time.perf_counter() - t)
        cpu[key].append(time.process_time() - c)

    for c in cams:  # warm-up
        capture(radiance[c], c, 0)
    if peer:
        peer[0].apply_np(srgb, peer[1](rng=np.random.default_rng(0)))
    for rep in range(args.reps):
        for c in cams:
            timed(c, lambda c=c, rep=rep: capture(radiance[c], c, rep, luminance_scale_cd_m2=3000.0))
        sampled = sample_camera(np.random.default_rng(100 + rep), "automotive")
        timed("automotive, a sampled camera per call (augmentation)",
              lambda cam=sampled, rep=rep: capture(radiance["automotive"], cam, rep, luminance_scale_cd_m2=3000.0))
        timed("unprocess (automotive ISP)", lambda: unprocess_to_linear(srgb, camera_preset("automotive").isp))
        if peer:
            timed("euler-preprocess capture ('camera' preset)",
                  lambda rep=rep: peer[0].apply_np(srgb, peer[1](rng=np.random.default_rng(rep))))
    try:
        cpu_name = [ln.split(":", 1)[1].strip() for ln in subprocess.run(
            ["lscpu"], capture_output=True, text=True).stdout.splitlines() if ln.startswith("Model name")][0]
    except Exception:  # noqa: BLE001
        cpu_name = platform.processor()
    load = os.getloadavg()[0]
    print(f"# capture of a {srgb.shape[1]}x{srgb.shape[0]} frame, median of {args.reps} interleaved "
          f"rounds, one thread; CPU: {cpu_name}; load average {load:.1f}")
    print(f"{'case':48s} {'wall ms':>9s} {'CPU ms':>9s}")
    med = {k: 1e3 * float(np.median(v)) for k, v in times.items()}
    med_cpu = {k: 1e3 * float(np.median(v)) for k, v in cpu.items()}
    for k, v in med.items():
        label = f"fogsim capture, camera {k!r}" if k in cams else k
        print(f"{label:48s} {v:9.1f} {med_cpu[k]:9.1f}")
    if peer:
        e = med["euler-preprocess capture ('camera' preset)"]
        ec = med_cpu["euler-preprocess capture ('camera' preset)"]
        print(f"speed-up of fogsim 'automotive' over euler-preprocess: {e / med['automotive']:.1f}x wall, "
              f"{ec / med_cpu['automotive']:.1f}x CPU")


if __name__ == "__main__":
    main()
