"""kornia: physical fog in an AugmentationSequential, the depth as a mask data key.

    python examples/kornia_fog.py
"""

from __future__ import annotations

import kornia.augmentation as K
import torch

from fogsim.integrations.kornia import PhysicalFog


def main() -> None:
    torch.manual_seed(0)
    images = torch.rand(4, 3, 64, 96)                   # float in [0, 1], as kornia takes them
    depth = torch.linspace(5.0, 150.0, 64)[None, None, :, None].expand(4, 1, 64, 96).clone()
    depth[:, :, :8] = float("inf")                      # sky
    aug = K.AugmentationSequential(
        K.RandomHorizontalFlip(p=0.5),
        PhysicalFog(mor_range=(150.0, 600.0), depth_type="distance", p=1.0),
        K.ColorJitter(0.1, 0.1, 0.1, 0.0, p=1.0),
        data_keys=["input", "mask"],                    # the depth moves with the image
    )
    foggy, depth_out = aug(images, depth)
    fog = aug[1]
    mor = fog.last_params["mor_m"].tolist()
    print(f"foggy {tuple(foggy.shape)}, MOR per image: " + ", ".join(f"{m:.0f} m" for m in mor))


if __name__ == "__main__":
    main()
