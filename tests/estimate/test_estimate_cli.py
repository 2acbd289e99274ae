"""``fogsim estimate`` end to end: one image (depth, disparity + camera JSON, clear image, JSON
out), a folder with a report and a plot, and the bad-input contract (exit 2, one line on stderr
naming the file or option, no output)."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from fogsim import Fog
from fogsim.image.pipeline import PHYSICAL, ImageGeometry, fog_image
from fogsim.io.images import write_image
from tests.estimate.conftest import street
from tests.checks import run_cli as run

BETA = 0.02


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    v = street(1, 256, 128)
    r = fog_image(v.rgb_srgb, ImageGeometry.from_depth(v.z_depth_m, v.intrinsics),
                  Fog.from_beta(BETA), PHYSICAL)
    write_image(root / "foggy.png", r.foggy)
    write_image(root / "clear.png", v.rgb_srgb)
    np.save(root / "dist.npy", v.distance_m)
    np.save(root / "z.npy", v.z_depth_m)
    k = v.intrinsics
    cam = {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "baseline_m": 0.5}
    (root / "cam.json").write_text(json.dumps(cam))
    # a Cityscapes-style 16-bit disparity PNG of the same view: p = 256 B fx / z + 1, sky p = 1
    with np.errstate(divide="ignore"):
        disp = np.where(np.isfinite(v.z_depth_m), 0.5 * k.fx / v.z_depth_m, 0.0)
    p = np.clip(np.rint(disp * 256.0) + 1, 1, 65535).astype(np.uint16)
    cv2.imwrite(str(root / "disparity.png"), p)
    np.save(root / "disparity_as_depth.npy", disp)
    return root


def test_one_image_with_depth_clear_and_json(files, capsys, tmp_path):
    rc, out, err = run(["estimate", files / "foggy.png", "--depth", files / "dist.npy",
                        "--depth-kind", "distance", "--clear", files / "clear.png", "--json"], capsys)
    assert rc == 0 and err == "", err
    rec = json.loads(out)
    assert abs(rec["beta_per_m"] / BETA - 1) < 0.03 and rec["method"] == "clear_regression"
    assert rec["mor_m"] == pytest.approx(math.log(20) / rec["beta_per_m"])
    assert rec["fade_density"] > 0 and len(rec["beta_ci95"]) == 2
    # z-depth + camera JSON, no clear image, a JSON file and a CSV report
    rc, out, err = run(["estimate", files / "foggy.png", "--depth", files / "z.npy", "--camera",
                        files / "cam.json", "--json", tmp_path / "e.json", "-o", tmp_path / "e.csv",
                        "--ci", "jacobian"], capsys)
    assert rc == 0 and "MOR" in out and "dark_channel_profile" in out, (out, err)
    rec = json.loads((tmp_path / "e.json").read_text())
    assert abs(rec["beta_per_m"] / BETA - 1) < 0.15
    with open(tmp_path / "e.csv", newline="") as f:
        row = next(csv.DictReader(f))
    assert float(row["beta_per_m"]) == pytest.approx(rec["beta_per_m"], rel=1e-5)


def test_disparity_and_camera_like_fogsim_image(files, capsys):
    rc, out, err = run(["estimate", files / "foggy.png", "--disparity", files / "disparity.png",
                        "--camera", files / "cam.json", "--clear", files / "clear.png", "--json",
                        "--no-fade"], capsys)
    assert rc == 0, err
    rec = json.loads(out)
    assert abs(rec["beta_per_m"] / BETA - 1) < 0.05 and "fade_density" not in rec


def test_no_depth_gives_the_fade_density(files, capsys):
    rc, out, err = run(["estimate", files / "foggy.png"], capsys)
    assert rc == 0 and err == "" and "FADE density" in out and "MOR" not in out


def test_folder_report_and_plot(files, capsys, tmp_path):
    imgs, depth = tmp_path / "imgs", tmp_path / "depth"
    imgs.mkdir()
    depth.mkdir()
    v = street(1, 256, 128)
    geo = ImageGeometry.from_distance(v.distance_m)
    for mor in (300, 100):
        write_image(imgs / f"street_mor_{mor}.png",
                    fog_image(v.rgb_srgb, geo, Fog.from_mor(mor), PHYSICAL).foggy)
        np.save(depth / f"street_mor_{mor}.npy", v.distance_m)
    rc, out, err = run(["estimate", "--folder", imgs, "--depth-dir", depth, "--depth-kind",
                        "distance", "--truth", "filenames", "--report", tmp_path / "r.csv",
                        "--plot", tmp_path / "p.png", "--n-boot", "20"], capsys)
    assert rc == 0, err
    assert "2 images, 2 estimated" in out and "estimate" in err  # the tqdm bar on stderr
    with open(tmp_path / "r.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["file"] for r in rows} == {"street_mor_300.png", "street_mor_100.png"}
    assert all(abs(float(r["mor_error"])) < 0.2 for r in rows)
    assert (tmp_path / "p.png").stat().st_size > 1000


@pytest.mark.parametrize("case, needle", [
    (["--depth", "{f}/dist.npy"], "z-depth needs intrinsics"),  # z by default
    (["--depth", "{f}/disparity_as_depth.npy", "--depth-kind", "distance"], "disparity"),
    (["--depth", "{f}/dist.npy", "--depth-kind", "distance", "--clear", "{f}/small.png"], "small.png"),
    (["--depth", "{f}/short.npy", "--depth-kind", "distance"], "short.npy"),
    (["--depth", "{f}/sky.npy", "--depth-kind", "distance"], "sky.npy"),
    (["--disparity", "{f}/disparity.png"], "--disparity needs --camera"),
    (["--depth", "{f}/missing.npy", "--depth-kind", "distance"], "missing.npy"),
    (["--depth", "{f}/dist.npy", "--depth-kind", "distance", "-o", "{f}/out.txt"], "-o"),
    (["--depth-dir", "{f}"], "--depth-dir"),
    (["--space", "lab"], "--space"),
])
def test_bad_input_is_one_line_exit_2(files, capsys, tmp_path, case, needle):
    write_image(files / "small.png", np.zeros((10, 10, 3), np.uint8))
    np.save(files / "short.npy", np.ones((5, 5)) * 20)
    np.save(files / "sky.npy", np.full((128, 256), np.inf))
    argv = ["estimate", files / "foggy.png"] + [a.format(f=files) for a in case] + \
        ["--json", tmp_path / "never.json"]
    rc, out, err = run(argv, capsys)
    assert rc == 2, (rc, out, err)
    assert len(err.strip().splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "never.json").exists()


def test_folder_needs_a_report_and_plot_needs_truth(files, capsys, tmp_path):
    rc, _, err = run(["estimate", "--folder", files], capsys)
    assert rc == 2 and "--report" in err
    rc, _, err = run(["estimate", "--folder", files, "--report", tmp_path / "r.csv", "--plot",
                      tmp_path / "p.png"], capsys)
    assert rc == 2 and "--truth" in err and not (tmp_path / "r.csv").exists()
    rc, _, err = run(["estimate"], capsys)
    assert rc == 2 and "IMAGE or --folder" in err


def test_help_and_subprocess(files):
    r = subprocess.run([sys.executable, "-m", "fogsim", "estimate", "--help"], capture_output=True,
                       text=True, timeout=120, check=False)
    assert r.returncode == 0 and "--folder" in r.stdout and "--disparity" in r.stdout
    r = subprocess.run([sys.executable, "-m", "fogsim", "estimate", str(files / "foggy.png"),
                        "--depth", str(files / "short.npy"), "--depth-kind", "distance"],
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_directional_method_end_to_end(capsys, tmp_path):
    # 16-bit sRGB PNGs of a model image (directional airlight, dimming, wide-angle extinction):
    # the CLI decodes them to linear light and recovers beta; camera-frame ray directions suffice
    from fogsim.camera.geometry import ray_directions
    from fogsim.physics.color import linear_to_srgb
    from tests.estimate.test_directional import _model

    v = street(1, 160, 80)
    k = v.intrinsics
    clear = np.asarray(v.rgb_linear, np.float64) * 0.8
    beta = 0.02
    dirs = ray_directions(clear.shape[:2], k)
    foggy = _model(clear, v.distance_m, dirs, 1.0 / k.fx, beta, 0.87)
    for name, img in (("f.png", foggy), ("c.png", clear)):
        write_image(tmp_path / name, np.rint(linear_to_srgb(np.clip(img, 0, 1)) * 65535).astype(np.uint16))
    np.save(tmp_path / "d.npy", v.distance_m)
    cam = {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}
    (tmp_path / "cam.json").write_text(json.dumps(cam))
    base = ["estimate", tmp_path / "f.png", "--depth", tmp_path / "d.npy", "--depth-kind", "distance",
            "--clear", tmp_path / "c.png", "--camera", tmp_path / "cam.json", "--method", "directional"]
    rc, out, err = run(base + ["--json"], capsys)
    assert rc == 0 and err == "", err
    rec = json.loads(out)
    assert rec["method"] == "directional" and rec["phase_g"] == 0.87
    assert rec["beta_per_m"] == pytest.approx(beta, rel=0.02)
    assert rec["wide_angle_beta_per_m"] < rec["beta_per_m"]
    lo, hi = rec["beta_ci95"]  # the block bootstrap with the model's error (0.15 in ln beta)
    assert lo < beta < hi and 1.5 < hi / lo < 2.5
    assert rec["mor_ci95"] == pytest.approx([math.log(20) / hi, math.log(20) / lo])
    rc, out, err = run(base + ["--phase-g", "none", "-o", tmp_path / "r.csv", "--n-boot", "20"], capsys)
    assert rc == 0 and "directional" in out and "(95 % " in out, (out, err)
    with open(tmp_path / "r.csv", newline="") as f:
        row = next(csv.DictReader(f))
    assert float(row["beta_per_m"]) < 0.9 * beta  # without the factor: the apparent extinction
    assert float(row["beta_ci_low"]) < float(row["beta_per_m"]) < float(row["beta_ci_high"])
    rc, out, err = run(base + ["--json", "--ci", "none"], capsys)
    assert rc == 0 and all(v is None or math.isnan(v) for v in json.loads(out)["beta_ci95"]), out
    for extra, needle in ((["--phase-g", "2"], "--phase-g"), (["--airlight", "1,1,1"], "--airlight")):
        rc, out, err = run(base + extra, capsys)
        assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    rc, out, err = run(base[:8] + base[10:], capsys)  # no camera
    assert rc == 2 and "--camera" in err, err
    # a camera calibrated for another image size: its ray directions would be wrong (was fitted)
    (tmp_path / "cam2.json").write_text(json.dumps({**cam, "width": 100, "height": 50}))
    rc, out, err = run(base[:9] + [tmp_path / "cam2.json"] + base[10:], capsys)
    assert rc == 2 and "size 160x80 does not match the camera calibration 100x50" in err, err


def test_directional_method_over_a_folder(capsys, tmp_path):
    # the batch path of --method directional: the same fit per image, a row per image in the report
    from fogsim.camera.geometry import ray_directions
    from fogsim.physics.color import linear_to_srgb
    from tests.estimate.test_directional import _model

    v = street(1, 96, 48)
    k = v.intrinsics
    clear = np.asarray(v.rgb_linear, np.float64) * 0.8
    dirs = ray_directions(clear.shape[:2], k)
    for sub in ("f", "c", "d"):
        (tmp_path / sub).mkdir()
    betas = {"a": 0.01, "b": 0.03}
    for name, beta in betas.items():
        foggy = _model(clear, v.distance_m, dirs, 1.0 / k.fx, beta, 0.87)
        for sub, img in (("f", foggy), ("c", clear)):
            write_image(tmp_path / sub / f"{name}.png",
                        np.rint(linear_to_srgb(np.clip(img, 0, 1)) * 65535).astype(np.uint16))
        np.save(tmp_path / "d" / f"{name}.npy", v.distance_m)
    (tmp_path / "cam.json").write_text(json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
    base = ["estimate", "--folder", tmp_path / "f", "--depth-dir", tmp_path / "d", "--depth-kind", "distance",
            "--clear-dir", tmp_path / "c", "--camera", tmp_path / "cam.json", "--method", "directional",
            "-o", tmp_path / "r.csv", "--no-progress"]
    rc, out, err = run(base, capsys)
    assert rc == 0, err
    with open(tmp_path / "r.csv", newline="") as f:
        rows = {r["file"]: r for r in csv.DictReader(f)}
    for name, beta in betas.items():
        r = rows[f"{name}.png"]
        assert r["method"] == "directional" and r["error"] == ""
        assert float(r["beta_per_m"]) == pytest.approx(beta, rel=0.03)
        assert float(r["mor_ci_low"]) < float(r["mor_m"]) < float(r["mor_ci_high"])
    rc, out, err = run(base + ["--ci", "jacobian"], capsys)
    assert rc == 2 and "--ci" in err and len(err.strip().splitlines()) == 1, err
    rc, out, err = run(base[:9] + base[11:], capsys)  # no camera
    assert rc == 2 and "--camera" in err and len(err.strip().splitlines()) == 1, err
    rc, out, err = run(base + ["--space", "srgb"], capsys)
    assert rc == 2 and "--space" in err, err
