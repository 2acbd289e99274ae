"""Depth-aware fog inside an albumentations pipeline (depth as an additional target).

    python examples/albumentations_depth.py
"""

from __future__ import annotations

import albumentations as A
import numpy as np

from fogsim.augment import UniformMOR
from fogsim.integrations.albumentations import PhysicalFog


def main() -> None:
    rng = np.random.default_rng(0)
    h, w = 64, 128
    image = (rng.random((h, w, 3)) * 160 + 40).astype(np.uint8)
    image[: h // 4] = 235
    rows = np.arange(h, dtype=np.float64)[:, None] - h / 4 + 1
    distance = np.where(rows > 0, 160.0 / np.maximum(rows, 1e-9), np.inf) * np.ones((1, w))

    aug = A.Compose(
        [A.HorizontalFlip(p=0.5),
         PhysicalFog(UniformMOR(100.0, 600.0), depth_type="distance", mode="physical")],
        additional_targets={"depth": "mask"}, seed=0, save_applied_params=True)
    for i in range(3):
        out = aug(image=image, depth=distance)
        fog = dict(out["applied_transforms"])["PhysicalFog"]
        print(f"sample {i}: MOR {fog['mor_m']:.0f} m, beta {fog['beta_per_m']:.4f} 1/m, "
              f"mean {out['image'].mean():.1f} (clear {image.mean():.1f})")


if __name__ == "__main__":
    main()
