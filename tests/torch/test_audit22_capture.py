"""Regressions of the camera audit in the torch twin: the shake blur follows each image's exposure,
the ISP clips negative raw before the demosaic without clip_highlights, huge radiance is captured
(or refused naming the scale), an empty batch and out-of-range exposures / ISOs are refused."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.camera.camera_model import CameraModel, camera_preset, capture
from fogsim.camera.isp import ISPParams, process
from fogsim.camera.optics import OpticsParams, apply_optics
from fogsim.errors import FogsimInputError
from fogsim.torch.capture import apply_optics_torch, capture_torch, process_torch


def _spot(h=64, w=128, peak=50.0):
    rad = np.full((h, w, 3), 1.0, np.float32)
    rad[h // 2, w // 2] = peak
    return rad


def test_angular_velocity_blur_uses_each_images_exposure():
    cam = CameraModel("shake", optics=OpticsParams(angular_velocity_rad_s=(0.0, 2.0), exposure_s=0.01))
    rad = _spot()
    ts = (0.001, 0.03, 0.001)
    x = torch.from_numpy(rad).permute(2, 0, 1)[None].repeat(len(ts), 1, 1, 1)
    out = capture_torch(x, cam, luminance_scale_cd_m2=1.0, exposure_s=torch.tensor(ts))
    for i, t in enumerate(ts):
        ref = capture(rad, cam, 0, luminance_scale_cd_m2=1.0, exposure_s=t).raw_normalised
        np.testing.assert_allclose(out["raw"][i, 0].numpy(), ref, atol=1e-5)
    row = out["raw"][1, 0, 32].double()
    base = row.median()
    assert float((row - base).sum() / (row.max() - base)) == pytest.approx(128 * 2.0 * 0.03, rel=0.08)


@pytest.mark.parametrize("clip", [True, False])
def test_isp_clips_negative_raw_before_the_demosaic(clip):
    m = np.random.default_rng(0).normal(0.01, 0.02, (32, 32)).astype(np.float32)
    for method in ("bilinear", "edge_aware"):
        cam = CameraModel(isp=ISPParams(clip_highlights=clip, demosaic_method=method))
        a = process(m, cam.isp)
        b = process_torch(torch.from_numpy(m)[None, None], cam)[0].permute(1, 2, 0).numpy()
        assert np.abs(a - b).max() < 1e-3, method


@pytest.mark.parametrize("camera", ["automotive", "ideal"])
def test_huge_radiance_is_captured_as_its_scaled_copy(camera):
    cam = camera_preset(camera)
    ref = capture_torch(torch.full((2, 3, 16, 16), 1e3), cam, luminance_scale_cd_m2=1.0)["srgb"]
    for v in (1e37, 3e38):
        out = capture_torch(torch.full((2, 3, 16, 16), v), cam, luminance_scale_cd_m2=1.0)["srgb"]
        assert bool(torch.isfinite(out).all())
        assert float(out.mean()) == pytest.approx(float(ref.mean()), abs=2e-3), v


def test_optics_of_huge_radiance_is_the_scaled_optics():
    rng = np.random.default_rng(3)
    base = rng.random((48, 80, 3)).astype(np.float32)
    p = OpticsParams(defocus_radius_px=12.0, glare_psf_fraction=0.02, glare_uniform_fraction=0.01)
    k = 2.0 ** 120
    x = torch.from_numpy(base).permute(2, 0, 1)[None]
    big = apply_optics_torch(x * k, p)
    assert bool(torch.isfinite(big).all())
    np.testing.assert_allclose((big / k).numpy(), apply_optics_torch(x, p).numpy(), rtol=1e-5, atol=1e-6)
    ref = apply_optics(base, p)
    np.testing.assert_allclose((big / k)[0].permute(1, 2, 0).numpy(), ref, atol=1e-4)


def test_overflowing_scale_or_exposure_is_refused_naming_it():
    cam = camera_preset("automotive")
    with pytest.raises(FogsimInputError, match="luminance_scale_cd_m2"):
        capture_torch(torch.ones(1, 3, 16, 16), cam, luminance_scale_cd_m2=1e40)
    with pytest.raises(FogsimInputError, match="image 1.*exposure_s"):
        capture_torch(torch.full((2, 3, 16, 16), 1e33), cam, luminance_scale_cd_m2=1.0,
                      exposure_s=torch.tensor([1e-3, 1e6]))


def test_empty_batch_is_refused():
    cam = camera_preset("automotive")
    for kw in ({}, {"luminance_scale_cd_m2": 1.0, "exposure_s": 0.01}):
        with pytest.raises(FogsimInputError, match=r"radiance.*B >= 1"):
            capture_torch(torch.zeros(0, 3, 16, 16), cam, **kw)


def test_exposure_and_iso_limits_are_numpys():
    cam = camera_preset("automotive")
    x = torch.ones(2, 3, 16, 16)
    with pytest.raises(FogsimInputError, match="exposure_s"):
        capture_torch(x, cam, luminance_scale_cd_m2=1.0, exposure_s=1e7)
    with pytest.raises(FogsimInputError, match="iso"):
        capture_torch(x, cam, luminance_scale_cd_m2=1.0, iso=torch.tensor([100.0, 1e12]))
    # the limits themselves are accepted
    out = capture_torch(x * 1e-9, camera_preset("ideal"), luminance_scale_cd_m2=1.0, exposure_s=1e6, iso=1e8)
    assert out["exposure_s"].tolist() == [1e6, 1e6]
