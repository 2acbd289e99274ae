"""End to end on the real Cityscapes frame: `fogsim cityscapes` with stereoscopic depth completion,
guided and DBF refinement, against the reference Octave run (statistical: the reference's depth
completion is RANSAC-seed dependent; thresholds from
docs/reference_algorithms.md#agreement-and-tolerances)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.cli.main import main as fogsim_main
from fogsim.io.images import read_image_raw
from tests.conftest import shared_path

FRAME = "hamburg_000000_046078"
pytestmark = pytest.mark.golden


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    src = shared_path("cityscapes", FRAME)
    root = tmp_path_factory.mktemp("cityscapes")
    for folder, suffix in (("leftImg8bit", "leftImg8bit.png"), ("rightImg8bit", "rightImg8bit.png"),
                           ("disparity", "disparity.png"), ("camera", "camera.json"),
                           ("gtFine", "gtFine_instanceIds.png")):
        d = root / folder / "train" / "hamburg"
        d.mkdir(parents=True)
        (d / f"{FRAME}_{suffix}").symlink_to(src / f"{FRAME}_{suffix}")
    out = tmp_path_factory.mktemp("foggy")
    rc = fogsim_main(["cityscapes", str(root), "--out", str(out), "--refine", "guided", "dbf",
                      "--beta", "0.005", "0.01", "0.02", "--no-progress"])
    assert rc == 0
    return src, out


@pytest.mark.parametrize("beta", ["0.005", "0.01", "0.02"])
@pytest.mark.parametrize("ours,ref", [("leftImg8bit_transmittance", "transmittance_stereogf"),
                                      ("leftImg8bit_transmittanceDBF", "transmittance_stereoDBF")])
def test_transmittance_statistically_matches_reference(generated, beta, ours, ref):
    src, out = generated
    a = read_image_raw(out / ours / "train" / "hamburg" / f"{FRAME}_leftImg8bit_transmittance_beta_{beta}.png")
    r = read_image_raw(src / "reference" / ref / f"{FRAME}_leftImg8bit_transmittance_beta_{beta}.png")
    d = np.abs(a.astype(int) - r.astype(int))
    assert (d / 255).mean() <= 0.01
    assert np.percentile(d / 255, 99) <= 0.2
    assert (d > 1).mean() <= 0.10


def test_released_names_and_depth_cache(generated):
    src, out = generated
    for folder in ("leftImg8bit_foggy", "leftImg8bit_foggyDBF"):
        for b in ("0.005", "0.01", "0.02"):
            assert (out / folder / "train" / "hamburg" / f"{FRAME}_leftImg8bit_foggy_beta_{b}.png").is_file()
    cache = out / "depth_stereoscopic" / "train" / "hamburg" / f"{FRAME}_depth_stereoscopic.npz"
    assert cache.is_file()
    rec = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()][-1]
    assert rec["status"] == "ok" and len(rec["outputs"]) == 12
    assert rec["airlight_pixel_rc"] == [117, 951]


def test_ground_fog_field_on_the_real_frame_clears_the_sky(tmp_path):
    """--fog-field on the real frame with its camera height and pitch: a 20 m deep ground fog
    leaves the sky and the tops of buildings far clearer than homogeneous fog of the same ground
    density, while the road ahead (rays that stay low) is as foggy."""
    src = shared_path("cityscapes", FRAME)
    root = tmp_path / "cs"
    for folder, suffix in (("leftImg8bit", "leftImg8bit.png"), ("rightImg8bit", "rightImg8bit.png"),
                           ("disparity", "disparity.png"), ("camera", "camera.json")):
        d = root / folder / "train" / "hamburg"
        d.mkdir(parents=True)
        (d / f"{FRAME}_{suffix}").symlink_to(src / f"{FRAME}_{suffix}")
    common = ["--completion", "nearest", "--refine", "guided", "--mor", "100", "--no-progress"]
    assert fogsim_main(["cityscapes", str(root), "-o", str(tmp_path / "g"), *common,
                        "--fog-field", "ground:scale_height_m=8,top_m=20"]) == 0
    assert fogsim_main(["cityscapes", str(root), "-o", str(tmp_path / "h"), *common]) == 0
    tg = read_image_raw(next((tmp_path / "g" / "leftImg8bit_transmittance").rglob("*.png"))).astype(float) / 255
    th = read_image_raw(next((tmp_path / "h" / "leftImg8bit_transmittance").rglob("*.png"))).astype(float) / 255
    assert tg.shape == th.shape == (1024, 2048)
    top, road = slice(0, 150), (slice(700, 800), slice(400, 1600))  # sky, building tops; road ahead
    assert tg[top].mean() > th[top].mean() + 0.2  # 0.32 vs 0.07 (MOR 100 m, ground fog 8 m, top 20 m)
    assert abs(tg[road].mean() - th[road].mean()) < 0.05


def test_cli_nearest_completion_is_the_reference_nearest_baseline(tmp_path):
    """`fogsim cityscapes --completion nearest` writes the reference's `nearest` variant: nearest
    fill and no filtering (>= 99.8 % of its transmittance PNG identical, the tie-breaking limit),
    in its own folder; `--refine guided` on top is a filtered image, not the baseline."""
    src = shared_path("cityscapes", FRAME)
    root = tmp_path / "cs"
    for folder, suffix in (("leftImg8bit", "leftImg8bit.png"), ("disparity", "disparity.png"),
                           ("camera", "camera.json")):
        d = root / folder / "train" / "hamburg"
        d.mkdir(parents=True)
        (d / f"{FRAME}_{suffix}").symlink_to(src / f"{FRAME}_{suffix}")
    common = ["--completion", "nearest", "--beta", "0.01", "--no-progress"]
    assert fogsim_main(["cityscapes", str(root), "-o", str(tmp_path / "n"), *common]) == 0
    assert fogsim_main(["cityscapes", str(root), "-o", str(tmp_path / "g"), *common, "--refine", "guided"]) == 0
    name = f"{FRAME}_leftImg8bit_transmittance_beta_0.01.png"
    ref = read_image_raw(src / "reference" / "transmittance_nearest" / name)
    assert not (tmp_path / "n" / "leftImg8bit_transmittance").exists()
    ours = read_image_raw(tmp_path / "n" / "leftImg8bit_transmittanceUnrefined" / "train" / "hamburg" / name)
    guided = read_image_raw(tmp_path / "g" / "leftImg8bit_transmittance" / "train" / "hamburg" / name)
    assert (ours == ref).mean() >= 0.998
    assert (guided == ref).mean() < 0.6
    foggy = tmp_path / "n" / "leftImg8bit_foggyUnrefined" / "train" / "hamburg" / f"{FRAME}_leftImg8bit_foggy_beta_0.01.png"
    assert foggy.is_file()
