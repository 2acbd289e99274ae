"""Audit 24, point-cloud I/O: truncated and forged LAS headers, the LAS header state (CRS VLRs,
EVLRs, global encoding) on writing, PCL's packed ``rgb`` colour, the PCD VIEWPOINT rotation and
float32 overflow in the raw ``.bin`` writers."""

from __future__ import annotations

import struct
import tracemalloc

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.io import pointcloud
from fogsim.io.pointcloud import LasHeaderState, read_points, write_points

WKT = ('PROJCS["WGS 84 / UTM zone 10N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",'
       '6378137,298.257223563]],PRIMEM["Greenwich",0],UNIT["degree",0.0174532925199433]],'
       'PROJECTION["Transverse_Mercator"],PARAMETER["central_meridian",-123],'
       'PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",500000],UNIT["metre",1],'
       'AUTHORITY["EPSG","32610"]]')


def _cloud(n: int = 100, seed: int = 0) -> np.ndarray:
    pts = np.random.default_rng(seed).normal(0.0, 10.0, (n, 4))
    pts[:, 3] = 0.5
    return pts


def _las(path, n: int = 100):
    pytest.importorskip("laspy")
    if str(path).endswith(".laz"):
        pytest.importorskip("lazrs")
    write_points(path, _cloud(n), intensity_scale="unit")
    return path


def _set_legacy_count(path, count: int) -> None:
    """Patch the LAS 1.2 header's point count (uint32 at byte 107)."""
    b = bytearray(path.read_bytes())
    struct.pack_into("<I", b, 107, count)
    path.write_bytes(bytes(b))


# -- 1. truncated and forged LAS headers ---------------------------------------------------------

def test_truncated_las_is_refused_naming_the_count_and_the_size(tmp_path):
    src = _las(tmp_path / "full.las")
    cut = tmp_path / "cut.las"
    cut.write_bytes(src.read_bytes()[:-60 * 34])  # 40 of 100 point-format-3 records left
    with pytest.raises(FogsimInputError) as exc:
        read_points(cut)
    msg = str(exc.value)
    assert str(cut) in msg and "100 points" in msg and f"{cut.stat().st_size} bytes" in msg
    assert "\n" not in msg


def test_truncated_las_fails_the_cli(tmp_path, capsys):
    src = _las(tmp_path / "full.las")
    cut = tmp_path / "cut.las"
    cut.write_bytes(src.read_bytes()[:-60 * 34])
    out = tmp_path / "out.las"
    assert main(["lidar", str(cut), "--mor", "50", "-o", str(out)]) == 2
    assert "100 points" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("count", [30_000_000, 2 ** 32 - 1])
def test_forged_las_point_count_is_refused_before_allocating(tmp_path, count):
    bomb = _las(tmp_path / "bomb.las", 10)
    _set_legacy_count(bomb, count)
    tracemalloc.start()
    try:
        with pytest.raises(FogsimInputError) as exc:
            read_points(bomb)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert f"{count} points" in str(exc.value) and f"{bomb.stat().st_size} bytes" in str(exc.value)
    assert peak < 20 * 2 ** 20, f"{peak} bytes allocated for a {bomb.stat().st_size}-byte file"


def test_forged_laz_point_count_costs_one_chunk(tmp_path):
    bomb = _las(tmp_path / "bomb.laz", 10)
    _set_legacy_count(bomb, 30_000_000)  # 1 GB of point records if believed
    tracemalloc.start()
    try:
        with pytest.raises(FogsimInputError) as exc:
            read_points(bomb)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(bomb) in str(exc.value)
    assert peak < 100 * 2 ** 20, f"{peak} bytes allocated for a {bomb.stat().st_size}-byte file"


