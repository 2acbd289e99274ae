"""The generic paired-folders generator."""

from __future__ import annotations

import json

import numpy as np

from fogsim.cli.main import main as fogsim_main
from fogsim.datasets.folders import run_folders
from fogsim.io.images import read_rgb, write_image


def make_pairs(tmp_path):
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    rng = np.random.default_rng(1)
    for name in ("seq0/000", "seq0/001", "seq1/000"):
        write_image(imgs / f"{name}.png", rng.integers(0, 256, (20, 30, 3), dtype=np.uint8))
        (deps / name).parent.mkdir(parents=True, exist_ok=True)
        np.save(deps / f"{name}.npy", np.linspace(5, 200, 600).reshape(20, 30))
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"fx": 30.0, "fy": 30.0, "cx": 14.5, "cy": 9.5}))
    return imgs, deps, cam


def test_folders_end_to_end_and_resume(tmp_path):
    imgs, deps, cam = make_pairs(tmp_path)
    out = tmp_path / "out"
    s = run_folders(imgs, deps, out, mors=[100, 30], camera=str(cam), transmittance=True, progress=False)
    assert (s["done"], s["failed"]) == (3, 0)
    a = read_rgb(out / "mor_30/seq1/000.png")
    b = read_rgb(out / "mor_100/seq1/000.png")
    clear = read_rgb(imgs / "seq1/000.png")
    # denser fog moves every pixel closer to the airlight than lighter fog does
    assert np.abs(a.astype(int) - clear).mean() > np.abs(b.astype(int) - clear).mean()
    assert (out / "transmittance_mor_30/seq0/001.png").is_file()
    s = run_folders(imgs, deps, out, mors=[100, 30], camera=str(cam), transmittance=True, progress=False)
    assert (s["skipped"], s["done"]) == (3, 0)


def test_missing_depth_is_a_reported_failure(tmp_path, capsys):
    imgs, deps, cam = make_pairs(tmp_path)
    (deps / "seq0/001.npy").unlink()
    rc = fogsim_main(["folders", str(imgs), str(deps), "--out", str(tmp_path / "o"), "--mor", "50",
                      "--camera", str(cam), "--no-progress"])
    assert rc == 1
    assert "seq0/001" in capsys.readouterr().err
    assert (tmp_path / "o/mor_50/seq0/000.png").is_file()


def test_symlinked_image_folders_are_followed_once(tmp_path):
    """A dataset assembled from links: a symlinked sub-folder of IMAGES was skipped without a
    word; a link to a folder above must not loop."""
    imgs, deps, cam = make_pairs(tmp_path)
    elsewhere = tmp_path / "elsewhere" / "city2"
    write_image(elsewhere / "b.png", np.full((20, 30, 3), 90, np.uint8))
    (imgs / "city2").symlink_to(elsewhere, target_is_directory=True)
    (imgs / "seq0" / "loop").symlink_to(imgs, target_is_directory=True)  # back to the root
    (deps / "city2").mkdir()
    np.save(deps / "city2" / "b.npy", np.full((20, 30), 40.0))
    out = tmp_path / "out"
    s = run_folders(imgs, deps, out, mors=[50], camera=str(cam), progress=False)
    assert (s["done"], s["failed"]) == (4, 0)
    assert (out / "mor_50/city2/b.png").is_file()


def test_depth_scale_refuses_a_folder_mixing_depth_images_and_arrays(tmp_path, capsys):
    """--depth-scale multiplies every depth file: on a folder of 1/256 m PNGs and metric .npy
    it silently shrank the arrays 256 times (almost no fog)."""
    imgs, deps, cam = make_pairs(tmp_path)
    write_image(deps / "seq1/000.png", np.full((20, 30), 30 * 256, np.uint16))
    (deps / "seq1/000.npy").unlink()
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(tmp_path / "out"), "--mor", "50",
                      "--camera", str(cam), "--depth-scale", "0.00390625", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "--depth-scale" in err[0] and "000.png" in err[0] and "000.npy" in err[0], err
    assert not (tmp_path / "out" / "mor_50").exists()
    # one kind only: the scale applies
    for name in ("seq0/000", "seq0/001"):
        (deps / f"{name}.npy").unlink()
        write_image(deps / f"{name}.png", np.full((20, 30), 30 * 256, np.uint16))
    assert fogsim_main(["folders", str(imgs), str(deps), "-o", str(tmp_path / "out"), "--mor", "50",
                        "--camera", str(cam), "--depth-scale", "0.00390625", "--no-progress"]) == 0
