"""Benchmark of the dual-reference cross-bilateral filter (Foggy Cityscapes-DBF) on one core.

Median-of-N wall time at 2048x1024 for ``fogsim.image.dual_bilateral_filter`` (sparse boxed
bilateral grids, numba) against a straightforward baseline measured in the same run: the
filter of docs/reference_algorithms.md#dual-reference-cross-bilateral-filter done densely in numpy/scipy (``np.add.at`` accumulation into the full 58x109xL label
grid and the full 5-D colour grid, separable ``scipy.ndimage.convolve1d`` blurs,
``scipy.ndimage.map_coordinates`` order-1 slicing). Also reports each one's peak resident memory
(measured in a fresh subprocess) and the measured Octave reference time (6.4-34.5 s,
docs/reference_algorithms.md#reference-timings).
Uses the real Cityscapes frame from ../shared/data when present, else a synthetic frame.
Run: ``.venv/bin/python bench/bench_dbf.py [--repeat 5]``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402

cv2.setNumThreads(1)

from fogsim.cpuinfo import cpu_name  # noqa: E402

from fogsim.image.compose import to_uint8  # noqa: E402
from fogsim.image.dbf import dbf_labels_from_instance_ids, dual_bilateral_filter  # noqa: E402
from fogsim.image.lab import rgb_to_lab_matlab  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FRAME = REPO.parent / "shared" / "data" / "cityscapes" / "hamburg_000000_046078"
OCTAVE_S = (6.4, 34.5)  # docs/reference_algorithms.md#reference-timings (2 cores; meta_octave.json: 8.7-16.3 s on hamburg)



def load_inputs():
    """(t0, rgb uint8, labels, description) at 2048x1024, beta = 0.01."""
    if FRAME.exists():
        from fogsim.image.pipeline import fog_image
        from fogsim.io.depth import read_camera_json
        from fogsim.io.images import read_image_raw, read_rgb

        f = "hamburg_000000_046078"
        rgb = read_rgb(FRAME / f"{f}_leftImg8bit.png")
        z = np.load(FRAME / "reference" / f"{f}_depth_stereoscopic_float64.npz")["depth_map"]
        cam = read_camera_json(FRAME / f"{f}_camera.json")
        t0 = fog_image(rgb, z, beta=0.01, intrinsics=cam, mode="reference",
                       refine="none").transmittance_raw
        labels = dbf_labels_from_instance_ids(read_image_raw(FRAME / f"{f}_gtFine_instanceIds.png"))
        return t0, rgb, labels, f"Cityscapes {f} (beta 0.01, {labels.max()} labels)"
    rng = np.random.default_rng(0)
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (1024, 2048, 3), dtype=np.uint8), (9, 9), 0)
    z = np.linspace(4, 400, 1024)[:, None] * np.ones((1, 2048))
    t0 = np.exp(-0.01 * z)
    t0[:200] = 0.0
    labels = 1 + (np.arange(1024)[:, None] // 128) * 16 + np.arange(2048)[None, :] // 128
    return t0, rgb, labels.astype(np.int32), "synthetic 2048x1024 (128 labels)"


# ---- straightforward dense baseline (a direct dense port of the reference filter) -------------
def baseline_dbf(t0, rgb, labels, sig_s=20.0, sig_r=0.1, lam=5.0):
    h, w = t0.shape
    C = rgb_to_lab_matlab(rgb) / 100.0
    C[..., 1] -= C[..., 1].min()
    C[..., 2] -= C[..., 2].min()
    cmin = C.reshape(-1, 3).min(0)
    cmax = C.reshape(-1, 3).max(0)
    ii, jj = np.mgrid[0:h, 0:w].astype(np.float64)
    q = [ii / sig_s, jj / sig_s] + [(C[..., k] - cmin[k]) / sig_r for k in range(3)]
    cells = [np.floor(v + 0.5).astype(np.intp) + 3 for v in q]
    sizes = [int((h - 1) // sig_s) + 7, int((w - 1) // sig_s) + 7] + [
        int(np.floor((cmax[k] - cmin[k]) / sig_r)) + 7 for k in range(3)]
    k1 = np.exp(-0.5 * np.array([1.0, 0.0, 1.0]))
    k1 /= k1.sum()

    def grid(idx, shape, axes):
        num = np.zeros(shape)
        den = np.zeros(shape)
        np.add.at(num, idx, t0)
        np.add.at(den, idx, 1.0)
        for ax in axes:
            num = ndimage.convolve1d(num, k1, axis=ax, mode="constant")
            den = ndimage.convolve1d(den, k1, axis=ax, mode="constant")
        return num, den

    pos = [v + 3 for v in q]
    nl, wl = grid((cells[0], cells[1], labels), tuple(sizes[:2]) + (int(labels.max()) + 1,), (0, 1))
    co = np.stack([pos[0], pos[1], labels.astype(np.float64)])
    NL = ndimage.map_coordinates(nl, co, order=1)
    WL = ndimage.map_coordinates(wl, co, order=1)
    nc, wc = grid(tuple(cells), tuple(sizes), range(5))
    NC = ndimage.map_coordinates(nc, np.stack(pos), order=1)
    WC = ndimage.map_coordinates(wc, np.stack(pos), order=1)
    den = WL + lam * WC
    return np.where(den == 0, 0.0, (NL + lam * NC) / np.where(den == 0, 1.0, den))


IMPLS = {"fogsim": dual_bilateral_filter, "baseline": baseline_dbf}


def median_s(fn, repeat: int) -> tuple[float, float, np.ndarray]:
    out = fn()  # warm-up (numba compilation, caches)
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), float(np.min(ts)), out


def _peak_child(name: str, path: str) -> None:
    """Subprocess mode: run one implementation once, print its peak RSS above the inputs."""
    with np.load(path) as z:
        t0, rgb, labels = z["t0"], z["rgb"], z["labels"]
    if name == "fogsim":
        dual_bilateral_filter(t0[:64, :64].copy(), rgb[:64, :64].copy(), labels[:64, :64].copy())
    before = _vm_hwm_kib()
    IMPLS[name](t0, rgb, labels)
    after = _vm_hwm_kib()
    print(json.dumps({"peak_mib": after / 1024, "above_inputs_mib": (after - before) / 1024}))


def _vm_hwm_kib() -> float:
    """Peak resident set of this process (VmHWM; ru_maxrss would include the parent's, Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return float(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def peak_mib(name: str, path: str) -> dict:
    r = subprocess.run([sys.executable, __file__, "--peak-child", name, path], capture_output=True,
                       text=True, check=True, env={**os.environ, "NUMBA_NUM_THREADS": "1"})
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline-repeat", type=int, default=3)
    ap.add_argument("--peak-child", nargs=2, metavar=("IMPL", "NPZ"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.peak_child:
        _peak_child(*args.peak_child)
        return
    t0, rgb, labels, what = load_inputs()
    print(f"DBF, {what}, 1 thread, {cpu_name()}, numpy {np.__version__}, "
          f"load average {os.getloadavg()[0]:.2f}")
    ours_s, ours_min, ours = median_s(lambda: dual_bilateral_filter(t0, rgb, labels), args.repeat)
    base_s, base_min, base = median_s(lambda: baseline_dbf(t0, rgb, labels), args.baseline_repeat)
    dt = float(np.abs(ours - base).max())
    same8 = float((to_uint8(ours) == to_uint8(base)).mean() * 100)
    with tempfile.TemporaryDirectory() as tmp:  # inputs for the memory subprocesses (deleted)
        path = str(Path(tmp) / "inputs.npz")
        np.savez(path, t0=t0, rgb=rgb, labels=labels)
        mem = {k: peak_mib(k, path) for k in IMPLS}
    print(f"{'implementation':44s} {'median s':>9s} {'min s':>7s} {'speed-up':>9s} "
          f"{'peak RSS MiB':>13s} {'(above inputs)':>15s}")
    print(f"{'fogsim dual_bilateral_filter (boxed grids)':44s} {ours_s:9.3f} {ours_min:7.3f} "
          f"{base_s / ours_s:8.1f}x {mem['fogsim']['peak_mib']:13.0f} "
          f"{mem['fogsim']['above_inputs_mib']:15.0f}")
    print(f"{'baseline: add.at + convolve1d + map_coords':44s} {base_s:9.3f} {base_min:7.3f} "
          f"{1.0:8.1f}x {mem['baseline']['peak_mib']:13.0f} "
          f"{mem['baseline']['above_inputs_mib']:15.0f}")
    print(f"{'Octave reference (measured)':44s} {OCTAVE_S[0]:4.1f}-{OCTAVE_S[1]:4.1f} "
          f"{base_s / OCTAVE_S[1]:4.1f}-{base_s / OCTAVE_S[0]:.1f}x (vs baseline)")
    print(f"fogsim vs baseline: max |dt| {dt:.2e}, 8-bit t identical {same8:.4f} % "
          f"(repeats: {args.repeat} / {args.baseline_repeat})")


if __name__ == "__main__":
    main()
