"""The learned translator on a real photograph (docs/learned_fog.md#on-a-real-photograph).

Reads the real Cityscapes frame of ``../shared/data`` (licensed: numbers only are printed, no
image is written) and compares, at beta 0.01 and 0.02 (MOR 300 and 150 m):

* the structured translator and the unstructured baseline, from the clear image alone;
* fogsim's physical mode with the frame's stereoscopically completed depth;
* the reference Foggy Cityscapes output (Octave run of the reference code: sRGB composition,
  guided-filter refinement) -- a model, not a measurement, but the field's standard.

Scores: PSNR / SSIM of each against the reference output, and the structured translator's
predicted distance against the stereo distance (median ratio, share within a factor 1.5) on
pixels with valid depth below 200 m.

Run: python scripts/learned_fog_real.py [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

FRAME = "hamburg_000000_046078"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[1] / ".." / "shared" / "data")
    args = ap.parse_args()
    root = args.data / "cityscapes" / FRAME
    if not root.is_dir():
        print(f"no reference data at {root} (licensed; see docs/learned_fog.md)", file=sys.stderr)
        return 2
    from fogsim.camera.geometry import z_depth_to_distance
    from fogsim.image.pipeline import PHYSICAL, fog_image
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_rgb
    from fogsim.learn.translator import BASELINE_WEIGHTS, translate
    from fogsim.metrics.image import psnr, ssim

    rgb = read_rgb(root / f"{FRAME}_leftImg8bit.png")
    cam = read_camera_json(root / f"{FRAME}_camera.json")
    depth = np.load(root / "reference" / f"{FRAME}_depth_stereoscopic_float64.npz")["depth_map"]
    dist = z_depth_to_distance(np.where(depth > 0, depth, np.inf), cam)
    valid = np.isfinite(dist) & (dist > 0) & (dist < 200.0)
    print(f"| beta (1/m) | MOR (m) | output | PSNR vs reference (dB) | SSIM vs reference |")
    print("|---|---|---|---|---|")
    dist_rows = []
    for beta in (0.01, 0.02):
        mor = math.log(20.0) / beta
        ref = read_rgb(root / "reference" / "foggy_stereogf" / f"{FRAME}_leftImg8bit_foggy_beta_{beta}.png")
        outs = {"structured translator (image only)": translate(rgb, mor),
                "unstructured baseline (image only)": translate(rgb, mor, weights=BASELINE_WEIGHTS)}
        phys = fog_image(rgb, depth, beta=beta, intrinsics=cam, config=PHYSICAL).foggy
        for name, o in list(outs.items()) + [("fogsim physical mode, stereo depth", phys)]:
            img = o.foggy if hasattr(o, "foggy") else o
            print(f"| {beta:g} | {mor:.0f} | {name} | {psnr(img, ref, data_range=255):.2f} | "
                  f"{ssim(img, ref, data_range=255):.3f} |")
        d = outs["structured translator (image only)"].distance_m
        r = d[valid] / dist[valid]
        dist_rows.append((beta, float(np.median(r)), float(np.mean((r > 1 / 1.5) & (r < 1.5))),
                          float(np.median(np.abs(np.log(r))))))
    print()
    for beta, med, within, mlog in dist_rows:
        print(f"beta {beta:g}: predicted / stereo distance (valid, < 200 m): median ratio {med:.2f}, "
              f"{100 * within:.0f} % within a factor 1.5, median |ln ratio| {mlog:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
