"""Benchmark of the guided filter and the reference airlight estimator on one core, against the
frozen versions before the speed work (tests/image/_frozen_refine_reference.py), and of the whole
fog_image(...) calls that use them (FOGGY_CITYSCAPES: guided filter; PHYSICAL: airlight only).

* **tight**: the same frame again and again (hot caches), old and new calls alternating.
* **interleaved**: calls cycle over 3 frames (the real Cityscapes frame, its mirror image and a
  synthetic frame; fog_image with MOR 600 / 300 / 150 m) and between two calls a 64 MiB pass over
  other memory evicts the caches (as decoding the next PNG would); old and new alternate (their
  order swapped every round), so both see the same interference; only the call is timed.
  For the whole fog_image calls, "old" swaps the frozen functions into the pipeline.

Every cell: median wall ms / median thread-CPU ms (CPU time leaves out preemption by other
processes). Also checks that old and new give bit-identical results on the frames.
Uses the real Cityscapes frame from ../shared/data when present, else a synthetic frame of the
same size. Run: ``.venv/bin/python bench/bench_refine.py [--repeat 9]``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO))
from bench_image import load_frame  # noqa: E402

import fogsim.image.airlight as airlight_mod  # noqa: E402
import fogsim.image.pipeline as pipeline_mod  # noqa: E402
from fogsim.camera.geometry import z_depth_to_distance  # noqa: E402
from fogsim.cpuinfo import cpu_name  # noqa: E402
from fogsim.image.airlight import estimate_airlight_reference  # noqa: E402
from fogsim.image.guided_filter import guided_filter  # noqa: E402
from fogsim.image.pipeline import FOGGY_CITYSCAPES, PHYSICAL, ImageGeometry, fog_image  # noqa: E402
from fogsim.physics.fog import Fog  # noqa: E402
from fogsim.physics.transmittance import transmittance  # noqa: E402
from tests.image import _frozen_refine_reference as old  # noqa: E402

BETAS = (3.0 / 600.0, 3.0 / 300.0, 3.0 / 150.0)  # MOR 600, 300, 150 m (5 % contrast)


def frames():
    rgb, z, cam, name = load_frame()
    z = np.ascontiguousarray(z, dtype=np.float64)
    rng = np.random.default_rng(1)
    h, w = z.shape
    syn_rgb = cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), (5, 5), 0)
    syn_z = np.linspace(3.0, 500.0, h)[:, None] * np.ones((1, w))
    syn_z[: h // 5] = np.inf
    return name, cam, [(rgb, z), (np.ascontiguousarray(rgb[:, ::-1]), np.ascontiguousarray(z[:, ::-1])),
                       (syn_rgb, syn_z)]


def _timed(fn):
    c0, t0 = time.thread_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.thread_time() - c0


def _med(ts):
    a = np.array(ts) * 1e3
    return float(np.median(a[:, 0])), float(np.median(a[:, 1]))


def tight_pair(fa, fb, repeat):
    """Medians of fa() and fb() called alternately on hot caches."""
    fa()
    fb()
    ta, tb = [], []
    for i in range(repeat):
        for f, ts in ((fa, ta), (fb, tb)) if i % 2 == 0 else ((fb, tb), (fa, ta)):
            ts.append(_timed(f))
    return _med(ta), _med(tb)


def interleaved_pair(fas, fbs, repeat, scratch):
    """fas, fbs: one callable per frame; every round times each frame's a and b call (order
    swapped every round), with a cache-evicting pass over scratch before each call."""
    for f in (*fas, *fbs):
        f()
    ta, tb = [], []
    for i in range(repeat):
        for fa, fb in zip(fas, fbs):
            for f, ts in ((fa, ta), (fb, tb)) if i % 2 == 0 else ((fb, tb), (fa, ta)):
                scratch += 1  # other work: 64 MiB read + write
                ts.append(_timed(f))
    return _med(ta), _med(tb)


class use_old:
    """Context: the pipeline runs the frozen guided filter and airlight estimator."""

    def __enter__(self):
        self.saved = pipeline_mod.guided_filter, airlight_mod.estimate_airlight_reference
        pipeline_mod.guided_filter = old.guided_filter
        airlight_mod.estimate_airlight_reference = old.estimate_airlight_reference

    def __exit__(self, *exc):
        pipeline_mod.guided_filter, airlight_mod.estimate_airlight_reference = self.saved


def run_old(fn):
    def g():
        with use_old():
            return fn()
    return g


def bits_equal(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a.view(np.uint8), b.view(np.uint8))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=9)
    args = ap.parse_args()
    n = args.repeat
    warnings.simplefilter("ignore", DeprecationWarning)
    name, cam, fr = frames()
    scratch = np.zeros(64 << 20, np.uint8)
    t0s = [transmittance(z_depth_to_distance(z, cam, "reference"), beta) for (_, z), beta in zip(fr, BETAS)]
    geos = [ImageGeometry.from_depth(z, cam) for _, z in fr]

    # identity on the frames (every float64 bit of the filtered map; airlight value, row, col)
    gf_same = all(bits_equal(guided_filter(t, rgb), old.guided_filter(t, rgb)) for (rgb, _), t in zip(fr, t0s))
    air_same = True
    for rgb, _ in fr:
        a, b = estimate_airlight_reference(rgb), old.estimate_airlight_reference(rgb)
        air_same &= (a.row, a.col) == (b.row, b.col) and bits_equal(a.value, b.value)

    rows = []
    rgb0, t00 = fr[0][0], t0s[0]
    rows.append(("guided_filter (r=20, eps=1e-3), tight",
                 *tight_pair(lambda: old.guided_filter(t00, rgb0), lambda: guided_filter(t00, rgb0), n)))
    rows.append(("guided_filter, interleaved",
                 *interleaved_pair([lambda t=t, r=r: old.guided_filter(t, r) for (r, _), t in zip(fr, t0s)],
                                   [lambda t=t, r=r: guided_filter(t, r) for (r, _), t in zip(fr, t0s)],
                                   max(3, n // 2), scratch)))
    rows.append(("estimate_airlight_reference, tight",
                 *tight_pair(lambda: old.estimate_airlight_reference(rgb0),
                             lambda: estimate_airlight_reference(rgb0), 3 * n)))
    rows.append(("estimate_airlight_reference, interleaved",
                 *interleaved_pair([lambda r=r: old.estimate_airlight_reference(r) for r, _ in fr],
                                   [lambda r=r: estimate_airlight_reference(r) for r, _ in fr],
                                   3 * n, scratch)))
    whole = {}
    for label, cfg, k in (("fog_image PHYSICAL (airlight estimated)", PHYSICAL, 3 * n),
                          ("fog_image FOGGY_CITYSCAPES (guided filter)", FOGGY_CITYSCAPES, max(3, n // 2))):
        calls = [lambda r=r, g=g, b=b, c=cfg: fog_image(r, g, Fog.from_beta(b), c)
                 for (r, _), g, b in zip(fr, geos, BETAS)]
        whole[label] = [run_old(f)() for f in calls], [f() for f in calls]
        rows.append((label + ", interleaved", *interleaved_pair([run_old(f) for f in calls], calls, k, scratch)))
    fog_same = all(bits_equal(a.foggy, b.foggy) and bits_equal(a.transmittance, b.transmittance)
                   and (a.airlight.row, a.airlight.col) == (b.airlight.row, b.airlight.col)
                   for olds, news in whole.values() for a, b in zip(olds, news))

    h, w = fr[0][1].shape
    print(f"\nfogsim guided filter + airlight estimator, old (frozen) vs new: {name}, {w}x{h}, one core "
          f"({cpu_name()}), median of {n} tight / 3x{n} or 3x{max(3, n // 2)} interleaved; "
          f"load average {os.getloadavg()[0]:.1f}")
    print("each cell: median wall ms / median thread-CPU ms; interleaved: 3 frames, 64 MiB evicted "
          "between calls, old and new alternating")
    print(f"{'':48s} {'old':>13s} {'new':>13s} {'old/new (CPU)':>14s}")
    for label, a, b in rows:
        print(f"{label:48s} {a[0]:6.1f}/{a[1]:6.1f} {b[0]:6.1f}/{b[1]:6.1f} {a[1] / b[1]:13.2f}x")
    print(f"bit-identical on the 3 frames: guided filter {gf_same}, airlight (value, row, col) {air_same}, "
          f"fog_image foggy + transmittance + airlight pixel {fog_same}")
    return 0 if gf_same and air_same and fog_same else 1


if __name__ == "__main__":
    sys.exit(main())
