"""``fogsim lidar`` / ``fogsim lidar-power`` end to end on small synthetic files."""

from __future__ import annotations

import numpy as np

from fogsim.cli.main import main
from fogsim.io.pointcloud import read_points, write_points

from .helpers import synthetic_cloud


def test_lidar_cli(tmp_path, capsys):
    src = write_points(tmp_path / "in.bin", synthetic_cloud(3000, columns=4))
    out = tmp_path / "out.bin"
    rc = main(["lidar", str(src), "--mor", "50", "--sensor", "hdl64", "--seed", "1", "-o",
               str(out), "--labels", str(tmp_path / "l.npy"), "--plot", str(tmp_path / "p.png")])
    assert rc == 0
    pts = read_points(out).points
    labels = np.load(tmp_path / "l.npy")
    assert labels.shape == (pts.shape[0],) and (labels == 2).any()
    assert (tmp_path / "p.png").stat().st_size > 10000
    rc = main(["lidar", str(src), "--mor", "50", "--mode", "reference", "-o",
               str(tmp_path / "ref.pcd")])
    assert rc == 0 and read_points(tmp_path / "ref.pcd").points.shape == (3000, 4)


def test_lidar_power_and_errors(tmp_path, capsys):
    assert main(["lidar-power", "--mor", "50", "--sensor", "hdl64", "--plot",
                 str(tmp_path / "pw.png")]) == 0
    assert (tmp_path / "pw.png").is_file()
    src = write_points(tmp_path / "in.bin", synthetic_cloud(10, columns=4))
    assert main(["lidar", str(src), "--mor", "50", "--sensor", "hdl99", "-o",
                 str(tmp_path / "o.bin")]) == 2
    assert "sensor" in capsys.readouterr().err
    assert main(["lidar", str(tmp_path / "nope.bin"), "--mor", "50", "-o",
                 str(tmp_path / "o.bin")]) == 2
