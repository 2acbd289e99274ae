"""Regressions of the camera audit: the shake blur follows the frame's exposure, zero disparity is a
match at infinity, the IMX490 preset keeps its read noise above 0 DN, huge radiance is captured (or
refused) instead of turning black, and the capture's exposure and ISO limits."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.camera.camera_model import CameraModel, camera_preset, capture
from fogsim.camera.optics import OpticsParams, apply_optics
from fogsim.camera.sensor import capture_raw, sensor_preset
from fogsim.errors import FogsimInputError


def _spot(h=64, w=128, peak=50.0):
    rad = np.full((h, w, 3), 1.0, np.float32)
    rad[h // 2, w // 2] = peak
    return rad


def _blur_length_px(raw: np.ndarray) -> float:
    """Equivalent width of the spot's row: its light above the background over its peak."""
    row = raw[raw.shape[0] // 2].astype(np.float64)
    base = np.median(row)
    return float((row - base).sum() / (row.max() - base))


@pytest.mark.parametrize("optics_exposure_s", [0.0, 0.01])
def test_angular_velocity_blur_uses_the_exposure_of_the_frame(optics_exposure_s):
    # yaw 2 rad/s, fx = W = 128 px: the spot streaks over f * omega * t px, whatever
    # OpticsParams.exposure_s says (capture's exposure is what the sensor integrates)
    cam = CameraModel("shake", optics=OpticsParams(angular_velocity_rad_s=(0.0, 2.0),
                                                   exposure_s=optics_exposure_s))
    for t in (0.001, 0.03):
        r = capture(_spot(), cam, 0, luminance_scale_cd_m2=1.0, exposure_s=t)
        want = max(1.0, 128 * 2.0 * t)  # a sub-pixel blur stays about one pixel wide
        assert _blur_length_px(r.raw_normalised) == pytest.approx(want, rel=0.08), t


def test_angular_velocity_blur_with_auto_exposure():
    cam = CameraModel("shake", optics=OpticsParams(angular_velocity_rad_s=(0.0, 2.0)),
                      max_exposure_s=0.05)
    r = capture(_spot(peak=5.0) * np.float32(0.02), cam, 0, luminance_scale_cd_m2=1.0)
    assert 0.02 < r.exposure_s <= 0.05  # a dim scene: a long exposure
    assert _blur_length_px(r.raw_normalised) == pytest.approx(128 * 2.0 * r.exposure_s, rel=0.08)


def test_angular_velocity_blur_refuses_exposures_beyond_its_range():
    cam = CameraModel("shake", optics=OpticsParams(angular_velocity_rad_s=(0.1, 0.0)))
    with pytest.raises(FogsimInputError, match="exposure_s=100.*angular_velocity_rad_s"):
        capture(_spot(), cam, 0, luminance_scale_cd_m2=1.0, exposure_s=100.0)


def test_sgbm_keeps_zero_disparity_as_a_match_at_infinity():
    import cv2

    from fogsim.camera.geometry import disparity_to_depth
    from fogsim.camera.stereo import disparity_sgbm

    img = cv2.GaussianBlur((np.random.default_rng(0).random((60, 300)) * 255).astype(np.uint8), (3, 3), 0)
    d = disparity_sgbm(img, img, max_disparity_px=32)
    # an identical pair matches at disparity 0 everywhere but the left strip the search cannot reach
    assert np.isnan(d[:, :32]).all()
    assert (d[:, 40:] == 0).mean() > 0.95
    assert np.isnan(d).mean() < 0.15
    z = disparity_to_depth(np.nan_to_num(d, nan=1.0), 0.2, 100.0)
    assert np.isinf(z[d == 0]).all()


def test_imx490_dark_frame_keeps_the_negative_read_noise():
    p = sensor_preset("automotive-imx490").params
    assert p.black_level_dn > 10 * p.read_noise_e / p.gain_e_per_dn  # pedestal >> noise in DN
    dn = capture_raw(np.zeros((512, 512)), p, np.random.default_rng(0)).dn.astype(np.float64)
    g = p.gain_e_per_dn
    # docs/camera_sensor.md: mean B + I_d t / g, std sqrt((sigma_read^2 + mu_dark) / g^2 + 1/12)
    assert dn.mean() - p.black_level_dn == pytest.approx(p.dark_signal_e / g, abs=0.01)
    assert dn.std() == pytest.approx(np.sqrt((p.read_noise_e ** 2 + p.dark_signal_e) / g ** 2 + 1 / 12),
                                     rel=0.02)
    assert (dn == 0).mean() == 0.0


@pytest.mark.parametrize("camera", ["automotive", "ideal"])
def test_huge_radiance_is_captured_as_its_scaled_copy(camera):
    # the auto exposure makes a uniform scene the same picture at any luminance: the glare FFT of
    # 1e37 cd/m^2 overflowed float32 and the NaN came out black
    ref = capture(np.full((16, 16, 3), 1e3, np.float32), camera, 0, luminance_scale_cd_m2=1.0)
    for v in (1e37, 3e38):
        r = capture(np.full((16, 16, 3), v, np.float32), camera, 0, luminance_scale_cd_m2=1.0)
        assert np.isfinite(r.srgb).all()
        assert r.srgb.mean() == pytest.approx(ref.srgb.mean(), abs=2e-3), v
        assert r.info["clipped_fraction"] == ref.info["clipped_fraction"]


def test_optics_of_huge_radiance_is_the_scaled_optics():
    rng = np.random.default_rng(3)
    base = rng.random((48, 80, 3)).astype(np.float32)
    base[10, 20] = 40.0
    p = OpticsParams(psf_sigma_px=0.8, defocus_radius_px=12.0, glare_psf_fraction=0.02,
                     glare_uniform_fraction=0.01, bloom_threshold=5.0, bloom_fraction=0.5,
                     lateral_ca_fraction=(0.001, -0.001))
    k = np.float32(2.0 ** 120)
    big = apply_optics(base * k, OpticsParams(**{**p.__dict__, "bloom_threshold": 5.0 * float(k)}))
    assert np.isfinite(big).all()
    np.testing.assert_allclose(big / k, apply_optics(base, p), rtol=1e-5, atol=1e-6)


def test_overflowing_scale_or_exposure_is_refused_naming_it():
    rad = np.full((16, 16, 3), 1.0, np.float32)
    with pytest.raises(FogsimInputError, match="luminance_scale_cd_m2"):
        capture(rad, "automotive", luminance_scale_cd_m2=1e40)
    with pytest.raises(FogsimInputError, match="exposure_s"):
        capture(rad * np.float32(1e35), "automotive", luminance_scale_cd_m2=1.0, exposure_s=1e6)
    with pytest.raises(FogsimInputError, match="exposure_s"):
        capture(rad * np.float32(1e33), "ideal", luminance_scale_cd_m2=1.0, exposure_s=1e3, iso=1e7)


def test_nan_after_the_lens_is_refused_not_black(monkeypatch):
    import fogsim.camera.camera_model as cm

    real = cm._optics

    def nan_lens(*args, **kwargs):
        out = real(*args, **kwargs)
        if isinstance(out, tuple):  # three (H, W) planes (lateral CA)
            g = out[1].copy()
            g[3, 5] = np.nan
            return out[0], g, out[2]
        out = out.copy()
        out[3, 5, 1] = np.nan
        return out

    monkeypatch.setattr(cm, "_optics", nan_lens)
    for camera in ("ideal", "automotive"):
        with pytest.raises(FogsimInputError, match="radiance.*not finite"):
            capture(np.full((16, 16, 3), 100.0, np.float32), camera, 0, luminance_scale_cd_m2=1.0)


def test_capture_and_camera_refuse_exposures_and_isos_beyond_the_sensor_limits():
    rad = np.full((16, 16, 3), 100.0, np.float32)
    for camera in ("ideal", "automotive"):
        with pytest.raises(FogsimInputError, match="exposure_s"):
            capture(rad, camera, luminance_scale_cd_m2=1.0, exposure_s=1e7)
        with pytest.raises(FogsimInputError, match="iso"):
            capture(rad, camera, luminance_scale_cd_m2=1.0, iso=1e12)
    for kw, name in (({"exposure": 1e7}, "exposure"), ({"iso": 1e12}, "iso"),
                     ({"max_exposure_s": 1e7}, "max_exposure_s"), ({"max_iso": 1e12}, "max_iso")):
        with pytest.raises(FogsimInputError, match=name):
            camera_preset("ideal").with_(**kw)
