"""Benchmark of the fused fast path of image fog (fogsim.image._fused.fog_u8_fused) on one core.

The whole call for a 2048x1024 uint8 RGB frame and its z-depth: distance from z-depth,
t = exp(-beta D), composition (linear light or the reference sRGB-value one) and 8-bit encoding,
with the depth statistics for validation. Compared in the same run with the unfused pieces the
pipeline uses today: ``z_depth_to_distance`` + ``transmittance`` + ``compose_fog``.

Two ways of timing each call (median of N):

* **tight**: the same frame and density again and again (hot caches).
* **interleaved**: calls alternate over 3 (frame, density) pairs (the real frame, its mirror
  image and a synthetic frame; MOR 600 / 300 / 150 m), and between two calls a 64 MiB pass over
  other memory evicts the caches (as decoding the next PNG would); only the fog call is timed.

Uses the real Cityscapes frame from ../shared/data when present (depth made C-contiguous float64,
as ``fogsim.io.depth.read_depth`` returns it), else a synthetic frame of the same size.
Run: ``.venv/bin/python bench/bench_fast_path.py [--repeat 15]``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_image import load_frame

from fogsim.camera.geometry import z_depth_to_distance
from fogsim.cpuinfo import cpu_name
from fogsim.image._fused import fog_u8_fused
from fogsim.image.airlight import estimate_airlight_reference
from fogsim.image.compose import MODES, compose_fog
from fogsim.image.pipeline import FOGGY_CITYSCAPES, FOGGY_SYNSCAPES, PHYSICAL, ImageGeometry, fog_image
from fogsim.physics.fog import Fog
from fogsim.physics.transmittance import transmittance

# compose_fog's name of the physical linear-light mode ("linear" before the rename)
PHYS = "physical" if "physical" in MODES else "linear"
CONV = {"linear": "physical", "reference": "reference"}
BETAS = (3.0 / 600.0, 3.0 / 300.0, 3.0 / 150.0)  # MOR 600, 300, 150 m (5 % contrast)


def unfused(rgb, z, cam, beta, L, mode):
    d = z_depth_to_distance(z, cam, CONV[mode])
    t = transmittance(d, beta)
    return compose_fog(rgb, t, L, mode=PHYS if mode == "linear" else "reference")


def fused(rgb, z, cam, beta, L, mode, out=None):
    return fog_u8_fused(rgb, z, (beta, beta, beta), L, mode=mode, intrinsics=cam,
                        convention=CONV[mode], out=out)[0]


def frames():
    rgb, z, cam, name = load_frame()
    z = np.ascontiguousarray(z, dtype=np.float64)
    rng = np.random.default_rng(1)
    h, w = z.shape
    syn_rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    syn_z = np.linspace(3.0, 500.0, h)[:, None] * np.ones((1, w))
    syn_z[: h // 5] = np.inf
    return name, cam, [(rgb, z), (np.ascontiguousarray(rgb[:, ::-1]), np.ascontiguousarray(z[:, ::-1])),
                       (syn_rgb, syn_z)]


def _timed(fn):
    c0, t0 = time.thread_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.thread_time() - c0


def _medians(ts):
    a = np.array(ts) * 1e3
    return float(np.median(a[:, 0])), float(np.median(a[:, 1]))


def time_tight(fn, repeat):
    """(median wall ms, median thread-CPU ms) of fn() called repeatedly."""
    fn()
    return _medians([_timed(fn) for _ in range(repeat)])


def time_interleaved(fns, repeat, scratch):
    """fns: callables cycled in turn, with a pass over scratch between two calls (not timed)."""
    for f in fns:
        f()
    ts = []
    for i in range(repeat * len(fns)):
        scratch += 1  # other work: 64 MiB read + write
        ts.append(_timed(fns[i % len(fns)]))
    return _medians(ts)


def measure(fr, cam, L, mode, dt, n, scratch):
    """Timings of one (mode, depth dtype) and the number of output bytes fused != unfused."""
    sets = [(rgb, z.astype(dt), beta) for (rgb, z), beta in zip(fr, BETAS)]
    outs = [np.empty_like(rgb) for rgb, _, _ in sets]
    diff = sum(int(np.count_nonzero(fused(r, z, cam, b, L, mode) != unfused(r, z, cam, b, L, mode)))
               for r, z, b in sets)
    r0, z0, b0 = sets[0]
    o0 = outs[0]
    res = {
        "fused": time_tight(lambda: fused(r0, z0, cam, b0, L, mode), n),
        "fused_out": time_tight(lambda: fused(r0, z0, cam, b0, L, mode, o0), n),
        "unfused": time_tight(lambda: unfused(r0, z0, cam, b0, L, mode), max(3, n // 2)),
        "fused_i": time_interleaved(
            [lambda r=r, z=z, b=b: fused(r, z, cam, b, L, mode) for r, z, b in sets], n, scratch),
        "fused_out_i": time_interleaved(
            [lambda r=r, z=z, b=b, o=o: fused(r, z, cam, b, L, mode, o)
             for (r, z, b), o in zip(sets, outs)], n, scratch),
        "unfused_i": time_interleaved(
            [lambda r=r, z=z, b=b: unfused(r, z, cam, b, L, mode) for r, z, b in sets],
            max(3, n // 2), scratch),
    }
    return res, diff


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    n = args.repeat
    warnings.simplefilter("ignore", DeprecationWarning)
    name, cam, fr = frames()
    L = estimate_airlight_reference(fr[0][0]).value
    scratch = np.zeros(64 << 20, np.uint8)
    rows = []
    for mode in ("linear", "reference"):
        for dt in (np.float64, np.float32):
            rows.append((mode, np.dtype(dt).name, *measure(fr, cam, L, mode, dt, n, scratch)))

    t_air = time_tight(lambda: estimate_airlight_reference(fr[0][0]), n)
    t_air_i = time_interleaved([lambda r=r: estimate_airlight_reference(r) for r, _ in fr], n, scratch)
    h, w = fr[0][1].shape
    print(f"\nfogsim fused fast path: {name}, {w}x{h}, one core ({cpu_name()}), median of {n} "
          f"(interleaved: {n} per frame x 3 frames); "
          f"load average {os.getloadavg()[0]:.1f}")
    print("each cell: median wall ms / median thread-CPU ms (CPU time leaves out preemption by "
          "other processes)")
    hdr = f"{'mode':9s} {'depth':7s} {'fused':>11s} {'fused out=':>11s} {'unfused':>11s} {'x':>5s}"
    print(f"{'':17s} {'interleaved (cold caches)':^41s} | {'tight loop (hot caches)':^41s}")
    print(hdr + " | " + hdr[18:] + f" {'bytes differ':>12s}")

    def cell(v):
        return f"{v[0]:5.1f}/{v[1]:5.1f}"

    for mode, dt, r, diff in rows:
        print(f"{mode:9s} {dt:7s} {cell(r['fused_i'])} {cell(r['fused_out_i'])} {cell(r['unfused_i'])} "
              f"{r['unfused_i'][1] / r['fused_out_i'][1]:4.1f}x | {cell(r['fused'])} "
              f"{cell(r['fused_out'])} {cell(r['unfused'])} {r['unfused'][1] / r['fused_out'][1]:4.1f}x"
              f" {diff:12d}")
    print(f"airlight estimate (estimate_airlight_reference): interleaved {cell(t_air_i)} ms, "
          f"tight {cell(t_air)} ms")
    # the whole public call, as users make it: fog_image(clear, geometry, medium, config)
    whole = []
    for label, cfg, given in (("PHYSICAL, airlight estimated", PHYSICAL, False),
                              ("PHYSICAL, airlight given, out=", PHYSICAL, True),
                              ("FOGGY_SYNSCAPES, airlight estimated", FOGGY_SYNSCAPES, False),
                              ("FOGGY_CITYSCAPES (guided filter)", FOGGY_CITYSCAPES, False)):
        fns = []
        for (rgb, z), beta in zip(fr, BETAS):
            geo = ImageGeometry.from_depth(z, cam)
            c = cfg.with_(airlight=estimate_airlight_reference(rgb)) if given else cfg
            o = np.empty_like(rgb) if given else None
            fns.append(lambda rgb=rgb, geo=geo, beta=beta, c=c, o=o:
                       fog_image(rgb, geo, Fog.from_beta(beta), c, out=o))
        k = n if cfg is not FOGGY_CITYSCAPES else max(3, n // 3)
        whole.append((label, time_interleaved(fns, k, scratch)))
    print("\nthe whole fog_image(clear, ImageGeometry.from_depth(z, camera), Fog, config) call, "
          "interleaved over the 3 frames (median wall / thread-CPU ms):")
    for label, v in whole:
        print(f"  {label:38s} {cell(v)}")
    print("fused: fog_u8_fused (distance + exp + compose + encode + depth stats, one pass); unfused: "
          "z_depth_to_distance + transmittance + compose_fog, measured in this run; x: unfused / "
          "fused with out= (CPU time); bytes differ: fused vs unfused output over the 3 frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
