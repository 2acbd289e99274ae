"""Night fog at 2048x1024 with 50 lights: light airlight, glow + blur, the whole NIGHT fog_image,
and the constant-airlight physical fog_image as the baseline (median of several runs, one core:
the kernels are numba ``parallel=False``; pin OpenCV with ``cv2.setNumThreads(1)``).

    python bench/bench_night.py [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from fogsim import Fog
from fogsim.camera import Intrinsics
from fogsim.camera.geometry import z_depth_to_distance
from fogsim.image import NIGHT, PHYSICAL, ImageGeometry, LightSource, NightConfig, fog_image
from fogsim.image.night import glow_image, light_airlight_image, multiple_scattering_blur


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    h, w = 1024, 2048
    k = Intrinsics(2262.0, 2265.0, 1096.0, 513.0)
    rng = np.random.default_rng(0)
    z = np.full((h, w), 60.0)
    z[:300] = np.inf
    z[600:] = np.linspace(60.0, 4.0, h - 600)[:, None]
    dist = z_depth_to_distance(z, k)
    img = rng.integers(0, 60, (h, w, 3), dtype=np.uint8)
    lights = [LightSource((rng.uniform(-25, 25), rng.uniform(-7, 1), rng.uniform(4, 90)),
                          rng.uniform(500, 8000)) for _ in range(50)]
    fog = Fog.from_mor(60.0)
    beta = fog.sigma_t_per_m
    geo = ImageGeometry.from_depth(z, k)
    lin = rng.random((h, w, 3)).astype(np.float32)
    cfg = NIGHT.with_(airlight=0.05, night=NightConfig(detect_lights=False))
    cases = {
        "baseline: physical fog_image (constant airlight)":
            lambda: fog_image(img, geo, fog, PHYSICAL.with_(airlight=0.05)),
        "light airlight, 50 isotropic points (table)":
            lambda: light_airlight_image((h, w), k, dist, lights, beta),
        "glow (APSF splat)": lambda: glow_image((h, w), k, dist, lights, beta),
        "multiple-scattering blur": lambda: multiple_scattering_blur(lin, beta * dist, k.fx),
        "NIGHT fog_image, 50 lights (all terms)": lambda: fog_image(img, geo, fog, cfg, lights=lights),
    }
    print(f"{'case':<52} {'median s':>9} {'min s':>7}")
    for name, fn in cases.items():
        fn()  # compile / warm up
        ts = []
        for _ in range(a.runs):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        print(f"{name:<52} {statistics.median(ts):9.3f} {min(ts):7.3f}")


if __name__ == "__main__":
    main()
