"""The CNN fog-density regressor (fogsim.estimate.cnn): the shipped weights load and rank a
density series of one street, the interval brackets the estimate, batches equal single images,
bad input and a missing torch give one-line errors, the CLI and folder mode use it, and the
training script runs end to end (``--quick``) and is deterministic for a seed."""

from __future__ import annotations

import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from fogsim.errors import FogsimDependencyError, FogsimInputError

from tests.conftest import load_script

REPO = Path(__file__).resolve().parents[2]
MORS = (30.0, 100.0, 300.0, 1000.0)


def spearman(a, b) -> float:
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


@pytest.fixture(scope="module")
def series():
    """One held-out street (seed 1003, not a training street) fogged by fogsim's physical mode at
    MOR 30 / 100 / 300 / 1000 m, 256 x 128."""
    from fogsim import Fog
    from fogsim.image import PHYSICAL, ImageGeometry, fog_image
    from fogsim.scene import generate_street_scene, render_camera

    v = render_camera(generate_street_scene(1003), width=256, height=128)
    geo = ImageGeometry.from_depth(v.z_depth_m, v.intrinsics)
    return np.stack([fog_image(v.rgb_srgb, geo, Fog.from_mor(m), PHYSICAL).foggy for m in MORS])


def test_shipped_weights_are_small_and_documented():
    from fogsim.estimate.cnn import DEFAULT_WEIGHTS, file_sha256, weights_metadata

    assert DEFAULT_WEIGHTS.is_file() and DEFAULT_WEIGHTS.stat().st_size <= 2 * 1024 * 1024
    meta = weights_metadata()
    assert meta["command"].startswith("python scripts/train_fog_regressor.py")
    assert meta["recipe"]["data_source"] == "physical" and isinstance(meta["recipe"]["seed"], int)
    assert meta["weights_sha256"] == file_sha256(DEFAULT_WEIGHTS)
    held = meta["held_out"]["pt_day"]  # metrics on held-out path-traced frames are recorded
    assert held["frames"] > 0 and min(held["scenes"]) >= 1000 > meta["recipe"]["train_scene_seeds"][1]


def test_shipped_weights_rank_a_density_series(series):
    pytest.importorskip("torch")
    from fogsim.estimate.cnn import estimate_mor_cnn

    est = estimate_mor_cnn(series)
    assert est.mor_m.shape == (4,) and est.method == "cnn"
    assert spearman(MORS, est.mor_m) > 0.9
    # denser fog, a smaller MOR; and within a factor of 2.5 of the truth on this in-domain series
    assert np.all(np.abs(np.log(est.mor_m / np.array(MORS))) < math.log(2.5)), est.mor_m
    lo, hi = est.mor_ci95
    assert np.all(lo < est.mor_m) and np.all(est.mor_m < hi)
    assert np.allclose(est.beta_per_m, math.log(20.0) / est.mor_m)


def test_single_image_batch_and_dtypes_agree(series):
    pytest.importorskip("torch")
    from fogsim.estimate.cnn import estimate_mor_cnn

    batch = estimate_mor_cnn(series)
    one = estimate_mor_cnn(series[1])
    assert isinstance(one.mor_m, float) and one.mor_m == pytest.approx(batch.mor_m[1], rel=1e-5)
    as_float = estimate_mor_cnn(series[1].astype(np.float32) / 255.0)
    assert as_float.mor_m == pytest.approx(one.mor_m, rel=1e-5)
    as16 = estimate_mor_cnn(series[1].astype(np.uint16) * 257)
    assert as16.mor_m == pytest.approx(one.mor_m, rel=1e-4)
    wide = estimate_mor_cnn(series[1], level=0.99)
    assert wide.mor_ci95[0] < one.mor_ci95[0] and wide.mor_ci95[1] > one.mor_ci95[1]
    d = one.to_dict()
    assert json.loads(json.dumps(d))["method"] == "cnn" and len(d["mor_ci95"]) == 2


@pytest.mark.parametrize("bad, what", [
    (np.zeros((64, 128), np.uint8), "shape"),
    (np.zeros((64, 128, 4), np.uint8), "shape"),
    (np.zeros((0, 64, 128, 3), np.uint8), "shape"),
    (np.full((64, 128, 3), 2.0), "expected sRGB-encoded values in \\[0, 1\\]"),
    (np.full((64, 128, 3), np.nan), "NaN"),
    (np.zeros((64, 128, 3), np.int32), "dtype"),
])
def test_bad_images_are_refused(bad, what):
    pytest.importorskip("torch")
    from fogsim.estimate.cnn import estimate_mor_cnn

    with pytest.raises(FogsimInputError, match=what) as e:
        estimate_mor_cnn(bad)
    assert "image_srgb" in str(e.value) and "\n" not in str(e.value)


