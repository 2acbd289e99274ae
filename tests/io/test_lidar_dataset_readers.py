"""Dataset point-cloud readers (Waymo v2, Argoverse 2, ONCE, PandaSet) and typed writers.

Every input is synthetic, built here in ``tmp_path`` with the real on-disk schemas (column names,
Arrow types, nesting) of the datasets; nothing is copied from the datasets or their devkits. The
expected points of the Waymo range images are computed per pixel from the conventions written in
``fogsim.io.lidar_datasets.read_waymo_v2`` (and inverted back to pixels as a check of the helper).
"""

from __future__ import annotations

import gzip
import json
import math
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.errors import FogsimDependencyError, FogsimInputError
from fogsim.io.pointcloud import (
    FORMATS,
    WRITE_FORMATS,
    detect_format,
    read_points,
    write_points,
)

SEG = "10023947602400723454_1120_000_1140_000"
RI = "[LiDARComponent].range_image_return{}.{}"
CAL = "[LiDARCalibrationComponent]."


def _one_line_error(fn, path, *args, match=None, **kw) -> str:
    with pytest.raises(FogsimInputError) as ei:
        fn(*args, **kw)
    msg = str(ei.value)
    assert "\n" not in msg and str(path) in msg, msg
    if match:
        assert match.lower() in msg.lower(), msg
    return msg


def _rot(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


# -- Waymo v2 --------------------------------------------------------------------------------

H, W = 8, 16
#: laser -> (extrinsic, inclination values ascending or None, (min, max))
LASERS = {
    1: (_rot(0.02, -0.03, 0.7), (1.43, 0.0, 2.18),
        np.sort(np.deg2rad([-17.6, -13.0, -9.1, -6.2, -4.0, -2.1, 0.4, 2.4])), None),
    3: (_rot(0.0, 0.0, math.pi / 2 + 0.1), (1.0, 1.05, 0.95), None, (-1.2, 0.6)),  # pure yaw
}


def _extrinsic(laser: int) -> np.ndarray:
    rot, t, _vals, _mm = LASERS[laser]
    mat = np.eye(4)
    mat[:3, :3], mat[:3, 3] = rot, t
    return mat


def _row_inclination(laser: int, row: int) -> float:
    """Row 0 is the highest beam: inclination values are stored lowest first."""
    _, _t, vals, mm = LASERS[laser]
    if vals is not None:
        return float(vals[H - 1 - row])
    lo, hi = mm
    return lo + (H - 1 - row + 0.5) / H * (hi - lo)


def _pixel_point(laser: int, row: int, col: int, rng_m: float) -> np.ndarray:
    """Vehicle-frame point of one pixel: column j looks along vehicle azimuth
    pi (2 (W - j - 0.5) / W - 1); the sensor-frame azimuth subtracts the extrinsic's yaw."""
    mat = _extrinsic(laser)
    yaw = math.atan2(mat[1, 0], mat[0, 0])
    az = math.pi * (2 * (W - col - 0.5) / W - 1) - yaw
    inc = _row_inclination(laser, row)
    local = rng_m * np.array([math.cos(az) * math.cos(inc), math.sin(az) * math.cos(inc),
                              math.sin(inc)])
    return mat[:3, :3] @ local + mat[:3, 3]


def _point_pixel(laser: int, p: np.ndarray) -> tuple[int, int, float]:
    """The inverse of _pixel_point (nearest row and column)."""
    mat = _extrinsic(laser)
    q = mat[:3, :3].T @ (p - mat[:3, 3])
    r = float(np.linalg.norm(q))
    inc = math.asin(q[2] / r)
    yaw = math.atan2(mat[1, 0], mat[0, 0])
    az_vehicle = math.atan2(q[1], q[0]) + yaw
    col = (W - 0.5 - (az_vehicle / math.pi + 1) * W / 2) % W
    rows = [abs(_row_inclination(laser, i) - inc) for i in range(H)]
    return int(np.argmin(rows)), round(col) % W, r


def _frame(seed: int, nret2: int = 5):
    """Range images and expected points of lasers 1 and 3, returns 1 and 2."""
    rng = np.random.default_rng(seed)
    images, expected = {}, {}
    for ret in (1, 2):
        for laser in LASERS:
            ri = np.zeros((H, W, 4), np.float32)
            ri[:, :, 0] = -1.0  # no return
            ri[:, :, 3] = -1.0
            npx = 20 if ret == 1 else nret2
            flat = rng.choice(H * W, npx, replace=False)
            rows, cols = np.unravel_index(np.sort(flat), (H, W))
            exp = []
            for i, j in zip(rows, cols):
                r = float(np.float32(rng.uniform(2.0, 60.0)))
                raw, el = float(np.float32(rng.uniform(0, 3))), float(np.float32(rng.uniform(0, 1)))
                nlz = float(rng.choice([-1.0, 1.0]))
                ri[i, j] = (r, raw, el, nlz)
                p = _pixel_point(laser, int(i), int(j), r)
                assert _point_pixel(laser, p)[:2] == (i, j)  # the helper inverts itself
                exp.append([*p, math.tanh(raw), el, nlz, laser, ret])
            images[(laser, ret)] = ri
            expected[(laser, ret)] = np.array(exp)
    return images, expected


def _write_waymo(tmp_path: Path, stamps=(1553_000_000_000_001,), *, drop=(), shape_of=None,
                 calibration=True, cal_rows=None):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    rows = {"key.segment_context_name": [], "key.frame_timestamp_micros": [],
            "key.laser_name": []}
    for ret in (1, 2):
        rows[RI.format(ret, "values")] = []
        rows[RI.format(ret, "shape")] = []
    truth = {}
    for k, ts in enumerate(stamps):
        images, expected = _frame(k)
        truth[ts] = expected
        for laser in LASERS:
            rows["key.segment_context_name"].append(SEG)
            rows["key.frame_timestamp_micros"].append(ts)
            rows["key.laser_name"].append(laser)
            for ret in (1, 2):
                ri = images[(laser, ret)]
                rows[RI.format(ret, "values")].append(ri.ravel().tolist())
                shape = list(ri.shape) if shape_of is None else shape_of
                rows[RI.format(ret, "shape")].append(shape)
    types = {"key.segment_context_name": pa.string(), "key.frame_timestamp_micros": pa.int64(),
             "key.laser_name": pa.int8()}
    for ret in (1, 2):
        types[RI.format(ret, "values")] = pa.list_(pa.float32())
        types[RI.format(ret, "shape")] = pa.list_(pa.int32(), 3)
    table = pa.table({n: pa.array(v, types[n]) for n, v in rows.items() if n not in drop})
    lidar = tmp_path / "lidar" / f"{SEG}.parquet"
    lidar.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, lidar)
    if calibration:
        lasers = cal_rows if cal_rows is not None else list(LASERS)
        extr, lo, hi, vals = [], [], [], []
        for laser in lasers:
            extr.append(_extrinsic(laser).ravel().tolist())
            _r, _t, v, mm = LASERS[laser]
            vals.append(None if v is None else v.tolist())
            lo.append(float(v.min()) if v is not None else mm[0])
            hi.append(float(v.max()) if v is not None else mm[1])
        cal = pa.table({
            "key.segment_context_name": pa.array([SEG] * len(lasers), pa.string()),
            "key.laser_name": pa.array(lasers, pa.int8()),
            CAL + "extrinsic.transform": pa.array(extr, pa.list_(pa.float64(), 16)),
            CAL + "beam_inclination.min": pa.array(lo, pa.float64()),
            CAL + "beam_inclination.max": pa.array(hi, pa.float64()),
            CAL + "beam_inclination.values": pa.array(vals, pa.list_(pa.float64())),
        })
        cpath = tmp_path / "lidar_calibration" / f"{SEG}.parquet"
        cpath.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(cal, cpath)
    return lidar, truth