def test_laz_read_in_chunks_gives_the_same_points(tmp_path, monkeypatch):
    src = _las(tmp_path / "s.laz", 50)
    whole = read_points(src)
    monkeypatch.setattr(pointcloud, "_LAZ_MAX_RATIO", 0)  # never trust the count: chunks
    monkeypatch.setattr(pointcloud, "_LAZ_CHUNK_POINTS", 7)
    chunked = read_points(src)
    np.testing.assert_array_equal(chunked.points, whole.points)
    assert chunked.columns == whole.columns


def test_an_exception_without_text_is_named(tmp_path, monkeypatch):
    laspy = pytest.importorskip("laspy")
    src = _las(tmp_path / "s.las", 10)

    def boom(*_a, **_k):
        raise MemoryError()

    monkeypatch.setattr(laspy, "open", boom)
    monkeypatch.setattr(laspy, "read", boom)
    with pytest.raises(FogsimInputError, match=r"cannot read LAS/LAZ \(MemoryError\)"):
        read_points(src)


def _las14_with_evlr(path):
    laspy = pytest.importorskip("laspy")
    from laspy.vlrs.vlrlist import VLRList

    h = laspy.LasHeader(point_format=6, version="1.4")
    h.evlrs = VLRList([laspy.VLR("fogsim_test", 42, "payload", b"x" * 100)])
    las = laspy.LasData(h)
    las.x = las.y = las.z = np.arange(3.0)
    las.intensity = np.array([300, 400, 500], np.uint16)
    las.write(str(path))
    return path


@pytest.mark.parametrize("length", [10 ** 8, 2 ** 40])
def test_evlr_length_beyond_the_file_is_refused(tmp_path, length):
    p = _las14_with_evlr(tmp_path / "ev.las")
    b = bytearray(p.read_bytes())
    start = struct.unpack_from("<Q", b, 235)[0]
    struct.pack_into("<Q", b, start + 20, length)
    p.write_bytes(bytes(b))
    with pytest.raises(FogsimInputError, match=rf"EVLR 0 at byte {start} claims {length} bytes"):
        read_points(p)


# -- 2. LAS header state on writing --------------------------------------------------------------

def _survey(path, n: int = 200):
    """A georeferenced LAS 1.4 survey: WKT CRS VLR, an EVLR, adjusted standard GPS time, header
    ids and an extra-bytes dimension."""
    laspy = pytest.importorskip("laspy")
    from laspy.vlrs.known import WktCoordinateSystemVlr
    from laspy.vlrs.vlrlist import VLRList

    rng = np.random.default_rng(1)
    h = laspy.LasHeader(point_format=6, version="1.4")
    h.scales = [0.01] * 3
    h.offsets = [500000, 4182000, 0]
    h.vlrs.append(WktCoordinateSystemVlr(WKT))
    h.global_encoding.wkt = True
    h.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
    h.evlrs = VLRList([laspy.VLR("fogsim_test", 7, "survey notes", b"flight 3, 2021-06-01")])
    h.file_source_id = 3
    h.system_identifier = "RIEGL VQ-1560i"
    h.add_extra_dim(laspy.ExtraBytesParams(name="range_m", type=np.float32))
    las = laspy.LasData(h)
    las.x = 500123.4 + rng.uniform(-40, 40, n)
    las.y = 4182345.6 + rng.uniform(-40, 40, n)
    las.z = 12.3 + rng.uniform(-2, 2, n)
    las.intensity = rng.integers(300, 60000, n).astype(np.uint16)
    las.gps_time = 3e8 + np.arange(n) * 1e-4
    las.range_m = rng.uniform(1, 50, n).astype(np.float32)
    las.write(str(path))
    return path


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_las_header_state_is_written_back(tmp_path, ext):
    laspy = pytest.importorskip("laspy")
    if ext == "laz":
        pytest.importorskip("lazrs")
    cloud = read_points(_survey(tmp_path / "survey.las"))
    assert isinstance(cloud.las_header, LasHeaderState)
    out = tmp_path / f"out.{ext}"
    write_points(out, cloud.points, columns=cloud.columns, dtypes=cloud.dtypes,
                 intensity_scale="uint16", las_point_format=cloud.las_point_format,
                 las_header=cloud.las_header)
    b = laspy.read(str(out))
    h = b.header
    assert str(h.version) == "1.4"
    assert [type(v).__name__ for v in h.vlrs].count("ExtraBytesVlr") == 1  # written anew, once
    wkt = [v for v in h.vlrs if type(v).__name__ == "WktCoordinateSystemVlr"]
    assert len(wkt) == 1 and wkt[0].string.rstrip("\0") == WKT
    assert h.global_encoding.wkt and int(h.global_encoding.gps_time_type) == 1
    assert [(v.user_id, v.record_id, bytes(v.record_data)) for v in h.evlrs] == [
        ("fogsim_test", 7, b"flight 3, 2021-06-01")]
    assert h.file_source_id == 3 and h.system_identifier == "RIEGL VQ-1560i"
    np.testing.assert_allclose(b.gps_time, 3e8 + np.arange(200) * 1e-4)
    np.testing.assert_allclose(np.asarray(b.x), cloud.points[:, 0], atol=1e-6)
    again = read_points(out)
    assert again.las_header.global_encoding == cloud.las_header.global_encoding == 0b1_0001


