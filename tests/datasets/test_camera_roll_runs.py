"""A camera JSON's extrinsic roll reaches height fog everywhere the JSON is read: the
ImageGeometry keyword ``camera_roll_rad``, ``fogsim image``, ``fogsim folders`` and
``fogsim cityscapes`` (which before only warned that they did not apply it)."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from fogsim import Fog
from fogsim.cli.main import main
from fogsim.datasets.cityscapes import camera_mount, run_cityscapes
from fogsim.datasets.folders import run_folders
from fogsim.errors import FogsimInputError
from fogsim.image import ImageGeometry, fog_image
from fogsim.io.depth import read_camera_json
from fogsim.io.images import read_image_raw, write_image
from fogsim.physics import ExponentialHeightFog
from fogsim.scene import CameraPose, default_intrinsics

from .test_cityscapes_dataset import make_tree

W, H = 64, 32


@pytest.mark.parametrize("pitch, roll", [(0.0, 0.3), (0.15, -0.7), (-0.2, math.pi)])
def test_roll_keyword_is_the_scene_pose_rotation(pitch, roll):
    k = default_intrinsics(W, H)
    geo = ImageGeometry.from_distance(np.full((H, W), 10.0), k, camera_pitch_rad=pitch, camera_roll_rad=roll)
    pose = CameraPose((0.0, 0.0, 1.5), yaw_rad=0.0, pitch_rad=pitch, roll_rad=roll)
    want = ImageGeometry.from_distance(np.full((H, W), 10.0), k, camera_to_world=pose.to_world())
    np.testing.assert_allclose(geo.world_directions((H, W)), want.world_directions((H, W)), atol=1e-12)
    assert geo.pitch_rad == pytest.approx(want.pitch_rad)


def test_rolled_camera_stands_over_the_medium_ground():
    k = default_intrinsics(W, H)
    d = np.full((H, W), 40.0)
    hf = ExponentialHeightFog(Fog.from_mor(50.0), scale_height_m=3.0, ground_height_m=7.5)
    rgb = np.full((H, W, 3), 128, np.uint8)
    got = fog_image(rgb, ImageGeometry.from_distance(d, k, camera_height_m=2.0, camera_pitch_rad=0.1,
                                                     camera_roll_rad=0.4), hf)
    pose = CameraPose((0.0, 0.0, 9.5), yaw_rad=0.0, pitch_rad=0.1, roll_rad=0.4)
    want = fog_image(rgb, ImageGeometry.from_distance(d, k, camera_to_world=pose.to_world()), hf)
    np.testing.assert_allclose(got.transmittance, want.transmittance, atol=1e-12)
    level = fog_image(rgb, ImageGeometry.from_distance(d, k, camera_height_m=2.0, camera_pitch_rad=0.1), hf)
    assert np.abs(level.transmittance - got.transmittance).max() > 0.05  # the roll matters here
    assert got.info["camera_roll_rad"] == pytest.approx(0.4)


def test_roll_keyword_errors():
    k = default_intrinsics(W, H)
    d = np.full((H, W), 10.0)
    with pytest.raises(FogsimInputError, match="camera_roll_rad"):
        ImageGeometry.from_distance(d, k, camera_roll_rad=float("nan"))
    with pytest.raises(FogsimInputError, match="camera_roll_rad=0.2"):
        ImageGeometry.from_distance(d, k, camera_roll_rad=0.2, camera_to_world=np.eye(4))


def _rolled_json(path, roll_rad, fx=40.0):
    path.write_text(json.dumps({"extrinsic": {"z": 3.0, "pitch": -0.1, "roll": roll_rad},
                                "intrinsic": {"fx": fx, "fy": fx, "u0": (W - 1) / 2, "v0": (H - 1) / 2}}))
    return path


def _want_t(roll_rad, depth_m, k):
    hf = ExponentialHeightFog(Fog.from_mor(50.0), scale_height_m=3.0)
    geo = ImageGeometry.from_depth(depth_m, k, camera_height_m=3.0, camera_pitch_rad=0.1,
                                   camera_roll_rad=roll_rad)
    return fog_image(np.full((H, W, 3), 128, np.uint8), geo, hf).transmittance


def test_folders_applies_the_camera_roll(tmp_path):
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    write_image(imgs / "f.png", np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8))
    deps.mkdir()
    z = np.tile(np.linspace(5.0, 80.0, H)[:, None], (1, W))
    np.save(deps / "f.npy", z)
    hf = ExponentialHeightFog(Fog.from_mor(50.0), scale_height_m=3.0)
    ts = {}
    for roll in (0.0, 0.5):
        cam = _rolled_json(tmp_path / f"cam{roll}.json", roll)
        out = tmp_path / f"out{roll}"
        with warnings.catch_warnings():
            warnings.filterwarnings("error", message=".*roll")  # no "roll not applied" warning
            s = run_folders(imgs, deps, out, media=[hf], camera=str(cam), transmittance=True,
                            progress=False)
        assert (s["done"], s["failed"]) == (1, 0)
        (t_png,) = (out).glob("transmittance_*/f.png")
        ts[roll] = read_image_raw(t_png).astype(float) / 255
        k = read_camera_json(cam)
        np.testing.assert_allclose(ts[roll], _want_t(roll, z, k), atol=0.5 / 255 + 1e-9)
    assert np.abs(ts[0.5] - ts[0.0]).max() > 0.1


def test_cityscapes_applies_the_camera_roll(tmp_path):
    hf = ExponentialHeightFog(Fog.from_mor(50.0), scale_height_m=3.0)
    ts = {}
    for roll in (0.0, 0.5):
        root = make_tree(tmp_path / f"cs{roll}")
        for cam in (root / "camera").rglob("*_camera.json"):
            obj = json.loads(cam.read_text())
            obj["extrinsic"].update({"z": 3.0, "pitch": -0.1, "roll": roll})
            cam.write_text(json.dumps(obj))
        out = tmp_path / f"out{roll}"
        with warnings.catch_warnings():
            warnings.filterwarnings("error", message=".*roll")
            s = run_cityscapes(root, out, media=[hf], refinements=["none"], splits=("val",),
                               workers=1, progress=False)
        assert s["failed"] == 0 and s["done"] == 1
        (t_png,) = out.rglob("*transmittance*.png")
        ts[roll] = read_image_raw(t_png).astype(float) / 255
    assert np.abs(ts[0.5] - ts[0.0]).max() > 0.1


def test_image_cli_and_mount_agree(tmp_path, capsys):
    cam = _rolled_json(tmp_path / "cam.json", 0.5)
    assert camera_mount(cam) == pytest.approx({"camera_height_m": 3.0, "camera_pitch_rad": 0.1,
                                               "camera_roll_rad": 0.5})
    write_image(tmp_path / "c.png", np.full((H, W, 3), 128, np.uint8))
    z = np.tile(np.linspace(5.0, 80.0, H)[:, None], (1, W))
    np.save(tmp_path / "z.npy", z)
    t = tmp_path / "t.npy"
    assert main(["image", str(tmp_path / "c.png"), "--depth", str(tmp_path / "z.npy"), "--camera", str(cam),
                 "--mor", "50", "--height-fog", "3", "-o", str(tmp_path / "f.png"),
                 "--transmittance", str(t)]) == 0
    capsys.readouterr()
    np.testing.assert_allclose(np.load(t), _want_t(0.5, z, read_camera_json(cam)), atol=1e-6)