def _waymo_expected(truth_frame, lasers=(1, 3), returns=(1, 2)) -> np.ndarray:
    return np.concatenate([truth_frame[(laser, ret)] for ret in returns for laser in lasers])


def test_waymo_range_images_back_to_points(tmp_path):
    lidar, truth = _write_waymo(tmp_path)
    cloud = read_points(lidar)
    assert detect_format(lidar) == "waymo"
    from fogsim.io.lidar_datasets import WAYMO_COLUMNS
    assert cloud.columns == WAYMO_COLUMNS and cloud.intensity_scale == "waymo_tanh"
    assert cloud.points.dtype == np.float32 and cloud.points.flags.c_contiguous
    assert cloud.dtypes == (np.dtype("f4"),) * 5 + (np.dtype("i1"), np.dtype("i1"), np.dtype("u1"))
    assert cloud.sensor_origin_m is None  # two lasers
    exp = _waymo_expected(truth[next(iter(truth))])
    assert cloud.points.shape == exp.shape
    np.testing.assert_allclose(cloud.points[:, :3], exp[:, :3], atol=2e-5 * 60, rtol=0)
    np.testing.assert_allclose(cloud.points[:, 3:5], exp[:, 3:5], atol=1e-6)
    np.testing.assert_array_equal(cloud.points[:, 5:], exp[:, 5:])


