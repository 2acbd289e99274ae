"""Reference mode against the deterministic and noisy LiDAR_fog_sim runs in ../shared/data/lidar.

Fog mask and kept rows must be bit-identical; fog rows' positions bit-identical; fog intensities
equal to float64 precision (76 of 84 noise-free runs are bit-identical by sha256; the rest differ
by up to 3 ulp -- 5 for the raw-intensity runs in float64 -- in the regenerated soft-return integral).
"""

from __future__ import annotations

import csv
import hashlib
import json

import numpy as np
import pytest

from fogsim.lidar.reference import HAHNER_STALE_BETA, hahner_beta, simulate_fog_reference

from .helpers import LIDAR_DATA, require_lidar_data


def _runs(folder: str) -> list[str]:
    index = LIDAR_DATA / "reference" / "runs_index.csv"
    if not index.is_file():
        return ["<missing>"]
    with open(index, newline="") as f:
        return [row["tag"] for row in csv.DictReader(f) if row["folder"] == f"reference/{folder}"]


def _load(folder: str, tag: str):
    data = require_lidar_data()
    meta = json.loads((data / "reference" / folder / f"{tag}.json").read_text())
    z = np.load(data / "reference" / folder / f"{tag}.npz")
    fed_name = meta["input_as_fed"]
    if fed_name.endswith(".npy"):
        fed = np.load(data / fed_name)
    else:  # RAWINTENSITY runs: the raw KITTI file
        fed = np.fromfile(data / "kitti_000000.bin", dtype=np.float32).reshape(-1, 4)
    ref = fed.astype(np.float64)
    ref[:, 3] = z["intensity"]
    ref[z["fog_mask"]] = z["fog_points"]
    return meta, fed, z["fog_mask"], ref


def _check(meta, fed, mask_ref, ref, rng):
    out, mask, info = simulate_fog_reference(
        fed, meta["alpha"], beta=meta["beta"], beta_0=meta["beta_0"], noise=meta["noise"],
        gain=meta["gain"], noise_variant=meta["noise_variant"], rng=rng)
    assert out.dtype == np.float64 and out.shape == fed.shape
    np.testing.assert_array_equal(mask, mask_ref)
    assert info.num_fog_responses == meta["num_fog"]
    keep = ~mask
    np.testing.assert_array_equal(out[keep], ref[keep])          # kept points: identical
    np.testing.assert_array_equal(out[mask, :3], ref[mask, :3])  # fog positions: identical
    np.testing.assert_allclose(out[mask, 3], ref[mask, 3], rtol=2e-15, atol=0)
    if fed.shape[1] > 4:
        np.testing.assert_array_equal(out[mask, 4], ref[mask, 4])
    if meta.get("gain") and "gain_factor" in meta:
        assert info.gain_factor == pytest.approx(meta["gain_factor"], rel=0, abs=0)
    return out


@pytest.mark.golden
@pytest.mark.parametrize("tag", _runs("noise0"))
def test_noise0_run(tag):
    meta, fed, mask_ref, ref = _load("noise0", tag)
    expected_beta = HAHNER_STALE_BETA if meta["beta_config"] == "stalebeta" else \
        hahner_beta(meta["alpha"])
    assert expected_beta == pytest.approx(meta["beta"], rel=1e-15)
    out = _check(meta, fed, mask_ref, ref, rng=None)
    if meta["num_fog"] and meta["alpha"] < 0.1:  # bit-identical rebuild of the whole array
        assert hashlib.sha256(out.tobytes()).hexdigest() == meta["sha256_float64_output"]


@pytest.mark.golden
@pytest.mark.parametrize("tag", _runs("batch_viewer"))
def test_noisy_run(tag):
    meta, fed, mask_ref, ref = _load("batch_viewer", tag)
    out = _check(meta, fed, mask_ref, ref, rng=np.random.default_rng(42))
    if "RAWINTENSITY" not in tag:  # the same RNG stream: bit-identical with noise on
        assert hashlib.sha256(out.tobytes()).hexdigest() == meta["sha256_float64_output"]
    fog_r = np.linalg.norm(out[mask_ref, :3], axis=1)
    if meta["num_fog"]:
        assert fog_r.min() == pytest.approx(meta["fog_range_min"], rel=1e-12)
        assert fog_r.max() == pytest.approx(meta["fog_range_max"], rel=1e-12)
    if meta["noise_variant"] == "v4" and meta["num_fog"]:  # documented bounds: +0..+10 m
        table_r = 4.4
        assert fog_r.min() >= table_r and fog_r.max() <= 4.71 + 10.0


@pytest.mark.golden
def test_noise_changes_positions_not_mask():
    meta, fed, mask_ref, ref = _load("noise0", "kitti_000000_alpha0.06_corrbeta_nogain")
    out, mask, _ = simulate_fog_reference(fed, 0.06, noise=10, noise_variant="v4",
                                          rng=np.random.default_rng(7))
    np.testing.assert_array_equal(mask, mask_ref)
    r = np.linalg.norm(out[mask, :3], axis=1)
    assert np.all(r >= 4.6023 - 1e-9) and np.all(r <= 4.6024 + 10.0)
