"""OpenPCDet: a `- NAME: fogsim_fog` entry of DATA_AUGMENTOR.AUG_CONFIG_LIST.

With OpenPCDet installed, register the method on its DataAugmentor before building datasets:

    from pcdet.datasets.augmentor.data_augmentor import DataAugmentor
    from fogsim.integrations.openpcdet import register
    register(DataAugmentor)

This example runs without OpenPCDet: it calls the method as DataAugmentor does (build with
``config=``, then ``aug(data_dict=...)``) and checks that the sample still collates.

    python examples/openpcdet_fog.py
"""

from __future__ import annotations

import numpy as np

from fogsim.integrations.openpcdet import fogsim_fog

YAML_ENTRY = {"NAME": "fogsim_fog", "MOR_RANGE": [30, 300], "SENSOR": "hdl64",
              "INTENSITY_SCALE": "unit", "P": 1.0, "LOG": True}


def tiny_scan(n: int = 20_000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r, az, el = rng.uniform(2, 80, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.43, 0.03, n)
    return np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el),
                     rng.uniform(0, 0.99, n)], 1).astype(np.float32)


def main() -> None:
    aug = fogsim_fog(None, config=YAML_ENTRY)          # what DataAugmentor.__init__ does
    batch = []
    for frame in range(2):
        data = aug(data_dict={"points": tiny_scan(seed=frame), "frame_id": f"{frame:06d}"})
        batch.append(data)
        print(f"frame {data['frame_id']}: MOR {float(data['fog_mor_m']):.0f} m -> "
              f"{data['points'].shape}, keys {sorted(data)}")
    betas = np.stack([b["fog_beta_per_m"] for b in batch])  # collate_batch's np.stack
    print(f"collated fog_beta_per_m {betas.shape} {betas.dtype}")


if __name__ == "__main__":
    main()