def test_waymo_azimuth_follows_the_vehicle_frame_and_row_zero_looks_up(tmp_path):
    """The yaw correction makes column j look along vehicle azimuth pi (2 (W - j - 0.5) / W - 1)
    whatever the sensor's yaw; the inclinations run from the top row down (stored lowest first)."""
    from fogsim.io.lidar_datasets import read_waymo_v2

    lidar, truth = _write_waymo(tmp_path)
    # SIDE_LEFT is yawed by pi/2 + 0.1 (not a multiple of the 2 pi / W column spacing) and not
    # tilted: its points' vehicle-frame azimuths seen from the sensor fall on column centres
    side = read_waymo_v2(lidar, lasers=["SIDE_LEFT"], returns=(1,))
    t = np.asarray(LASERS[3][1])
    assert side.sensor_origin_m == pytest.approx(tuple(t))
    d = side.points[:, :3].astype(np.float64) - t
    col = W - 0.5 - (np.arctan2(d[:, 1], d[:, 0]) / math.pi + 1) * W / 2
    np.testing.assert_allclose(col, np.rint(col), atol=1e-4)
    assert len(np.unique(np.rint(col) % W)) > 3
    # elevations are the rows' inclinations, uniform pixel centres from max (row 0) to min
    lo, hi = LASERS[3][3]
    centres = lo + (np.arange(H) + 0.5) / H * (hi - lo)
    elev = np.arcsin(d[:, 2] / np.linalg.norm(d, axis=1))
    assert np.abs(elev[:, None] - centres[None, :]).min(axis=1).max() < 1e-5
    # row-major order: the first points come from the top rows (highest inclination)
    assert elev[0] >= elev[-1]
    # TOP (tilted, non-uniform inclinations): elevation in the sensor frame is a stored value
    top = read_waymo_v2(lidar, lasers=1, returns=(1,))
    q = (top.points[:, :3].astype(np.float64) - LASERS[1][1]) @ LASERS[1][0]
    elev = np.arcsin(q[:, 2] / np.linalg.norm(q, axis=1))
    assert np.abs(elev[:, None] - LASERS[1][2][None, :]).min(axis=1).max() < 1e-5
    assert elev[0] == pytest.approx(max(elev), abs=1e-6) or elev[0] >= elev[-1]
    # by name, and only return 2
    top2 = read_waymo_v2(lidar, lasers="TOP", returns=[2])
    np.testing.assert_allclose(top2.points[:, :3], truth[next(iter(truth))][(1, 2)][:, :3],
                               atol=2e-3)
    assert set(top2.points[:, 7]) == {2}


def test_waymo_frame_selection(tmp_path):
    stamps = (1000, 3000, 2000)
    lidar, truth = _write_waymo(tmp_path, stamps=stamps)
    _one_line_error(read_points, lidar, lidar, match="holds 3 frames")
    by_index = read_points(lidar, frame=1)  # timestamps in increasing order: 1000, 2000, 3000
    by_stamp = read_points(lidar, timestamp=2000)
    np.testing.assert_array_equal(by_index.points, by_stamp.points)
    np.testing.assert_allclose(by_stamp.points[:, :3], _waymo_expected(truth[2000])[:, :3],
                               atol=2e-3)
    _one_line_error(read_points, lidar, lidar, frame=3, match="expected 0 .. 2")
    _one_line_error(read_points, lidar, lidar, timestamp=1234, match="no frame")
    _one_line_error(read_points, lidar, lidar, frame=0, timestamp=1000, match="not both")


@pytest.mark.parametrize("column", [RI.format(1, "shape"), RI.format(2, "values"),
                                    "key.laser_name"])
def test_waymo_missing_columns(tmp_path, column):
    lidar, _ = _write_waymo(tmp_path, drop=(column,))
    _one_line_error(read_points, lidar, lidar, match=column)


@pytest.mark.parametrize("shape,match", [([H, W, 3], "[H, W, 4]"), ([H, W - 1, 4], "needs"),
                                         ([H, 0, 4], "[H, W, 4]")])
def test_waymo_wrong_shapes(tmp_path, shape, match):
    lidar, _ = _write_waymo(tmp_path, shape_of=shape)
    _one_line_error(read_points, lidar, lidar, match=match)


