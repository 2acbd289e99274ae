"""``fogsim lidar <waymo>.parquet`` with several lasers (the default, all of them): every laser's
points are fogged from that laser's own position, not from the vehicle origin."""

from __future__ import annotations

import json

import numpy as np

from fogsim.cli.main import main
from fogsim.io.pointcloud import read_points
from fogsim.lidar import fog_points
from fogsim.physics.fog import Fog
from tests.io.test_lidar_dataset_readers import LASERS, _write_waymo


def test_every_laser_is_fogged_from_its_own_position(tmp_path, capsys):
    lidar, _truth = _write_waymo(tmp_path)
    out, labels = tmp_path / "o.pcd", tmp_path / "l.npy"
    assert main(["lidar", str(lidar), "--mor", "25", "-o", str(out), "--labels", str(labels),
                 "--json"]) == 0
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    fogged, lab, cloud = read_points(out), np.load(labels), read_points(lidar)
    lid = fogged.points[:, fogged.columns.index("laser_name")]
    for laser, (_rot, origin, _v, _mm) in LASERS.items():
        rows = (lid == laser) & (lab == 2)
        assert rows.sum() > 3
        d = np.linalg.norm(fogged.points[rows, :3] - np.asarray(origin), axis=1)
        assert np.ptp(d) < 0.2 and float(np.median(d)) < 2.5, (laser, d)
        # the same as fogging that laser alone from its extrinsic translation (seed 0)
        src = cloud.points[cloud.points[:, 6] == laser]
        alone = fog_points(src, Fog.from_mor(25), intensity_scale="waymo_tanh",
                           rng=np.random.default_rng(0), sensor_origin_m=origin)
        np.testing.assert_allclose(fogged.points[lid == laser], alone.points, rtol=0, atol=1e-5)
    assert rec["sensor_origin_m"] is None
    assert rec["model"]["laser_origins_m"] == {"TOP": list(LASERS[1][1]),
                                               "SIDE_LEFT": list(LASERS[3][1])}
    assert sum(rec["counts"].values()) == cloud.points.shape[0]


def test_sensor_origin_option_still_sets_one_position(tmp_path, capsys):
    lidar, _truth = _write_waymo(tmp_path)
    out, labels = tmp_path / "o.pcd", tmp_path / "l.npy"
    assert main(["lidar", str(lidar), "--mor", "25", "--sensor-origin=1,1,1", "-o", str(out),
                 "--labels", str(labels)]) == 0
    fogged, lab = read_points(out), np.load(labels)
    d = np.linalg.norm(fogged.points[lab == 2, :3] - 1.0, axis=1)
    assert np.ptp(d) < 0.2
