"""Round trips of every point-cloud format and clear errors on broken files."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.io.pointcloud import read_points, write_points

from .helpers import LIDAR_DATA, synthetic_cloud

COLS = ("x", "y", "z", "intensity", "ring")


@pytest.mark.parametrize("name,binary", [("a.pcd", True), ("a.pcd", False), ("a.ply", True),
                                         ("a.ply", False), ("a.npy", True),
                                         ("a.pcd.bin", True)])
def test_round_trip(tmp_path, name, binary):
    pc = synthetic_cloud(500)
    path = write_points(tmp_path / name, pc, columns=COLS, binary=binary)
    back = read_points(path)
    assert back.columns[:4] == COLS[:4]
    np.testing.assert_array_equal(back.points.astype(np.float32), pc)


def test_kitti_bin(tmp_path):
    pc = synthetic_cloud(100, columns=4)
    back = read_points(write_points(tmp_path / "000000.bin", pc))
    assert back.intensity_scale == "unit" and back.points.dtype == np.float32
    np.testing.assert_array_equal(back.points, pc)


def test_las_round_trip(tmp_path):
    pytest.importorskip("laspy")
    pc = synthetic_cloud(300, columns=4)
    for suffix in (".las", ".laz"):
        if suffix == ".laz":
            pytest.importorskip("lazrs")
        back = read_points(write_points(tmp_path / f"a{suffix}", pc, intensity_scale="unit"))
        assert back.intensity_scale == "uint16"
        np.testing.assert_allclose(back.points[:, :3], pc[:, :3], atol=6e-4)
        np.testing.assert_allclose(back.points[:, 3] / 65535, pc[:, 3], atol=1e-5)


def test_bad_files(tmp_path):
    (tmp_path / "odd.bin").write_bytes(np.zeros(7, np.float32).tobytes())
    with pytest.raises(FogsimInputError, match="multiple of 4"):
        read_points(tmp_path / "odd.bin")
    (tmp_path / "x.txt").write_text("nope")
    with pytest.raises(FogsimInputError, match="unknown point-cloud format"):
        read_points(tmp_path / "x.txt")
    (tmp_path / "b.ply").write_text("not a ply")
    with pytest.raises(FogsimInputError, match="not a PLY"):
        read_points(tmp_path / "b.ply")
    (tmp_path / "c.pcd").write_text("VERSION 0.7\nFIELDS x y\n")
    with pytest.raises(FogsimInputError, match="PCD"):
        read_points(tmp_path / "c.pcd")
    with pytest.raises(FogsimInputError, match="no such"):
        read_points(tmp_path / "missing.pcd")


def test_real_scans_read():
    if not (LIDAR_DATA / "kitti_000000.bin").is_file():
        pytest.skip("reference LiDAR scans not available in ../shared/data/lidar")
    k = read_points(LIDAR_DATA / "kitti_000000.bin")
    assert k.points.shape == (115384, 4) and k.intensity_scale == "unit"
    n = read_points(LIDAR_DATA / "n015-2018-07-24-11-22-45+0800__LIDAR_TOP__1532402927647951.pcd.bin")
    assert n.points.shape == (34688, 5) and n.intensity_scale == "uint8"