def test_waymo_truncated_and_not_parquet(tmp_path):
    lidar, _ = _write_waymo(tmp_path)
    blob = lidar.read_bytes()
    lidar.write_bytes(blob[: len(blob) // 2])
    _one_line_error(read_points, lidar, lidar, match="parquet")
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"PAR1 not really")
    _one_line_error(read_points, junk, junk, match="parquet")


def test_waymo_calibration_problems(tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    lidar, _ = _write_waymo(tmp_path, calibration=False)
    _one_line_error(read_points, lidar, lidar, match="lidar_calibration")
    lidar, _ = _write_waymo(tmp_path, cal_rows=[1])  # no row for laser 3 (SIDE_LEFT)
    cal = tmp_path / "lidar_calibration" / f"{SEG}.parquet"
    _one_line_error(read_points, cal, lidar, match="SIDE_LEFT")
    from fogsim.io.lidar_datasets import read_waymo_v2

    assert read_waymo_v2(lidar, lasers=["TOP"]).points.shape[0] == 25
    table = pq.read_table(cal)
    # inclination values that do not match the range image's rows
    bad = table.set_column(table.schema.get_field_index(CAL + "beam_inclination.values"),
                           CAL + "beam_inclination.values",
                           pa.array([[0.1, 0.2, 0.3]], pa.list_(pa.float64())))
    pq.write_table(bad, cal)
    _one_line_error(read_waymo_v2, cal, lidar, lasers=["TOP"], match="beam_inclination.values")
    # an extrinsic that is not rigid, and one with 15 values
    for vals, match in (([2.0] * 16, "rigid"), ([0.0] * 15, "16 finite")):
        bad = table.set_column(table.schema.get_field_index(CAL + "extrinsic.transform"),
                               CAL + "extrinsic.transform", pa.array([vals], pa.list_(pa.float64())))
        pq.write_table(bad, cal)
        _one_line_error(read_waymo_v2, cal, lidar, lasers=["TOP"], match=match)
    _one_line_error(read_waymo_v2, lidar, lidar, calibration=tmp_path / "nope.parquet",
                    match="nope.parquet")
    with pytest.raises(FogsimInputError, match="lasers"):
        read_waymo_v2(lidar, lasers=["ROOF"])
    with pytest.raises(FogsimInputError, match="returns"):
        read_waymo_v2(lidar, returns=(3,))


# -- Argoverse 2 -----------------------------------------------------------------------------

def _av2_sweep(n=400, seed=0):
    rng = np.random.default_rng(seed)
    az, r = rng.uniform(-np.pi, np.pi, n), rng.uniform(3.0, 90.0, n)
    return {"x": (1.35 + r * np.cos(az)).astype(np.float16),
            "y": (r * np.sin(az)).astype(np.float16),
            "z": rng.uniform(-1.5, 3.0, n).astype(np.float16),
            "intensity": rng.integers(0, 256, n).astype(np.uint8),
            "laser_number": rng.integers(0, 64, n).astype(np.uint8),
            "offset_ns": rng.integers(0, 100_000_000, n).astype(np.int32)}


def _write_av2(tmp_path: Path, data=None, calibration=True, name="315966265259836000.feather"):
    pa = pytest.importorskip("pyarrow")
    feather = pytest.importorskip("pyarrow.feather")
    data = _av2_sweep() if data is None else data
    log = tmp_path / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
    path = log / "sensors" / "lidar" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    feather.write_feather(pa.table({k: pa.array(v) for k, v in data.items()}), str(path))
    if calibration:
        (log / "calibration").mkdir(exist_ok=True)
        cal = pa.table({
            "sensor_name": ["ring_front_center", "up_lidar", "down_lidar"],
            "qw": [0.5, 0.999997, -0.00007], "qx": [-0.5, 0.0, -0.994953],
            "qy": [0.5, 0.0, 0.1], "qz": [-0.5, 0.0, 0.0],
            "tx_m": [1.6254, 1.35018, 1.348416], "ty_m": [0.0036, 0.0, 0.005202],
            "tz_m": [1.4002, 1.64042, 1.525692]})
        feather.write_feather(cal, str(log / "calibration" / "egovehicle_SE3_sensor.feather"))
    return path, data


def test_argoverse2_sweep(tmp_path):
    path, data = _write_av2(tmp_path)
    cloud = read_points(path)
    assert detect_format(path) == "argoverse2"
    assert cloud.columns == ("x", "y", "z", "intensity", "laser_number", "offset_ns")
    assert cloud.dtypes == tuple(np.dtype(t) for t in ("f2", "f2", "f2", "u1", "u1", "i4"))
    assert cloud.intensity_scale == "uint8" and cloud.points.dtype == np.float64
    for k, c in enumerate(cloud.columns):
        np.testing.assert_array_equal(cloud.points[:, k], data[c].astype(np.float64))
    assert cloud.sensor_origin_m == pytest.approx(((1.35018 + 1.348416) / 2, 0.005202 / 2,
                                                   (1.64042 + 1.525692) / 2))
    # without the calibration next to it: no origin; an explicit missing file is an error
    lone, _ = _write_av2(tmp_path / "other", calibration=False)
    assert read_points(lone).sensor_origin_m is None
    from fogsim.io.lidar_datasets import read_argoverse2

    assert read_argoverse2(path, calibration=None).sensor_origin_m is None
    _one_line_error(read_argoverse2, tmp_path / "cal.feather", lone,
                    calibration=tmp_path / "cal.feather")


def test_argoverse2_write_keeps_the_schema(tmp_path):
    feather = pytest.importorskip("pyarrow.feather")
    path, _ = _write_av2(tmp_path)
    cloud = read_points(path)
    out = write_points(tmp_path / "copy.feather", cloud.points, columns=cloud.columns,
                       dtypes=cloud.dtypes)
    assert feather.read_table(str(out)).schema.equals(feather.read_table(str(path)).schema,
                                                      check_metadata=False)
    back = read_points(out)
    np.testing.assert_array_equal(back.points, cloud.points)
    assert back.dtypes == cloud.dtypes


def test_argoverse2_hostile(tmp_path):
    pa = pytest.importorskip("pyarrow")
    data = _av2_sweep(50)
    del data["laser_number"]
    path, _ = _write_av2(tmp_path / "a", data)
    _one_line_error(read_points, path, path, match="laser_number")
    data = _av2_sweep(50)
    data["name"] = np.array(["p"] * 50)
    path, _ = _write_av2(tmp_path / "b", data)
    _one_line_error(read_points, path, path, match="'name'")
    data = {k: pa.array(v) for k, v in _av2_sweep(50).items()}
    data["intensity"] = pa.array([None] + list(range(49)), pa.uint8())
    path, _ = _write_av2(tmp_path / "c", data)
    _one_line_error(read_points, path, path, match="null")
    path, _ = _write_av2(tmp_path / "d")
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 3])
    _one_line_error(read_points, path, path, match="feather")