def test_bad_level_and_missing_weights_are_refused(tmp_path):
    pytest.importorskip("torch")
    from fogsim.estimate.cnn import estimate_mor_cnn

    img = np.zeros((64, 128, 3), np.uint8)
    with pytest.raises(FogsimInputError, match="level"):
        estimate_mor_cnn(img, level=1.5)
    with pytest.raises(FogsimInputError, match="file not found"):
        estimate_mor_cnn(img, weights=tmp_path / "none.npz")
    junk = tmp_path / "junk.npz"
    np.savez(junk, w=np.zeros(3))
    with pytest.raises(FogsimInputError, match="do not match the network"):
        estimate_mor_cnn(img, weights=junk)
    for name, write in (("text.npz", lambda p: p.write_text("not weights")),
                        ("one.npy", lambda p: np.save(p, np.zeros(3)))):
        write(tmp_path / name)
        with pytest.raises(FogsimInputError, match="not a .npz archive; expected the fog regressor"):
            estimate_mor_cnn(img, weights=tmp_path / name)
    (tmp_path / "junk.json").write_text("{broken")
    with pytest.raises(FogsimInputError, match="not valid JSON"):
        estimate_mor_cnn(img, weights=junk)


def test_missing_torch_is_a_dependency_error(monkeypatch):
    from fogsim.estimate import cnn

    monkeypatch.setitem(sys.modules, "torch", None)  # import torch -> ImportError
    with pytest.raises(FogsimDependencyError, match=r"pip install 'fogsim\[torch\]'"):
        cnn.estimate_mor_cnn(np.zeros((64, 128, 3), np.uint8))
    with pytest.raises(FogsimDependencyError):
        cnn.build_network()


def test_cli_and_folder_mode(series, tmp_path, capsys):
    pytest.importorskip("torch")
    from fogsim.cli.main import main
    from fogsim.estimate import estimate_folder, estimate_mor_cnn
    from fogsim.io.images import write_image

    for m, img in zip(MORS, series):
        write_image(tmp_path / "imgs" / f"mor_{m:g}.png", img)
    rc = main(["estimate", str(tmp_path / "imgs" / "mor_100.png"), "--method", "cnn", "--json", "--no-fade"])
    rec = json.loads(capsys.readouterr().out)
    assert rc == 0 and rec["method"] == "cnn"
    assert rec["mor_m"] == pytest.approx(estimate_mor_cnn(series[1]).mor_m, rel=1e-5)
    assert main(["estimate", str(tmp_path / "imgs" / "mor_100.png"), "--method", "cnn",
                 "--depth", str(tmp_path / "d.npy")]) == 2
    assert "--method cnn" in capsys.readouterr().err
    rows = estimate_folder(tmp_path / "imgs", method="cnn", fade=False, truth="filenames", progress=False)
    assert [r["method"] for r in rows] == ["cnn"] * 4
    by = {r["true_mor_m"]: r["mor_m"] for r in rows}
    assert spearman(list(by), list(by.values())) > 0.9
    with pytest.raises(FogsimInputError, match="method"):
        estimate_folder(tmp_path / "imgs", method="nn", progress=False)


def _script():
    return load_script("train_fog_regressor")


def test_training_script_quick_is_deterministic(tmp_path):
    torch = pytest.importorskip("torch")
    pytest.importorskip("albumentations")
    from fogsim.estimate.cnn import estimate_mor_cnn

    threads, determ = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    try:
        script = _script()
        for name, seed in (("a", 3), ("b", 3), ("c", 4)):
            assert script.main(["--quick", "--quiet", "--seed", str(seed),
                                "--out", str(tmp_path / f"{name}.npz")]) == 0
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(determ)
    load = lambda n: dict(np.load(tmp_path / f"{n}.npz"))
    a, b, c = load("a"), load("b"), load("c")
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    assert not all(np.array_equal(a[k], c[k]) for k in a if a[k].dtype.kind == "f")
    meta = json.loads((tmp_path / "a.json").read_text())
    assert meta["recipe"]["seed"] == 3 and meta["held_out"]["raster_day"]["frames"] > 0
    assert "--quick" in meta["command"] and len(meta["train_nll_per_epoch"]) == 2
    # the written weights are loadable by the package
    est = estimate_mor_cnn(np.zeros((64, 128, 3), np.uint8), weights=tmp_path / "a.npz")
    assert math.isfinite(est.mor_m) and est.mor_m > 0


def test_overlay_mapping_is_monotone():
    script = _script()
    coefs = [script.overlay_coef(m, (20.0, 1000.0)) for m in (20.0, 50.0, 150.0, 400.0, 1000.0)]
    assert coefs[0] == pytest.approx(1.0) and coefs[-1] == pytest.approx(0.1)
    assert all(a > b for a, b in itertools.pairwise(coefs))
