"""Disparity from a stereo pair (OpenCV SGBM) on the real Middlebury pair bundled in scikit-image."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.camera.stereo import disparity_sgbm
from fogsim.errors import FogsimInputError


@pytest.fixture(scope="module")
def motorcycle():
    from skimage import data

    return data.stereo_motorcycle()


def test_sgbm_recovers_ground_truth_disparity(motorcycle):
    left, right, gt = motorcycle
    d = disparity_sgbm(left, right, max_disparity_px=128)
    ok = np.isfinite(d) & np.isfinite(gt)
    assert ok.mean() > 0.6
    err = np.abs(d[ok] - gt[ok])
    assert np.median(err) < 1.0
    assert (err < 3).mean() > 0.85


def test_sgbm_bad_input(motorcycle):
    left, right, _ = motorcycle
    with pytest.raises(FogsimInputError, match="shape"):
        disparity_sgbm(left, right[:-1])
    with pytest.raises(FogsimInputError, match="uint8"):
        disparity_sgbm(left.astype(np.float32), right.astype(np.float32))
    with pytest.raises(FogsimInputError, match="block_size"):
        disparity_sgbm(left, right, block_size=4)


def test_cli_stereo_pair(tmp_path, motorcycle):
    from fogsim.cli.main import main
    from fogsim.io.images import read_rgb, write_image

    left, right, _ = motorcycle
    write_image(tmp_path / "l.png", left)
    write_image(tmp_path / "r.png", right)
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"fx": 994.978, "fy": 994.978, "cx": 311.193, "cy": 254.877,
                               "baseline_m": 0.193001}))
    rc = main(["image", str(tmp_path / "l.png"), "--right", str(tmp_path / "r.png"), "--camera", str(cam),
               "--mor", "20", "-o", str(tmp_path / "f.png")])
    assert rc == 0
    foggy = read_rgb(tmp_path / "f.png")
    assert foggy.shape == left.shape
    assert foggy.astype(int).mean() > left.astype(int).mean()  # fog brightens toward the airlight
