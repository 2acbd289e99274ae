"""LiDAR fog augmentor on an OpenPCDet / mmdetection3d style sample dict.

    python examples/lidar_augmentor.py
"""

from __future__ import annotations

import numpy as np

from fogsim.augment import UniformMOR
from fogsim.integrations.lidar_augmentor import LidarFogAugmentor


def tiny_scan(n: int = 20_000, seed: int = 0) -> np.ndarray:
    """A synthetic KITTI-like scan: float32 (x, y, z, reflectance in [0, 1])."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(2.0, 80.0, n)
    az = rng.uniform(-np.pi, np.pi, n)
    el = rng.uniform(-0.43, 0.03, n)
    return np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el),
                     rng.uniform(0.0, 0.99, n)], 1).astype(np.float32)


def main() -> None:
    aug = LidarFogAugmentor(UniformMOR(30.0, 300.0), sensor="hdl64", intensity_scale="unit",
                            label_column=True, seed=0)
    for frame in range(3):
        data = aug({"points": tiny_scan(seed=frame), "frame_id": f"{frame:06d}"})
        prm = data["fog_params"]
        print(f"frame {data['frame_id']}: MOR {prm['mor_m']:.0f} m -> {data['points'].shape} "
              f"{prm['counts']}")


if __name__ == "__main__":
    main()
