"""Foggy Cityscapes (stereogf) reproduced exactly from the reference completed depth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.image import estimate_airlight_reference, fog_image
from fogsim.io.depth import read_camera_json, read_cityscapes_disparity
from fogsim.io.images import read_image_raw, read_rgb
from fogsim.image.depth_fill import fill_invalid_nearest
from fogsim.physics.transmittance import transmittance
from fogsim.camera.geometry import z_depth_to_distance
from fogsim.image.compose import to_uint8
from tests.conftest import shared_path

FRAME = "hamburg_000000_046078"
pytestmark = pytest.mark.golden


@pytest.fixture(scope="module")
def frame():
    root = shared_path("cityscapes", FRAME)
    rgb = read_rgb(root / f"{FRAME}_leftImg8bit.png")
    cam = read_camera_json(root / f"{FRAME}_camera.json")
    depth = np.load(root / "reference" / f"{FRAME}_depth_stereoscopic_float64.npz")["depth_map"]
    meta = json.loads((root / "reference" / "meta_octave.json").read_text())
    return root, rgb, cam, depth, meta


def test_airlight_pixel_matches_reference(frame):
    root, rgb, cam, depth, meta = frame
    est = estimate_airlight_reference(rgb)
    assert est.linear_index(rgb.shape[0]) == meta["index_L_rf"]
    np.testing.assert_array_equal(est.value, np.asarray(meta["L_atm_rf"], dtype=float))


@pytest.mark.parametrize("beta", [0.005, 0.01, 0.02])
def test_guided_transmittance_png_identical(frame, beta):
    root, rgb, cam, depth, meta = frame
    res = fog_image(rgb, depth, beta=beta, intrinsics=cam, mode="reference")
    ref = read_image_raw(root / "reference" / "transmittance_stereogf"
                         / f"{FRAME}_leftImg8bit_transmittance_beta_{beta}.png")
    t8 = res.transmittance_uint8()
    assert t8.shape == ref.shape
    assert np.array_equal(t8, ref), f"{(t8 != ref).sum()} pixels differ"
    lo, hi = meta[f"stereogf_{int(beta * 1000)}_t_minmax"]
    assert res.transmittance.min() == pytest.approx(lo, abs=1e-12)
    assert res.transmittance.max() == pytest.approx(hi, abs=1e-12)


@pytest.mark.parametrize("beta", [0.01, 0.02])
def test_foggy_png_identical(frame, beta):
    root, rgb, cam, depth, meta = frame
    res = fog_image(rgb, depth, beta=beta, intrinsics=cam, mode="reference")
    ref = read_rgb(root / "reference" / "foggy_stereogf" / f"{FRAME}_leftImg8bit_foggy_beta_{beta}.png")
    assert np.array_equal(res.foggy, ref), f"{(res.foggy != ref).sum()} values differ"


@pytest.mark.parametrize("beta", [0.005, 0.01, 0.02])
def test_nearest_baseline_transmittance(frame, beta):
    """The 'nearest' variant from the raw disparity: exact up to nearest-neighbour tie-breaking."""
    root, rgb, cam, _, _ = frame
    dm = read_cityscapes_disparity(root / f"{FRAME}_disparity.png", cam)
    assert int(dm.invalid.sum()) == 360456
    filled = fill_invalid_nearest(dm.depth_m)
    t = transmittance(z_depth_to_distance(filled, cam, "reference"), beta)
    ref = read_image_raw(root / "reference" / "transmittance_nearest"
                         / f"{FRAME}_leftImg8bit_transmittance_beta_{beta}.png")
    assert (to_uint8(t) == ref).mean() >= 0.998
