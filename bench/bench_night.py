"""Night fog at 2048x1024 with 50 lights: light airlight (isotropic points; HG points; HG with 25 of
the lights narrow 10-degree headlight spots), glow, blur, glow + blur, the whole NIGHT fog_image
(HG, the default), and the constant-airlight physical fog_image as the baseline, all in the same run and
interleaved (round-robin: every case once per round), median of the rounds, on one core (numba
kernels are ``parallel=False`` and pinned with ``numba.set_num_threads(1)``; OpenCV with
``cv2.setNumThreads(1)``). Wall and process CPU time are both reported: on a shared machine the CPU
time is the steadier one.

    python bench/bench_night.py [--runs 7] [--exact]

``--exact`` also prints the accuracy of the fast light airlight against ``method="exact"``, isotropic
and HG (slow: a few minutes; HG's exact is per-pixel quadrature).
"""

from __future__ import annotations

import dataclasses

import argparse
import os
import statistics
import time

import cv2
import numba
import numpy as np

from fogsim import Fog
from fogsim.camera import Intrinsics
from fogsim.camera.geometry import z_depth_to_distance
from fogsim.image import (
    NIGHT,
    PHYSICAL,
    ImageGeometry,
    LightSource,
    NightConfig,
    fog_image,
)
from fogsim.image.night import (
    glow_image,
    light_airlight_image,
    multiple_scattering_blur,
)


def scene():
    """The benchmark scene: sky, a wall at 60 m, a ground plane from 60 m to 4 m, 50 lamps."""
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
    return h, w, k, z, dist, img, lights, rng


def headlight_scene(lights):
    """The benchmark's lights with every second one a headlight: a 10-degree spot (2-degree soft
    edge) pointing along the road, toward or away from the camera."""
    import math

    r = np.random.default_rng(5)
    out = []
    for i, li in enumerate(lights):
        if i % 2:
            d = (r.uniform(-0.3, 0.3), r.uniform(0.0, 0.3), r.choice([-1.0, 1.0]))
            out.append(LightSource(li.position_m, li.intensity_cd, kind="spot", direction=d,
                                   cone_half_angle_rad=math.radians(10), falloff_rad=math.radians(2)))
        else:
            out.append(li)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--exact", action="store_true", help="accuracy against method='exact' (slow)")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    numba.set_num_threads(1)
    h, w, k, z, dist, img, lights, rng = scene()
    spots = headlight_scene(lights)
    fog = Fog.from_mor(60.0)
    g = fog.hg_g
    beta = fog.sigma_t_per_m
    geo = ImageGeometry.from_depth(z, k)
    lin = rng.random((h, w, 3)).astype(np.float32)
    tau = beta * dist
    cfg = NIGHT.with_(airlight=0.05, night=NightConfig(detect_lights=False, glow=True, blur=True))  # every term on
    preset = NIGHT.with_(airlight=0.05, night=dataclasses.replace(NIGHT.night, detect_lights=False))

    def glow_blur():
        g = glow_image((h, w), k, dist, lights, beta)
        g += lin
        return multiple_scattering_blur(g, tau, k.fx)

    cases = {
        "baseline: physical fog_image (constant airlight)":
            lambda: fog_image(img, geo, fog, PHYSICAL.with_(airlight=0.05)),
        "light airlight, 50 isotropic points (table)":
            lambda: light_airlight_image((h, w), k, dist, lights, beta),
        f"light airlight, 50 HG points, g={g} (table)":
            lambda: light_airlight_image((h, w), k, dist, lights, beta, g=g),
        "light airlight, HG, 25 points + 25 headlight spots":
            lambda: light_airlight_image((h, w), k, dist, spots, beta, g=g),
        "glow (APSF splat)": lambda: glow_image((h, w), k, dist, lights, beta),
        "multiple-scattering blur": lambda: multiple_scattering_blur(lin, tau, k.fx),
        "glow + blur": glow_blur,
        "NIGHT fog_image, 50 lights (all terms, HG)": lambda: fog_image(img, geo, fog, cfg, lights=lights),
        "NIGHT preset fog_image, 50 lights (the default terms)":
            lambda: fog_image(img, geo, fog, preset, lights=lights),
    }
    for fn in cases.values():
        fn()  # compile / warm up (numba cache, APSF nodes)
    wall: dict[str, list[float]] = {n: [] for n in cases}
    cpu: dict[str, list[float]] = {n: [] for n in cases}
    load0 = os.getloadavg()[0]
    for _ in range(a.runs):
        for name, fn in cases.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    load1 = os.getloadavg()[0]
    print(f"2048x1024, {a.runs} interleaved rounds, load average {load0:.1f} -> {load1:.1f}")
    print(f"| {'case':<52} | wall median s | wall min s | CPU median s |")
    print(f"|{'-' * 54}|---------------|------------|--------------|")
    for name in cases:
        print(f"| {name:<52} | {statistics.median(wall[name]):13.3f} | {min(wall[name]):10.3f} "
              f"| {statistics.median(cpu[name]):12.3f} |")
    if a.exact:
        for name, ls, gg in (("isotropic points", lights, 0.0), ("HG points", lights, g),
                             ("HG points + headlights", spots, g)):
            ex = light_airlight_image((h, w), k, dist, ls, beta, g=gg, method="exact")
            tb = light_airlight_image((h, w), k, dist, ls, beta, g=gg)
            rel = np.abs(tb - ex)[..., 1] / ex[..., 1]
            print(f"fast vs exact light airlight, {name} (G): median {np.median(rel):.2e}, "
                  f"p99 {np.quantile(rel, 0.99):.2e}, max {rel.max():.2e}")


if __name__ == "__main__":
    main()
