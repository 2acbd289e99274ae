"""``fogsim lidar`` / ``lidar-power`` on hostile arguments and files.

Every refusal: exit code 2, exactly one line on stderr naming the file or parameter, and no output
(the folder listing is unchanged: no output file, no leftover temporary).
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.io.pointcloud import read_points, write_points
from fogsim.lidar import fog_points
from fogsim.physics import Fog


def _cloud(n=400, seed=0):
    rng = np.random.default_rng(seed)
    az = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(2.0, 80.0, n)
    return np.stack([r * np.cos(az), r * np.sin(az), rng.uniform(-2, 1, n),
                     rng.uniform(0, 0.99, n)], 1).astype(np.float32)


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def run(argv, capsys):
    """rc, stdout, stderr of ``fogsim ARGV`` (argparse errors included)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def refused(argv, capsys, folder, *names):
    """Assert exit 2, one stderr line naming each of ``names``, and nothing new in ``folder``."""
    before = _listing(folder)
    rc, _out, err = run(argv, capsys)
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    for n in names:
        assert str(n) in lines[0], (n, lines[0])
    assert _listing(folder) == before
    assert not [p for p in folder.rglob("*") if ".tmp" in p.name]
    return lines[0]


@pytest.fixture()
def cloud(tmp_path):
    return write_points(tmp_path / "a.bin", _cloud())


M = ["--mor", "50"]


# -- outputs onto inputs / onto each other ---------------------------------------------------

def test_output_onto_input(tmp_path, capsys, cloud, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "link.bin").symlink_to("a.bin")
    os.link(cloud, tmp_path / "hard.bin")
    for o in ("a.bin", "./a.bin", str(cloud), "link.bin", "hard.bin", "sub/../a.bin"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        line = refused(["lidar", "a.bin", *M, "-o", o], capsys, tmp_path, f"-o {Path(o)}")
        assert "input" in line
    src = tmp_path / "linkin.bin"
    src.symlink_to("a.bin")  # the input through a symlink, the output the real file
    refused(["lidar", src, *M, "-o", cloud], capsys, tmp_path, "-o")


def test_labels_onto_output_or_input(tmp_path, capsys, cloud):
    out = tmp_path / "o.npy"
    refused(["lidar", cloud, *M, "-o", out, "--labels", out], capsys, tmp_path, "--labels")
    npy = write_points(tmp_path / "in.npy", _cloud())
    refused(["lidar", npy, *M, "-o", out, "--labels", npy], capsys, tmp_path, "--labels", "input")


def test_plot_onto_input_output_or_labels(tmp_path, capsys, cloud):
    (tmp_path / "in.png").symlink_to("a.bin")
    refused(["lidar", cloud, *M, "-o", tmp_path / "o.bin", "--plot", tmp_path / "in.png"],
            capsys, tmp_path, "--plot", "input")
    (tmp_path / "out.png").symlink_to("o.bin")  # dangling: -o creates it
    refused(["lidar", cloud, *M, "-o", tmp_path / "o.bin", "--plot", tmp_path / "out.png"],
            capsys, tmp_path, "--plot")
    (tmp_path / "lab.png").symlink_to("l.npy")
    refused(["lidar", cloud, *M, "-o", tmp_path / "o.bin", "--labels", tmp_path / "l.npy",
             "--plot", tmp_path / "lab.png"], capsys, tmp_path, "--plot")


# -- output names validated before any work --------------------------------------------------

@pytest.mark.parametrize("extra,names", [
    (["-o", "o.txt"], ["-o", "o.txt", "--out-format"]),
    (["-o", "o"], ["-o", "no extension"]),
    (["-o", "."], ["-o"]),
    (["-o", "o.bin", "--labels", "l.txt"], ["--labels", ".npy"]),
    (["-o", "o.bin", "--labels", "l"], ["--labels"]),
    (["-o", "o.bin", "--plot", "p.xyz"], ["--plot", "p.xyz", ".png"]),
    (["-o", "o.bin", "--plot", "p"], ["--plot", "no extension"]),
    (["-o", "o.bin", "--out-format", "xyz"], ["--out-format"]),
    (["-o", "o.bin", "--format", "xyz"], ["--format"]),
    (["-o", "nofolder.bin/o.bin"], ["-o", "is a file"]),
])
def test_bad_output_names(tmp_path, capsys, cloud, monkeypatch, extra, names):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "nofolder.bin").write_bytes(b"")
    refused(["lidar", "a.bin", *M, *extra], capsys, tmp_path, *names)


