"""Second audit of the LiDAR path: range-noise bounds, output-format conversion, --no-noise,
integer clouds, LAS 8-bit intensities, ASCII PCD rows, rng/fog validation, messages."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.io.pointcloud import conform_to_format, read_points, write_points
from fogsim.lidar import fog_points
from fogsim.lidar.intensity import INTENSITY_SCALES, convert_scale
from fogsim.physics import Fog

from .helpers import synthetic_cloud


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    return err.splitlines()[-1] if err else ""


# -- 1. range noise never moves a point to the range limits ----------------------------------

OUTSIDE = np.array([[150, 0, 0, .9], [.5, .1, 0, .9], [.05, 0, 0, .5], [30, 0, 0, .5]], "f4")


@pytest.mark.parametrize("mode", ["physical", "waveform"])
def test_noise_keeps_points_outside_the_nominal_range(mode):
    r_in = np.linalg.norm(OUTSIDE[:, :3].astype(float), axis=1)
    for seed in range(5):
        res = fog_points(OUTSIDE, Fog.from_mor(2000), "hdl64", mode=mode, rng=seed,
                         intensity_scale="unit", lost="keep")
        r_out = np.linalg.norm(res.points[:, :3].astype(float), axis=1)
        # centimetres (3 sigma of a 2 cm accuracy; the waveform's peak jitter at the low SNR of a
        # 150 m return: std 4 cm, 0.4 % of beams beyond 0.2 m), never metres
        assert np.all(np.abs(r_out - r_in[res.rows_source]) < 0.5), (mode, seed, r_out)


def test_cli_noise_keeps_points_outside_the_nominal_range(tmp_path):
    src = tmp_path / "range.bin"
    OUTSIDE.tofile(src)
    assert main(["lidar", str(src), "--mor", "2000", "-o", str(tmp_path / "o.bin")]) == 0
    out = read_points(tmp_path / "o.bin").points
    np.testing.assert_allclose(np.linalg.norm(out[:, :3], axis=1),
                               np.linalg.norm(OUTSIDE[:, :3], axis=1), atol=0.2)


# -- 2. every output format in its own convention and layout ---------------------------------

def _sources():
    rng = np.random.default_rng(4)
    n = 200
    xyz = np.column_stack([rng.uniform(-60, 60, (n, 2)), rng.uniform(-2, 2, n)])
    kitti = np.column_stack([xyz, rng.uniform(0, 1, n)]).astype(np.float32)
    nus = np.column_stack([xyz, rng.integers(0, 256, n), rng.integers(0, 32, n)]).astype(np.float32)
    las = np.column_stack([xyz, rng.integers(0, 65536, n), rng.integers(1, 3, n)])
    av2 = np.column_stack([xyz, rng.integers(0, 256, n), rng.integers(0, 64, n),
                           rng.integers(0, 10 ** 8, n)])
    ref = np.column_stack([xyz, rng.uniform(0, 255, n)])  # reference output: 0..255 floats
    f4, f8 = np.dtype("f4"), np.dtype("f8")
    return {
        "kitti": (kitti, ("x", "y", "z", "intensity"), (f4,) * 4, "unit"),
        "nuscenes": (nus, ("x", "y", "z", "intensity", "ring"), (f4,) * 5, "uint8"),
        "las": (las, ("x", "y", "z", "intensity", "return_number"),
                (f8, f8, f8, np.dtype("u2"), np.dtype("u1")), "uint16"),
        "argoverse2": (av2, ("x", "y", "z", "intensity", "laser_number", "offset_ns"),
                       (f4, f4, f4, np.dtype("u1"), np.dtype("u1"), np.dtype("i4")), "uint8"),
        "reference": (ref, ("x", "y", "z", "intensity"), (f8,) * 4, "uint8"),
    }


OUT_FORMATS = {"kitti": "o.bin", "nuscenes": "o.pcd.bin", "once": "o.bin", "pcd": "o.pcd",
               "ply": "o.ply", "npy": "o.npy", "las": "o.las", "argoverse2": "o.feather"}
LAYOUT = {"kitti": 4, "once": 4, "nuscenes": 5, "las": None, "argoverse2": None}


@pytest.mark.parametrize("src", list(_sources()))
@pytest.mark.parametrize("fmt", list(OUT_FORMATS))
def test_every_writer_reader_pair_round_trips(tmp_path, src, fmt):
    if fmt == "las":
        pytest.importorskip("laspy")
    if fmt == "argoverse2":
        pytest.importorskip("pyarrow")
    pts, cols, dts, scale = _sources()[src]
    rows = conform_to_format(fmt, pts, cols, dts, scale)
    path = write_points(tmp_path / OUT_FORMATS[fmt], rows.points, columns=rows.columns,
                        format=fmt, intensity_scale=rows.intensity_scale, dtypes=rows.dtypes)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # LAS: small uint16 values draw a warning
        back = read_points(path, format="once" if fmt == "once" else None)
    assert back.points.shape[0] == pts.shape[0]
    assert back.columns[:4] == ("x", "y", "z", "intensity")
    if LAYOUT.get(fmt):
        assert back.points.shape[1] == LAYOUT[fmt]
    if fmt == "argoverse2":
        assert back.columns[4:6] == ("laser_number", "offset_ns")
    atol_xyz = 6e-4 if fmt == "las" else 1e-5 * 60
    np.testing.assert_allclose(back.points[:, :3], pts[:, :3], atol=atol_xyz)
    # the file's own convention, read back into the input's scale
    stored = back.intensity_scale if back.intensity_scale != "auto" else rows.intensity_scale
    assert stored == {"pcd": scale, "ply": scale, "npy": scale}.get(fmt, rows.intensity_scale)
    assert back.points[:, 3].max() <= INTENSITY_SCALES[stored][0]
    again = convert_scale(back.points[:, 3], stored, scale)
    smax_in = INTENSITY_SCALES[scale][0]
    quant = 0.5 * smax_in / INTENSITY_SCALES[stored][0] if fmt in ("argoverse2", "las") else 0.0
    np.testing.assert_allclose(again, pts[:, 3], atol=quant + 1e-6 * smax_in)


def test_ring_is_carried_between_formats(tmp_path):
    pytest.importorskip("pyarrow")
    pts, cols, dts, scale = _sources()["nuscenes"]
    rows = conform_to_format("argoverse2", pts, cols, dts, scale)
    assert rows.filled == ("offset_ns",) and rows.dropped == ()
    np.testing.assert_array_equal(rows.points[:, 4], pts[:, 4])
    pts, cols, dts, scale = _sources()["argoverse2"]
    rows = conform_to_format("nuscenes", pts, cols, dts, scale)
    assert rows.columns == ("x", "y", "z", "intensity", "ring") and rows.dropped == ("offset_ns",)
    np.testing.assert_array_equal(rows.points[:, 4], pts[:, 4])


def test_cli_output_formats_convert_intensity_and_layout(tmp_path, capsys):
    pytest.importorskip("pyarrow")
    src = write_points(tmp_path / "in.bin", synthetic_cloud(800, columns=4))
    args = ["--mor", "50", "--seed", "2"]
    assert main(["lidar", str(src), *args, "-o", str(tmp_path / "o.npy")]) == 0
    ref = read_points(tmp_path / "o.npy").points  # 0..1, as fogged
    assert main(["lidar", str(src), *args, "-o", str(tmp_path / "o.feather")]) == 0
    assert "laser_number" in capsys.readouterr().err  # filled columns are named
    av = read_points(tmp_path / "o.feather")
    assert av.dtypes[3] == np.uint8
    np.testing.assert_allclose(av.points[:, 3], ref[:, 3] * 255, atol=0.5 + 1e-6)
    assert main(["lidar", str(src), *args, "-o", str(tmp_path / "o.pcd.bin")]) == 0
    nus = read_points(tmp_path / "o.pcd.bin").points
    assert nus.shape == (ref.shape[0], 5)
    np.testing.assert_allclose(nus[:, 3], ref[:, 3] * 255, rtol=1e-6)
    # nuScenes (5 columns, 0..255) -> KITTI (4 columns, 0..1)
    assert main(["lidar", str(tmp_path / "o.pcd.bin"), "--mor", "1e6", "--no-noise", "-o",
                 str(tmp_path / "k.bin")]) == 0
    assert "ring" in capsys.readouterr().err
    k = read_points(tmp_path / "k.bin").points
    assert k.shape == (nus.shape[0], 4) and k[:, 3].max() <= 1.0
    # reference mode writes 0..255: a KITTI file gets 0..1
    assert main(["lidar", str(src), "--mor", "50", "--mode", "reference", "-o",
                 str(tmp_path / "r.bin")]) == 0
    assert read_points(tmp_path / "r.bin").points[:, 3].max() <= 1.0


def test_write_points_refuses_an_unreadable_argoverse2_layout(tmp_path):
    pytest.importorskip("pyarrow")
    with pytest.raises(FogsimInputError, match="laser_number"):
        write_points(tmp_path / "o.feather", synthetic_cloud(10, columns=4))
    assert not (tmp_path / "o.feather").exists()


# -- 3. --no-noise in the reference and waveform modes ---------------------------------------

def test_no_noise_reference_is_honoured(tmp_path):
    src = write_points(tmp_path / "in.bin", synthetic_cloud(3000, columns=4))
    assert main(["lidar", str(src), "--mor", "30", "--mode", "reference", "--no-noise", "-o",
                 str(tmp_path / "a.npy")]) == 0
    got = read_points(tmp_path / "a.npy").points
    pts = read_points(src).points
    want = fog_points(pts, Fog.from_mor(30), mode="reference", intensity_scale="unit",
                      reference_noise_m=0.0).points
    noisy = fog_points(pts, Fog.from_mor(30), mode="reference", intensity_scale="unit").points
    assert not np.array_equal(want, noisy)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


def test_no_noise_waveform_is_refused(tmp_path, capsys):
    src = write_points(tmp_path / "in.bin", synthetic_cloud(50, columns=4))
    assert main(["lidar", str(src), "--mor", "30", "--mode", "waveform", "--no-noise", "-o",
                 str(tmp_path / "a.bin")]) == 2
    assert "--no-noise" in _one_line(capsys)
    assert not (tmp_path / "a.bin").exists()


# -- 4. integer clouds: fog returns rounded, not truncated -----------------------------------

@pytest.mark.parametrize("mode", ["physical", "waveform"])
def test_integer_cloud_coordinates_are_rounded(mode):
    p = np.array([[30, 40, 0, 200], [60, 80, 5, 10]], np.int32)
    a = fog_points(p, Fog.from_mor(30), intensity_scale="uint8", mode=mode, rng=0)
    b = fog_points(p, Fog.from_mor(30), intensity_scale="uint8", mode=mode, rng=0,
                   sensor_origin_m=(0, 0, 0))
    assert a.points.dtype == np.int32
    np.testing.assert_array_equal(a.points, b.points)
    fog = a.labels_out == 2
    assert fog.any() and np.all(np.abs(a.points[fog, :2]).sum(axis=1) > 0)
    # the float computation, rounded
    f = fog_points(p.astype(np.float64), Fog.from_mor(30), intensity_scale="uint8", mode=mode,
                   rng=0)
    np.testing.assert_array_equal(a.points[:, :3], np.rint(f.points[:, :3]))


# -- 5. LAS with 8-bit values in the uint16 field --------------------------------------------

def test_las_with_8bit_intensities_warns(tmp_path):
    pytest.importorskip("laspy")
    pts = synthetic_cloud(100, columns=4).astype(np.float64)
    pts[:, 3] = np.rint(pts[:, 3] * 255)
    path = write_points(tmp_path / "a.las", pts, intensity_scale="uint16")
    with pytest.warns(UserWarning, match="<= 255"):
        read_points(path)
    pts[:, 3] *= 257
    path = write_points(tmp_path / "b.las", pts, intensity_scale="uint16")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_points(path)


# -- 6. ASCII PCD rows are checked line by line ----------------------------------------------

def test_ascii_pcd_rows_with_wrong_counts(tmp_path):
    head = ("VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n")
    p = tmp_path / "m.pcd"
    p.write_text(head + "1 2 3\n0.5 4 5 6 0.25\n")  # 8 values in all, rows of 3 and 5
    with pytest.raises(FogsimInputError, match="point 0 has 3 values") as ei:
        read_points(p)
    assert "\n" not in str(ei.value) and str(p) in str(ei.value)
    p.write_text(head + "1 2 3 0.5\n\n4 5 6 0.25\n\n")  # blank lines are fine
    assert read_points(p).points.shape == (2, 4)


# -- 7. rng and fog validation ---------------------------------------------------------------

@pytest.mark.parametrize("rng", [-1, np.int64(-3)])
def test_negative_seed_is_an_input_error(rng):
    p = synthetic_cloud(20, columns=4)
    with pytest.raises(FogsimInputError, match="rng"):
        fog_points(p, Fog.from_mor(50), intensity_scale="unit", rng=rng)


def test_nan_bare_fog_is_refused():
    p = synthetic_cloud(20, columns=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        with pytest.raises(FogsimInputError, match="NaN"):
            fog_points(p, float("nan"), intensity_scale="unit")
        assert fog_points(p, float("inf"), intensity_scale="unit").counts()["unchanged"] == 20


# -- 8. messages -----------------------------------------------------------------------------

def test_sensor_position_error_names_its_option(tmp_path, capsys):
    src = write_points(tmp_path / "in.bin", synthetic_cloud(50, columns=4))
    with pytest.raises(SystemExit) as ei:  # an argparse type error
        main(["lidar", str(src), "--mor", "50", "--fog-field", "banks",
              "--sensor-position=nan,0,0", "-o", str(tmp_path / "o.bin")])
    assert ei.value.code == 2
    err = _one_line(capsys)
    assert "--sensor-position" in err and "--sensor-origin" not in err


def test_ascii_pcd_float32_overflow_is_one_clear_error(tmp_path):
    p = tmp_path / "o.pcd"
    p.write_text("VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n"
                 "COUNT 1 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3 1e39\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy overflow warning leaks
        with pytest.raises(FogsimInputError, match="float32") as ei:
            read_points(p)
    assert "intensity" in str(ei.value) and "NaN" not in str(ei.value)


def test_not_a_regular_file(tmp_path, capsys):
    (tmp_path / "d").mkdir()
    cases = [(str(tmp_path / "d"), "directory"), ("", "empty")]
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "f.bin")
        cases.append((str(tmp_path / "f.bin"), "FIFO"))
    for path, what in cases:
        with pytest.raises(FogsimInputError, match=what) as ei:
            read_points(path)
        assert "no such" not in str(ei.value)
        assert main(["lidar", path, "--mor", "50", "-o", str(tmp_path / "o.bin")]) == 2
        assert "no such" not in _one_line(capsys)


def test_power_plot_title_formats_small_mor(tmp_path, monkeypatch):
    from matplotlib.axes import Axes

    titles = []
    orig = Axes.set_title
    monkeypatch.setattr(Axes, "set_title", lambda self, t, *a, **k: (titles.append(t),
                                                                      orig(self, t, *a, **k))[1])
    assert main(["lidar-power", "--mor", "1e-3", "--plot", str(tmp_path / "p.png")]) == 0
    assert any("MOR 0.001 m" in t for t in titles), titles
