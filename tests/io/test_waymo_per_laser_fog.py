"""Several Waymo lasers in one cloud: each laser's points fogged from its own position.

``read_waymo_v2`` gives each laser's extrinsic translation (``WaymoPointCloud.laser_origins_m``)
and ``fog_per_laser`` groups the points by ``laser_name``, fogs each group from its laser and puts
the rows back in their order. The frames are the synthetic ones of
``tests/io/test_lidar_dataset_readers.py`` (lasers 1 TOP and 3 SIDE_LEFT at different places).
"""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.io.pointcloud import PointCloud, read_points
from fogsim.lidar import fog_points
from fogsim.physics.fog import Fog
from tests.io.test_lidar_dataset_readers import LASERS, _write_waymo


def _cloud(tmp_path):
    lidar, _truth = _write_waymo(tmp_path)
    return read_points(lidar)


def test_reader_gives_each_lasers_position(tmp_path):
    from fogsim.io.lidar_datasets import WaymoPointCloud, read_waymo_v2

    cloud = _cloud(tmp_path)
    assert isinstance(cloud, WaymoPointCloud) and cloud.sensor_origin_m is None
    assert cloud.laser_origins_m == {k: tuple(float(v) for v in LASERS[k][1]) for k in LASERS}
    lidar = tmp_path / "lidar" / next(p.name for p in (tmp_path / "lidar").iterdir())
    top = read_waymo_v2(lidar, lasers="TOP")
    assert top.sensor_origin_m == top.laser_origins_m[1] == tuple(float(v) for v in LASERS[1][1])


@pytest.mark.parametrize("lost", ["drop", "keep"])
def test_each_laser_fogged_from_its_own_position(tmp_path, lost):
    from fogsim.io.lidar_datasets import fog_per_laser

    cloud = _cloud(tmp_path)
    fog = Fog.from_mor(25)
    res = fog_per_laser(cloud, fog, sensor="hdl64", intensity_scale="waymo_tanh", lost=lost,
                        rng=np.random.default_rng(4))
    lid = cloud.points[:, cloud.columns.index("laser_name")]
    for laser, origin in cloud.laser_origins_m.items():
        idx = np.flatnonzero(lid == laser)
        own = fog_points(cloud.points[idx], fog, sensor="hdl64", intensity_scale="waymo_tanh",
                         lost=lost, rng=np.random.default_rng(4), sensor_origin_m=origin)
        np.testing.assert_array_equal(res.labels[idx], own.labels)
        rows = np.isin(res.rows_source, idx)
        np.testing.assert_array_equal(res.points[rows], own.points)  # the same rows, the same noise
        fogret = res.points[rows][res.labels_out[rows] == 2]
        assert len(fogret) > 3
        d = np.linalg.norm(fogret[:, :3].astype(np.float64) - np.asarray(origin), axis=1)
        assert np.ptp(d) < 0.2  # at the soft-return peak around this laser (noise: cm)
    assert np.all(np.diff(res.rows_source) > 0)  # the input's row order
    np.testing.assert_array_equal(res.labels_out, res.labels[res.rows_source])
    assert res.info["sensor_origin_m"] is None
    assert set(res.info["laser_origins_m"]) == {"TOP", "SIDE_LEFT"}
    assert res.counts()["fog return"] == int(np.sum(res.labels == 2))


def test_grouping_changes_no_noise(tmp_path):
    """All lasers at one position: the per-laser fog is the one-call fog, bit for bit, and the
    caller's generator moves on as after one call."""
    from fogsim.io.lidar_datasets import WaymoPointCloud, fog_per_laser

    base = _cloud(tmp_path)
    o = (1.2, -0.3, 1.9)
    cloud = WaymoPointCloud(base.points, base.columns, base.intensity_scale, base.dtypes, None,
                            {k: o for k in base.laser_origins_m})
    for mode in ("physical", "waveform"):
        g1, g2 = np.random.default_rng(11), np.random.default_rng(11)
        res = fog_per_laser(cloud, Fog.from_mor(30), sensor="hdl64", intensity_scale="waymo_tanh",
                            mode=mode, rng=g1)
        one = fog_points(cloud.points, Fog.from_mor(30), sensor="hdl64",
                         intensity_scale="waymo_tanh", mode=mode, rng=g2, sensor_origin_m=o)
        np.testing.assert_array_equal(res.points, one.points)
        np.testing.assert_array_equal(res.labels, one.labels)
        assert g1.integers(1 << 62) == g2.integers(1 << 62)


def test_one_origin_or_a_plain_cloud_is_one_call(tmp_path):
    from fogsim.io.lidar_datasets import fog_per_laser

    cloud = _cloud(tmp_path)
    given = fog_per_laser(cloud, Fog.from_mor(30), intensity_scale="waymo_tanh", rng=1,
                          sensor_origin_m=(0.0, 0.0, 0.0))
    one = fog_points(cloud.points, Fog.from_mor(30), intensity_scale="waymo_tanh", rng=1)
    np.testing.assert_array_equal(given.points, one.points)
    plain = PointCloud(cloud.points[:, :4].copy(), ("x", "y", "z", "intensity"), "waymo_tanh")
    np.testing.assert_array_equal(
        fog_per_laser(plain, Fog.from_mor(30), intensity_scale="waymo_tanh", rng=1).points,
        fog_points(plain.points, Fog.from_mor(30), intensity_scale="waymo_tanh", rng=1).points)


def test_reference_mode_without_rng_is_one_reference_stream(tmp_path):
    from fogsim.io.lidar_datasets import fog_per_laser

    cloud = _cloud(tmp_path)
    fog = Fog.from_mor(25)
    kw = dict(sensor="hdl64", intensity_scale="waymo_tanh", mode="reference")
    a = fog_per_laser(cloud, fog, rng=None, **kw)
    b = fog_per_laser(cloud, fog, rng=np.random.default_rng(42), **kw)
    np.testing.assert_array_equal(a.points, b.points)  # what --seed 42 gives, not a restart per laser


def test_merged_info_covers_every_laser_in_height_fog(tmp_path):
    from fogsim.io.lidar_datasets import fog_per_laser
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    cloud = _cloud(tmp_path)
    fog = ExponentialHeightFog(Fog.from_mor(50), 5.0)
    res = fog_per_laser(cloud, fog, sensor="hdl64", intensity_scale="waymo_tanh", rng=np.random.default_rng(1))
    per = res.info["per_laser"]
    assert set(per) == {"TOP", "SIDE_LEFT"}
    tau = [p["optical_depth_max"] for p in per.values()]
    assert res.info["optical_depth_max"] == max(tau)
    lo = [p["alpha_near_sensor_per_m"][0] for p in per.values()]
    hi = [p["alpha_near_sensor_per_m"][1] for p in per.values()]
    assert res.info["alpha_near_sensor_per_m"] == [min(lo), max(hi)]
    # each laser sits at its own height in the fog: their near-sensor extinctions differ
    origins = cloud.laser_origins_m
    if origins[1][2] != origins[3][2]:
        assert per["TOP"]["alpha_near_sensor_per_m"] != per["SIDE_LEFT"]["alpha_near_sensor_per_m"]