def test_output_is_a_folder(tmp_path, capsys, cloud):
    (tmp_path / "d.bin").mkdir()
    refused(["lidar", cloud, *M, "-o", tmp_path / "d.bin"], capsys, tmp_path, "-o", "folder")
    (tmp_path / "p.png").mkdir()
    refused(["lidar", cloud, *M, "-o", tmp_path / "o.bin", "--plot", tmp_path / "p.png"],
            capsys, tmp_path, "--plot", "folder")


def test_output_checked_before_reading_a_bad_input(tmp_path, capsys):
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex -5\nend_header\n")
    refused(["lidar", tmp_path / "bad.ply", *M, "-o", tmp_path / "o.txt"], capsys, tmp_path,
            "-o")
    refused(["lidar", tmp_path / "bad.ply", *M, "-o", tmp_path / "o.bin"], capsys, tmp_path,
            "bad.ply", "vertex count")


# -- numbers refused at parse time -----------------------------------------------------------

@pytest.mark.parametrize("extra,name", [
    (["--seed", "-1", *M], "--seed"), (["--seed", "x", *M], "--seed"),
    (["--mor", "0"], "--mor"), (["--mor", "-50"], "--mor"), (["--mor", "nan"], "--mor"),
    (["--mor", "inf"], "--mor"), (["--mor", "fifty"], "--mor"),
    (["--alpha", "0"], "--alpha"), (["--alpha", "inf"], "--alpha"), (["--alpha", "-1"], "--alpha"),
    (["--mor", "50", "--beta", "0.01"], "--beta"), ([], "--mor"),
    ([*M, "--sensor-origin", "1,2"], "--sensor-origin"),
    ([*M, "--sensor-origin", "1,2,nan"], "--sensor-origin"),
    ([*M, "--sensor-origin", "a,b,c"], "--sensor-origin"),
    ([*M, "--sensor", "hdl99"], "--sensor hdl99"),
])
def test_bad_numbers(tmp_path, capsys, cloud, extra, name):
    refused(["lidar", cloud, *extra, "-o", tmp_path / "o.bin"], capsys, tmp_path, name)


@pytest.mark.parametrize("extra,names", [
    (["--mor", "-1", "--plot", "p.png"], ["--mor"]),
    (["--alpha", "inf", "--plot", "p.png"], ["--alpha"]),
    (["--mor", "50", "--plot", "p.xyz"], ["--plot", "p.xyz"]),
    (["--mor", "50", "--plot", "p"], ["--plot"]),
    (["--mor", "50", "--plot", "d.png"], ["--plot", "folder"]),
    (["--mor", "50", "--plot", "f.png/p.png"], ["--plot", "is a file"]),
    (["--plot", "p.png"], ["--mor"]),
    (["--mor", "50", "--sensor", "nope", "--plot", "p.png"], ["--sensor nope"]),
])
def test_lidar_power_refusals(tmp_path, capsys, monkeypatch, extra, names):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.png").mkdir()
    (tmp_path / "f.png").write_bytes(b"")
    refused(["lidar-power", *extra], capsys, tmp_path, *names)


# -- a failure late in the call leaves no output at all --------------------------------------

@pytest.mark.parametrize("exc,rc", [(FogsimInputError("--plot p.png: cannot draw"), 2),
                                    (RuntimeError("plot backend exploded"), 1)])
