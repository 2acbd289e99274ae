"""Dual-reference cross-bilateral filter (Foggy Cityscapes-DBF) and the MATLAB rgb2lab constants."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import ndimage

from fogsim.errors import FogsimInputError
from fogsim.image import (
    dbf_labels_from_instance_ids,
    dual_bilateral_filter,
    fog_image,
    refine_transmittance,
    rgb_to_lab_matlab,
)
from tests.conftest import shared_path

FRAME = "hamburg_000000_046078"


# ---- golden: Foggy Cityscapes-DBF reproduced exactly from the reference completed depth --------
@pytest.fixture(scope="module")
def frame():
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_image_raw, read_rgb

    root = shared_path("cityscapes", FRAME)
    rgb = read_rgb(root / f"{FRAME}_leftImg8bit.png")
    cam = read_camera_json(root / f"{FRAME}_camera.json")
    depth = np.load(root / "reference" / f"{FRAME}_depth_stereoscopic_float64.npz")["depth_map"]
    ids = read_image_raw(root / f"{FRAME}_gtFine_instanceIds.png")
    meta = json.loads((root / "reference" / "meta_octave.json").read_text())
    return root, rgb, cam, depth, ids, meta


@pytest.mark.golden
def test_labels_count_matches_reference(frame):
    _, _, _, _, ids, meta = frame
    assert ids.dtype == np.uint16
    labels = dbf_labels_from_instance_ids(ids)
    assert labels.min() == 1 and labels.max() == meta["n_labels"] == 86
    assert np.unique(labels).size == 86


@pytest.mark.golden
@pytest.mark.parametrize("beta", [0.005, 0.01, 0.02])
def test_dbf_transmittance_png_identical(frame, beta):
    from fogsim.io.images import read_image_raw, read_rgb

    root, rgb, cam, depth, ids, meta = frame
    res = fog_image(rgb, depth, beta=beta, intrinsics=cam, mode="reference", refine="dbf",
                    instance_ids=ids)
    assert res.refine == "dbf"
    ref = read_image_raw(root / "reference" / "transmittance_stereoDBF"
                         / f"{FRAME}_leftImg8bit_transmittance_beta_{beta}.png")
    t8 = res.transmittance_uint8()
    assert t8.shape == ref.shape
    assert np.array_equal(t8, ref), f"{(t8 != ref).sum()} pixels differ"
    lo, hi = meta[f"stereoDBF_{int(beta * 1000)}_t_minmax"]
    assert res.transmittance.min() == pytest.approx(lo, abs=1e-12)
    assert res.transmittance.max() == pytest.approx(hi, abs=1e-12)
    if beta == 0.01:
        foggy_ref = read_rgb(root / "reference" / "foggy_stereoDBF"
                             / f"{FRAME}_leftImg8bit_foggy_beta_{beta}.png")
        assert np.array_equal(res.foggy, foggy_ref), f"{(res.foggy != foggy_ref).sum()} values differ"


# ---- synthetic properties ------------------------------------------------------------------------
def _scene(h=70, w=90, seed=0):
    rng = np.random.default_rng(seed)
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, : w // 2] = (200, 40, 40)
    rgb[:, w // 2:] = (30, 90, 220)
    rgb = np.clip(rgb.astype(int) + rng.integers(-25, 26, rgb.shape), 0, 255).astype(np.uint8)
    labels = np.ones((h, w), np.int32)
    labels[h // 2:, :] = 2
    t0 = np.exp(-0.01 * np.linspace(5, 300, h * w).reshape(h, w))
    return t0, rgb, labels


def _dense_dbf(t0, rgb, labels, sig_s=20.0, sig_r=0.1, lam=5.0):
    """Straight dense statement of the DBF (full 5-D grid), for small images only.

    docs/reference_algorithms.md#dual-reference-cross-bilateral-filter
    """
    h, w = t0.shape
    C = rgb_to_lab_matlab(rgb) / 100.0
    C[..., 1] -= C[..., 1].min()
    C[..., 2] -= C[..., 2].min()
    cmin = C.reshape(-1, 3).min(0)
    cmax = C.reshape(-1, 3).max(0)
    ii, jj = np.mgrid[0:h, 0:w].astype(float)
    q = [ii / sig_s, jj / sig_s] + [(C[..., k] - cmin[k]) / sig_r for k in range(3)]
    cells = [np.floor(v + 0.5).astype(int) + 3 for v in q]
    sizes = [int((h - 1) // sig_s) + 7, int((w - 1) // sig_s) + 7] + [
        int(np.floor((cmax[k] - cmin[k]) / sig_r)) + 7 for k in range(3)]
    k1 = np.exp(-0.5 * np.array([1.0, 0.0, 1.0]))
    k1 /= k1.sum()

    ok = ~np.isnan(t0.ravel())  # NaN counts with weight 0

    def grid(idx, shape, axes):
        flat = np.ravel_multi_index(idx, shape).ravel()[ok]
        n = np.bincount(flat, t0.ravel()[ok], int(np.prod(shape))).reshape(shape)
        d = np.bincount(flat, None, int(np.prod(shape))).reshape(shape).astype(float)
        for ax in axes:
            n = ndimage.convolve1d(n, k1, axis=ax, mode="constant")
            d = ndimage.convolve1d(d, k1, axis=ax, mode="constant")
        return n, d

    pos = [v.ravel() + 3 for v in q]
    nl, wl = grid((cells[0], cells[1], labels), tuple(sizes[:2]) + (labels.max() + 1,), (0, 1))
    co = np.stack(pos[:2] + [labels.ravel().astype(float)])
    NL = ndimage.map_coordinates(nl, co, order=1)
    WL = ndimage.map_coordinates(wl, co, order=1)
    nc, wc = grid(tuple(cells), tuple(sizes), range(5))
    NC = ndimage.map_coordinates(nc, np.stack(pos), order=1)
    WC = ndimage.map_coordinates(wc, np.stack(pos), order=1)
    return ((NL + lam * NC) / (WL + lam * WC)).reshape(h, w)


def test_matches_dense_statement_of_the_spec():
    t0, rgb, labels = _scene()
    t = dual_bilateral_filter(t0, rgb, labels)
    np.testing.assert_allclose(t, _dense_dbf(t0, rgb, labels), rtol=0, atol=1e-14)
    t2 = dual_bilateral_filter(t0, rgb, labels, sigma_s_px=7, sigma_r=0.05, lam=2.0)
    np.testing.assert_allclose(t2, _dense_dbf(t0, rgb, labels, 7.0, 0.05, 2.0), rtol=0, atol=1e-14)
    assert np.abs(t2 - t).max() > 1e-3  # the parameters are used


def test_nan_pixels_count_with_weight_zero():
    """NaN t0 pixels are left out of the grids; a uniquely coloured NaN patch is sliced from
    cells outside every box (the checked slicing path) and gets its neighbours' values."""
    t0, rgb, labels = _scene()
    t0 = t0.copy()
    rgb = rgb.copy()
    t0[10:14, 20:25] = np.nan
    rgb[10:14, 20:25] = (0, 255, 0)
    t = dual_bilateral_filter(t0, rgb, labels)
    assert np.isfinite(t).all()
    np.testing.assert_allclose(t, _dense_dbf(t0, rgb, labels), rtol=0, atol=1e-14)


