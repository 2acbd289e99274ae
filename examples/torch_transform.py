"""Batched physical fog on a PyTorch batch, with a CMAda-style curriculum (runs in seconds).

    python examples/torch_transform.py [--device cuda]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from fogsim.augment import Curriculum, LogUniformBeta, UniformMOR
from fogsim.camera.intrinsics import Intrinsics
from fogsim.torch import PhysicalFog, params_to_records


def tiny_batch(b: int = 4, h: int = 64, w: int = 128, seed: int = 0):
    """Synthetic street-like batch: a bright sky band (depth inf) above a receding ground plane."""
    rng = np.random.default_rng(seed)
    img = (rng.random((b, 3, h, w)) * 160 + 40).astype(np.uint8)
    img[:, :, : h // 4] = 235
    rows = np.arange(h, dtype=np.float64)[:, None] - h / 4 + 1
    depth = np.where(rows > 0, 1.6 * 100.0 / np.maximum(rows, 1e-9), np.inf) * np.ones((1, w))
    return torch.from_numpy(img), torch.from_numpy(np.repeat(depth[None, None], b, 0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = ap.parse_args()
    dev = torch.device(args.device)
    images, depth = tiny_batch()
    images, depth = images.to(dev), depth.to(dev)
    cam = Intrinsics(fx=100.0, fy=100.0, cx=63.5, cy=15.5)

    # stage 0: light fog (MOR 400-800 m); stage 1: log-uniform beta up to dense fog
    cur = Curriculum([UniformMOR(400.0, 800.0), LogUniformBeta(0.005, 0.03)])
    fog = PhysicalFog(cur, mode="physical", intrinsics=cam).to(dev)
    gen = torch.Generator(device=dev).manual_seed(0)
    for epoch in range(2):
        cur.set_stage(epoch)
        foggy, params = fog(images, depth, generator=gen)
        print(f"epoch {epoch}: {tuple(foggy.shape)} {foggy.dtype} on {foggy.device}")
        for rec in params_to_records(params):
            print(f"  beta {rec['beta_per_m']:.4f} 1/m  MOR {rec['mor_m']:.0f} m  "
                  f"airlight {[round(v, 3) for v in rec['airlight']]}")

    # differentiable in beta: d(mean image)/d(beta) on float images
    beta = torch.full((images.shape[0],), 0.01, dtype=torch.float64, device=dev, requires_grad=True)
    out, _ = fog.apply(images.float() / 255.0, depth, {"beta_per_m": beta})
    out.mean().backward()
    print("d mean / d beta:", [round(float(g), 4) for g in beta.grad])


if __name__ == "__main__":
    main()