def test_late_failure_leaves_no_outputs(tmp_path, capsys, cloud, monkeypatch, exc, rc):
    import fogsim.lidar.plots as plots

    def boom(*a, **k):
        raise exc

    monkeypatch.setattr(plots, "plot_fog_result", boom)
    before = _listing(tmp_path)
    got, _out, err = run(["lidar", cloud, *M, "-o", tmp_path / "o.pcd", "--labels",
                          tmp_path / "l.npy", "--plot", tmp_path / "p.png"], capsys)
    assert got == rc and len(err.strip().splitlines()) == 1, err
    assert _listing(tmp_path) == before  # neither o.pcd nor l.npy, no temporaries


def test_plot_written_into_new_folder_then_failure_removes_folder(tmp_path, capsys, cloud,
                                                                  monkeypatch):
    import fogsim.lidar.plots as plots

    monkeypatch.setattr(plots, "plot_fog_result",
                        lambda *a, **k: (_ for _ in ()).throw(FogsimInputError("--plot: no")))
    refused(["lidar", cloud, *M, "-o", tmp_path / "new" / "deep" / "o.bin", "--plot",
             tmp_path / "p.png"], capsys, tmp_path, "--plot")


# -- hostile input files through the CLI -----------------------------------------------------

def test_hostile_files(tmp_path, capsys):
    good = write_points(tmp_path / "g.ply", _cloud(), binary=True).read_bytes()
    (tmp_path / "cut.ply").write_bytes(good[:-5])
    refused(["lidar", tmp_path / "cut.ply", *M, "-o", tmp_path / "o.bin"], capsys, tmp_path,
            "cut.ply", "truncated")
    (tmp_path / "u.pcd").write_bytes(b"FIELDS x y z \xc3\xa9\nDATA ascii\n")
    refused(["lidar", tmp_path / "u.pcd", *M, "-o", tmp_path / "o.bin"], capsys, tmp_path,
            "u.pcd", "ASCII")
    np.save(tmp_path / "c.npy", np.ones((4, 4), np.complex64))
    refused(["lidar", tmp_path / "c.npy", *M, "-o", tmp_path / "o.bin"], capsys, tmp_path,
            "c.npy", "complex64")
    refused(["lidar", tmp_path / "missing.bin", *M, "-o", tmp_path / "o.bin"], capsys, tmp_path,
            "missing.bin")


@pytest.mark.parametrize("name,column", [("k.bin", 3), ("n.pcd.bin", 4), ("k2.bin", 0)])
def test_nonfinite_values_in_declared_scale_formats(tmp_path, capsys, name, column):
    pc = np.hstack([_cloud(), np.full((400, 1), 7, np.float32)]) if "pcd" in name else _cloud()
    if "pcd" in name:
        pc[:, 3] = np.round(pc[:, 3] * 255)
    pc[[3, 5, 8], column] = np.nan
    src = tmp_path / name
    pc.astype("<f4").tofile(src)
    line = refused(["lidar", src, *M, "-o", tmp_path / "o.bin"], capsys, tmp_path,
                   name, f"column {column}", "NaN/inf")
    assert ": 3" in line


@pytest.mark.parametrize("dtype", ["<f2", ">f4", ">f8", "<i2"])
def test_odd_npy_dtypes_are_fogged(tmp_path, capsys, dtype):
    pc = _cloud().astype(np.float64)
    pc[:, 3] = np.round(pc[:, 3] * 255)
    np.save(tmp_path / "in.npy", np.asfortranarray(pc.astype(dtype)))
    rc, _out, err = run(["lidar", tmp_path / "in.npy", *M, "--intensity-scale", "uint8", "-o",
                         tmp_path / "o.npy"], capsys)
    assert rc == 0, err
    assert np.load(tmp_path / "o.npy").shape[1] == 4


# -- georeferenced LAS -----------------------------------------------------------------------

UTM = (512_345.25, 4_181_234.5, 48.0)