def test_las12_geotiff_state_stays_las12(tmp_path):
    laspy = pytest.importorskip("laspy")
    from laspy.vlrs.known import GeoKeyDirectoryVlr

    h = laspy.LasHeader(point_format=3, version="1.2")
    keys = GeoKeyDirectoryVlr()
    keys.parse_record_data(struct.pack("<8H", 1, 1, 0, 1, 3072, 0, 1, 32610))
    h.vlrs.append(keys)
    h.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
    las = laspy.LasData(h)
    las.x = las.y = las.z = np.arange(4.0)
    las.intensity = np.array([300, 400, 500, 600], np.uint16)
    src = tmp_path / "g.las"
    las.write(str(src))
    cloud = read_points(src)
    out = tmp_path / "o.las"
    write_points(out, cloud.points, columns=cloud.columns, dtypes=cloud.dtypes,
                 intensity_scale="uint16", las_point_format=cloud.las_point_format,
                 las_header=cloud.las_header)
    o = laspy.read(str(out)).header
    assert str(o.version) == "1.2" and int(o.global_encoding.value) == 1
    geo = [v for v in o.vlrs if type(v).__name__ == "GeoKeyDirectoryVlr"]
    assert len(geo) == 1 and [k.value_offset for k in geo[0].geo_keys] == [32610]


def test_las_header_is_refused_for_other_formats(tmp_path):
    cloud = read_points(_survey(tmp_path / "survey.las"))
    with pytest.raises(FogsimInputError, match=r"las_header: PCD is not LAS"):
        write_points(tmp_path / "o.pcd", cloud.points, columns=cloud.columns,
                     las_header=cloud.las_header)
    with pytest.raises(FogsimInputError, match=r"las_header=dict: expected a .*LasHeaderState"):
        write_points(tmp_path / "o.las", cloud.points, columns=cloud.columns,
                     intensity_scale="uint16", las_header={"vlrs": ()})
    assert not (tmp_path / "o.pcd").exists() and not (tmp_path / "o.las").exists()


# -- 3. PCL's packed rgb colour ------------------------------------------------------------------

N_RGB = 1000
RGB_RECORD = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"),
                       ("rgb", "<u4")])


