"""`fogsim image --night/--lights` composes with the documented NIGHT config (glow and blur off),
the same pixels as the Python API; --glow / --blur add those terms."""

from __future__ import annotations

import json
import warnings

import cv2
import numpy as np
import pytest

from fogsim import Fog
from fogsim.cli.main import main
from fogsim.image import NIGHT, ImageGeometry, fog_image, read_lights_json
from fogsim.io.depth import read_camera_json
from fogsim.io.images import read_rgb


@pytest.fixture
def night_inputs(tmp_path):
    rng = np.random.default_rng(1)
    np.save(tmp_path / "depth.npy", rng.uniform(5, 200, (48, 64)))
    (tmp_path / "cam.json").write_text(json.dumps({"fx": 50.0, "fy": 50.0, "cx": 32.0, "cy": 24.0}))
    night = np.full((48, 64, 3), 20, np.uint8)
    night[10:14, 30:34] = 255
    cv2.imwrite(str(tmp_path / "night.png"), night)
    (tmp_path / "lights.json").write_text(json.dumps([{"position_m": [0, 0, 20], "intensity_cd": 5000}]))
    return tmp_path


def _cli(d, out, *extra):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["image", str(d / "night.png"), "--depth", str(d / "depth.npy"), "--camera",
                   str(d / "cam.json"), "--mor", "60", "--lights", str(d / "lights.json"),
                   "-o", str(d / out), *extra])
    assert rc == 0
    return cv2.imread(str(d / out), cv2.IMREAD_UNCHANGED)[..., ::-1].astype(int)


def test_night_cli_equals_the_api_night_config(night_inputs):
    d = night_inputs
    cli = _cli(d, "cli.png")
    img = read_rgb(str(d / "night.png"))
    geo = ImageGeometry.from_depth(np.load(d / "depth.npy"), read_camera_json(str(d / "cam.json")))
    lights = read_lights_json(str(d / "lights.json"))
    api = fog_image(img, geo, Fog.from_mor(60.0), NIGHT, lights=lights).foggy.astype(int)
    assert np.array_equal(cli, api)
    # the optional terms change the image (they are the ones left out by default)
    glow_blur = _cli(d, "gb.png", "--glow", "--blur")
    assert np.abs(glow_blur - cli).max() > 5
