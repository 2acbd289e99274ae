"""Depth-aware fog inside an albumentations pipeline (depth as an additional target).

Compose with the depth as a mask target, ReplayCompose, A.to_dict / A.from_dict (the fog settings
survive) and a YAML-style plain-dict sampler. Runs in seconds on its own tiny data.

    python examples/albumentations_depth.py
"""

from __future__ import annotations

import albumentations as A
import numpy as np

from fogsim.camera.intrinsics import Intrinsics
from fogsim.integrations.albumentations import PhysicalFog


def tiny_sample(h: int = 64, w: int = 128, seed: int = 0):
    """A bright sky band (depth inf) above a receding ground plane; a few LiDAR-style holes (0)."""
    rng = np.random.default_rng(seed)
    image = (rng.random((h, w, 3)) * 160 + 40).astype(np.uint8)
    image[: h // 4] = 235
    rows = np.arange(h, dtype=np.float64)[:, None] - h / 4 + 1
    depth = np.where(rows > 0, 160.0 / np.maximum(rows, 1e-9), np.inf) * np.ones((1, w))
    depth[h // 2:: 7, :: 5] = 0.0  # no measurement: filled from the nearest valid pixel
    return image, depth


def main() -> None:
    image, depth = tiny_sample()
    cam = Intrinsics(fx=100.0, fy=100.0, cx=63.5, cy=15.5)

    # 1. Compose: the depth is a mask target, so the flip moves it with the image
    aug = A.Compose(
        [A.HorizontalFlip(p=0.5),
         PhysicalFog(mor_range=(100.0, 600.0), depth_type="z", intrinsics=cam, p=1.0)],
        additional_targets={"depth": "mask"}, seed=0, save_applied_params=True)
    for i in range(3):
        out = aug(image=image, depth=depth)
        fog = dict(out["applied_transforms"])["PhysicalFog"]
        print(f"sample {i}: MOR {fog['mor_m']:.0f} m, beta {fog['beta_per_m']:.4f} 1/m, "
              f"mean {out['image'].mean():.1f} (clear {image.mean():.1f})")

    # 2. ReplayCompose: the same fog on another sample, with that sample's depth
    replay = A.ReplayCompose([PhysicalFog(mor_range=(100.0, 600.0), depth_type="distance", p=1.0)],
                             additional_targets={"depth": "mask"})
    first = replay(image=image, depth=depth)
    other_image, other_depth = tiny_sample(seed=1)
    again = A.ReplayCompose.replay(first["replay"], image=other_image, depth=other_depth * 2)
    mor = first["replay"]["transforms"][0]["params"]["mor_m"]
    print(f"replayed MOR {mor:.0f} m on another sample: mean {again['image'].mean():.1f}")

    # 3. to_dict / from_dict: the sampler, intrinsics and depth_type come back as they were
    back = A.from_dict(A.to_dict(aug))
    t = back.transforms[1]
    print(f"restored: {t.sampler!r}, depth_type={t.depth_type}, fx={t.intrinsics.fx}")

    # 4. a sampler as a plain dict, as in a YAML config
    cfg = {"type": "LogUniformBeta", "low_per_m": 0.002, "high_per_m": 0.05}
    yaml_aug = A.Compose([PhysicalFog(cfg, depth_type="distance", p=1.0)], seed=1,
                         additional_targets={"depth": "mask"}, save_applied_params=True)
    out = yaml_aug(image=image, depth=depth)
    print(f"YAML sampler: MOR {dict(out['applied_transforms'])['PhysicalFog']['mor_m']:.0f} m")

    # 5. float32 images (sRGB-encoded in [0, 1]) stay float32
    f = yaml_aug(image=image.astype(np.float32) / 255.0, depth=depth)["image"]
    print(f"float32 in, {f.dtype} out, max {f.max():.3f}")


if __name__ == "__main__":
    main()