def _utm_las(path):
    laspy = pytest.importorskip("laspy")
    pc = _cloud(600, seed=4).astype(np.float64)
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.array([512_000.0, 4_181_000.0, 0.0])
    las = laspy.LasData(header)
    las.x, las.y, las.z = pc[:, 0] + UTM[0], pc[:, 1] + UTM[1], pc[:, 2] + UTM[2]
    las.intensity = np.rint(pc[:, 3] * 65535).astype(np.uint16)
    las.write(str(path))
    return path


def test_georeferenced_las_refused_without_sensor_origin(tmp_path, capsys):
    src = _utm_las(tmp_path / "survey.las")
    line = refused(["lidar", src, *M, "-o", tmp_path / "o.las", "--labels", tmp_path / "l.npy"],
                   capsys, tmp_path, "survey.las", "--sensor-origin", "1000 m")
    assert "georeferenced" in line.lower()


def test_georeferenced_las_with_sensor_origin_matches_shifted_cloud(tmp_path, capsys):
    src = _utm_las(tmp_path / "survey.las")
    origin = ",".join(str(v) for v in UTM)
    rc, _out, err = run(["lidar", src, *M, f"--sensor-origin={origin}", "-o", tmp_path / "o.npy",
                         "--labels", tmp_path / "l.npy", "--plot", tmp_path / "p.png"], capsys)
    assert rc == 0, err
    cloud = read_points(src)
    shifted = cloud.points.copy()
    shifted[:, :3] -= UTM
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        want = fog_points(shifted, Fog.from_mor(50.0), intensity_scale="uint16", rng=np.random.default_rng(0))
    expect = want.points.copy()
    expect[:, :3] += UTM
    np.testing.assert_array_equal(np.load(tmp_path / "o.npy"), expect)
    np.testing.assert_array_equal(np.load(tmp_path / "l.npy"), want.labels_out)
    assert (want.labels == 2).any() and (tmp_path / "p.png").stat().st_size > 1000
    # and as LAS, back in the original UTM frame (millimetre scale)
    rc, _out, err = run(["lidar", src, *M, f"--sensor-origin={origin}", "-o",
                         tmp_path / "o.las"], capsys)
    assert rc == 0, err
    back = read_points(tmp_path / "o.las").points
    np.testing.assert_allclose(back[:, :3], expect[:, :3], atol=1.5e-3, rtol=0)


def test_lidar_takes_the_shared_fog_vocabulary(tmp_path, capsys, cloud):
    """--mor/--beta/--preset/--contrast/--angstrom as every command; --alpha still works (warned)."""
    outs = {}
    for name, fog_args in (("beta", ["--beta", "0.02"]), ("alpha", ["--alpha", "0.02"]),
                           ("vis", ["--mor", str(math.log(50) / 0.02), "--contrast", "0.02"])):
        out = tmp_path / f"{name}.bin"
        rc, _o, err = run(["lidar", cloud, *fog_args, "--no-noise", "-o", out], capsys)
        assert rc == 0, err
        assert ("deprecated" in err) == (name == "alpha")
        outs[name] = out.read_bytes()
    assert outs["beta"] == outs["alpha"] == outs["vis"]
    rc, _o, err = run(["lidar", cloud, "--preset", "dense", "--angstrom", "1.0", "--no-noise", "-o",
                       tmp_path / "p.bin"], capsys)
    assert rc == 0, err


def test_pcd_viewpoint_survives_a_fog_run(tmp_path, capsys):
    """A PCD cloud recorded away from the origin (its VIEWPOINT) is fogged from that sensor
    position, and the output PCD keeps the VIEWPOINT, so a second run fogs from it again."""
    pts = _cloud() + np.array([500.0, 0.0, 0.0, 0.0], np.float32)
    src, out = tmp_path / "in.pcd", tmp_path / "out.pcd"
    write_points(src, pts, sensor_origin_m=(500.0, 0.0, 0.0))
    assert read_points(src).sensor_origin_m == (500.0, 0.0, 0.0)
    rc, _out, err = run(["lidar", src, "-o", out, *M, "--intensity-scale", "unit", "--seed", "0"],
                        capsys)
    assert rc == 0, err
    assert read_points(out).sensor_origin_m == (500.0, 0.0, 0.0)