def test_constant_t0_stays_constant():
    _, rgb, labels = _scene()
    t = dual_bilateral_filter(np.full(labels.shape, 0.37), rgb, labels)
    np.testing.assert_allclose(t, 0.37, rtol=0, atol=1e-14)


def test_output_is_within_input_range_and_smooths():
    t0, rgb, labels = _scene(seed=3)
    noisy = np.clip(t0 + np.random.default_rng(1).normal(0, 0.05, t0.shape), 0, 1)
    t = dual_bilateral_filter(noisy, rgb, labels)
    assert t.min() >= noisy.min() - 1e-15 and t.max() <= noisy.max() + 1e-15
    assert np.abs(np.diff(t, axis=1)).mean() < 0.5 * np.abs(np.diff(noisy, axis=1)).mean()


def test_edges_of_labels_and_colour_are_preserved():
    """A step in t0 that coincides with a label and colour edge is kept far sharper than a blur."""
    h, w = 60, 120
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, w // 2:] = 255
    labels = np.ones((h, w), np.int32)
    labels[:, w // 2:] = 2
    t0 = np.where(np.arange(w) < w // 2, 0.2, 0.9) * np.ones((h, 1))
    t = dual_bilateral_filter(t0, rgb, labels)
    np.testing.assert_allclose(t[:, : w // 2], 0.2, atol=1e-12)
    np.testing.assert_allclose(t[:, w // 2:], 0.9, atol=1e-12)


def test_labels_from_instance_ids_with_out_of_roi():
    ids = np.full((8, 10), 7, np.uint16)
    ids[:, 6:] = 26001          # a car instance
    ids[5:, :3] = 24000         # a person (instance id >= 1000)
    ids[0:2, 0:3] = 3           # 'out of roi', nearest pixels are id 7 (below) ...
    ids[0:2, 7:10] = 3          # ... and the car (below)
    lab = dbf_labels_from_instance_ids(ids)
    assert lab.dtype == np.int32 and lab.shape == ids.shape
    # distinct ids sorted ascending: 7 -> 1, 24000 -> 2, 26001 -> 3 (3 itself is gone)
    expected = np.where(ids == 7, 1, np.where(ids == 24000, 2, 3))
    expected[0:2, 0:3] = 1
    expected[0:2, 7:10] = 3
    np.testing.assert_array_equal(lab, expected)
    ids2 = ids.copy()
    ids2[:, 8:] = 26005         # a second car: own label normally, merged with merge_instances
    assert dbf_labels_from_instance_ids(ids2).max() == 4
    m = dbf_labels_from_instance_ids(ids2, merge_instances=True)
    assert m.max() == 3  # classes 7, 24, 26
    assert len(np.unique(m[:, 6:])) == 1


def test_rgb_to_lab_matlab_known_values():
    lab = rgb_to_lab_matlab(np.array([[[255, 255, 255], [0, 0, 0]]], np.uint8))
    assert lab.dtype == np.float64
    assert lab[0, 0, 0] == pytest.approx(100.0, abs=1e-9)
    np.testing.assert_allclose(lab[0, 0, 1:], 0.0, atol=0.02)
    np.testing.assert_array_equal(lab[0, 1], [0.0, 0.0, 0.0])
    skimage_color = pytest.importorskip("skimage.color")
    rng = np.random.default_rng(0)
    cols = np.vstack([rng.integers(0, 256, (50, 3)), [[255, 0, 0], [0, 255, 0], [0, 0, 255],
                                                     [128, 128, 128], [10, 5, 3]]]).astype(np.uint8)
    ours = rgb_to_lab_matlab(cols)
    sk = skimage_color.rgb2lab(cols[None] / 255.0)[0]  # CIE/IEC constants: close, not equal
    np.testing.assert_allclose(ours, sk, atol=5e-2)
    assert np.abs(ours - sk).mean() < 1e-2 and np.abs(ours - sk).max() > 1e-6
    # float input in [0, 1] gives the same values as uint8
    np.testing.assert_array_equal(rgb_to_lab_matlab(cols / 255.0), ours)


def test_pipeline_and_refine_transmittance():
    t0, rgb, labels = _scene()
    direct = dual_bilateral_filter(t0, rgb, labels)
    np.testing.assert_array_equal(refine_transmittance(t0, rgb, "dbf", labels=labels), direct)
    ids = np.where(labels == 1, 7, 26001).astype(np.uint16)
    np.testing.assert_array_equal(refine_transmittance(t0, rgb, "dbf", instance_ids=ids), direct)
    res = fog_image(rgb, distance_m=-np.log(t0) / 0.01, beta=0.01, mode="reference",
                    refine="dbf", labels=labels, airlight=1.0)
    np.testing.assert_allclose(res.transmittance, direct, atol=1e-12)
    rgb3 = np.stack([direct, direct], axis=-1)
    np.testing.assert_array_equal(
        refine_transmittance(np.stack([t0, t0], axis=-1), rgb, "dbf", labels=labels), rgb3)


def test_cli_refine_dbf(tmp_path):
    from fogsim.cli.main import main
    from fogsim.io.images import read_image_raw, write_image

    t0, rgb, labels = _scene()
    write_image(tmp_path / "rgb.png", rgb)
    write_image(tmp_path / "ids.png", np.where(labels == 1, 7, 26001).astype(np.uint16))
    np.save(tmp_path / "d.npy", -np.log(t0) / 0.01)
    rc = main(["image", str(tmp_path / "rgb.png"), "--depth", str(tmp_path / "d.npy"),
               "--depth-kind", "distance", "--beta", "0.01", "--mode", "reference",
               "--refine", "dbf", "--instance-ids", str(tmp_path / "ids.png"),
               "-o", str(tmp_path / "f.png"), "--transmittance", str(tmp_path / "t.png")])
    assert rc == 0
    t8 = read_image_raw(tmp_path / "t.png")
    res = fog_image(rgb, distance_m=-np.log(t0) / 0.01, beta=0.01, mode="reference",
                    refine="dbf", labels=labels)
    np.testing.assert_array_equal(t8, res.transmittance_uint8())
    np.testing.assert_array_equal(read_image_raw(tmp_path / "f.png"), res.foggy)


@pytest.mark.parametrize("call, word", [
    (lambda t, g, lab: dual_bilateral_filter(t[..., None], g, lab), "t0"),
    (lambda t, g, lab: dual_bilateral_filter(np.where(lab == 1, np.inf, t), g, lab), "t0"),
    (lambda t, g, lab: dual_bilateral_filter(t, g[:-1], lab), "rgb"),
    (lambda t, g, lab: dual_bilateral_filter(t, g, lab[:, :-1]), "labels"),
    (lambda t, g, lab: dual_bilateral_filter(t, g, lab.astype(float)), "labels"),
    (lambda t, g, lab: dual_bilateral_filter(t, g, -lab), "labels"),
    (lambda t, g, lab: dual_bilateral_filter(t, g, lab, sigma_s_px=0), "sigma_s_px"),
    (lambda t, g, lab: dual_bilateral_filter(t, g, lab, sigma_r=-0.1), "sigma_r"),
    (lambda t, g, lab: dual_bilateral_filter(t, g, lab, lam=np.nan), "lam"),
    (lambda t, g, lab: dual_bilateral_filter(t, g * 2.0, lab), "rgb"),
    (lambda t, g, lab: dbf_labels_from_instance_ids(np.full((4, 4), 3, np.uint16)), "instance_ids"),
    (lambda t, g, lab: dbf_labels_from_instance_ids(lab.astype(float)), "instance_ids"),
    (lambda t, g, lab: refine_transmittance(t, g, "dbf"), "labels="),
    (lambda t, g, lab: refine_transmittance(t, g, "guided", labels=lab), "labels="),
    (lambda t, g, lab: refine_transmittance(t, g, "bilateral"), "refine="),
    (lambda t, g, lab: rgb_to_lab_matlab(g[..., :2]), "rgb"),
])
def test_bad_input_raises_one_line(call, word):
    t0, rgb, labels = _scene(20, 30)
    with pytest.raises(FogsimInputError) as ei:
        call(t0, rgb, labels)
    msg = str(ei.value)
    assert word in msg and "\n" not in msg
