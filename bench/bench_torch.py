"""Throughput of fogsim's PyTorch fog transform against albumentations RandomFog and the numpy pipeline.

Batch of 8 uint8 RGB images at 1024x2048 with metric distance maps (a synthetic street: textured
ground, a saturated sky band at infinity); median of several timed runs after one warm-up, all rows
measured in the same process. Prints a markdown table (images per second; higher is better).

    python bench/bench_torch.py [--repeats 5] [--batch 8] [--height 1024] [--width 2048]

albumentations is pip-installed into the benchmark's environment (``pip install albumentations``);
its row is skipped with a note when it is missing. A CUDA row is added when
``torch.cuda.is_available()``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import torch

from fogsim.image import fog_image
from fogsim.torch import PhysicalFog


def scene(b: int, h: int, w: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    img = (rng.random((b, h, w, 3)) * 200 + 20).astype(np.uint8)
    img[:, : h // 4] = rng.integers(235, 256, (b, h // 4, w, 3))
    rows = np.arange(h, dtype=np.float64)[:, None] - h / 4 + 1
    dist = np.where(rows > 0, 1.6 * 1000.0 / np.maximum(rows, 1e-9), np.inf) * np.ones((1, w))
    dist = np.repeat(dist[None], b, 0) * rng.uniform(0.9, 1.1, (b, h, w))
    return img, dist.astype(np.float32)


def timeit(fn, repeats: int) -> float:
    fn()  # warm-up (numba JIT, allocator)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--slow-repeats", type=int, default=3, help="repeats of the per-image rows")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--height", type=int, default=1024)
    ap.add_argument("--width", type=int, default=2048)
    ap.add_argument("--no-cpu", action="store_true", help="only the CUDA rows")
    args = ap.parse_args()
    b, h, w = args.batch, args.height, args.width
    img, dist = scene(b, h, w)
    timg = torch.from_numpy(img).permute(0, 3, 1, 2).contiguous()
    tdist = torch.from_numpy(dist)[:, None].contiguous()
    gen = torch.Generator().manual_seed(0)
    rows: list[tuple[str, float]] = []

    def torch_row(label, dev, **kw):
        fog = PhysicalFog("foggy_cityscapes", depth_type="distance", **kw)
        x, d = timg.to(dev), tdist.to(dev)
        g = torch.Generator(device=dev).manual_seed(0)

        def run():
            fog(x, d, generator=g)
            if dev.type == "cuda":
                torch.cuda.synchronize()

        rows.append((label, b / timeit(run, args.repeats)))

    cpu = torch.device("cpu")
    if not args.no_cpu:
        torch_row("fogsim torch CPU, linear, airlight estimated", cpu, mode="physical")
        torch_row("fogsim torch CPU, reference, airlight estimated", cpu, mode="reference")
        torch_row("fogsim torch CPU, reference, airlight given, check_values=False", cpu,
                  mode="reference", airlight=1.0, check_values=False)
        for mode in ("linear", "reference"):
            def np_run(mode=mode):
                for i in range(b):
                    fog_image(img[i], distance_m=dist[i], beta=0.01, mode=mode, refine="none")
            rows.append((f"fogsim numpy fog_image, {mode}, refine none (per image)",
                         b / timeit(np_run, args.slow_repeats)))
        try:
            import albumentations as A

            rf = A.RandomFog(p=1.0)
            rf.set_random_seed(0)

            def rf_run():
                for i in range(b):
                    rf(image=img[i])
            rows.append((f"albumentations {A.__version__} RandomFog() defaults (per image)",
                         b / timeit(rf_run, args.slow_repeats)))
        except ImportError:
            print("albumentations not installed: pip install albumentations (row skipped)")
    if torch.cuda.is_available():
        cuda = torch.device("cuda")
        torch_row(f"fogsim torch CUDA ({torch.cuda.get_device_name()}), linear, airlight estimated",
                  cuda, mode="physical")
        torch_row("fogsim torch CUDA, reference, airlight estimated", cuda, mode="reference")
        torch_row("fogsim torch CUDA, reference, airlight given, check_values=False", cuda,
                  mode="reference", airlight=1.0, check_values=False)

    print(f"\nMachine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"torch {torch.__version__} ({torch.get_num_threads()} threads), numpy {np.__version__}, "
          f"Python {platform.python_version()}")
    print(f"Batch {b} x {h}x{w} uint8; median of {args.repeats} (torch) / {args.slow_repeats} "
          "(per-image rows) runs after a warm-up\n")
    print("| pipeline | images/s | s per batch |")
    print("|---|---:|---:|")
    for label, ips in rows:
        print(f"| {label} | {ips:.2f} | {b / ips:.3f} |")
    rf = [ips for label, ips in rows if label.startswith("albumentations")]
    if rf:
        print("\nSpeed-up over RandomFog: " + ", ".join(
            f"{label.split(',')[1].strip()} {ips / rf[0]:.0f}x"
            for label, ips in rows if label.startswith("fogsim torch CPU")))


if __name__ == "__main__":
    main()