def _pcl_rgb_pcd(path) -> np.ndarray:
    """A binary PCD as PCL writes pcl::PointXYZRGB (+ intensity): rgb TYPE F SIZE 4 holding
    0xFFRRGGBB (alpha 255). Returns the colours."""
    rng = np.random.default_rng(0)
    rec = np.zeros(N_RGB, RGB_RECORD)
    rec["x"], rec["y"] = rng.uniform(-30, 30, (2, N_RGB)).astype("<f4")
    rec["z"] = rng.uniform(-1, 2, N_RGB)
    rec["intensity"] = rng.random(N_RGB)
    r, g, b = (rng.integers(0, 256, N_RGB, dtype=np.uint32) for _ in range(3))
    rec["rgb"] = (np.uint32(255) << 24) | (r << 16) | (g << 8) | b
    head = ("VERSION 0.7\nFIELDS x y z intensity rgb\nSIZE 4 4 4 4 4\nTYPE F F F F F\n"
            f"COUNT 1 1 1 1 1\nWIDTH {N_RGB}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
            f"POINTS {N_RGB}\nDATA binary\n")
    path.write_bytes(head.encode() + rec.tobytes())
    return rec["rgb"].copy()


def _pcd_rgb_bits(path) -> np.ndarray:
    blob = path.read_bytes()
    off = blob.index(b"DATA binary\n") + len(b"DATA binary\n")
    return np.frombuffer(blob, RGB_RECORD, count=N_RGB, offset=off)["rgb"]


def test_packed_rgb_reads_as_its_uint32_bits(tmp_path):
    colours = _pcl_rgb_pcd(tmp_path / "c.pcd")
    assert int(((colours >> 16) & 0xFF >= 128).sum()) > 400  # NaN patterns as floats
    cloud = read_points(tmp_path / "c.pcd")
    k = cloud.columns.index("rgb")
    assert cloud.dtypes[k] == np.float32
    assert not np.isnan(cloud.points).any()
    np.testing.assert_array_equal(cloud.points[:, k], colours.astype(np.float64))


def test_packed_rgb_is_written_back_with_the_same_bits(tmp_path):
    colours = _pcl_rgb_pcd(tmp_path / "c.pcd")
    cloud = read_points(tmp_path / "c.pcd")
    write_points(tmp_path / "o.pcd", cloud.points, columns=cloud.columns, dtypes=cloud.dtypes)
    assert b"TYPE F F F F F\n" in (tmp_path / "o.pcd").read_bytes()
    np.testing.assert_array_equal(_pcd_rgb_bits(tmp_path / "o.pcd"), colours)
    # ascii: U 4 integers, as PCL's ascii writer; read back as the same colours
    write_points(tmp_path / "a.pcd", cloud.points, columns=cloud.columns, dtypes=cloud.dtypes,
                 binary=False)
    assert "TYPE F F F F U\n" in (tmp_path / "a.pcd").read_text()
    k = cloud.columns.index("rgb")
    np.testing.assert_array_equal(read_points(tmp_path / "a.pcd").points[:, k], cloud.points[:, k])
    # other formats: a uint32 column, exact
    for name in ("o.ply", "o.npy"):
        write_points(tmp_path / name, cloud.points, columns=cloud.columns, dtypes=cloud.dtypes)
        np.testing.assert_array_equal(read_points(tmp_path / name).points[:, k],
                                      cloud.points[:, k])


def test_packed_rgb_ascii_text_is_the_float_of_its_bits(tmp_path):
    """PCL's own example file: 4.2108e+06 in an F 4 rgb field is the float 4210800.0, whose bits
    are 0x4A8080E0 (not the integer 4210800 = 0x404070)."""
    p = tmp_path / "t.pcd"
    p.write_text("VERSION .7\nFIELDS x y z intensity rgb\nSIZE 4 4 4 4 4\nTYPE F F F F F\n"
                 "COUNT 1 1 1 1 1\nWIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\n"
                 "DATA ascii\n0.93773 0.33763 0 0.5 4.2108e+06\n")
    assert read_points(p).points[0, 4] == 0x4A8080E0