# -- ONCE ------------------------------------------------------------------------------------

def test_once_bin(tmp_path):
    rng = np.random.default_rng(1)
    pts = np.hstack([rng.uniform(-60, 60, (300, 3)), rng.integers(0, 256, (300, 1))]).astype(
        np.float32)
    path = tmp_path / "data" / "000076" / "lidar_roof" / "1616343528200.bin"
    path.parent.mkdir(parents=True)
    pts.tofile(path)
    cloud = read_points(path, format="once")
    assert cloud.columns == ("x", "y", "z", "intensity") and cloud.intensity_scale == "uint8"
    assert cloud.points.dtype == np.float32 and cloud.dtypes == (np.dtype("f4"),) * 4
    np.testing.assert_array_equal(cloud.points, pts)
    assert detect_format(path) == "kitti"  # a .bin name does not say ONCE: format='once'
    path.write_bytes(path.read_bytes()[:-6])
    _one_line_error(read_points, path, path, format="once", match="multiple of 4")
    back = write_points(tmp_path / "o.bin", pts, format="once")
    np.testing.assert_array_equal(np.fromfile(back, "<f4").reshape(-1, 4), pts)
    _one_line_error(write_points, tmp_path / "o5.bin", tmp_path / "o5.bin",
                    np.zeros((3, 5), np.float32), format="once", match="x, y, z, intensity")


# -- PandaSet --------------------------------------------------------------------------------

def _quat(rot: np.ndarray) -> dict:
    """(w, x, y, z) of a rotation matrix (w > 0 branch: our rotations are moderate)."""
    w = math.sqrt(1.0 + np.trace(rot)) / 2.0
    return {"w": w, "x": (rot[2, 1] - rot[1, 2]) / (4 * w), "y": (rot[0, 2] - rot[2, 0]) / (4 * w),
            "z": (rot[1, 0] - rot[0, 1]) / (4 * w)}


POSE_ROT = _rot(0.01, -0.02, 2.4)
POSE_POS = np.array([-35.2, 812.7, 3.1])


def _write_pandaset(tmp_path: Path, n=300, name="01.pkl.gz", drop=(), poses=True):
    pd = pytest.importorskip("pandas")
    rng = np.random.default_rng(2)
    az, r = rng.uniform(-np.pi, np.pi, n), rng.uniform(2.0, 120.0, n)
    sensor = np.stack([r * np.cos(az), r * np.sin(az), rng.uniform(-2, 2, n)], 1)
    world = sensor @ POSE_ROT.T + POSE_POS
    df = pd.DataFrame({"x": world[:, 0], "y": world[:, 1], "z": world[:, 2],
                       "i": rng.integers(0, 256, n).astype(np.float64),
                       "t": 1557539924.0 + rng.uniform(0, 0.1, n),
                       "d": rng.integers(0, 2, n).astype(np.int64)})
    df = df.drop(columns=list(drop))
    folder = tmp_path / "002" / "lidar"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    df.to_pickle(path)
    if poses:
        entries = [{"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                    "heading": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0}},
                   {"position": dict(zip("xyz", POSE_POS.tolist())), "heading": _quat(POSE_ROT)}]
        (folder / "poses.json").write_text(json.dumps(entries))
    return path, sensor, df


def test_pandaset_to_sensor_frame(tmp_path):
    path, sensor, df = _write_pandaset(tmp_path)
    assert detect_format(path) == "pandaset"
    cloud = read_points(path, trust_pickle=True)
    assert cloud.columns == ("x", "y", "z", "intensity", "t", "d")
    assert cloud.dtypes == (np.dtype("f8"),) * 5 + (np.dtype("i8"),)
    assert cloud.intensity_scale == "uint8" and cloud.points.dtype == np.float64
    np.testing.assert_allclose(cloud.points[:, :3], sensor, atol=1e-9)
    np.testing.assert_array_equal(cloud.points[:, 3:], df[["i", "t", "d"]].to_numpy())
    from fogsim.io.lidar_datasets import read_pandaset

    world = read_pandaset(path, trust_pickle=True, poses=None)
    np.testing.assert_array_equal(world.points[:, :3], df[["x", "y", "z"]].to_numpy())
    only64 = read_pandaset(path, trust_pickle=True, sensor_id=0)
    assert set(only64.points[:, 5]) == {0} and len(only64.points) == int((df["d"] == 0).sum())
    one = read_pandaset(path, trust_pickle=True, poses={"position": dict(zip("xyz", POSE_POS)),
                                                        "heading": _quat(POSE_ROT)})
    np.testing.assert_allclose(one.points, cloud.points, atol=1e-9)


def test_pandaset_pickle_needs_opt_in(tmp_path):
    """Without trust_pickle nothing is unpickled: a pickle that would touch a file leaves none."""
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (Path.touch, (marker,))

    path = tmp_path / "lidar" / "00.pkl.gz"
    path.parent.mkdir()
    with gzip.open(path, "wb") as fh:
        pickle.dump(Evil(), fh)
    msg = _one_line_error(read_points, path, path, match="trust_pickle")
    assert "--trust-pickle" in msg and not marker.exists()
    pytest.importorskip("pandas")
    # trusted (here the marker appears: this is what trusting means), but not a DataFrame
    _one_line_error(read_points, path, path, trust_pickle=True, match="DataFrame")


def test_pandaset_hostile(tmp_path):
    pytest.importorskip("pandas")
    path, _, _ = _write_pandaset(tmp_path / "a", drop=("d",))
    _one_line_error(read_points, path, path, trust_pickle=True, match="'d'")
    path, _, _ = _write_pandaset(tmp_path / "b")
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 2])
    _one_line_error(read_points, path, path, trust_pickle=True, match="pickle")
    path.write_bytes(b"not gzip at all")
    _one_line_error(read_points, path, path, trust_pickle=True, match="gzip")
    path, _, _ = _write_pandaset(tmp_path / "c", poses=False)
    _one_line_error(read_points, path, path, trust_pickle=True, match="poses.json")
    path, _, _ = _write_pandaset(tmp_path / "d", name="07.pkl.gz")  # poses.json holds 2 poses
    _one_line_error(read_points, path.parent / "poses.json", path, trust_pickle=True,
                    match="holds 2 poses")
    (path.parent / "poses.json").write_text("{broken")
    _one_line_error(read_points, path.parent / "poses.json", path, trust_pickle=True, frame=1,
                    match="JSON")
    (path.parent / "poses.json").write_text(json.dumps([{"position": {"x": 0}}] * 2))
    _one_line_error(read_points, path.parent / "poses.json", path, trust_pickle=True, frame=1,
                    match="heading")


