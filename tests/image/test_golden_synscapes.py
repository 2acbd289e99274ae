"""Foggy Synscapes (exact depth, no refinement) reproduced exactly for all five betas."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.image import fog_image
from fogsim.io.depth import read_camera_json, read_depth
from fogsim.io.images import read_image_raw, read_rgb
from fogsim.image.compose import to_uint8
from tests.conftest import shared_path

pytestmark = pytest.mark.golden


@pytest.fixture(scope="module")
def frame():
    root = shared_path("synscapes", "1")
    rgb = read_rgb(root / "1_rgb.png")
    cam = read_camera_json(root / "camera.json")
    depth = read_depth(root / "1_depth_float32.npz").depth_m
    meta = json.loads((root / "reference" / "meta_octave.json").read_text())
    return root, rgb, cam, depth, meta


@pytest.mark.parametrize("beta", [0.005, 0.01, 0.02, 0.03, 0.06])
def test_inverted_transmittance_png_identical(frame, beta):
    root, rgb, cam, depth, meta = frame
    res = fog_image(rgb, depth, beta=beta, intrinsics=cam, mode="reference", refine="none")
    # the reference demo writes 1 - t, not t
    ref = read_image_raw(root / "reference" / f"1_inverted_transmittance_beta_{beta}.png")
    ours = to_uint8(1.0 - res.transmittance)
    assert np.array_equal(ours, ref), f"{(ours != ref).sum()} pixels differ"


@pytest.mark.parametrize("beta", [0.02, 0.06])
def test_foggy_png_identical(frame, beta):
    root, rgb, cam, depth, meta = frame
    res = fog_image(rgb, depth, beta=beta, intrinsics=cam, mode="reference", refine="none")
    assert res.airlight.linear_index(rgb.shape[0]) == meta["index_L"]
    np.testing.assert_allclose(res.airlight.value, meta["L_atm"], atol=1e-12)
    ref = read_rgb(root / "reference" / f"1_foggy_beta_{beta}.png")
    assert np.array_equal(res.foggy, ref), f"{(res.foggy != ref).sum()} values differ"
