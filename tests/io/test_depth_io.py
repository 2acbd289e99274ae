"""Depth readers with explicit units, and camera JSON layouts."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.io.depth import (
    read_camera_json,
    read_cityscapes_disparity,
    read_depth,
    read_kitti_depth_png,
    write_exr_depth,
)


def _depth(h=6, w=8, seed=0):
    return np.random.default_rng(seed).uniform(2.0, 80.0, (h, w))


def _write_png(path, a):
    assert cv2.imwrite(str(path), a)
    return path


def test_npy(tmp_path):
    d = _depth()
    d[0, 0] = np.inf
    d[1, 1] = np.nan
    np.save(tmp_path / "d.npy", d)
    dm = read_depth(tmp_path / "d.npy")
    assert dm.depth_m.dtype == np.float64 and dm.depth_m.shape == d.shape
    np.testing.assert_array_equal(dm.depth_m, d)
    assert dm.invalid.sum() == 1 and dm.invalid[1, 1]
    assert "d.npy" in dm.source
    # float32 and (H, W, 1) and integers are accepted
    np.save(tmp_path / "f.npy", d.astype(np.float32)[..., None])
    np.testing.assert_array_equal(read_depth(tmp_path / "f.npy").depth_m,
                                  d.astype(np.float32).astype(np.float64))
    np.save(tmp_path / "i.npy", np.full((3, 3), 7, np.int16))
    np.testing.assert_array_equal(read_depth(tmp_path / "i.npy", scale_m=1.0).depth_m, 7.0)
    # ... but integers only with their scale: millimetres from a depth camera are not metres
    np.save(tmp_path / "mm.npy", np.full((3, 3), 20000, np.uint16))
    with pytest.raises(FogsimInputError, match=r"mm\.npy: a uint16 depth array needs its scale"):
        read_depth(tmp_path / "mm.npy")
    np.testing.assert_array_equal(read_depth(tmp_path / "mm.npy", scale_m=0.001).depth_m, 20.0)
    # a scale multiplies
    np.testing.assert_array_equal(read_depth(tmp_path / "d.npy", scale_m=0.5).depth_m, d * 0.5)


def test_npy_bad_arrays(tmp_path):
    np.save(tmp_path / "a.npy", np.ones((2, 3, 4)))
    with pytest.raises(FogsimInputError, match="a.npy.*shape"):
        read_depth(tmp_path / "a.npy")
    np.save(tmp_path / "b.npy", np.array([["x", "y"]]))
    with pytest.raises(FogsimInputError, match="b.npy.*numeric"):
        read_depth(tmp_path / "b.npy")
    neg = _depth()
    neg[2, 2] = -1.0
    np.save(tmp_path / "n.npy", neg)
    with pytest.raises(FogsimInputError, match="n.npy.*negative"):
        read_depth(tmp_path / "n.npy")
    with pytest.raises(FogsimInputError, match="scale"):
        read_depth(tmp_path / "a.npy", scale_m=0.0)


@pytest.mark.parametrize("key", ["depth", "depth_map"])
def test_npz_default_keys(tmp_path, key):
    d = _depth()
    np.savez(tmp_path / "d.npz", **{key: d, "rgb": np.zeros((6, 8, 3))})
    np.testing.assert_array_equal(read_depth(tmp_path / "d.npz").depth_m, d)


def test_npz_key_choice(tmp_path):
    d1, d2 = _depth(seed=1), _depth(seed=2)
    np.savez(tmp_path / "two.npz", a=d1, b=d2)
    with pytest.raises(FogsimInputError, match=r"two.npz.*several arrays"):
        read_depth(tmp_path / "two.npz")
    np.testing.assert_array_equal(read_depth(tmp_path / "two.npz", key="b").depth_m, d2)
    with pytest.raises(FogsimInputError, match=r"two.npz.*'c'"):
        read_depth(tmp_path / "two.npz", key="c")
    np.savez(tmp_path / "one.npz", whatever=d1)
    np.testing.assert_array_equal(read_depth(tmp_path / "one.npz").depth_m, d1)
    # 'depth' wins over 'depth_map'
    np.savez(tmp_path / "both.npz", depth_map=d1, depth=d2)
    np.testing.assert_array_equal(read_depth(tmp_path / "both.npz").depth_m, d2)


def test_png16_with_scale(tmp_path):
    raw = np.array([[0, 256, 512], [1024, 65535, 0]], np.uint16)
    p = _write_png(tmp_path / "kitti.png", raw)
    dm = read_depth(p, scale_m=1 / 256)
    want = np.array([[np.nan, 1.0, 2.0], [4.0, 65535 / 256, np.nan]])
    np.testing.assert_array_equal(dm.depth_m, want)
    np.testing.assert_array_equal(dm.invalid, np.isnan(want))
    np.testing.assert_array_equal(read_kitti_depth_png(p).depth_m, want)
    with pytest.raises(FogsimInputError, match=r"kitti.png.*--depth-scale"):
        read_depth(p)


def test_png8_refused_without_scale(tmp_path):
    p = _write_png(tmp_path / "d8.png", np.full((4, 4), 100, np.uint8))
    with pytest.raises(FogsimInputError, match=r"d8.png.*8-bit"):
        read_depth(p)
    np.testing.assert_array_equal(read_depth(p, scale_m=0.5).depth_m, 50.0)
    rgb = _write_png(tmp_path / "rgb.png", np.full((4, 4, 3), 100, np.uint16))
    with pytest.raises(FogsimInputError, match=r"rgb.png.*single-channel"):
        read_depth(rgb, scale_m=1.0)


def test_unit_interval_refused_as_non_metric(tmp_path):
    d = np.random.default_rng(3).uniform(0.0, 1.0, (5, 5))
    d[0, 0] = np.inf  # infinity does not make it metric
    np.save(tmp_path / "rel.npy", d)
    with pytest.raises(FogsimInputError, match=r"rel.npy.*\[0, 1\]"):
        read_depth(tmp_path / "rel.npy")
    np.testing.assert_array_equal(read_depth(tmp_path / "rel.npy", scale_m=1.0).depth_m, d)
    np.testing.assert_allclose(read_depth(tmp_path / "rel.npy", scale_m=100.0).depth_m, d * 100)
    # one value above 1 m: metric
    d[1, 1] = 1.5
    np.save(tmp_path / "ok.npy", d)
    read_depth(tmp_path / "ok.npy")


def test_integer_exr_depth_needs_its_scale(tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR")
    mm = np.full((4, 6), 20000, np.uint32)  # millimetres, as a UINT channel
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {"Z": mm}) as f:
        f.write(str(tmp_path / "mm.exr"))
    with pytest.raises(FogsimInputError, match=r"mm\.exr: a uint32 depth EXR channel needs its scale"):
        read_depth(tmp_path / "mm.exr")
    np.testing.assert_array_equal(read_depth(tmp_path / "mm.exr", scale_m=0.001).depth_m, 20.0)


def test_exr_round_trip(tmp_path):
    pytest.importorskip("OpenEXR")
    d = _depth(7, 9).astype(np.float32)
    d[0, 0] = np.inf
    path = write_exr_depth(tmp_path / "d.exr", d)
    assert path == tmp_path / "d.exr" and path.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["d.exr"]
    dm = read_depth(path)
    np.testing.assert_array_equal(dm.depth_m, d.astype(np.float64))
    assert dm.depth_m.dtype == np.float64 and "EXR" in dm.source


@pytest.mark.parametrize("name, data", [
    ("bad.npy", b"\x93NUMPY garbage"), ("bad.npz", b"PK\x03\x04 not a zip"),
    ("bad.png", b"\x89PNG\r\n\x1a\n truncated"), ("bad.exr", b"v/1\x01 not an exr"),
    ("empty.png", b""),
])
def test_corrupt_file_names_the_file(tmp_path, name, data):
    if name.endswith(".exr"):
        pytest.importorskip("OpenEXR")
    p = tmp_path / name
    p.write_bytes(data)
    with pytest.raises(FogsimInputError) as ei:
        read_depth(p, scale_m=1.0 if name.endswith(".png") else None)
    assert name in str(ei.value)
    assert "\n" not in str(ei.value)


def test_missing_and_unsupported(tmp_path):
    with pytest.raises(FogsimInputError, match=r"nope.npy.*not found"):
        read_depth(tmp_path / "nope.npy")
    with pytest.raises(FogsimInputError, match="directory"):
        read_depth(tmp_path)
    (tmp_path / "d.txt").write_text("1 2 3")
    with pytest.raises(FogsimInputError, match=r"d.txt.*unsupported"):
        read_depth(tmp_path / "d.txt")


def test_cityscapes_disparity_png(tmp_path):
    from fogsim.camera import Intrinsics

    raw = np.array([[0, 1, 257, 513]], np.uint16)
    p = _write_png(tmp_path / "disp.png", raw)
    k = Intrinsics(fx=2000.0, fy=2000.0, cx=1.0, cy=1.0, pixel_origin=1, baseline_m=0.2)
    dm = read_cityscapes_disparity(p, k)
    assert np.isnan(dm.depth_m[0, 0]) and dm.invalid[0, 0]
    assert dm.depth_m[0, 1] == np.inf and not dm.invalid[0, 1]
    assert dm.depth_m[0, 2] == pytest.approx(400.0) and dm.depth_m[0, 3] == pytest.approx(200.0)
    p8 = _write_png(tmp_path / "d8.png", np.ones((2, 2), np.uint8))
    with pytest.raises(FogsimInputError, match="d8.png.*16-bit"):
        read_cityscapes_disparity(p8, k)


def _json(tmp_path, obj, name="cam.json"):
    p = tmp_path / name
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def test_camera_json_cityscapes(tmp_path):
    obj = {"extrinsic": {"baseline": 0.209313, "pitch": 0.038},
           "intrinsic": {"fx": 2262.52, "fy": 2265.30, "u0": 1096.98, "v0": 513.137}}
    k = read_camera_json(_json(tmp_path, obj))
    assert (k.fx, k.fy, k.cx, k.cy) == (2262.52, 2265.30, 1096.98, 513.137)
    assert k.pixel_origin == 1 and k.baseline_m == 0.209313
    assert k.width is None and k.height is None
    no_base = read_camera_json(_json(tmp_path, {"intrinsic": obj["intrinsic"]}, "nb.json"))
    assert no_base.baseline_m is None


def test_camera_json_synscapes(tmp_path):
    obj = {"camera": {"intrinsic": {"fx": 1590.83, "fy": 1592.79, "u0": 771.31, "v0": 360.79,
                                    "resx": 1440, "resy": 720}, "extrinsic": {"x": 1.7}}}
    k = read_camera_json(_json(tmp_path, obj))
    assert (k.fx, k.fy, k.cx, k.cy) == (1590.83, 1592.79, 771.31, 360.79)
    assert (k.width, k.height, k.pixel_origin, k.baseline_m) == (1440, 720, 1, None)


def test_camera_json_generic(tmp_path):
    k = read_camera_json(_json(tmp_path, {"fx": 700, "fy": 710.5, "cx": 320.0, "cy": 240.0}))
    assert (k.fx, k.fy, k.cx, k.cy, k.pixel_origin, k.baseline_m) == (700.0, 710.5, 320.0, 240.0,
                                                                      0, None)
    k = read_camera_json(_json(tmp_path, {"fx": 700, "cx": 320.0, "cy": 240.0, "pixel_origin": 1,
                                          "baseline_m": 0.54, "width": 640, "height": 480}, "g.json"))
    assert (k.fy, k.pixel_origin, k.baseline_m, k.width, k.height) == (700.0, 1, 0.54, 640, 480)


@pytest.mark.parametrize("text, match", [
    ("{not json", "not valid JSON"),
    (json.dumps({"intrinsic": {"fx": 1.0}}), "lacks a field"),
    (json.dumps({"fx": "abc", "cx": 1, "cy": 1}), "bad value"),
    (json.dumps({"fx": -5.0, "cx": 1, "cy": 1}), "fx"),
    (json.dumps({"focal": 1.0}), "unknown camera JSON layout"),
    (json.dumps([1, 2, 3]), "unknown camera JSON layout"),
    (json.dumps({"camera": {"intrinsic": {"fx": 1.0, "fy": 1.0, "u0": 1.0}}}), "lacks a field"),
])
def test_camera_json_broken(tmp_path, text, match):
    p = _json(tmp_path, text, "broken_cam.json")
    with pytest.raises(FogsimInputError, match=match) as ei:
        read_camera_json(p)
    assert "broken_cam.json" in str(ei.value)


def test_camera_json_missing(tmp_path):
    with pytest.raises(FogsimInputError, match="missing.json.*not found"):
        read_camera_json(tmp_path / "missing.json")


def test_an_all_zero_depth_map_is_refused(tmp_path):
    # a blank map (every value 0, no sky) would give an image without fog, silently
    np.save(tmp_path / "z.npy", np.zeros((4, 6), np.float32))
    with pytest.raises(FogsimInputError, match="every depth value is 0"):
        read_depth(tmp_path / "z.npy")
    d = np.zeros((4, 6))
    d[0] = np.inf  # all sky and camera-near: allowed (a valid, if odd, map)
    np.save(tmp_path / "s.npy", d)
    assert np.isinf(read_depth(tmp_path / "s.npy").depth_m).sum() == 6


def test_a_colour_exr_is_not_read_as_depth(tmp_path):
    # an RGB EXR passed as depth was read as metres from its R channel, silently
    pytest.importorskip("OpenEXR")
    from fogsim.render.render import write_exr_rgb

    rng = np.random.default_rng(0)
    colour = rng.uniform(0, 1, (8, 12, 3)).astype(np.float32)
    write_exr_rgb(tmp_path / "rgb.exr", colour)
    with pytest.raises(FogsimInputError, match=r"rgb\.exr: an RGB colour EXR"):
        read_depth(tmp_path / "rgb.exr")
    grey = np.repeat(rng.uniform(1, 50, (8, 12, 1)), 3, axis=2).astype(np.float32)  # depth as R = G = B
    write_exr_rgb(tmp_path / "grey.exr", grey)
    np.testing.assert_array_equal(read_depth(tmp_path / "grey.exr").depth_m, grey[..., 0])
