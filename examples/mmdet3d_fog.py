"""mmdetection3d: FogsimLidarFog as a registered pipeline step, built by mmengine's Compose.

In an mmdet3d config:

    custom_imports = dict(imports=["fogsim.integrations.mmdet3d"], allow_failed_imports=False)
    train_pipeline = [dict(type="LoadPointsFromFile", coord_type="LIDAR", load_dim=4, use_dim=4),
                      dict(type="FogsimLidarFog", mor_range=(30, 300), sensor="hdl64",
                           intensity_scale="unit", p=0.5), ...]

    python examples/mmdet3d_fog.py
"""

from __future__ import annotations

import numpy as np
from mmengine.dataset import Compose

import fogsim.integrations.mmdet3d  # noqa: F401  (registers FogsimLidarFog)


def tiny_scan(n: int = 20_000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r, az, el = rng.uniform(2, 80, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.43, 0.03, n)
    return np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el),
                     rng.uniform(0, 0.99, n)], 1).astype(np.float32)


def main() -> None:
    pipeline = Compose([dict(type="FogsimLidarFog", mor_range=(30, 300), sensor="hdl64",
                             intensity_scale="unit", seed=0)])
    for frame in range(2):
        pts = tiny_scan(seed=frame)
        out = pipeline({"points": pts, "pts_semantic_mask": np.zeros(len(pts), np.int64)})
        prm = out["fog_params"]
        print(f"frame {frame}: MOR {prm['mor_m']:.0f} m -> {out['points'].shape}, "
              f"mask {out['pts_semantic_mask'].shape}, {prm['counts']}")


if __name__ == "__main__":
    main()