# -- writers keep every column and dtype -----------------------------------------------------

TYPED = ("f4", "f4", "f8", "u1", "u2", "i4", "i1", "u4", "f8")
TYPED_COLS = ("x", "y", "z", "intensity", "ring", "t_us", "flag", "id", "gps_time")


def _typed_cloud(n=200, seed=3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-50, 50, n), rng.uniform(-50, 50, n), rng.uniform(-2, 2, n),
                     rng.integers(0, 256, n), rng.integers(0, 65536, n),
                     rng.integers(-2**31, 2**31, n), rng.integers(-128, 128, n),
                     rng.integers(0, 2**32, n), 1.6e9 + rng.uniform(0, 1, n)], 1)


def _as_stored(pts, dtypes) -> np.ndarray:
    return np.stack([pts[:, k].astype(dt) for k, dt in enumerate(dtypes)], 1).astype(np.float64)


@pytest.mark.parametrize("name,binary", [("t.pcd", True), ("t.pcd", False), ("t.ply", True),
                                         ("t.ply", False)])
def test_pcd_ply_keep_every_dtype(tmp_path, name, binary):
    pts = _typed_cloud()
    path = write_points(tmp_path / name, pts, columns=TYPED_COLS, dtypes=TYPED, binary=binary)
    back = read_points(path)
    assert back.columns == TYPED_COLS
    assert back.dtypes == tuple(np.dtype(d) for d in TYPED)
    np.testing.assert_array_equal(back.points, _as_stored(pts, TYPED))
    # and again, from what was read: the same bytes
    again = write_points(tmp_path / f"again{Path(name).suffix}", back.points, columns=back.columns,
                         dtypes=back.dtypes, binary=binary)
    assert again.read_bytes().split(b"\n", 3)[3] == path.read_bytes().split(b"\n", 3)[3]


def test_pcd_ply_default_dtype_is_the_arrays(tmp_path):
    pts = _typed_cloud()
    for name in ("d.pcd", "d.ply"):
        back = read_points(write_points(tmp_path / name, pts, columns=TYPED_COLS))
        assert back.dtypes == (np.dtype("f8"),) * len(TYPED)  # float64 stays float64
        np.testing.assert_array_equal(back.points, pts)
        ints = np.rint(pts[:, :4]).astype(np.int16)
        back = read_points(write_points(tmp_path / f"i{name}", ints))
        assert back.dtypes == (np.dtype("i2"),) * 4
        np.testing.assert_array_equal(back.points, ints)
    head = (tmp_path / "d.pcd").read_bytes().split(b"DATA")[0].decode()
    assert "SIZE 8 8 8 8" in head and "TYPE F F F F" in head


