"""fogsim.torch.capture.capture_torch agrees with the numpy camera (fogsim.camera.camera_model)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.camera.camera_model import CameraModel, camera_preset, capture
from fogsim.camera.isp import ISPParams
from fogsim.camera.optics import OpticsParams
from fogsim.errors import FogsimInputError
from fogsim.torch.capture import capture_torch, torch_supported_camera


def _smooth(h=64, w=96, gain=1.0):
    yy, xx = np.mgrid[0:h, 0:w] / np.array([h, w])[:, None, None]
    img = np.stack([0.2 + 0.3 * xx, 0.3 + 0.2 * yy, 0.1 + 0.1 * xx * yy], -1)
    return (img * gain).astype(np.float32)


def _t(img):
    return torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None]


def _np(x):
    return x[0].detach().permute(1, 2, 0).numpy()


def _real_sensor_camera(**isp):
    cam = torch_supported_camera(camera_preset("automotive"))
    return dataclasses.replace(cam, isp=dataclasses.replace(cam.isp, **isp))


def test_ideal_camera_matches_numpy():
    img = _smooth()
    ref = capture(img, camera_preset("ideal"))
    out = capture_torch(_t(img), camera_preset("ideal"))
    assert out["srgb"].shape == (1, 3, 64, 96) and out["raw"].shape == (1, 1, 64, 96)
    assert float(out["exposure_s"][0]) == pytest.approx(ref.exposure_s, rel=1e-9)
    assert float(out["iso"][0]) == pytest.approx(ref.iso)
    d = np.abs(_np(out["srgb"]) - ref.srgb)[2:-2, 2:-2]
    assert d.max() < 2 / 255
    np.testing.assert_allclose(out["raw"][0, 0].numpy(), ref.raw_normalised, rtol=1e-5, atol=1e-6)


def test_supported_optics_and_isp_match_numpy():
    cam = CameraModel("t", OpticsParams(psf_sigma_px=0.8, natural_vignetting=True,
                                        vignetting_k=(-0.1, 0.0, 0.0), glare_uniform_fraction=0.01),
                      None, ISPParams(wb_gains_rgb=(1.9, 1.0, 1.6), sharpen_amount=0.4,
                                      ccm_cam_to_srgb=((1.5, -0.4, -0.1), (-0.2, 1.4, -0.2),
                                                       (0.0, -0.5, 1.5))))
    img = _smooth()
    ref = capture(img, cam)
    out = capture_torch(_t(img), cam)
    assert float(out["exposure_s"][0]) == pytest.approx(ref.exposure_s, rel=1e-6)
    assert np.abs(_np(out["srgb"]) - ref.srgb)[4:-4, 4:-4].max() < 2 / 255


def test_real_sensor_flat_patch_statistics_match_numpy():
    cam = _real_sensor_camera(wb_gains_rgb=(2.0, 1.0, 1.5))
    img = np.full((128, 128, 3), 0.25, np.float32)
    ref = capture(img, cam, 1)
    out = capture_torch(_t(img), cam, torch.Generator().manual_seed(1))
    assert float(out["exposure_s"][0]) == pytest.approx(ref.exposure_s, rel=1e-6)
    assert float(out["iso"][0]) == pytest.approx(ref.iso, rel=1e-6)
    raw_t = out["raw"][0, 0].numpy()
    for dy in (0, 1):  # each Bayer site: mean within 1 %, variance within 10 %
        for dx in (0, 1):
            a, b = ref.raw_normalised[dy::2, dx::2], raw_t[dy::2, dx::2]
            assert b.mean() == pytest.approx(a.mean(), rel=0.01)
            assert b.var() == pytest.approx(a.var(), rel=0.10)
    s_ref, s_t = ref.srgb[8:-8, 8:-8], _np(out["srgb"])[8:-8, 8:-8]
    for c in range(3):
        assert s_t[..., c].mean() == pytest.approx(s_ref[..., c].mean(), rel=0.01)
        assert s_t[..., c].var() == pytest.approx(s_ref[..., c].var(), rel=0.10)


def test_batch_gets_one_exposure_per_image():
    cam = _real_sensor_camera()
    imgs = torch.cat([_t(_smooth(gain=g)) for g in (0.2, 2.0, 20.0)])
    out = capture_torch(imgs, cam, torch.Generator().manual_seed(0), luminance_scale_cd_m2=1000.0)
    t = out["exposure_s"].tolist()
    assert len(set(t)) == 3 and t[0] > t[1] > t[2]
    for i, g in enumerate((0.2, 2.0, 20.0)):  # each one as numpy's camera would expose it alone
        ref = capture(_smooth(gain=g), cam, 0, luminance_scale_cd_m2=1000.0)
        assert t[i] == pytest.approx(ref.exposure_s, rel=1e-6)
        assert float(out["iso"][i]) == pytest.approx(ref.iso, rel=1e-6)


def test_seeded_generator_is_deterministic():
    cam = _real_sensor_camera()
    x = _t(_smooth()).repeat(2, 1, 1, 1)
    a = capture_torch(x, cam, torch.Generator().manual_seed(7))
    b = capture_torch(x, cam, torch.Generator().manual_seed(7))
    c = capture_torch(x, cam, torch.Generator().manual_seed(8))
    assert torch.equal(a["srgb"], b["srgb"]) and torch.equal(a["raw"], b["raw"])
    assert not torch.equal(a["raw"], c["raw"])
    assert not torch.equal(a["raw"][0], a["raw"][1])  # independent noise per image


def test_gradients_flow_through_ideal_camera():
    cam = camera_preset("ideal").with_(optics=OpticsParams(psf_sigma_px=1.0, natural_vignetting=True))
    x = _t(_smooth()).double().requires_grad_(True)
    out = capture_torch(x, cam)
    out["srgb"].mean().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all() and float(x.grad.abs().sum()) > 0
    assert torch.autograd.gradcheck(lambda r: capture_torch(r, cam, exposure_s=1e-3)["srgb"],
                                    (x[:, :, :8, :8].detach().clone().requires_grad_(True),))


@pytest.mark.parametrize("change, name", [
    ({"isp": ISPParams(denoise_method="nlmeans")}, "nlmeans"),
    ({"isp": ISPParams(demosaic_method="vng")}, "demosaic_method"),
])
def test_unsupported_options_raise(change, name):
    cam = camera_preset("ideal").with_(**change)
    with pytest.raises(FogsimInputError, match=name):
        capture_torch(_t(_smooth()), cam)


def test_sourced_presets_run_and_phone_needs_no_stripping():
    # every sourced preset uses the edge-aware demosaic, which torch now has
    for name in ("automotive", "cityscapes", "phone"):
        cam = camera_preset(name)
        assert torch_supported_camera(cam) == cam
        out = capture_torch(_t(_smooth()), cam, torch.Generator().manual_seed(0))
        assert out["srgb"].min() >= 0 and out["srgb"].max() <= 1
    vng = camera_preset("automotive").with_(isp=ISPParams(demosaic_method="vng"))
    with pytest.raises(FogsimInputError, match="not implemented in torch"):
        capture_torch(_t(_smooth()), vng)
    assert torch_supported_camera(vng).isp.demosaic_method == "edge_aware"


@pytest.mark.parametrize("bad", [np.zeros((8, 8, 3), np.float32), torch.zeros(1, 3, 8),
                                 torch.zeros(1, 3, 8, 8, dtype=torch.uint8),
                                 -torch.ones(1, 3, 8, 8), torch.full((1, 3, 8, 8), float("nan"))])
def test_bad_radiance_raises(bad):
    with pytest.raises(FogsimInputError):
        capture_torch(bad, camera_preset("ideal"))


def test_bad_camera_and_overrides_raise():
    with pytest.raises(FogsimInputError):
        capture_torch(_t(_smooth()), "ideal")
    with pytest.raises(FogsimInputError, match="exposure_s"):
        capture_torch(_t(_smooth()), camera_preset("ideal"), exposure_s=-1.0)
    with pytest.raises(FogsimInputError, match="iso"):
        capture_torch(_t(_smooth()), camera_preset("ideal"), iso=[100.0, 200.0])


def test_dark_scene_raises_iso_like_numpy():
    cam = _real_sensor_camera()
    img = _smooth(gain=0.01)
    ref = capture(img, cam, 0, luminance_scale_cd_m2=100.0)
    out = capture_torch(_t(img), cam, torch.Generator().manual_seed(0), luminance_scale_cd_m2=100.0)
    assert ref.exposure_s == pytest.approx(cam.max_exposure_s) and ref.iso > cam.sensor.base_iso
    assert float(out["exposure_s"][0]) == pytest.approx(ref.exposure_s)
    assert float(out["iso"][0]) == pytest.approx(ref.iso, rel=1e-6)


@pytest.mark.parametrize("seed", range(3))
def test_edge_aware_demosaic_picks_the_direction_on_the_16bit_codes(seed):
    """Gradients within one 16-bit code of each other: compared in float, the torch demosaic
    picked the other green pair (0.3 of full scale at that pixel; 16 sRGB codes in the
    automotive capture). On the codes it agrees with OpenCV's everywhere."""
    from fogsim.camera.isp import demosaic
    from fogsim.torch.capture import demosaic_edge_aware

    m = np.full((8, 8), 0.3, np.float32)
    m[2, 3], m[2, 5] = 0.50, 0.60 + 4e-6  # |left - right| = 0.1 + 4e-6: 6553 codes
    m[1, 4], m[3, 4] = 0.20, 0.30         # |down - up| = 0.1: 6554 codes
    t = demosaic_edge_aware(torch.from_numpy(m)[None, None].double())[0].permute(1, 2, 0).numpy()
    assert abs(t[2, 4, 1] - demosaic(m, "RGGB", "edge_aware")[2, 4, 1]) <= 1.5 / 65535
    rng = np.random.default_rng(seed)  # random mosaics: many near-ties
    r = (rng.integers(0, 4, (64, 96)) / 3.0 * 0.5 + 0.25).astype(np.float32)
    for pattern in ("RGGB", "GBRG"):
        want = demosaic(r, pattern, "edge_aware")
        got = demosaic_edge_aware(torch.from_numpy(r)[None, None], pattern)[0].permute(1, 2, 0).numpy()
        assert np.abs(got - want)[4:-4, 4:-4].max() <= 1.5 / 65535


def test_the_torch_twin_takes_the_same_exposure_decisions():
    """Absolute night renders (lamps above 10 cd/m^2), ISO given alone, ISO below base: the
    torch capture follows the numpy capture's rules."""
    cam = camera_preset("automotive")
    night = np.full((64, 96, 3), 0.15, np.float32)
    night[10:14, 20:24] = 5000.0
    grey = np.full((64, 96, 3), 200.0, np.float32)
    for rad, kw in ((night, {}), (grey, {"iso": 800.0}), (night, {"exposure_s": 0.004, "iso": 10.0})):
        want = capture(rad, cam, 0, **kw)
        got = capture_torch(_t(rad), cam, **kw)
        assert float(got["exposure_s"][0]) == pytest.approx(want.exposure_s, rel=1e-6), kw
        assert float(got["iso"][0]) == pytest.approx(want.iso, rel=1e-6), kw
