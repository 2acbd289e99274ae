"""Benchmark of the image fog building blocks on one core (2048x1024 Cityscapes frame).

Prints a median-of-N table and compares each fogsim kernel with a straightforward numpy/OpenCV
baseline measured in the same run, and with the measured Octave reference times
(docs/reference_algorithms.md#reference-timings).
Uses the real Cityscapes frame from ../shared/data when present, else a synthetic frame of the
same size. Run: ``.venv/bin/python bench/bench_image.py [--repeat 7]``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from fogsim.cpuinfo import cpu_name  # noqa: E402

from fogsim.camera.geometry import z_depth_to_distance  # noqa: E402
from fogsim.camera.intrinsics import Intrinsics  # noqa: E402
from fogsim.image.airlight import estimate_airlight_reference  # noqa: E402
from fogsim.image.compose import compose_fog, to_uint8  # noqa: E402
from fogsim.image.guided_filter import guided_filter  # noqa: E402
from fogsim.physics.transmittance import transmittance  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FRAME = REPO.parent / "shared" / "data" / "cityscapes" / "hamburg_000000_046078"



def median_ms(fn, repeat: int) -> float:
    fn()  # warm-up (numba compilation, caches)
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts) * 1e3)


def load_frame():
    if FRAME.exists():
        from fogsim.io.depth import read_camera_json
        from fogsim.io.images import read_rgb

        rgb = read_rgb(FRAME / "hamburg_000000_046078_leftImg8bit.png")
        z = np.load(FRAME / "reference" / "hamburg_000000_046078_depth_stereoscopic_float64.npz")["depth_map"]
        return rgb, z, read_camera_json(FRAME / "hamburg_000000_046078_camera.json"), "Cityscapes hamburg_000000_046078"
    rng = np.random.default_rng(0)
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (1024, 2048, 3), dtype=np.uint8), (5, 5), 0)
    z = np.linspace(4, 400, 1024)[:, None] * np.ones((1, 2048))
    z[:200] = np.inf
    return rgb, z, Intrinsics(2268.36, 2225.54, 1048.64, 519.277, pixel_origin=1), "synthetic 2048x1024"


# ---- straightforward baselines (what a careful port would write) ---------------------------------
def baseline_compose(rgb, t, L):
    R = rgb.astype(np.float64) / 255.0
    return to_uint8(t[..., None] * R + (1.0 - t[..., None]) * L)


def baseline_airlight(rgb):
    import scipy.ndimage as ndi

    R = rgb.astype(np.float64) / 255.0
    dark = ndi.minimum_filter(R, size=(15, 15, 1), mode="nearest").min(axis=2)
    flat = dark.ravel(order="F")
    k = flat.size // 1000
    k += 1 - k % 2
    cand = np.argsort(-flat, kind="stable")[:k]
    h = rgb.shape[0]
    pix = R[cand % h, cand // h]
    g = pix @ np.array([0.298936021293775, 0.587043074451121, 0.114020904255103])
    return pix[np.flatnonzero(g == np.median(g))[0]]


def baseline_guided(p, rgb, r=20, eps=1e-3):
    I = rgb.astype(np.float64) / 255.0
    box = lambda a: cv2.boxFilter(a, -1, (2 * r + 1, 2 * r + 1), borderType=cv2.BORDER_REPLICATE)  # noqa: E731
    mu = box(I)
    mp = box(p)
    cov = box(I * p[..., None]) - mu * mp[..., None]
    S = np.empty(p.shape + (3, 3))
    for i in range(3):
        for j in range(i, 3):
            S[..., i, j] = S[..., j, i] = box(I[..., i] * I[..., j]) - mu[..., i] * mu[..., j]
    S += eps * np.eye(3)
    a = np.linalg.solve(S, cov[..., None])[..., 0]
    b = mp - (a * mu).sum(-1)
    return np.clip((box(a) * I).sum(-1) + box(b), 0, 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    rgb, z, cam, name = load_frame()
    n = args.repeat
    d = z_depth_to_distance(z, cam, "reference")
    t0 = transmittance(d, 0.01)
    tq = guided_filter(t0, rgb)
    L = estimate_airlight_reference(rgb).value
    rows = []

    def row(what, fn, base=None, ref=None, target=None):
        ms = median_ms(fn, n)
        b = median_ms(base, max(3, n // 2)) if base else None
        rows.append((what, ms, b, ref, target))

    row("transmittance exp(-beta d)", lambda: transmittance(d, 0.01))
    row("composition, reference (sRGB, 8-bit)", lambda: compose_fog(rgb, tq, L),
        lambda: baseline_compose(rgb, tq, L), None, 10)
    row("composition, linear light (8-bit)", lambda: compose_fog(rgb, tq, L, mode="physical"))
    row("atmospheric light, reference", lambda: estimate_airlight_reference(rgb),
        lambda: baseline_airlight(rgb), None, 30)
    row("guided filter 41x41 (replicate)", lambda: guided_filter(t0, rgb),
        lambda: baseline_guided(t0, rgb), "1400-6500", 100)

    # end to end: the CLI in a fresh process vs. PNG codec time alone
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)
        from fogsim.io.images import write_image

        write_image(tmpd / "rgb.png", rgb)
        np.save(tmpd / "depth.npy", z)
        cam_json = tmpd / "cam.json"
        cam_json.write_text('{"fx": %r, "fy": %r, "cx": %r, "cy": %r, "pixel_origin": 1}'
                            % (cam.fx, cam.fy, cam.cx, cam.cy))

        def cli():
            from fogsim.cli.main import main as fogsim_main

            fogsim_main(["image", str(tmpd / "rgb.png"), "--depth", str(tmpd / "depth.npy"),
                         "--camera", str(cam_json), "--beta", "0.01", "--mode", "reference",
                         "-o", str(tmpd / "foggy.png"), "--transmittance", str(tmpd / "t.png")])

        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):
            row("fogsim image (in-process: read PNG+npy, fog, write 2 PNG)", cli)

        def codec():
            a = cv2.imread(str(tmpd / "rgb.png"), cv2.IMREAD_UNCHANGED)
            np.load(tmpd / "depth.npy")
            cv2.imwrite(str(tmpd / "c1.png"), a)
            cv2.imwrite(str(tmpd / "c2.png"), a[..., 0])

        row("  PNG/npy codec alone (read + write 2 PNG)", codec)
        ts = []
        for _ in range(3):
            t = time.perf_counter()
            subprocess.run([str(Path(sys.executable).parent / "fogsim"), "image", str(tmpd / "rgb.png"),
                            "--depth", str(tmpd / "depth.npy"), "--camera", str(cam_json), "--beta",
                            "0.01", "--mode", "reference", "-o", str(tmpd / "foggy.png")],
                           check=True, capture_output=True)
            ts.append(time.perf_counter() - t)
        rows.append(("fogsim image CLI, new process (incl. imports)", float(np.median(ts) * 1e3),
                     None, None, None))

    print(f"\nfogsim image benchmark: {name}, {rgb.shape[1]}x{rgb.shape[0]}, one core "
          f"({cpu_name()}), median of {n}")
    print(f"{'step':58s} {'fogsim ms':>10s} {'baseline ms':>12s} {'speed-up':>9s} "
          f"{'Octave ref ms':>14s} {'target ms':>10s}")
    for what, ms, b, ref, target in rows:
        su = f"{b / ms:8.1f}x" if b else ""
        print(f"{what:58s} {ms:10.1f} {b if b else float('nan'):12.1f} {su:>9s} "
              f"{ref or '':>14s} {('<= %d' % target) if target else '':>10s}")
    print("baseline: straightforward numpy/OpenCV port of the same algorithm (cv2.boxFilter, "
          "np.argsort, numpy broadcasting), measured in this run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