def test_64bit_integers_and_half_floats(tmp_path):
    rng = np.random.default_rng(4)
    pts = np.hstack([rng.uniform(-9, 9, (20, 4)), rng.integers(0, 2**52, (20, 1))])
    dts = ("f2", "f4", "f4", "f4", "i8")
    pcd = read_points(write_points(tmp_path / "w.pcd", pts, dtypes=dts))
    assert pcd.dtypes == (np.dtype("f4"),) * 4 + (np.dtype("i8"),)  # no half type in PCD
    np.testing.assert_array_equal(pcd.points[:, 4], pts[:, 4])
    np.testing.assert_array_equal(pcd.points[:, 0], pts[:, 0].astype(np.float16))
    _one_line_error(write_points, tmp_path / "w.ply", tmp_path / "w.ply", pts, dtypes=dts,
                    match="64-bit")
    assert not (tmp_path / "w.ply").exists()
    small = pts.copy()
    small[:, 4] = np.arange(20)
    ply = read_points(write_points(tmp_path / "s.ply", small, dtypes=dts))
    assert ply.dtypes[4] == np.dtype("i4")  # PLY int: every value fits
    np.testing.assert_array_equal(ply.points[:, 4], np.arange(20))


def test_npy_keeps_dtype(tmp_path):
    rng = np.random.default_rng(5)
    for dt in (np.int16, np.float64, np.float16, np.uint8):
        arr = (rng.uniform(0, 200, (30, 5))).astype(dt)
        path = write_points(tmp_path / f"{np.dtype(dt).name}.npy", arr)
        assert np.load(path).dtype == dt
        cloud = read_points(path)
        assert cloud.dtypes == (np.dtype(dt),) * 5
        again = write_points(tmp_path / f"again_{np.dtype(dt).name}.npy", cloud.points,
                             dtypes=cloud.dtypes)
        np.testing.assert_array_equal(np.load(again), arr)
        assert np.load(again).dtype == dt
    mixed = write_points(tmp_path / "mixed.npy", _typed_cloud(), dtypes=TYPED)
    assert np.load(mixed).dtype == np.float64  # the dtype that holds every column exactly
    f32 = write_points(tmp_path / "f32.npy", _typed_cloud()[:, :5], dtypes=("f4",) * 4 + ("u2",))
    assert np.load(f32).dtype == np.float32


def test_kitti_and_nuscenes_stay_float32(tmp_path):
    for name, ncol in (("k.bin", 4), ("n.pcd.bin", 5)):
        pts = _typed_cloud()[:, :ncol]
        path = write_points(tmp_path / name, pts, dtypes=("f8",) * ncol)
        assert path.stat().st_size == pts.shape[0] * ncol * 4
        back = read_points(path)
        assert back.points.dtype == np.float32 and back.dtypes == (np.dtype("f4"),) * ncol


def test_writer_refuses_values_its_dtypes_cannot_hold(tmp_path):
    pts = _typed_cloud(10)
    bad = pts.copy()
    bad[0, 3] = 300.0
    _one_line_error(write_points, tmp_path / "a.pcd", tmp_path / "a.pcd", bad, columns=TYPED_COLS,
                    dtypes=TYPED, match="'intensity'")
    bad = pts.copy()
    bad[2, 4] = np.nan
    _one_line_error(write_points, tmp_path / "b.ply", tmp_path / "b.ply", bad, columns=TYPED_COLS,
                    dtypes=TYPED, match="non-finite")
    _one_line_error(write_points, tmp_path / "c.pcd", tmp_path / "c.pcd", pts, dtypes=("f4",) * 3,
                    match="one dtype per column")
    _one_line_error(write_points, tmp_path / "d.pcd", tmp_path / "d.pcd", pts,
                    dtypes=("U4",) * 9, match="integer or float")
    _one_line_error(write_points, tmp_path / "e.parquet", tmp_path / "e.parquet", pts,
                    match="read-only")
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    assert set(WRITE_FORMATS) < set(FORMATS)


# -- read -> fog -> write --------------------------------------------------------------------

