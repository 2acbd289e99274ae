"""Writers refuse what their readers cannot read back, readers refuse what their format cannot
hold, and the dataset readers check their selectors (one-line FogsimInputError naming the file or
parameter)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.io.pointcloud import conform_to_format, read_points, write_points

from .test_lidar_dataset_readers import _write_pandaset, _write_waymo
from tests.checks import refused


# -- LAS (bug 1) ------------------------------------------------------------------------------

def test_las_refuses_non_finite_coordinates_and_names_the_column(tmp_path):
    pytest.importorskip("laspy")
    out = tmp_path / "r.las"
    pts = np.array([[np.nan, 1, 2, 100], [1, 2, 3, 200.0]])
    msg = refused(write_points, out, pts, intensity_scale="uint16", match="'x'")
    assert str(out) in msg and not out.exists()
    pts = np.array([[1, np.inf, 2, 100], [1, 2, 3, 200.0]])
    refused(write_points, out, pts, intensity_scale="uint16", match="'y'")


def test_las_refuses_intensities_a_uint16_cannot_hold(tmp_path):
    pytest.importorskip("laspy")
    out = tmp_path / "r.las"
    pts = np.array([[0, 1, 2, 100], [1, 2, 3, 70000.0]])
    msg = refused(write_points, out, pts, intensity_scale="uint16", match="'intensity'")
    assert "70000" in msg and str(out) in msg and not out.exists()
    refused(write_points, out, np.array([[0, 1, 2, -3.0]]), intensity_scale="uint16",
             match="'intensity'")
    refused(write_points, out, np.array([[0, 1, 2, 1.5]]), intensity_scale="unit",
             match="'intensity'")  # 1.5 x 65535 > 65535


def test_las_refuses_a_span_its_millimetre_integers_cannot_hold(tmp_path):
    pytest.importorskip("laspy")
    out = tmp_path / "far.las"
    pts = np.array([[0, 0, 0, 1.0], [5e6, 0, 0, 1.0]])  # 5000 km
    msg = refused(write_points, out, pts, intensity_scale="uint16", match="'x'")
    assert "km" in msg and not out.exists()
    ok = np.array([[0, 0, 0, 1.0], [2e6, -3.5, 7.25, 65535.0]])  # 2000 km still fits
    back = read_points(write_points(tmp_path / "ok.las", ok, intensity_scale="uint16"))
    np.testing.assert_allclose(back.points[:, :4], ok, atol=6e-4)


# -- raw .bin (bugs 2, 10) ----------------------------------------------------------------------

@pytest.mark.parametrize("name,ncol,bad", [("k.bin", 4, 5), ("n.pcd.bin", 5, 4), ("n.pcd.bin", 5, 6)])
def test_raw_bin_writers_refuse_another_column_count(tmp_path, name, ncol, bad):
    pts = np.arange(bad * 4, dtype=np.float32).reshape(4, bad)
    out = tmp_path / name
    msg = refused(write_points, out, pts, intensity_scale="uint8" if ncol == 5 else "unit",
                   match=f"{ncol} float32 columns")
    assert str(out) in msg and "conform_to_format" in msg and not out.exists()
    # the documented remedy: conform_to_format, then the file reads back as the same points
    cols = ("x", "y", "z", "intensity") + tuple(f"c{k}" for k in range(4, bad))
    fmt = "kitti" if ncol == 4 else "nuscenes"
    rows = conform_to_format(fmt, pts, cols, intensity_scale="unit" if ncol == 4 else "uint8")
    back = read_points(write_points(out, rows.points, columns=rows.columns,
                                    intensity_scale=rows.intensity_scale))
    np.testing.assert_array_equal(back.points, rows.points.astype(np.float32))


@pytest.mark.parametrize("nbytes", [2, 30, 17])
def test_truncated_kitti_bin_isrefused(tmp_path, nbytes):
    path = tmp_path / "t.bin"
    path.write_bytes(np.arange(8, dtype="<f4").tobytes()[:nbytes])
    msg = refused(read_points, path, match=f"{nbytes} bytes")
    assert str(path) in msg and "multiple of 4" in msg
    with pytest.raises(FogsimInputError, match="multiple of 5"):
        read_points(tmp_path / "t.bin", format="nuscenes")


# -- column names (bug 11) ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["a.pcd", "a.ply"])
@pytest.mark.parametrize("bad,match", [("my ring", "columns[4]='my ring'"), ("", "columns[4]=''"),
                                       ("INTENSITY", "named twice"), ("ring\u00e9", "ASCII"),
                                       ("x\ty", "no spaces")])
def test_pcd_ply_writers_refuse_names_their_readers_refuse(tmp_path, name, bad, match):
    out = tmp_path / name
    cols = ("x", "y", "z", "intensity", bad)
    refused(write_points, out, np.ones((2, 5)), columns=cols, match=match)
    assert not out.exists()


def test_pcd_writer_refuses_the_padding_name(tmp_path):
    refused(write_points, tmp_path / "a.pcd", np.ones((2, 5)),
             columns=("x", "y", "z", "intensity", "_"), match="padding")
    # PLY has no padding fields: '_' is an ordinary name there
    back = read_points(write_points(tmp_path / "a.ply", np.ones((2, 5)),
                                    columns=("x", "y", "z", "intensity", "_")))
    assert back.columns[-1] == "_"


# -- PCD VIEWPOINT (bug 14) ----------------------------------------------------------------------

def _pcd(path, viewpoint):
    path.write_text("VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n"
                    "COUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\n" + (f"VIEWPOINT {viewpoint}\n" if viewpoint else "")
                    + "POINTS 2\nDATA ascii\n530 0 0 0.5\n500 20 0 0.25\n")
    return path


def test_pcd_viewpoint_translation_is_the_sensor_origin(tmp_path):
    assert read_points(_pcd(tmp_path / "v.pcd", "500 0 0 1 0 0 0")).sensor_origin_m == (500.0, 0.0, 0.0)
    # any orientation: the ranges from the sensor do not depend on it
    turned = read_points(_pcd(tmp_path / "r.pcd", "500 0 0 0.7071068 0 0 0.7071068"))
    assert turned.sensor_origin_m == (500.0, 0.0, 0.0)
    assert read_points(_pcd(tmp_path / "o.pcd", "0 0 0 1 0 0 0")).sensor_origin_m is None
    assert read_points(_pcd(tmp_path / "n.pcd", None)).sensor_origin_m is None


def test_pcd_viewpoint_feeds_fog_points(tmp_path):
    from fogsim import Fog
    from fogsim.lidar import fog_points

    cloud = read_points(_pcd(tmp_path / "v.pcd", "500 0 0 1 0 0 0"))
    res = fog_points(cloud.points, Fog.from_mor(500), intensity_scale="unit",
                     sensor_origin_m=cloud.sensor_origin_m)
    assert res.info["sensor_origin_m"] == (500.0, 0.0, 0.0)


@pytest.mark.parametrize("vp,match", [("500 0 0", "7 finite numbers"), ("500 0 nan 1 0 0 0", "7 finite"),
                                      ("a 0 0 1 0 0 0", "7 finite"), ("1 2 3 0 0 0 0", "zero")])
def test_bad_pcd_viewpoint_isrefused(tmp_path, vp, match):
    path = _pcd(tmp_path / "b.pcd", vp)
    msg = refused(read_points, path, match=match)
    assert str(path) in msg and "VIEWPOINT" in msg


# -- ASCII integer fields (bug 15) ---------------------------------------------------------------

@pytest.mark.parametrize("value", ["-7.5", "300", "2.5", "-1", "nan"])
def test_ascii_pcd_integer_field_needs_a_whole_value_in_range(tmp_path, value):
    path = tmp_path / "i.pcd"
    path.write_text("VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT 1 1 1 1\n"
                    f"WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3 {value}\n")
    msg = refused(read_points, path, match="'intensity' (uint8)")
    assert str(path) in msg


@pytest.mark.parametrize("ptype,value", [("uchar", "256"), ("char", "-129"), ("short", "1.25"),
                                         ("uint", "-1")])
def test_ascii_ply_integer_property_needs_a_whole_value_in_range(tmp_path, ptype, value):
    path = tmp_path / "i.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                    f"property float z\nproperty {ptype} intensity\nend_header\n1 2 3 {value}\n")
    refused(read_points, path, match="'intensity'")


def test_ascii_integer_fields_in_range_still_read(tmp_path):
    path = tmp_path / "ok.pcd"
    path.write_text("VERSION 0.7\nFIELDS x y z intensity ring\nSIZE 4 4 4 1 2\nTYPE F F F U I\n"
                    "COUNT 1 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n"
                    "1 2 3 255 -32768\n1 2 3 0 7.0\n")
    cloud = read_points(path)
    np.testing.assert_array_equal(cloud.points[:, 3:], [[255, -32768], [0, 7]])


# -- images (bug 5) ------------------------------------------------------------------------------

def test_rgba_png_round_trip_keeps_alpha_last(tmp_path):
    import cv2

    from fogsim.io.images import read_rgb, write_image

    a = np.zeros((3, 4, 4), np.uint8)
    a[..., 0], a[..., 1], a[..., 2], a[..., 3] = 200, 10, 30, 128
    a[0, 0] = (1, 2, 3, 255)
    path = write_image(tmp_path / "a.png", a)
    stored = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)  # OpenCV: BGRA
    np.testing.assert_array_equal(stored[..., [2, 1, 0, 3]], a)
    from PIL import Image

    np.testing.assert_array_equal(np.asarray(Image.open(path)), a)  # an RGBA PNG, as a viewer sees it
    with pytest.warns(UserWarning, match="alpha"):
        np.testing.assert_array_equal(read_rgb(path), a[..., :3])
    for dtype in (np.uint8, np.uint16):  # RGB and grey unchanged
        rgb = (np.arange(36).reshape(3, 4, 3) * 7).astype(dtype)
        np.testing.assert_array_equal(cv2.imread(str(write_image(tmp_path / "b.png", rgb)),
                                                 cv2.IMREAD_UNCHANGED)[..., ::-1], rgb)


@pytest.mark.parametrize("shape", [(3, 4, 2), (3, 4, 5), (3,), (2, 3, 4, 3)])
def test_write_image_refuses_other_shapes(tmp_path, shape):
    from fogsim.io.images import write_image

    out = tmp_path / "x.png"
    refused(write_image, out, np.zeros(shape, np.uint8), match=str(shape))
    assert not out.exists()


def test_output_name_ending_in_a_separator_isrefused(tmp_path):
    from fogsim.io.images import write_image

    name = str(tmp_path / "x.png") + "/"
    msg = refused(write_image, name, np.zeros((2, 2, 3), np.uint8), match="names a folder")
    assert name in msg and not (tmp_path / "x.png").exists()
    refused(write_points, str(tmp_path / "c.pcd") + "/", np.ones((2, 4)), match="names a folder")
    assert not (tmp_path / "c.pcd").exists()


def test_read_linear_rgb_message_says_what_it_accepts(tmp_path):
    from fogsim.io.images import read_linear_rgb

    np.save(tmp_path / "g4.npy", np.ones((4, 4, 4), np.float32))
    msg = refused(read_linear_rgb, tmp_path / "g4.npy", match="(H, W, 3)")
    assert "(H, W) or" not in msg
    np.save(tmp_path / "g.npy", np.ones((4, 4), np.float32))
    msg = refused(read_linear_rgb, tmp_path / "g.npy", match="(H, W, 3)")
    assert "(H, W) or" not in msg


# -- EXR depth writer (bug 16) --------------------------------------------------------------------

@pytest.mark.parametrize("depth,match", [
    (-np.ones((2, 2)), "negative"),
    (np.array([[1.0, -np.inf]]), "negative"),
    (np.ones((2, 2, 3)), "(H, W)"),
    (np.full((2, 2), 1e40), "exceed float32"),
    (np.ones(4), "(H, W)"),
    (np.ones((0, 3)), "(H, W)"),
    (np.ones((2, 2), complex), "complex"),
    (np.ones((2, 2), bool), "bool"),
])
def test_write_exr_depth_refuses_what_read_depth_cannot_read_back(tmp_path, depth, match):
    pytest.importorskip("OpenEXR")
    from fogsim.io.depth import write_exr_depth

    out = tmp_path / "d.exr"
    msg = refused(write_exr_depth, out, depth, match=match)
    assert str(out) in msg and "depth_m" in msg and not out.exists()
    assert not list(tmp_path.iterdir())  # no temporary file left either


def test_write_exr_depth_keeps_sky_and_holes(tmp_path):
    pytest.importorskip("OpenEXR")
    from fogsim.io.depth import read_depth, write_exr_depth

    d = np.array([[5.0, np.inf], [np.nan, 12.0]])
    back = read_depth(write_exr_depth(tmp_path / "d.exr", d))
    np.testing.assert_array_equal(back.invalid, [[False, False], [True, False]])
    np.testing.assert_array_equal(back.depth_m[~back.invalid], [5.0, np.inf, 12.0])
    back = read_depth(write_exr_depth(tmp_path / "u.exr", np.full((3, 4, 1), 7, np.uint16)))
    assert back.depth_m.shape == (3, 4) and np.all(back.depth_m == 7.0)


# -- dataset selectors (bugs 21, 28) -------------------------------------------------------------

@pytest.mark.parametrize("frame", [0.5, "0", True, 1.0, -1])
def test_pandaset_frame_must_be_an_integer(tmp_path, frame):
    path, _sensor, _df = _write_pandaset(tmp_path)
    refused(read_points, path, trust_pickle=True, frame=frame, match=f"frame={frame!r}")


@pytest.mark.parametrize("kw,match", [(dict(poses=5), "poses=5"), (dict(sensor_id=True), "sensor_id=True"),
                                      (dict(poses=""), "poses=''")])
def test_pandaset_poses_and_sensor_id_are_checked(tmp_path, kw, match):
    from fogsim.io.lidar_datasets import read_pandaset

    path, _sensor, _df = _write_pandaset(tmp_path)
    refused(read_pandaset, path, trust_pickle=True, match=match, **kw)


def test_pandaset_pose_message_has_no_stray_braces(tmp_path):
    from fogsim.io.lidar_datasets import read_pandaset

    path, _sensor, _df = _write_pandaset(tmp_path)
    msg = refused(read_pandaset, path, trust_pickle=True, poses={"position": {}}, match="heading")
    assert msg.endswith("expected {position: {x, y, z}, heading: {w, x, y, z}} with numbers"), msg


@pytest.mark.parametrize("kw,match", [
    (dict(frame=1.7), "frame=1.7"), (dict(frame=True), "frame=True"), (dict(frame="x"), "frame='x'"),
    (dict(timestamp=100.9), "timestamp=100.9"), (dict(timestamp="x"), "timestamp='x'"),
])
def test_waymo_frame_and_timestamp_must_be_integers(tmp_path, kw, match):
    lidar, _truth = _write_waymo(tmp_path, stamps=(100, 200))
    refused(read_points, lidar, match=match, **kw)


@pytest.mark.parametrize("kw,match", [(dict(returns=True), "returns=True"), (dict(returns=1.0), "returns=1.0"),
                                      (dict(returns="1"), "returns='1'"), (dict(calibration=5), "calibration=5")])
def test_waymo_returns_and_calibration_are_checked(tmp_path, kw, match):
    from fogsim.io.lidar_datasets import read_waymo_v2

    lidar, _truth = _write_waymo(tmp_path)
    refused(read_waymo_v2, lidar, match=match, **kw)


def test_waymo_selectors_accept_numpy_integers_and_one_return(tmp_path):
    from fogsim.io.lidar_datasets import read_waymo_v2

    lidar, _truth = _write_waymo(tmp_path, stamps=(100, 200))
    a = read_waymo_v2(lidar, frame=np.int64(1), returns=1)
    b = read_waymo_v2(lidar, timestamp=200, returns=(1,))
    np.testing.assert_array_equal(a.points, b.points)
    assert set(np.unique(a.points[:, -1])) == {1}


def test_argoverse2_calibration_argument_is_checked(tmp_path):
    from fogsim.io.lidar_datasets import read_argoverse2

    pytest.importorskip("pyarrow")
    out = write_points(tmp_path / "s.feather", np.zeros((2, 6)),
                       columns=("x", "y", "z", "intensity", "laser_number", "offset_ns"),
                       dtypes=("f2", "f2", "f2", "u1", "u1", "i4"))
    refused(read_argoverse2, out, calibration=5, match="calibration=5")
    assert read_argoverse2(out, calibration=None).sensor_origin_m is None


def test_pandaset_poses_json_round_trip_still_works(tmp_path):
    path, sensor, _df = _write_pandaset(tmp_path)
    cloud = read_points(path, trust_pickle=True, frame=np.int64(1))
    np.testing.assert_allclose(cloud.points[:, :3], sensor, atol=1e-9)
    assert json.loads((path.parent / "poses.json").read_text())


def test_pcd_writer_keeps_the_sensor_origin(tmp_path):
    pts = np.array([[530.0, 0, 0, 0.5], [500.0, 20, 0, 0.25]])
    for binary in (True, False):
        path = write_points(tmp_path / f"o{binary}.pcd", pts, binary=binary,
                            sensor_origin_m=(500.0, -1.25, np.float32(2.5)))
        back = read_points(path)
        assert back.sensor_origin_m == (500.0, -1.25, 2.5)
        np.testing.assert_array_equal(back.points, pts)
    assert read_points(write_points(tmp_path / "z.pcd", pts, sensor_origin_m=(0, 0, 0))).sensor_origin_m is None
    refused(write_points, tmp_path / "o.bin", pts, sensor_origin_m=(1, 2, 3), match="sensor_origin_m")
    refused(write_points, tmp_path / "o.pcd", pts, sensor_origin_m=(1, 2), match="sensor_origin_m=(1, 2)")
    refused(write_points, tmp_path / "o.pcd", pts, sensor_origin_m=(1, 2, np.nan), match="three finite")
