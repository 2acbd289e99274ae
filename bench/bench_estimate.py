"""Benchmark of ``fogsim.estimate.estimate_fog_directional`` (median of interleaved runs). Not a
test; run: python bench/bench_estimate.py [--rounds N]

A procedural street by day (ray caster) fogged by the fit's own model at 512 x 256 and
2048 x 1024, and the same street at night fogged by fogsim's ``NIGHT`` model with its lights
(512 x 256). Cases, interleaved round by round:

* ``default``: the fit as shipped (a grid and bounded searches, the trimmed refit, then the
  block-bootstrap interval, ``ci="bootstrap"``);
* ``ci=none``: the same without the interval;
* ``trim=0``: one fit;
* ``dense lstsq``: the baseline, the same one fit with each beta's linear coefficients solved
  by a dense ``numpy.linalg.lstsq`` of the (3n, 36) design (the solver before the block
  structure was used);
* ``night, lights``: the night frame with the scene's lights in the fit (``lights=``).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np


def _dense_profile(Y, Jt, veil, y, extra):
    """The baseline solver: the dense design and ``lstsq`` (coefficients as ``_profile_linear``)."""
    from fogsim.estimate.directional import _design_rows

    X = _design_rows(Y, Jt, veil, extra)
    return np.linalg.lstsq(X.reshape(-1, X.shape[-1]), y.ravel(), rcond=None)[0]


def _day_case(w: int, h: int):
    from fogsim.estimate.disentangle import airlight_basis
    from fogsim.estimate.directional import surface_extent_rad
    from fogsim.physics.multiple_scattering import wide_angle_factor
    from fogsim.scene import default_intrinsics, generate_street_scene, render_camera

    scene = generate_street_scene(1)
    k = default_intrinsics(w, h)
    r = render_camera(scene, k, width=w, height=h)
    clear = np.asarray(r.rgb_linear, np.float64)
    d = np.asarray(r.distance_m, np.float64)
    dirs, _ = scene.camera.pixel_rays(k, w, h)
    Y = airlight_basis(dirs, "directional")
    a = np.zeros((9, 3))
    a[0], a[1], a[3] = (0.8, 0.85, 0.9), 0.1, 0.15
    s = np.zeros(9)
    s[0], s[3] = 0.6, 0.1
    eta = wide_angle_factor(surface_extent_rad(d, 1.0 / k.fx), 0.87)
    t = np.where(np.isfinite(d), np.exp(-0.02 * eta * np.where(np.isfinite(d), d, 0.0)), 0.0)[..., None]
    foggy = (Y @ s)[..., None] * clear * t + (Y @ a) * (1 - t)
    return foggy, d, clear, dirs, 1.0 / k.fx


def _night_case(w: int, h: int):
    from fogsim import Fog
    from fogsim.camera.geometry import ray_directions
    from fogsim.image import NIGHT, ImageGeometry, fog_image
    from fogsim.image.lights import lights_from_scene
    from fogsim.scene import default_intrinsics, generate_street_scene, render_camera

    scene = generate_street_scene(0)
    k = default_intrinsics(w, h)
    cam = render_camera(scene, k, lighting="night")
    lights = lights_from_scene(scene)
    geo = ImageGeometry.from_distance(cam.distance_m, intrinsics=k)
    foggy = fog_image(cam.rgb_srgb, geo, Fog.from_mor(80.0), NIGHT, lights=lights, airlight=0.05).foggy
    return foggy, cam.distance_m, cam.rgb_srgb, ray_directions((h, w), k), 1.0 / k.fx, lights, k


def main() -> None:
    import fogsim.estimate.directional as D

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    fast = D._profile_linear

    def run(case, solver=fast, **kw):
        def call():
            D._profile_linear = solver
            try:
                foggy, d, clear, dirs, pix = case[:5]
                return D.estimate_fog_directional(foggy, d, clear, dirs, pixel_angle_rad=pix, **kw)
            finally:
                D._profile_linear = fast
        return call

    cases = []
    for w, h in ((512, 256), (2048, 1024)):
        day = _day_case(w, h)
        cases += [(f"day {w}x{h}, default (with the interval)", run(day)),
                  (f"day {w}x{h}, ci=none", run(day, ci="none")),
                  (f"day {w}x{h}, trim=0, ci=none", run(day, trim=0.0, ci="none")),
                  (f"day {w}x{h}, dense lstsq (baseline), trim=0, ci=none",
                   run(day, _dense_profile, trim=0.0, ci="none"))]
    night = _night_case(512, 256)
    lit = {"lights": night[5], "intrinsics": night[6], "white_nits": 10.0, "wide_angle": False}
    cases += [("night 512x256, lights (with the interval)", run(night, **lit)),
              ("night 512x256, lights, ci=none", run(night, ci="none", **lit))]
    for _, fn in cases:  # warm-up (numba kernels of the lights)
        fn()
    times: dict[str, list[float]] = {name: [] for name, _ in cases}
    errs: dict[str, float] = {}
    for _ in range(args.rounds):
        for name, fn in cases:
            t = time.perf_counter()
            e = fn()
            times[name].append(time.perf_counter() - t)
            truth = 0.02 if name.startswith("day") else np.log(20.0) / 80.0
            errs[name] = e.beta_per_m / truth - 1.0
    print(f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}; "
          f"median of {args.rounds} interleaved rounds")
    print("| case | median s | min s | max s | beta error |")
    print("|---|---|---|---|---|")
    for name, v in times.items():
        print(f"| {name} | {np.median(v):.2f} | {min(v):.2f} | {max(v):.2f} | {100 * errs[name]:+.2f} % |")
    for w in (512, 2048):
        base = np.median(times[f"day {w}x{w // 2}, dense lstsq (baseline), trim=0, ci=none"])
        one = np.median(times[f"day {w}x{w // 2}, trim=0, ci=none"])
        print(f"{w}x{w // 2}: one fit {base / one:.1f}x faster than the dense-lstsq baseline; the interval "
              f"adds {np.median(times[f'day {w}x{w // 2}, default (with the interval)']) - np.median(times[f'day {w}x{w // 2}, ci=none']):.2f} s")


if __name__ == "__main__":
    main()
