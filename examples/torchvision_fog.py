"""torchvision transforms v2: physical fog in a v2.Compose, the depth in the sample dict.

    python examples/torchvision_fog.py
"""

from __future__ import annotations

import torch
from torchvision import tv_tensors
from torchvision.transforms import v2

from fogsim.integrations.torchvision import Depth, PhysicalFog


def main() -> None:
    torch.manual_seed(0)
    image = torch.randint(0, 256, (3, 64, 96), dtype=torch.uint8)
    depth = torch.linspace(5.0, 150.0, 64)[None, :, None].expand(1, 64, 96).clone()
    fog = PhysicalFog(mor_range=(150.0, 600.0), depth_type="distance", p=1.0)
    tf = v2.Compose([v2.RandomHorizontalFlip(), fog, v2.ToDtype(torch.float32, scale=True)])
    for i in range(3):
        out = tf({"image": tv_tensors.Image(image), "depth": Depth(depth), "label": i})
        print(f"sample {i}: {tuple(out['image'].shape)} {out['image'].dtype}, "
              f"MOR {float(fog.last_params['mor_m'][0]):.0f} m")


if __name__ == "__main__":
    main()
