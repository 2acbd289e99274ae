"""Regression tests of the LiDAR audit fixes: range-gated fog returns (hdl64-s3d), the CLI's
reference seed, waymo_tanh attenuation, empty KITTI .bin, ``--columns``, plot formats, noise keyed
by the point (not the row), and the clutter wording of docs/lidar_validation.md."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.io.pointcloud import read_points, write_points
from fogsim.lidar import fog_points, get_sensor, soft_return, soft_return_strength
from fogsim.lidar.intensity import from_unit, to_unit
from fogsim.lidar.pulse import SPEED_OF_LIGHT_M_PER_S
from fogsim.physics import Fog

from .helpers import synthetic_cloud

DOCS = Path(__file__).resolve().parents[2] / "docs"


# -- 1. fog returns gated at the minimum range (hdl64-s3d) -----------------------------------

def _dim_far(n: int = 200) -> np.ndarray:
    # dim targets at 60 m: their echo is below the floor in dense fog, so each beam reports the
    # fog echo exactly when the fog echo clears the floor
    az = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([60 * np.cos(az), 60 * np.sin(az), np.full(n, -1.0),
                            np.full(n, 0.05)]).astype(np.float32)


def test_soft_return_strength_is_gated_at_min_range():
    s3d = get_sensor("hdl64-s3d")
    fog = Fog.from_mor(20)
    a, b = fog.sigma_t_at(s3d.wavelength_nm), fog.beta_back_at(s3d.wavelength_nm)
    r, p = soft_return_strength(a, b, s3d)
    assert r == s3d.min_range_m == 2.0
    # the gated waveform's maximum: f at the raw range of a reported 2 m (peak convention)
    gate_raw = 2.0 + SPEED_OF_LIGHT_M_PER_S * s3d.tau_h_s / 2.0
    k = 0.07 * math.pi * SPEED_OF_LIGHT_M_PER_S / 2.0 * b
    f = float(soft_return(np.float64(gate_raw), a, s3d.tau_h_s, s3d.crossover_r1_m, s3d.crossover_r2_m))
    assert p == pytest.approx(k * f, rel=1e-12)
    r_raw, p_raw = soft_return_strength(a, b, s3d, range_convention="raw")
    assert r_raw == 2.0 and p_raw > p  # the raw gate sits nearer the peak
    # a preset whose peak is beyond its minimum range is unchanged (the peak itself)
    r64, p64 = soft_return_strength(a, b, get_sensor("hdl64"))
    assert 1.0 < r64 < 1.3 and p64 > p


def test_hdl64_s3d_makes_fog_returns_at_min_range():
    res = fog_points(_dim_far(), Fog.from_mor(20), "hdl64-s3d", intensity_scale="unit")
    assert res.counts()["fog return"] == 200  # was 0: every beam lost
    rng_m = np.linalg.norm(res.points[res.labels_out == 2, :3].astype(np.float64), axis=1)
    np.testing.assert_allclose(rng_m, 2.0, rtol=1e-6)
    raw = fog_points(_dim_far(), Fog.from_mor(50), "hdl64-s3d", intensity_scale="unit",
                     range_convention="raw")
    assert raw.counts()["fog return"] == 200


@pytest.mark.parametrize("convention, onset_m", [("peak", 24.4), ("raw", 72.6)])
def test_hdl64_s3d_fog_onset_is_the_documented_one(convention, onset_m):
    def n_fog(mor):
        return fog_points(_dim_far(), Fog.from_mor(mor), "hdl64-s3d", intensity_scale="unit",
                          range_convention=convention).counts()["fog return"]

    assert n_fog(onset_m * 1.05) == 0 and n_fog(onset_m * 0.95) == 200
    assert "24 m" in (DOCS / "lidar.md").read_text(encoding="utf-8")


def test_s3d_waveform_fog_returns_lie_beyond_the_gate():
    k = synthetic_cloud(4000, columns=4)
    res = fog_points(k, Fog.from_mor(30), "hdl64-s3d", mode="waveform", intensity_scale="unit", rng=0)
    rr = np.linalg.norm(res.points[res.labels_out == 2, :3].astype(np.float64), axis=1)
    assert rr.size and rr.min() >= 2.0


# -- 2. CLI reference mode: no --seed means the reference's stream ---------------------------

def test_cli_reference_without_seed_is_the_reference_stream(tmp_path, capsys):
    src = write_points(tmp_path / "in.bin", synthetic_cloud(2000, columns=4))
    out = tmp_path / "ref.npy"
    assert main(["lidar", str(src), "--beta", "0.06", "--mode", "reference", "-o", str(out),
                 "--json"]) == 0
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rec["seed"] == 42
    pts = read_points(src).points
    api = fog_points(pts, Fog(0.06), mode="reference", intensity_scale="unit")  # rng=None: 42
    np.testing.assert_array_equal(np.load(out)[:, :3], api.points[:, :3].astype(np.float32))
    # the other modes keep their documented default seed 0
    assert main(["lidar", str(src), "--mor", "50", "-o", str(tmp_path / "p.bin"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["seed"] == 0


# -- 3. waymo_tanh: attenuated in the linear domain ------------------------------------------

def test_waymo_tanh_hard_returns_are_tanh_of_the_attenuated_raw_intensity():
    raw = np.array([0.5, 1.0, 3.0, 6.0])
    pts = np.column_stack([np.full(4, 20.0), np.zeros(4), np.zeros(4), np.tanh(raw)])
    fog = Fog.from_mor(50)
    res = fog_points(pts, fog, "hdl64", intensity_scale="waymo_tanh", lost="keep")
    assert (res.labels == 1).all()
    att = math.exp(-2 * fog.sigma_t_at(905.0) * 20.0)
    np.testing.assert_allclose(res.points[:, 3], np.tanh(np.arctanh(np.tanh(raw)) * att), rtol=1e-9)
    # the waveform mode attenuates in the same (linear) domain
    wav = fog_points(pts, fog, "hdl64", mode="waveform", intensity_scale="waymo_tanh", rng=0)
    assert wav.points[2, 3] > 2 * math.tanh(3.0) * att  # was tanh(raw) * ratio


def test_waymo_tanh_to_unit_from_unit():
    v = np.array([0.0, 0.3, 0.9, 1.0])
    u, scale = to_unit(v, "waymo_tanh")
    assert scale == "waymo_tanh" and np.isfinite(u).all()
    np.testing.assert_allclose(u[:3], np.arctanh(v[:3]))
    np.testing.assert_allclose(from_unit(u, "waymo_tanh"), v, atol=1e-15)


# -- 4. a 0-byte KITTI .bin is a cloud of 0 points ------------------------------------------

def test_empty_kitti_bin_round_trip(tmp_path, capsys):
    src = write_points(tmp_path / "in.bin", synthetic_cloud(200, columns=4))
    e1 = tmp_path / "e1.bin"
    assert main(["lidar", str(src), "--beta", "1000", "-o", str(e1)]) == 0
    assert e1.stat().st_size == 0
    assert read_points(e1).points.shape == (0, 4)
    assert main(["lidar", str(e1), "--mor", "50", "-o", str(tmp_path / "e2.bin")]) == 0
    assert read_points(tmp_path / "e2.bin").points.shape == (0, 4)
    empty = write_points(tmp_path / "w.bin", np.zeros((0, 4), np.float32))
    assert read_points(empty).points.shape == (0, 4)


# -- 5. --columns for raw .bin --------------------------------------------------------------

def _stf_like(path: Path, n: int) -> Path:
    k = synthetic_cloud(n, columns=4)
    s = np.column_stack([k[:, :3], np.rint(k[:, 3] * 255), np.arange(n) % 64]).astype(np.float32)
    s.tofile(path)
    return path


def test_cli_columns_option(tmp_path, capsys):
    src = _stf_like(tmp_path / "stf.bin", 2001)
    out = tmp_path / "o.pcd"
    assert main(["lidar", str(src), "--mor", "50", "--sensor", "hdl64-s3d", "-o", str(out)]) == 2
    assert "--columns N" in capsys.readouterr().err
    assert main(["lidar", str(src), "--mor", "50", "--sensor", "hdl64-s3d", "--columns", "5",
                 "--intensity-scale", "uint8", "-o", str(out)]) == 0
    pc = read_points(out)
    assert pc.points.shape[1] == 5 and pc.columns[4] == "ring"  # STF's fifth column
    # a point count that divides into 4-column records: the hint names --columns too
    src2 = _stf_like(tmp_path / "stf2.bin", 2000)
    assert main(["lidar", str(src2), "--mor", "50", "-o", str(tmp_path / "o2.bin")]) == 2
    assert "--columns N" in capsys.readouterr().err
    # nuScenes layout with an extra column; --columns refused where the file names its columns
    six = np.column_stack([np.fromfile(src2, np.float32).reshape(-1, 5),
                           np.ones(2000, np.float32)])
    six.tofile(tmp_path / "six.pcd.bin")
    assert main(["lidar", str(tmp_path / "six.pcd.bin"), "--columns", "6", "--mor", "50",
                 "-o", str(tmp_path / "o3.pcd")]) == 0
    assert read_points(tmp_path / "o3.pcd").columns[:6] == ("x", "y", "z", "intensity", "ring", "c5")
    np.save(tmp_path / "a.npy", synthetic_cloud(10, columns=4))
    assert main(["lidar", str(tmp_path / "a.npy"), "--columns", "4", "--mor", "50",
                 "-o", str(tmp_path / "o4.npy")]) == 2
    assert "--columns" in capsys.readouterr().err


# -- 6. --plot formats matplotlib writes without external tools -----------------------------

def test_plot_pgf_is_refused_upfront(tmp_path, capsys):
    src = write_points(tmp_path / "in.bin", synthetic_cloud(50, columns=4))
    rc = main(["lidar", str(src), "--mor", "50", "-o", str(tmp_path / "o.bin"), "--plot",
               str(tmp_path / "x.pgf")])
    err = capsys.readouterr().err
    assert rc == 2 and "internal error" not in err and ".png" in err and ".pgf" not in err.split(";")[-1]
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.bin").exists() and not (tmp_path / "x.pgf").exists()


# -- 7. noise keyed by the point, not the row ------------------------------------------------

@pytest.mark.parametrize("mode", ["physical", "waveform"])
def test_noise_does_not_depend_on_row_order_or_other_rows(mode):
    k = synthetic_cloud(3000, columns=4)
    fog = Fog.from_mor(50)
    kw = dict(mode=mode, intensity_scale="unit", rng=0, lost="keep")
    a = fog_points(k, fog, "hdl64", **kw)
    perm = np.random.default_rng(1).permutation(len(k))
    b = fog_points(k[perm], fog, "hdl64", **kw)
    np.testing.assert_array_equal(a.points[perm], b.points)
    np.testing.assert_array_equal(a.labels[perm], b.labels)
    c = fog_points(k[1:], fog, "hdl64", **kw)
    np.testing.assert_array_equal(a.points[1:], c.points)
    # deterministic for a seed; another seed gives other noise
    np.testing.assert_array_equal(fog_points(k, fog, "hdl64", **kw).points, a.points)
    d = fog_points(k, fog, "hdl64", **{**kw, "rng": 1})
    assert not np.array_equal(d.points, a.points)
    # duplicates get the same noise (documented)
    dup = fog_points(np.vstack([k[:5], k[:5]]), fog, "hdl64", **kw)
    np.testing.assert_array_equal(dup.points[:5], dup.points[5:])


def test_reference_mode_keeps_its_own_stream():
    k = synthetic_cloud(500, columns=4)
    a = fog_points(k, Fog.from_mor(50), mode="reference", intensity_scale="unit")
    b = fog_points(k, Fog.from_mor(50), mode="reference", intensity_scale="unit",
                   rng=np.random.default_rng(42))
    np.testing.assert_array_equal(a.points, b.points)


# -- 8. docs/lidar_validation.md section 2 says what it counts -------------------------------

def test_clutter_table_says_it_counts_output_rows():
    text = (DOCS / "lidar_validation.md").read_text(encoding="utf-8")
    sec = text[text.index("## 2. Fog clutter"):text.index("## 3.")]
    assert "of all points" not in sec and "output rows" in sec
