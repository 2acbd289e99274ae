"""Physical fog in a PyTorch DataLoader loop: sparse LiDAR-projected depth (0 = no measurement)
and a validity mask, fogged per batch after collation (on the GPU when there is one), with one
seeded generator and one device synchronisation per batch.

    python examples/torch_dataloader.py [--device cuda] [--workers 2]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from fogsim.camera.intrinsics import Intrinsics
from fogsim.torch import PhysicalFog, params_to_records


class TinyStreets(Dataset):
    """Synthetic samples: an image, a sparse depth map (0 where no LiDAR return) and its mask."""

    def __init__(self, n: int = 8, h: int = 64, w: int = 128) -> None:
        self.n, self.h, self.w = n, h, w

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int):
        rng = np.random.default_rng(i)
        h, w = self.h, self.w
        img = (rng.random((3, h, w)) * 160 + 40).astype(np.uint8)
        img[:, : h // 4] = 235
        rows = np.arange(h, dtype=np.float32)[:, None] - h / 4 + 1
        depth = np.where(rows > 0, 160.0 / np.maximum(rows, 1e-9), np.inf) * np.ones((1, w), np.float32)
        hit = rng.random((h, w)) < 0.25  # a LiDAR hits a quarter of the pixels
        hit[: h // 4] = True  # the sky is known: no return means inf
        sparse = np.where(hit, depth, 0.0).astype(np.float32)
        return torch.from_numpy(img), torch.from_numpy(sparse)[None], torch.from_numpy(hit)[None]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--workers", type=int, default=0)
    args = ap.parse_args()
    dev = torch.device(args.device)
    cam = Intrinsics(fx=100.0, fy=100.0, cx=63.5, cy=15.5)
    # on the GPU after collation: the whole batch at once, sampled with one generator
    fog = PhysicalFog(mor_range=(150.0, 600.0), intrinsics=cam, p=0.8, invalid="nearest")
    gen = torch.Generator(device=dev).manual_seed(0)
    loader = DataLoader(TinyStreets(), batch_size=4, num_workers=args.workers)
    for step, (images, depth, valid) in enumerate(loader):
        images, depth, valid = images.to(dev), depth.to(dev), valid.to(dev)
        foggy, params = fog(images, depth, valid_mask=valid, generator=gen)
        x = foggy.float() / 255.0  # ... the rest of the pipeline, the model ...
        for i, rec in enumerate(params_to_records(params)):
            mor = f"MOR {rec['mor_m']:.0f} m" if rec["applied"] else "no fog (MOR inf)"
            print(f"step {step} image {i}: {mor}, mean {float(x[i].mean()):.3f}")


if __name__ == "__main__":
    main()
