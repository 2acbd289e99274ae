"""fogsim lidar --rerun: a Rerun recording written with rerun's API, read back with its reader."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.view.rerun_export import range_image


def _cloud(tmp_path):
    from fogsim.io.pointcloud import write_points

    rng = np.random.default_rng(3)
    n = 3000
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.radians(rng.uniform(-24.0, 2.0, n))
    r = rng.uniform(3.0, 60.0, n)
    pts = np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el),
                           rng.uniform(0, 1, n)]).astype(np.float32)
    write_points(tmp_path / "scan.bin", pts)
    return pts


def test_range_image_bins_by_elevation_and_azimuth():
    pts = np.array([[10.0, 0.0, 0.0], [20.0, 0.0, 0.0], [0.0, 5.0, 0.0], [3.0, 0.0, -30.0]])
    img = range_image(pts, (-10.0, 10.0), 21, width=8)
    assert img.shape == (21, 8) and img.dtype == np.float32
    assert img[10, 4] == 10.0  # the nearer of two points in one cell; az 0 -> column W/2
    assert img[10, 6] == 5.0   # az +90 deg -> column 3W/4
    assert np.count_nonzero(img) == 2  # the steep point is outside the field of view


def test_lidar_rerun_export_reads_back(tmp_path, capsys):
    rr = pytest.importorskip("rerun")
    pytest.importorskip("rerun.chunk")
    from rerun.chunk import RrdReader

    from fogsim.cli.main import main
    from fogsim.io.images import write_image

    pts = _cloud(tmp_path)
    write_image(tmp_path / "cam.png", np.full((20, 30, 3), 90, np.uint8))
    rc = main(["lidar", str(tmp_path / "scan.bin"), "--mor", "30", "-o", str(tmp_path / "f.bin"),
               "--labels", str(tmp_path / "l.npy"), "--rerun", str(tmp_path / "out.rrd"),
               "--rerun-camera", str(tmp_path / "cam.png")])
    assert rc == 0, capsys.readouterr().err
    labels = np.load(tmp_path / "l.npy")
    reader = RrdReader(tmp_path / "out.rrd")
    (store,) = reader.recordings()
    assert store.application_id == "fogsim"
    chunks = {str(c.entity_path): c for c in reader.stream().to_chunks()}
    assert {"/world/lidar/clear", "/world/lidar/foggy", "/lidar/range_clear", "/lidar/range_foggy",
            "/camera/image", "/info"} <= set(chunks)

    def column(entity, name):
        batch = chunks[entity].to_record_batch()
        return batch.column(batch.schema.names.index(name)).to_pylist()[0]

    clear = np.array(column("/world/lidar/clear", "Points3D:positions"), np.float32)
    np.testing.assert_allclose(clear, pts[:, :3])
    foggy_ids = np.array(column("/world/lidar/foggy", "Points3D:class_ids"))
    np.testing.assert_array_equal(foggy_ids, labels)  # the --labels of the same call
    assert (foggy_ids == 2).any()  # fog returns at MOR 30 m
    assert rr.__version__


def test_rerun_option_errors(tmp_path, capsys):
    from fogsim.cli.main import main

    _cloud(tmp_path)
    assert main(["lidar", str(tmp_path / "scan.bin"), "--mor", "30", "-o", str(tmp_path / "f.bin"),
                 "--rerun", str(tmp_path / "out.txt")]) == 2
    assert "--rerun" in capsys.readouterr().err and not (tmp_path / "f.bin").exists()
    assert main(["lidar", str(tmp_path / "scan.bin"), "--mor", "30", "-o", str(tmp_path / "f.bin"),
                 "--rerun-camera", str(tmp_path / "x.png")]) == 2
    assert "only with --rerun" in capsys.readouterr().err