def test_end_to_end_fog_keeps_columns_and_dtypes(tmp_path):
    from fogsim.lidar import fog_points
    from fogsim.physics import Fog

    path, _ = _write_av2(tmp_path)
    cloud = read_points(path)
    res = fog_points(cloud.points, Fog.from_mor(50), "vlp32c", intensity_scale=cloud.intensity_scale,
                     sensor_origin_m=cloud.sensor_origin_m, rng=np.random.default_rng(0))
    assert res.points.dtype == cloud.points.dtype and (res.labels > 0).any()
    out = write_points(tmp_path / "foggy.feather", res.points, columns=cloud.columns,
                       dtypes=cloud.dtypes)
    back = read_points(out)
    assert back.columns == cloud.columns and back.dtypes == cloud.dtypes
    np.testing.assert_array_equal(back.points[:, 4:], res.points[:, 4:])  # laser, offset kept
    np.testing.assert_array_equal(back.points[:, 3], np.rint(res.points[:, 3]))  # uint8 intensity
    # Waymo (float32 + int8/uint8 columns) through PLY, PandaSet (float64 + int64) through PCD
    lidar, _ = _write_waymo(tmp_path / "w")
    w = read_points(lidar)
    wres = fog_points(w.points, Fog.from_mor(50), "hdl64", intensity_scale=w.intensity_scale)
    wout = read_points(write_points(tmp_path / "w.ply", wres.points, columns=w.columns,
                                    dtypes=w.dtypes))
    assert wout.columns == w.columns and wout.dtypes == w.dtypes
    np.testing.assert_array_equal(wout.points, wres.points.astype(np.float64))
    p_path, _, _ = _write_pandaset(tmp_path / "p")
    p = read_points(p_path, trust_pickle=True)
    pres = fog_points(p.points, Fog.from_mor(50), "pandar64", intensity_scale=p.intensity_scale)
    pout = read_points(write_points(tmp_path / "p.pcd", pres.points, columns=p.columns,
                                    dtypes=p.dtypes))
    assert pout.columns == p.columns and pout.dtypes == p.dtypes
    np.testing.assert_array_equal(pout.points[:, 5], pres.points[:, 5])


# -- CLI -------------------------------------------------------------------------------------

def _run(argv, capsys):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_dataset_formats(tmp_path, capsys):
    feather = pytest.importorskip("pyarrow.feather")
    path, _ = _write_av2(tmp_path / "av2")
    out = tmp_path / "foggy.feather"
    rc, _, err = _run(["lidar", path, "--mor", "50", "--sensor", "vlp32c", "-o", out], capsys)
    assert rc == 0, err
    assert feather.read_table(str(out)).schema.equals(feather.read_table(str(path)).schema,
                                                      check_metadata=False)
    lidar, _ = _write_waymo(tmp_path / "w", stamps=(10, 20))
    rc, _, err = _run(["lidar", lidar, "--mor", "50", "-o", tmp_path / "w.pcd"], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--frame" in err
    assert not (tmp_path / "w.pcd").exists()
    rc, _, err = _run(["lidar", lidar, "--frame", "1", "--mor", "50", "-o", tmp_path / "w.pcd"],
                      capsys)
    assert rc == 0, err
    assert read_points(tmp_path / "w.pcd").dtypes[5:] == (np.dtype("i1"), np.dtype("i1"),
                                                          np.dtype("u1"))
    rc, _, err = _run(["lidar", lidar, "--frame-timestamp", "20", "--mor", "50", "-o",
                       tmp_path / "w2.pcd"], capsys)
    assert rc == 0, err
    rc, _, err = _run(["lidar", lidar, "--frame", "0", "--mor", "50", "-o", tmp_path / "o.parquet"],
                      capsys)
    assert rc == 2 and "read-only" in err and not (tmp_path / "o.parquet").exists()


def test_cli_pandaset_needs_trust_pickle(tmp_path, capsys):
    pytest.importorskip("pandas")
    path, _, _ = _write_pandaset(tmp_path)
    out = tmp_path / "foggy.ply"
    rc, _, err = _run(["lidar", path, "--mor", "50", "--sensor", "pandar64", "-o", out], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "--trust-pickle" in err and str(path) in err and not out.exists()
    rc, _, err = _run(["lidar", path, "--trust-pickle", "--mor", "50", "--sensor", "pandar64",
                       "-o", out], capsys)
    assert rc == 0, err
    back = read_points(out)
    assert back.columns == ("x", "y", "z", "intensity", "t", "d")
    assert back.dtypes == (np.dtype("f8"),) * 5 + (np.dtype("i4"),)  # PLY int: every value fits


def test_cli_help_lists_the_formats(capsys):
    rc, out, _ = _run(["lidar", "--help"], capsys)
    assert rc == 0
    for word in ("--trust-pickle", "--frame", "--frame-timestamp", "waymo", "argoverse2",
                 "pandaset", "once"):
        assert word in out


# -- missing dependencies --------------------------------------------------------------------

def test_missing_pyarrow_and_pandas_name_the_extra(tmp_path, monkeypatch):
    for mod in ("pyarrow", "pyarrow.parquet", "pyarrow.feather", "pandas"):
        monkeypatch.setitem(sys.modules, mod, None)
    for name in ("s.feather", "s.parquet"):
        (tmp_path / name).write_bytes(b"x")
        with pytest.raises(FogsimDependencyError, match=r"fogsim\[datasets\]"):
            read_points(tmp_path / name)
    (tmp_path / "00.pkl.gz").write_bytes(b"x")
    with pytest.raises(FogsimDependencyError, match=r"fogsim\[datasets\]"):
        read_points(tmp_path / "00.pkl.gz", trust_pickle=True)
    with pytest.raises(FogsimDependencyError, match=r"fogsim\[datasets\]"):
        write_points(tmp_path / "o.feather", np.zeros((2, 6)))
