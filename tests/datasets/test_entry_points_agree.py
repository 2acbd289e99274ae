"""`fogsim image --completion stereoscopic` and `fogsim cityscapes` are one pipeline: the same
frame and seed give the same transmittance maps and foggy images, byte for byte."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from fogsim.cli.main import main as fogsim_main
from fogsim.datasets.cityscapes import frame_id_of
from fogsim.io.images import read_image_raw

from tests.conftest import shared_path

from .test_cityscapes_dataset import make_tree



def _compare(root: Path, split: str, city: str, fid: str, tmp: Path, betas=("0.01", "0.02"), seed="3"):
    out = tmp / "ds"
    assert fogsim_main(["cityscapes", str(root), "-o", str(out), "--beta", *betas, "--seed", seed,
                        "--split", split, "--no-progress"]) == 0
    # the single-image CLI on copies of the files in another folder: the frame id, not the path,
    # keys the completion's generator
    loose = tmp / "loose"
    loose.mkdir()
    files = {}
    for folder, suffix in (("leftImg8bit", "leftImg8bit.png"), ("rightImg8bit", "rightImg8bit.png"),
                           ("disparity", "disparity.png"), ("camera", "camera.json")):
        src = root / folder / split / city / f"{fid}_{suffix}"
        files[folder] = loose / src.name
        shutil.copyfile(src, files[folder])
    assert frame_id_of(files["leftImg8bit"]) == fid
    assert fogsim_main(["image", str(files["leftImg8bit"]), "--right", str(files["rightImg8bit"]),
                        "--disparity", str(files["disparity"]), "--camera", str(files["camera"]),
                        "--completion", "stereoscopic", "--seed", seed, "--mode", "reference",
                        "--beta", *betas, "-o", str(tmp / "img" / "f_{beta}.png"),
                        "--transmittance", str(tmp / "img" / "t_{beta}.png")]) == 0
    for b in betas:
        for kind, folder, name in (("t", "leftImg8bit_transmittance", "transmittance"),
                                   ("f", "leftImg8bit_foggy", "foggy")):
            ds = read_image_raw(out / folder / split / city / f"{fid}_leftImg8bit_{name}_beta_{b}.png")
            one = read_image_raw(tmp / "img" / f"{kind}_{b}.png")
            np.testing.assert_array_equal(ds, one, err_msg=f"{kind} beta {b}")


def test_single_image_and_dataset_agree_on_a_synthetic_frame(tmp_path):
    root = make_tree(tmp_path / "cs")
    _compare(root, "val", "bonn", "bonn_000000_000019", tmp_path)


@pytest.mark.golden
def test_single_image_and_dataset_agree_on_the_real_frame(tmp_path):
    real = shared_path("cityscapes", "hamburg_000000_046078")
    root = tmp_path / "cs"
    fid = real.name
    for folder, suffix in (("leftImg8bit", "leftImg8bit.png"), ("rightImg8bit", "rightImg8bit.png"),
                           ("disparity", "disparity.png"), ("camera", "camera.json")):
        d = root / folder / "train" / "hamburg"
        d.mkdir(parents=True, exist_ok=True)
        (d / f"{fid}_{suffix}").symlink_to(real / f"{fid}_{suffix}")
    _compare(root, "train", "hamburg", fid, tmp_path, betas=("0.005", "0.01", "0.02"), seed="0")
