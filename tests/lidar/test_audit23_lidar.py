"""Audit 23 (LiDAR): raw-signal scale per preset, plots, LAS 1.4, --columns ring, OpenPCDet key
names, CLI option checks, reference-mode warnings, the documented reference ulps."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.io.pointcloud import read_points, write_points
from fogsim.lidar import fog_points, get_sensor
from fogsim.lidar.config import LIDAR_WAVEFORM, LidarFogConfig
from fogsim.physics import Fog

from .helpers import LIDAR_DATA, require_lidar_data, synthetic_cloud
from tests.checks import run_cli as _run

DOCS = Path(__file__).resolve().parents[2] / "docs"


# -- 1. raw-signal presets: one scale per preset, never one from the scan ---------------------

def _raw_cloud(n: int = 3000) -> np.ndarray:
    """Ouster-like raw signal: stored value falls as 1/r^2 (so u r^2 spans a wide range)."""
    pts = synthetic_cloud(n, seed=3, columns=4).astype(np.float64)
    r = np.linalg.norm(pts[:, :3], axis=1)
    pts[:, 3] = np.clip(pts[:, 3] * 30.0 / r ** 2, 0.0, 1.0)
    return pts.astype(np.float32)


def test_raw_kind_beam_results_do_not_depend_on_the_rest_of_the_scan():
    """os1-64 (intensity_kind 'raw'): the scale was the scan's median u r^2, so a crop to 20 m
    changed almost every kept row. Now every row of the crop is bit-identical."""
    pts = _raw_cloud()
    near = np.linalg.norm(pts[:, :3], axis=1) < 20.0
    kw = dict(intensity_scale="unit", rng=0, lost="keep")
    full = fog_points(pts, Fog.from_mor(50), "os1-64", LIDAR_WAVEFORM, **kw)
    crop = fog_points(pts[near], Fog.from_mor(50), "os1-64", LIDAR_WAVEFORM, **kw)
    assert full.info["intensity_kind"] == "raw"
    assert (crop.labels == 2).sum() > 20
    np.testing.assert_array_equal(full.labels[near], crop.labels)
    np.testing.assert_array_equal(full.points[near], crop.points)
    # removing every other row changes none of the rest either
    half = fog_points(pts[::2], Fog.from_mor(50), "os1-64", LIDAR_WAVEFORM, **kw)
    np.testing.assert_array_equal(full.points[::2], half.points)


def test_raw_scale_is_the_presets_one_count_per_photo_electron():
    from fogsim.lidar.received import RAW_SIGNAL_FULL_COUNTS, raw_signal_scale_m2
    from fogsim.lidar.waveform import receiver_noise

    for name, floor in (("os1-64", 0.1 / 45 ** 2), ("os1-128-gen1", 0.1 / 40 ** 2)):
        k = raw_signal_scale_m2(receiver_noise(get_sensor(name)))
        assert k == pytest.approx(100.0 / (floor * RAW_SIGNAL_FULL_COUNTS), rel=1e-12)
    assert raw_signal_scale_m2(receiver_noise(get_sensor("os1-64"))) == pytest.approx(30.8995, rel=1e-5)
    pts = _raw_cloud(500)
    res = fog_points(pts, Fog.from_mor(50), "os1-64", LIDAR_WAVEFORM, intensity_scale="unit", rng=0)
    assert res.info["raw_scale_m2"] == pytest.approx(30.8995, rel=1e-5)
    ref = fog_points(pts, Fog.from_mor(50), "hdl64", LIDAR_WAVEFORM, intensity_scale="unit", rng=0)
    assert math.isnan(ref.info["raw_scale_m2"])  # reflectance presets use no raw scale


def _with_raw_scale(value: float) -> LidarFogConfig:
    """The waveform config with ``raw_scale_m2`` (a config field once fogsim.lidar.config has
    it; a subclass with the field until then)."""
    if "raw_scale_m2" in {f.name for f in dataclasses.fields(LidarFogConfig)}:
        return LIDAR_WAVEFORM.with_(raw_scale_m2=value)

    @dataclasses.dataclass(frozen=True)
    class _Cfg(LidarFogConfig):
        raw_scale_m2: float | None = None

    return _Cfg(**{**dataclasses.asdict(LIDAR_WAVEFORM), "raw_scale_m2": value})


def test_raw_scale_override_scales_fog_return_intensities():
    pts = _raw_cloud()
    kw = dict(intensity_scale="unit", rng=0, lost="keep")
    a = fog_points(pts, Fog.from_mor(40), "os1-64", _with_raw_scale(30.0), **kw)
    b = fog_points(pts, Fog.from_mor(40), "os1-64", _with_raw_scale(60.0), **kw)
    assert a.info["raw_scale_m2"] == 30.0 and b.info["raw_scale_m2"] == 60.0
    both = (a.labels == 2) & (b.labels == 2)
    assert both.sum() > 20
    ratio = b.points[both, 3].astype(np.float64) / a.points[both, 3]
    assert np.median(ratio) == pytest.approx(2.0, rel=1e-5)


@pytest.mark.skipif("raw_scale_m2" not in {f.name for f in dataclasses.fields(LidarFogConfig)},
                    reason="needs LidarFogConfig.raw_scale_m2 (fogsim/lidar/config.py)")
def test_cli_raw_scale_is_recorded(tmp_path, capsys):
    src = write_points(tmp_path / "in.npy", _raw_cloud(500))
    rc, out, err = _run(["lidar", src, "--mor", "50", "--mode", "waveform", "--sensor", "os1-64",
                         "--intensity-scale", "unit", "--raw-scale", "12.5", "-o",
                         tmp_path / "o.npy", "--json"], capsys)
    assert rc == 0, err
    assert json.loads(out)["model"]["raw_scale_m2"] == 12.5


def test_cli_raw_scale_warns_where_it_has_no_effect(tmp_path, capsys):
    src = write_points(tmp_path / "in.npy", synthetic_cloud(300, columns=4))
    rc, _, err = _run(["lidar", src, "--mor", "50", "--raw-scale", "12.5", "--intensity-scale",
                       "unit", "-o", tmp_path / "o.npy"], capsys)
    assert rc == 0 and "--raw-scale has no effect with --mode physical" in err, err
    rc, _, err = _run(["lidar", src, "--mor", "50", "--mode", "waveform", "--raw-scale", "12.5",
                       "--intensity-scale", "unit", "-o", tmp_path / "o2.npy"], capsys)
    assert rc == 0 and "--raw-scale has no effect for --sensor hdl64" in err, err


# -- 2. --plot with fog returns on one shell (float64, no noise) ------------------------------

def test_plot_of_a_noise_free_float64_cloud(tmp_path, monkeypatch):
    import matplotlib.figure

    from fogsim.lidar.plots import plot_fog_result

    seen = []
    save = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda self, *a, **k: (seen.append(self), save(self, *a, **k))[1])
    pts = synthetic_cloud(2000, columns=4).astype(np.float64)
    res = fog_points(pts, Fog.from_mor(30), "hdl64", intensity_scale="unit", rng=None)
    fog = res.labels_out == 2
    r = np.linalg.norm(res.points[fog, :3], axis=1)
    assert fog.sum() > 10 and r.max() - r.min() < 1e-9  # one shell: 60 bins did not fit
    plot_fog_result(tmp_path / "p.png", pts, res)  # raised "Too many bins for data range"
    assert (tmp_path / "p.png").stat().st_size > 0
    lo, hi = seen[0].axes[2].get_xlim()
    assert hi - lo >= 0.1 and lo < r.min() < hi  # widened to 0.1 m about the shell
    assert sum(p.get_height() for p in seen[0].axes[2].patches) == fog.sum()


# -- 9. power plot: hard-target curves never take the fog's colour ----------------------------

def test_power_plot_hard_targets_do_not_share_the_fog_colour(tmp_path, monkeypatch):
    import matplotlib.colors as mcolors
    import matplotlib.figure

    from fogsim.lidar.plots import LABEL_COLOURS, plot_power

    seen = []
    save = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda self, *a, **k: (seen.append(self), save(self, *a, **k))[1])
    plot_power(tmp_path / "p.png", Fog.from_mor(50), get_sensor("hdl64"), soft_gain=0.07,
               targets_m=(10, 20, 40, 80, 100, 120))
    lines = {ln.get_label(): mcolors.to_hex(ln.get_color()) for ln in seen[0].axes[0].get_lines()}
    fog = lines.pop("fog (soft target)")
    assert fog == LABEL_COLOURS[2]
    hard = [c for lab, c in lines.items() if lab.startswith("hard target")]
    assert len(hard) == 6 and fog not in hard and len(set(hard)) == 6


# -- 3. LAS 1.4 ------------------------------------------------------------------------------

def _las14(path: Path, n: int = 400, **dims) -> Path:
    laspy = pytest.importorskip("laspy")
    k = synthetic_cloud(n, columns=4)
    h = laspy.LasHeader(point_format=6, version="1.4")
    h.scales = np.array([0.001] * 3)
    h.offsets = np.zeros(3)
    las = laspy.LasData(h)
    las.x, las.y, las.z = k[:, 0], k[:, 1], k[:, 2]
    las.intensity = np.rint(k[:, 3] * 65535).astype(np.uint16)
    for name, v in dims.items():
        setattr(las, name, v)
    las.write(str(path))
    return path


@pytest.mark.parametrize("dims, name, value", [
    ({"classification": np.full(400, 64, np.uint8)}, "classification", 64),
    ({"return_number": np.full(400, 9, np.uint8), "number_of_returns": np.full(400, 9, np.uint8)},
     "return_number", 9),
    ({"classification": np.full(400, 2, np.uint8)}, "classification", 2)])
def test_cli_writes_las14_back_as_las14(tmp_path, capsys, dims, name, value):
    laspy = pytest.importorskip("laspy")
    src = _las14(tmp_path / "in.las", **dims)
    assert read_points(src).las_point_format == 6
    rc, _, err = _run(["lidar", src, "--mor", "50", "-o", tmp_path / "o.las"], capsys)
    assert rc == 0, err  # classes >= 32 and returns > 7 were refused
    out = laspy.read(str(tmp_path / "o.las"))
    assert str(out.header.version) == "1.4" and out.header.point_format.id == 6  # not 1.2 / 3
    assert set(np.asarray(out[name]).tolist()) == {value}


def test_las12_input_still_writes_point_format_3(tmp_path, capsys):
    laspy = pytest.importorskip("laspy")
    k = synthetic_cloud(300, columns=4).astype(np.float64)
    pts = np.column_stack([k, np.full(300, 2.0)])
    src = write_points(tmp_path / "in.las", pts, columns=("x", "y", "z", "intensity",
                                                          "classification"), intensity_scale="unit")
    assert laspy.read(str(src)).header.point_format.id == 3
    assert read_points(src).las_point_format == 3
    rc, _, err = _run(["lidar", src, "--mor", "50", "-o", tmp_path / "o.las"], capsys)
    assert rc == 0, err
    out = laspy.read(str(tmp_path / "o.las"))
    assert str(out.header.version) == "1.2" and out.header.point_format.id == 3


def test_write_points_las_point_format(tmp_path):
    laspy = pytest.importorskip("laspy")
    k = synthetic_cloud(50, columns=4).astype(np.float64)
    cols = ("x", "y", "z", "intensity", "classification")
    pts = np.column_stack([k, np.full(50, 64.0)])
    with pytest.raises(FogsimInputError, match=r"0\.\.31 \(point format 3\); LAS 1\.4 holds "
                                               r"0\.\.255: write_points\(\.\.\., las_point_format=6\)"):
        write_points(tmp_path / "a.las", pts, columns=cols, intensity_scale="unit")
    write_points(tmp_path / "b.las", pts, columns=cols, intensity_scale="unit", las_point_format=6)
    back = read_points(tmp_path / "b.las")
    assert back.las_point_format == 6 and (back.points[:, 4] == 64).all()
    # a column only LAS 1.4 has selects it; red/green/blue select format 7
    sa = np.column_stack([k, np.full(50, -1500.0), np.full(50, 300.0)])
    write_points(tmp_path / "c.las", sa, columns=("x", "y", "z", "intensity", "scan_angle", "red"),
                 intensity_scale="unit")
    c = laspy.read(str(tmp_path / "c.las"))
    assert c.header.point_format.id == 7 and (np.asarray(c.scan_angle) == -1500).all()
    with pytest.raises(FogsimInputError, match="las_point_format: PCD is not LAS"):
        write_points(tmp_path / "d.pcd", pts, columns=cols, las_point_format=6)
    with pytest.raises(FogsimInputError, match="las_point_format=11"):
        write_points(tmp_path / "e.las", pts, columns=cols, intensity_scale="unit",
                     las_point_format=11)


# -- 4. --columns 5: the fifth column is the ring ---------------------------------------------

def test_columns_5_names_the_ring_and_nuscenes_output_carries_it(tmp_path, capsys):
    from fogsim.cli.lidar_cmd import _columns_arg

    ns = argparse.Namespace(columns=5, input="stf.bin")
    assert _columns_arg(ns, "kitti") == ("x", "y", "z", "intensity", "ring")
    assert _columns_arg(argparse.Namespace(columns=6, input="a.bin"), "kitti")[4:] == ("ring", "c5")
    k = synthetic_cloud(600, columns=4)
    stf = np.column_stack([k[:, :3], np.rint(k[:, 3] * 255), np.arange(600) % 32]).astype(np.float32)
    stf.tofile(tmp_path / "stf.bin")
    rc, _, err = _run(["lidar", tmp_path / "stf.bin", "--columns", "5", "--intensity-scale", "uint8",
                       "--sensor", "hdl64-s3d", "--mor", "50", "--out-format", "nuscenes", "-o",
                       tmp_path / "foggy.bin"], capsys)
    assert rc == 0 and "filled with 0" not in err, err
    out = np.fromfile(tmp_path / "foggy.bin", np.float32).reshape(-1, 5)
    assert np.unique(out[:, 4]).size == 32  # zero-filled before: 1 value
    assert out[:, 3].max() > 1.0  # 0-255 intensities, the SeeingThroughFog layout


def test_docs_stf_example_writes_the_stf_layout():
    text = (DOCS / "lidar.md").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("fogsim lidar stf_scan.bin"))
    assert "--out-format nuscenes" in line


# -- 5. OpenPCDet: the YAML key is named --------------------------------------------------------

@pytest.mark.parametrize("cfg, start", [
    ({"MOR_RANGE": [300, 30]}, "fogsim_fog MOR_RANGE: high_m=30"),
    ({"MOR_RANGE": [0, 30]}, "fogsim_fog MOR_RANGE: low_m=0"),
    ({"BETA_RANGE": [0.1, -1]}, "fogsim_fog BETA_RANGE: high_per_m=-1"),
    ({"BETA": {"type": "UniformMOR", "low_m": 300, "high_m": 30}}, "fogsim_fog BETA: "),
    ({"SEED": -1}, "fogsim_fog SEED: seed=-1")])
def test_openpcdet_errors_name_the_yaml_key(cfg, start):
    from fogsim.integrations.openpcdet import OpenPCDetFog

    with pytest.raises(FogsimInputError) as exc:
        OpenPCDetFog.from_config({"NAME": "fogsim_fog", **cfg})
    assert str(exc.value).startswith(start), str(exc.value)


# -- 6. option mistakes: CLI flags, before the input is read ----------------------------------

@pytest.mark.parametrize("extra, message", [
    (["--return-mode", "dual"], "--return-mode dual: only --mode waveform"),
    (["--mode", "reference", "--return-mode", "dual"], "--return-mode dual: only --mode waveform"),
    (["--mode", "waveform", "--return-mode", "last", "--sensor", "os1-64"],
     "--return-mode last: --sensor os1-64 (Ouster OS1-64 (Rev 06)) reports strongest or dual "
     "returns only")])
def test_return_mode_mistakes_are_option_errors(tmp_path, capsys, extra, message):
    bad = tmp_path / "broken.bin"
    bad.write_bytes(b"\x00" * 7)  # not a whole record: reading it would fail
    rc, _, err = _run(["lidar", bad, "--mor", "50", *extra, "-o", tmp_path / "o.bin"], capsys)
    assert rc == 2 and message in err, err
    assert "broken.bin" not in err and "return_mode=" not in err


# -- 7. reference mode: the options it ignores are named ----------------------------------------

def test_reference_mode_warns_about_ignored_options(tmp_path, capsys):
    src = write_points(tmp_path / "in.bin", synthetic_cloud(800, columns=4))
    rc, _, err = _run(["lidar", src, "--mor", "50", "--mode", "reference", "-o",
                       tmp_path / "plain.bin"], capsys)
    assert rc == 0 and "no effect" not in err, err
    rc, _, err = _run(["lidar", src, "--mor", "50", "--mode", "reference", "--angstrom", "1",
                       "--return-mode", "last", "--keep-lost", "--sensor", "os1-64", "-o",
                       tmp_path / "opts.bin"], capsys)
    assert rc == 0, err
    assert ("--angstrom, --return-mode, --keep-lost, --sensor have no effect with --mode "
            "reference") in err, err
    # and indeed none of them changes the output
    assert (tmp_path / "plain.bin").read_bytes() == (tmp_path / "opts.bin").read_bytes()


# -- 8. the documented reference ulps -------------------------------------------------------

def _max_ulp(folder: str, tag: str, rng) -> tuple[float, float]:
    from fogsim.lidar.reference import simulate_fog_reference

    data = require_lidar_data()
    meta = json.loads((data / "reference" / folder / f"{tag}.json").read_text())
    z = np.load(data / "reference" / folder / f"{tag}.npz")
    fed = (np.load(data / meta["input_as_fed"]) if meta["input_as_fed"].endswith(".npy") else
           np.fromfile(data / "kitti_000000.bin", np.float32).reshape(-1, 4))
    ref = fed.astype(np.float64)
    ref[:, 3] = z["intensity"]
    ref[z["fog_mask"]] = z["fog_points"]
    out, _, _ = simulate_fog_reference(fed, meta["alpha"], beta=meta["beta"], beta_0=meta["beta_0"],
                                       noise=meta["noise"], gain=meta["gain"],
                                       noise_variant=meta["noise_variant"], rng=rng)
    d = out != ref
    ulp64 = float((np.abs(out[d] - ref[d]) / np.spacing(np.abs(ref[d]))).max()) if d.any() else 0.0
    o32, r32 = out.astype(np.float32), ref.astype(np.float32)
    if "sha256_float32_output" in meta:
        assert hashlib.sha256(o32.tobytes()).hexdigest() == meta["sha256_float32_output"]
    return ulp64, float((o32 != r32).sum())


@pytest.mark.golden
def test_documented_reference_ulps_are_measured():
    if not (LIDAR_DATA / "reference" / "runs_index.csv").is_file():
        pytest.skip("reference LiDAR data not found")
    text = " ".join((DOCS / "lidar.md").read_text().split())
    ulp, _ = _max_ulp("noise0", "nuscenes_1532402927647951_alpha0.1_stalebeta_gain", None)
    assert ulp == 3.0
    assert "by at most 2 ulp (3 ulp in `alpha0.1_stalebeta_gain`)" in text
    raw = [_max_ulp("batch_viewer", f"kitti_000000_RAWINTENSITY_alpha{a}_batch",
                    np.random.default_rng(42)) for a in ("0.03", "0.06")]
    assert [u for u, _ in raw] == [5.0, 3.0] and all(n32 == 0 for _, n32 in raw)
    assert "differ in float64 by at most 5 and 3 ulp" in text
    assert "bit-identical as float32" in text
