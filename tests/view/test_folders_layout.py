"""The frame list finds the `fogsim folders` layout (IMAGES/<sub>/x.png beside DEPTH/<sub>/x.npy)
and the listed frame fogs through the viewer's own call path."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.io.images import write_image
from fogsim.view.frame import FrameViewer


@pytest.fixture
def folders_root(tmp_path):
    rng = np.random.default_rng(0)
    for sub in ("day", "night"):
        (tmp_path / "images" / sub).mkdir(parents=True)
        (tmp_path / "depth" / sub).mkdir(parents=True)
        write_image(tmp_path / "images" / sub / "f0.png", rng.integers(0, 255, (24, 32, 3), dtype=np.uint8))
        np.save(tmp_path / "depth" / sub / "f0.npy", rng.uniform(5, 80, (24, 32)))
    (tmp_path / "images" / "g").mkdir()
    (tmp_path / "distance" / "g").mkdir(parents=True)
    write_image(tmp_path / "images" / "g" / "f1.png", rng.integers(0, 255, (24, 32, 3), dtype=np.uint8))
    np.save(tmp_path / "distance" / "g" / "f1.npy", rng.uniform(5, 80, (24, 32)))
    return tmp_path


def test_folders_layout_is_listed_with_its_camera(folders_root):
    ids = {f["id"]: f for f in FrameViewer(folders_root).frames()}
    # distances need no camera; z-depth is listed once a camera.json is there
    assert ids["images/g/f1.png"]["depth"] == "distance/g/f1.npy"
    assert ids["images/g/f1.png"]["depth_kind"] == "distance"
    assert "images/day/f0.png" not in ids
    (folders_root / "camera.json").write_text(json.dumps({"fx": 30.0, "fy": 30.0, "cx": 16.0, "cy": 12.0}))
    ids = {f["id"]: f for f in FrameViewer(folders_root).frames()}
    for sub in ("day", "night"):
        spec = ids[f"images/{sub}/f0.png"]
        assert spec["depth"] == f"depth/{sub}/f0.npy" and spec["depth_kind"] == "z"
        assert spec["camera"] == "camera.json"


def test_a_listed_folders_frame_fogs(folders_root):
    viewer = FrameViewer(folders_root)
    spec = next(f for f in viewer.frames() if f["id"] == "images/g/f1.png")
    q = {"rgb": spec["rgb"], "depth": spec["depth"], "depth_kind": spec["depth_kind"], "mor": "50"}
    r = viewer.render(q)
    d = np.load(folders_root / "distance" / "g" / "f1.npy")
    want = np.exp(-np.log(20) / 50 * d)
    assert r.foggy.shape == (24, 32, 3)
    assert np.abs(r.transmittance_u8 / 255.0 - want).max() <= 0.5 / 255 + 1e-9  # distances, not z