def test_a_format_without_a_sensor_position_warns_that_it_is_dropped(tmp_path, capsys):
    """PCD VIEWPOINT 500,0,0 written as KITTI .bin lost the position without a word: fogging
    the output again then fogged from the origin."""
    pts = _cloud() + np.array([500.0, 0.0, 0.0, 0.0], np.float32)
    src = tmp_path / "in.pcd"
    write_points(src, pts, sensor_origin_m=(500.0, 0.0, 0.0))
    rc, _out, err = run(["lidar", src, "-o", tmp_path / "o.bin", *M, "--intensity-scale", "unit"],
                        capsys)
    assert rc == 0, err
    lines = [x for x in err.splitlines() if "sensor position" in x]
    assert len(lines) == 1 and "o.bin" in lines[0] and "500.0" in lines[0] and "--sensor-origin" in lines[0]
    rc, _out, err = run(["lidar", src, "-o", tmp_path / "o.pcd", *M, "--intensity-scale", "unit"],
                        capsys)
    assert rc == 0 and "sensor position" not in err, err


def _las_with_dimensions(path):
    laspy = pytest.importorskip("laspy")
    rng = np.random.default_rng(0)
    n = 300
    header = laspy.LasHeader(point_format=3, version="1.4")
    header.scales, header.offsets = [0.001] * 3, [0.0, 0.0, 0.0]
    header.add_extra_dim(laspy.ExtraBytesParams(name="ring", type=np.uint16))
    las = laspy.LasData(header)
    las.x, las.y, las.z = rng.uniform(-40, 40, n), rng.uniform(-40, 40, n), rng.uniform(-2, 1, n)
    las.intensity = rng.integers(300, 65535, n).astype(np.uint16)
    las.ring = rng.integers(0, 64, n).astype(np.uint16)
    las.classification = rng.integers(0, 20, n).astype(np.uint8)
    las.red = np.full(n, 1000, np.uint16)
    las.point_source_id = np.full(n, 7, np.uint16)
    las.gps_time = np.linspace(1e5, 1e5 + 0.1, n)
    las.write(str(path))
    return path


def test_las_dimensions_are_read_and_written_not_dropped(tmp_path, capsys):
    """Only return_number, classification and gps_time were read (ring, red, point_source_id
    vanished without a word), and a 4-column LAS read back with 3 extra zero columns."""
    src = _las_with_dimensions(tmp_path / "dims.las")
    pc = read_points(src)
    assert pc.columns == ("x", "y", "z", "intensity", "classification", "point_source_id",
                          "gps_time", "red", "ring")
    rc, _out, err = run(["lidar", src, *M, "--no-noise", "-o", tmp_path / "o.las"], capsys)
    assert rc == 0 and "not written" not in err, err
    back = read_points(tmp_path / "o.las")
    assert back.columns == pc.columns
    col = lambda c, name: c.points[:, c.columns.index(name)]  # noqa: E731
    assert (col(back, "red") == 1000).all() and (col(back, "point_source_id") == 7).all()
    for name in ("classification", "ring"):  # each point keeps its own values
        assert set(col(back, name).tolist()) <= set(col(pc, name).tolist()), name
    assert dict(zip(back.columns, back.dtypes))["ring"] == np.uint16
    four = write_points(tmp_path / "four.las", pc.points[:, :4], intensity_scale="uint16")
    assert read_points(four).columns == ("x", "y", "z", "intensity")
    bad = np.column_stack([pc.points[:, :4], np.full(len(pc.points), 9.0)])
    with pytest.raises(FogsimInputError, match=r"'return_number'.*0\.\.7"):
        write_points(tmp_path / "bad.las", bad, columns=("x", "y", "z", "intensity", "return_number"),
                     intensity_scale="uint16")
