"""The shipped translator on the real Cityscapes frame (licensed data: skipped without it)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.conftest import shared_path

pytest.importorskip("torch")
pytestmark = pytest.mark.golden

FRAME = "hamburg_000000_046078"


def test_translator_on_a_real_photo_follows_stereo_geometry_and_the_reference_structure():
    from fogsim.camera.geometry import z_depth_to_distance
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_rgb
    from fogsim.learn.translator import BASELINE_WEIGHTS, translate
    from fogsim.metrics.image import ssim

    root = shared_path("cityscapes", FRAME)
    rgb = read_rgb(root / f"{FRAME}_leftImg8bit.png")
    cam = read_camera_json(root / f"{FRAME}_camera.json")
    depth = np.load(root / "reference" / f"{FRAME}_depth_stereoscopic_float64.npz")["depth_map"]
    dist = z_depth_to_distance(np.where(depth > 0, depth, np.inf), cam)
    ref = read_rgb(root / "reference" / "foggy_stereogf" / f"{FRAME}_leftImg8bit_foggy_beta_0.02.png")
    mor = math.log(20.0) / 0.02
    s = translate(rgb, mor)
    b = translate(rgb, mor, weights=BASELINE_WEIGHTS)
    # the structured output keeps the photo's structure better than the unstructured baseline
    assert ssim(s.foggy, ref, data_range=255) > ssim(b.foggy, ref, data_range=255) + 0.03
    # its distance head, trained on procedural streets only, is right on average on a real street
    valid = np.isfinite(dist) & (dist > 0) & (dist < 200.0)
    ratio = float(np.median(s.distance_m[valid] / dist[valid]))
    assert 0.67 < ratio < 1.5