def test_fog_run_on_a_pcl_rgb_cloud_keeps_the_colours(tmp_path, capsys):
    colours = _pcl_rgb_pcd(tmp_path / "c.pcd")
    out = tmp_path / "o.pcd"
    rc = main(["lidar", str(tmp_path / "c.pcd"), "--beta", "1e-12", "--no-noise",
               "--intensity-scale", "unit", "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    np.testing.assert_array_equal(_pcd_rgb_bits(out), colours)


# -- 4. PCD VIEWPOINT rotation -------------------------------------------------------------------

def _vp_pcd(path, viewpoint: str):
    pts = np.random.default_rng(0).random((5, 4)).astype("<f4")
    path.write_bytes((f"VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n"
                      f"COUNT 1 1 1 1\nWIDTH 5\nHEIGHT 1\nVIEWPOINT {viewpoint}\nPOINTS 5\n"
                      "DATA binary\n").encode() + pts.tobytes())
    return path


def _viewpoint_line(path) -> str:
    return next(ln for ln in path.read_bytes().split(b"\n") if ln.startswith(b"VIEWPOINT")).decode()


@pytest.mark.parametrize("vp, origin", [("1 2 3 0.7071068 0 0 0.7071068", (1.0, 2.0, 3.0)),
                                        ("0 0 0 0.5 0.5 0.5 0.5", None)])
def test_pcd_viewpoint_rotation_is_kept(tmp_path, vp, origin):
    cloud = read_points(_vp_pcd(tmp_path / "vp.pcd", vp))
    rot = tuple(float(v) for v in vp.split()[3:])
    assert cloud.sensor_origin_m == origin and cloud.sensor_orientation_wxyz == rot
    out = tmp_path / "o.pcd"
    write_points(out, cloud.points, columns=cloud.columns, dtypes=cloud.dtypes,
                 sensor_origin_m=cloud.sensor_origin_m,
                 sensor_orientation_wxyz=cloud.sensor_orientation_wxyz)
    assert [float(v) for v in _viewpoint_line(out).split()[4:]] == list(rot)
    assert read_points(out).sensor_orientation_wxyz == rot


def test_identity_viewpoint_rotation_is_none(tmp_path):
    assert read_points(_vp_pcd(tmp_path / "vp.pcd", "1 2 3 1 0 0 0")).sensor_orientation_wxyz \
        is None
    write_points(tmp_path / "o.pcd", _cloud(3), sensor_orientation_wxyz=(1, 0, 0, 0))
    assert _viewpoint_line(tmp_path / "o.pcd") == "VIEWPOINT 0 0 0 1 0 0 0"


@pytest.mark.parametrize("q, where", [((0, 0, 0, 0), "o.pcd"), ((1, 0, 0), "o.pcd"),
                                      ((1, float("nan"), 0, 0), "o.pcd"),
                                      ((0.5, 0.5, 0.5, 0.5), "o.ply")])
def test_bad_or_misplaced_orientation_is_refused(tmp_path, q, where):
    with pytest.raises(FogsimInputError, match="sensor_orientation_wxyz"):
        write_points(tmp_path / where, _cloud(3), sensor_orientation_wxyz=q)
    assert not (tmp_path / where).exists()


# -- 5. float32 overflow in the raw .bin writers -------------------------------------------------

@pytest.mark.parametrize("name, fmt, ncol", [("k.bin", None, 4), ("n.pcd.bin", None, 5),
                                             ("o.bin", "once", 4)])
def test_raw_bin_refuses_values_beyond_float32(tmp_path, name, fmt, ncol):
    pts = np.ones((2, ncol))
    pts[0, 0] = 1e39
    with pytest.raises(FogsimInputError, match=r"column 'x' has 1 values too large for float32"):
        write_points(tmp_path / name, pts, format=fmt)
    assert not (tmp_path / name).exists()
    pts[0, 0] = 3e38  # within float32: written
    write_points(tmp_path / name, pts, format=fmt)
    assert np.isfinite(read_points(tmp_path / name, format=fmt).points).all()
