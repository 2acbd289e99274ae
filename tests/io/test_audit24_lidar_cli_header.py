"""Follow-up for src/fogsim/cli/lidar_cmd.py (needs /tmp/w24/lidar_cmd.patch): fogsim lidar keeps
a LAS input's CRS VLR / GPS time type and a PCD input's VIEWPOINT rotation."""
import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.io.pointcloud import read_points


def test_fog_run_keeps_the_las_crs_and_gps_time_type(tmp_path, capsys):
    laspy = pytest.importorskip("laspy")
    from laspy.vlrs.known import WktCoordinateSystemVlr

    rng = np.random.default_rng(0)
    h = laspy.LasHeader(point_format=6, version="1.4")
    h.offsets = [500000, 4182000, 0]
    h.vlrs.append(WktCoordinateSystemVlr('PROJCS["WGS 84 / UTM zone 10N"]'))
    h.global_encoding.wkt = True
    h.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
    las = laspy.LasData(h)
    las.x = 500123.4 + rng.uniform(-40, 40, 500)
    las.y = 4182345.6 + rng.uniform(-40, 40, 500)
    las.z = 12.3 + rng.uniform(-2, 2, 500)
    las.intensity = rng.integers(300, 60000, 500).astype(np.uint16)
    las.gps_time = 3e8 + np.arange(500) * 1e-4
    src, out = tmp_path / "survey.las", tmp_path / "foggy.las"
    las.write(str(src))
    rc = main(["lidar", str(src), "--mor", "80", "--sensor-origin=500123.4,4182345.6,12.3",
               "--seed", "0", "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    o = laspy.read(str(out)).header
    assert [v.string.rstrip("\0") for v in o.vlrs if hasattr(v, "string")] == [
        'PROJCS["WGS 84 / UTM zone 10N"]']
    assert o.global_encoding.wkt and int(o.global_encoding.gps_time_type) == 1


def test_fog_run_keeps_the_pcd_viewpoint_rotation(tmp_path, capsys):
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-30, 30, (300, 2)), rng.uniform(-1, 2, 300),
                           rng.random(300)]).astype("<f4")
    src, out = tmp_path / "vp.pcd", tmp_path / "o.pcd"
    src.write_bytes(("VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n"
                     "COUNT 1 1 1 1\nWIDTH 300\nHEIGHT 1\nVIEWPOINT 1 2 3 0.7071068 0 0 0.7071068\n"
                     "POINTS 300\nDATA binary\n").encode() + pts.tobytes())
    rc = main(["lidar", str(src), "--mor", "50", "--intensity-scale", "unit", "--seed", "0",
               "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    back = read_points(out)
    assert back.sensor_origin_m == (1.0, 2.0, 3.0)
    assert back.sensor_orientation_wxyz == (0.7071068, 0.0, 0.0, 0.7071068)
