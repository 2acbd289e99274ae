"""Throughput of fogsim's PyTorch fog transform against albumentations RandomFog and the numpy pipeline.

Batch of 8 uint8 RGB images at 1024x2048 with metric distance maps (a synthetic street: textured
ground, a saturated sky band at infinity); median of several timed runs after one warm-up, all rows
measured in the same process. Prints a markdown table (images per second; higher is better).

By default the rows are measured **interleaved, as in a training loop**: every step runs the
other transforms of a typical pipeline (crop, flip, colour jitter, normalisation) on a fresh
batch, then each fog row once, in turn, so no row runs with caches warmed by its own previous
call (``--back-to-back`` times each row on its own instead). Only the fog calls are timed.

    python bench/bench_torch.py [--steps 7] [--threads 2] [--batch 8] [--height 1024] [--width 2048]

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


def other_transforms_torch(x: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """What a training loop does around the fog: random crop back to size, flip, jitter, normalise."""
    b, _, h, w = x.shape
    dy, dx = (int(v) for v in torch.randint(0, 16, (2,), generator=g))
    y = torch.nn.functional.pad(x.float(), (8, 8, 8, 8), mode="replicate")[:, :, dy:dy + h, dx:dx + w]
    if bool(torch.rand((), generator=g) < 0.5):
        y = y.flip(-1)
    y = (y * (0.8 + 0.4 * torch.rand((b, 1, 1, 1), generator=g))).clamp_(0, 255)
    return (y / 255.0 - 0.45) / 0.225


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=7, help="timed steps (median reported)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (fogsim's image threads)")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--height", type=int, default=1024)
    ap.add_argument("--width", type=int, default=2048)
    ap.add_argument("--back-to-back", action="store_true", help="time each row on its own")
    ap.add_argument("--no-cpu", action="store_true", help="only the CUDA rows")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    b, h, w = args.batch, args.height, args.width
    img, dist = scene(b, h, w)
    timg = torch.from_numpy(img).permute(0, 3, 1, 2).contiguous()
    tdist = torch.from_numpy(dist)[:, None].contiguous()
    tfloat = (timg.float() / 255.0).contiguous()
    g = torch.Generator().manual_seed(0)
    rows: dict[str, list[float]] = {}
    fns: list[tuple[str, object]] = []

    def add(label, fn):
        rows[label] = []
        fns.append((label, fn))

    if not args.no_cpu:
        for mode in ("physical", "reference"):
            fog = PhysicalFog("foggy_cityscapes", depth_type="distance", mode=mode)
            add(f"fogsim torch CPU uint8, {mode}, airlight estimated",
                lambda fog=fog: fog(timg, tdist, generator=g))
            add(f"fogsim torch CPU float32, {mode}, airlight estimated",
                lambda fog=fog: fog(tfloat, tdist, generator=g))
        fog = PhysicalFog("foggy_cityscapes", depth_type="distance", mode="physical")

        def autograd_run(fog=fog):
            beta = torch.full((b,), 0.01, dtype=torch.float64, requires_grad=True)
            fog.apply(tfloat, tdist, {"beta_per_m": beta})
        add("fogsim torch CPU float32, physical, autograd (beta requires grad)", autograd_run)

        def np_run():
            for i in range(b):
                fog_image(img[i], distance_m=dist[i], beta=0.01, mode="physical", refine="none")
        add("fogsim numpy fog_image, physical (per image)", np_run)
        try:
            import albumentations as A

            rf = A.RandomFog(p=1.0)
            rf.set_random_seed(0)

            def rf_run():
                for i in range(b):
                    rf(image=img[i])
            add(f"albumentations {A.__version__} RandomFog() defaults (per image)", rf_run)
        except ImportError:
            print("albumentations not installed: pip install albumentations (row skipped)")
    if torch.cuda.is_available():
        cuda = torch.device("cuda")
        xc, dc, xf = timg.to(cuda), tdist.to(cuda), tfloat.to(cuda)
        gc = torch.Generator(device=cuda).manual_seed(0)
        for mode in ("physical", "reference"):
            fog = PhysicalFog("foggy_cityscapes", depth_type="distance", mode=mode)

            def cu(x, fog=fog):
                fog(x, dc, generator=gc)
                torch.cuda.synchronize()
            add(f"fogsim torch CUDA ({torch.cuda.get_device_name()}) uint8, {mode}",
                lambda cu=cu: cu(xc))
            add(f"fogsim torch CUDA float32, {mode}", lambda cu=cu: cu(xf))

    for _, fn in fns:  # warm-up (numba JIT, allocator)
        fn()
    if args.back_to_back:
        for label, fn in fns:
            for _ in range(args.steps):
                t0 = time.perf_counter()
                fn()
                rows[label].append(time.perf_counter() - t0)
    else:
        for _ in range(args.steps):
            for label, fn in fns:
                other_transforms_torch(timg, g)  # the rest of the pipeline runs in between
                t0 = time.perf_counter()
                fn()
                rows[label].append(time.perf_counter() - t0)

    med = {label: statistics.median(ts) for label, ts in rows.items()}
    print(f"\nMachine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"torch {torch.__version__} ({torch.get_num_threads()} threads), numpy {np.__version__}, "
          f"Python {platform.python_version()}")
    print(f"Batch {b} x {h}x{w}; median of {args.steps} "
          f"{'back-to-back' if args.back_to_back else 'interleaved'} runs after a warm-up\n")
    rf = [t for label, t in med.items() if label.startswith("albumentations")]
    print("| pipeline | images/s | s per batch | x RandomFog |")
    print("|---|---:|---:|---:|")
    for label, t in med.items():
        ratio = f"{rf[0] / t:.1f}x" if rf else "-"
        print(f"| {label} | {b / t:.2f} | {t:.3f} | {ratio} |")
    u8 = med.get("fogsim torch CPU uint8, physical, airlight estimated")
    f32 = med.get("fogsim torch CPU float32, physical, airlight estimated")
    if u8 and f32:
        print(f"\nfloat32 / uint8 time (physical): {f32 / u8:.2f}")


if __name__ == "__main__":
    main()
