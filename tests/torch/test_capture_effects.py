"""capture_torch's lens and ISP effects agree with the numpy camera (fogsim.camera) and carry
gradients: defocus, thin-lens defocus, motion blur, diffraction, distortion, lateral CA, veiling
glare, bloom, bilateral denoise, JPEG (docs/camera_torch.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.camera.camera_model import CameraModel, camera_preset, capture
from fogsim.camera.isp import ISPParams, denoise, jpeg_roundtrip
from fogsim.camera.optics import OpticsParams, apply_optics
from fogsim.errors import FogsimInputError
from fogsim.torch.capture import (
    apply_optics_torch,
    bilateral_torch,
    capture_torch,
    torch_supported_camera,
)

RAW_TOL = 1e-4      # linear, normalised raw (0 black, 1 white)
SRGB_TOL = 1 / 255  # 8-bit display


def _scene(h=64, w=96, gain=1.0, seed=0, lamps=True):
    """A smooth gradient with texture and three point lamps (one on the left edge)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w] / np.array([h, w])[:, None, None]
    img = np.stack([0.2 + 0.3 * xx, 0.3 + 0.2 * yy, 0.1 + 0.1 * xx * yy], -1)
    img = img + 0.05 * rng.random((h, w, 3))
    if lamps:
        img[10, 20] = 200.0
        img[h - 2, w - 3] = 50.0
        img[h // 2, 0] = 80.0
    return (img * gain).astype(np.float32)


def _t(img):
    return torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None]


def _np(x):
    return x.detach().permute(1, 2, 0).numpy()


def _depth(h=64, w=96):
    """z-depth: a near object (3 m) on the left, the far road (40 m), sky (inf) at the top."""
    z = np.tile(np.linspace(5.0, 40.0, h)[:, None], (1, w))
    z[:, : w // 4] = 3.0
    z[: h // 6] = np.inf
    return z


CASES = {
    "psf+diffraction": OpticsParams(psf_sigma_px=0.6, diffraction=True, f_number=8.0, pixel_pitch_um=2.0),
    "defocus": OpticsParams(defocus_radius_px=2.5),
    "defocus-large-black": OpticsParams(defocus_radius_px=11.0, border="black"),
    "thin-lens": OpticsParams(focus_distance_m=10.0, f_number=2.0, focal_length_mm=8.0,
                              pixel_pitch_um=3.0, defocus_layers=4),
    "motion-diagonal": OpticsParams(psf_sigma_px=0.5, motion_px=(3.0, 1.5)),
    "motion-axis+psf": OpticsParams(psf_sigma_px=0.8, motion_px=(0.0, 2.5)),
    "angular-velocity": OpticsParams(angular_velocity_rad_s=(0.2, -0.6), exposure_s=0.03),
    "distortion": OpticsParams(distortion_coeffs=(-0.25, 0.03, 1e-3, -1e-3, 0.0)),
    "distortion+ca-replicate": OpticsParams(distortion_coeffs=(-0.2, 0.0, 0.0, 0.0, 0.0),
                                            lateral_ca_fraction=(0.002, -0.0015),
                                            distortion_border="replicate"),
    "lateral-ca": OpticsParams(lateral_ca_fraction=(0.003, -0.002), natural_vignetting=True),
    "glare": OpticsParams(glare_psf_fraction=0.03, glare_uniform_fraction=0.01,
                          glare_absorbed_fraction=0.2),
    "bloom": OpticsParams(psf_sigma_px=0.7, bloom_threshold=1.0),
    "bloom+glare-black": OpticsParams(bloom_threshold=1.0, bloom_fraction=0.5, glare_psf_fraction=0.01,
                                      glare_uniform_fraction=0.002, border="black"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_lens_effect_matches_numpy_capture(name):
    """Noise off (ideal sensor); a batch of two images of different brightness, so each gets its
    own exposure and, with bloom, its own saturation level; each against numpy alone."""
    cam = CameraModel(name, CASES[name])
    imgs = [_scene(), _scene(gain=0.05, seed=1)]
    kw = {"depth_m": np.stack([_depth(), _depth()])} if name == "thin-lens" else {}
    out = capture_torch(torch.cat([_t(i) for i in imgs]), cam, luminance_scale_cd_m2=3000.0, **kw)
    for i, img in enumerate(imgs):
        ref = capture(img, cam, luminance_scale_cd_m2=3000.0,
                      depth_m=kw["depth_m"][i] if kw else None)
        assert float(out["exposure_s"][i]) == pytest.approx(ref.exposure_s, rel=1e-6)
        d_raw = np.abs(out["raw"][i, 0].numpy() - ref.raw_normalised).max()
        d_srgb = np.abs(_np(out["srgb"][i]) - ref.srgb).max()
        assert d_raw <= RAW_TOL and d_srgb <= SRGB_TOL, (name, i, d_raw, d_srgb)
    # the effect did something: not the camera without it
    plain = capture(imgs[0], CameraModel("plain"), luminance_scale_cd_m2=3000.0)
    assert np.abs(out["raw"][0, 0].numpy() - plain.raw_normalised).max() > 10 * RAW_TOL


def test_bloom_only_in_the_image_that_saturates():
    """One batch, one image whose lamps exceed the saturation level and one below it (its own
    exposure is longer, but the threshold is per image): numpy decides per image, so does torch."""
    cam = CameraModel("b", OpticsParams(bloom_threshold=1.0, glare_psf_fraction=0.01))
    bright, flat = _scene(), _scene(lamps=False, seed=2)
    out = capture_torch(torch.cat([_t(bright), _t(flat)]), cam, exposure_s=2e-4, iso=100.0,
                        luminance_scale_cd_m2=3000.0)
    for i, img in enumerate((bright, flat)):
        ref = capture(img, cam, exposure_s=2e-4, iso=100.0, luminance_scale_cd_m2=3000.0)
        assert np.abs(out["raw"][i, 0].numpy() - ref.raw_normalised).max() <= RAW_TOL
        assert np.abs(_np(out["srgb"][i]) - ref.srgb).max() <= SRGB_TOL


@pytest.mark.parametrize("shape", [(64, 96), (61, 87)])
@pytest.mark.parametrize("name", ["bloom", "bloom+glare-black", "glare", "motion-diagonal", "lateral-ca"])
def test_apply_optics_torch_matches_apply_optics(shape, name):
    """The lens alone, even and odd sizes (the pyramid's area averages), radiance in cd/m^2 with
    lamps 100x the bloom level: within 1e-5 of the peak and 1e-4 relative on the background."""
    p = CASES[name]
    if math.isfinite(p.bloom_threshold):
        p = OpticsParams(**{**p.__dict__, "bloom_threshold": 2.0})
    img = _scene(*shape)
    ref = apply_optics(img, p)
    out = _np(apply_optics_torch(_t(img), p)[0])
    d = np.abs(out - ref)
    assert d.max() <= 1e-5 * ref.max()
    assert (d / (ref + 0.1)).max() <= 1e-3
    if "glare" in name or "bloom" in name:  # flux: kept (reflect) up to the absorbed part
        assert out.sum() == pytest.approx(ref.sum(), rel=1e-5)


def test_bilateral_matches_opencv():
    rng = np.random.default_rng(3)
    img = np.clip(_scene(lamps=False) + 0.05 * rng.standard_normal((64, 96, 3)), 0, 1).astype(np.float32)
    for strength, r in ((0.02, 2), (0.1, 3)):
        ref = denoise(img, "bilateral", strength, r)
        out = _np(bilateral_torch(_t(img), strength, r)[0])
        assert np.abs(out - ref).max() <= 1e-5
        assert np.abs(out - img).max() > 1e-3  # it filtered
    flat = np.full((8, 8, 3), 0.3, np.float32)  # a constant image comes back as is (as OpenCV)
    assert torch.equal(bilateral_torch(_t(flat), 0.02, 2), _t(flat))


@pytest.mark.parametrize("isp", [ISPParams(denoise_method="bilateral", denoise_strength=0.05),
                                 ISPParams(denoise_method="bilateral", sharpen_amount=0.5,
                                           tone_curve="brooks")])
def test_denoise_in_capture_matches_numpy(isp):
    cam = CameraModel("dn", OpticsParams(psf_sigma_px=0.5), None, isp)
    imgs = [_scene(lamps=False), _scene(gain=3.0, seed=4, lamps=False)]
    out = capture_torch(torch.cat([_t(i) for i in imgs]), cam)
    for i, img in enumerate(imgs):
        ref = capture(img, cam)
        assert np.abs(_np(out["srgb"][i]) - ref.srgb).max() <= SRGB_TOL / 10


def test_jpeg_matches_numpy():
    """The codec alone: torchvision's libjpeg gives OpenCV's bytes here (allowed: 1 code). In
    the capture, a pre-JPEG difference of 0.01 code can flip a rounding, which the codec
    spreads over its 8 x 8 block: a few codes at a few % of the pixels."""
    pytest.importorskip("torchvision")
    from fogsim.torch.capture import jpeg_torch

    img = np.clip(_scene(lamps=False) + 0.05 * np.random.default_rng(5).standard_normal((64, 96, 3)),
                  0, 1).astype(np.float32)
    for q in (50, 90):
        ref = jpeg_roundtrip(img, q)
        out = _np(jpeg_torch(_t(img), q)[0])
        assert np.abs(out - ref).max() <= 1 / 255 + 1e-6
        assert np.abs(out - img).max() > 2 / 255  # it compressed
    cam = CameraModel("j", OpticsParams(psf_sigma_px=0.5), None, ISPParams(jpeg_quality=90, sharpen_amount=0.3))
    imgs = [_scene(), _scene(gain=0.1, seed=6)]
    out = capture_torch(torch.cat([_t(i) for i in imgs]), cam)
    for i, img in enumerate(imgs):
        d = np.abs(_np(out["srgb"][i]) - capture(img, cam).srgb)
        assert d.max() <= 4 / 255 and d.mean() <= 0.1 / 255


def test_phone_preset_matches_numpy_with_a_bilinear_demosaic():
    """The phone preset (PSF, cos^4, CA, bloom, glare, bilateral, sharpening, JPEG 90) with its
    edge-aware demosaic made bilinear and the ideal sensor: every effect together."""
    pytest.importorskip("torchvision")
    cam = torch_supported_camera(camera_preset("phone")).with_(sensor=None)
    img = _scene()
    ref = capture(img, cam, luminance_scale_cd_m2=3000.0)
    out = capture_torch(_t(img), cam, luminance_scale_cd_m2=3000.0)
    assert np.abs(out["raw"][0, 0].numpy() - ref.raw_normalised).max() <= RAW_TOL
    d = np.abs(_np(out["srgb"][0]) - ref.srgb)
    assert d.max() <= 4 / 255 and d.mean() <= 0.1 / 255


PREVIOUSLY_REFUSED = [
    {"optics": OpticsParams(diffraction=True, f_number=4.0, pixel_pitch_um=3.0)},
    {"optics": OpticsParams(defocus_radius_px=2.0)},
    {"optics": OpticsParams(motion_px=(1.0, 0.0))},
    {"optics": OpticsParams(angular_velocity_rad_s=(0.1, 0.1), exposure_s=0.02)},
    {"optics": OpticsParams(lateral_ca_fraction=(0.001, 0.0))},
    {"optics": OpticsParams(distortion_coeffs=(-0.1, 0.0, 0.0, 0.0, 0.0))},
    {"optics": OpticsParams(glare_psf_fraction=0.01)},
    {"optics": OpticsParams(bloom_threshold=1.0)},
    {"isp": ISPParams(denoise_method="bilateral")},
    {"isp": ISPParams(jpeg_quality=90)},
]


@pytest.mark.parametrize("change", PREVIOUSLY_REFUSED, ids=lambda c: repr(c)[:60])
def test_previously_refused_effects_run(change):
    if "isp" in change and change["isp"].jpeg_quality is not None:
        pytest.importorskip("torchvision")
    out = capture_torch(_t(_scene()), camera_preset("ideal").with_(**change))
    assert torch.isfinite(out["srgb"]).all() and out["srgb"].shape == (1, 3, 64, 96)


def test_thin_lens_needs_a_matching_depth_map():
    cam = CameraModel("tl", CASES["thin-lens"])
    with pytest.raises(FogsimInputError, match="depth_m"):
        capture_torch(_t(_scene()), cam)
    with pytest.raises(FogsimInputError, match="depth_m"):
        capture_torch(_t(_scene()), cam, depth_m=np.ones((32, 32)))
    with pytest.raises(FogsimInputError, match="depth_m"):
        capture_torch(_t(_scene()), cam, depth_m=np.zeros((64, 96)))
    a = capture_torch(_t(_scene()), cam, depth_m=torch.from_numpy(_depth())[None])  # tensor, (1, H, W)
    b = capture_torch(_t(_scene()), cam, depth_m=_depth())                          # one (H, W) map
    assert torch.equal(a["srgb"], b["srgb"])


def test_nlmeans_and_vng_still_raise():
    for isp, name in ((ISPParams(denoise_method="nlmeans"), "nlmeans"),
                      (ISPParams(demosaic_method="vng"), "demosaic_method")):
        cam = camera_preset("ideal").with_(isp=isp)
        with pytest.raises(FogsimInputError, match=name):
            capture_torch(_t(_scene()), cam)
        assert capture_torch(_t(_scene()), torch_supported_camera(cam))["srgb"].shape == (1, 3, 64, 96)


# -- gradients ---------------------------------------------------------------------------------

def _tiny(h=10, w=12, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (0.2 + torch.rand(1, 3, h, w, generator=g, dtype=torch.float64)).requires_grad_(True)


@pytest.mark.parametrize("name", ["psf+diffraction", "defocus", "motion-diagonal", "distortion+ca-replicate",
                                  "lateral-ca", "glare"])
def test_lens_is_differentiable_gradcheck(name):
    p = CASES[name]
    assert torch.autograd.gradcheck(lambda x: apply_optics_torch(x, p), (_tiny(),), fast_mode=True)


def test_bloom_and_thin_lens_are_differentiable_gradcheck():
    x = _tiny()
    with torch.no_grad():
        x[0, :, 3, 4] = 50.0  # a lamp well above the level (away from the kink of min(L, T))
    p = OpticsParams(bloom_threshold=5.0, bloom_fraction=0.7, glare_psf_fraction=0.02, glare_uniform_fraction=0.01)
    assert torch.autograd.gradcheck(lambda r: apply_optics_torch(r, p), (x,), fast_mode=True)
    z = _depth(10, 12)
    assert torch.autograd.gradcheck(lambda r: apply_optics_torch(r, CASES["thin-lens"], depth_m=z[None]),
                                    (_tiny(seed=1),), fast_mode=True)


def test_bilateral_is_differentiable_gradcheck():
    x = (0.3 + 0.1 * torch.rand(1, 3, 8, 9, generator=torch.Generator().manual_seed(2),
                                dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda r: bilateral_torch(r, 0.05, 2), (x,), fast_mode=True)


def test_full_capture_gradients_and_jpeg_straight_through():
    """The whole camera with every effect (ideal sensor): finite differences of the radiance agree
    with the gradient (gradcheck); with JPEG on, the gradient is the one without it (straight
    through)."""
    lens = OpticsParams(psf_sigma_px=0.6, motion_px=(1.5, 0.5), natural_vignetting=True,
                        lateral_ca_fraction=(0.002, -0.002), distortion_coeffs=(-0.1, 0.0, 0.0, 0.0, 0.0),
                        glare_psf_fraction=0.02, glare_uniform_fraction=0.005)
    isp = ISPParams(denoise_method="bilateral", denoise_strength=0.1, sharpen_amount=0.3, tone_curve="brooks")
    cam = CameraModel("all", lens, None, isp)
    x = _tiny(12, 12, seed=3)
    assert torch.autograd.gradcheck(lambda r: capture_torch(r, cam, exposure_s=2e-4)["srgb"], (x,),
                                    fast_mode=True, atol=1e-5)
    pytest.importorskip("torchvision")
    grads = []
    for q in (None, 90):
        c = cam.with_(isp=ISPParams(**{**isp.__dict__, "jpeg_quality": q}))
        r = x.detach().clone().requires_grad_(True)
        capture_torch(r, c, exposure_s=2e-4)["srgb"].sum().backward()
        grads.append(r.grad)
    assert float(grads[0].abs().sum()) > 0
    torch.testing.assert_close(grads[1], grads[0])


@pytest.mark.parametrize("pattern", ["RGGB", "GRBG", "GBRG", "BGGR"])
def test_edge_aware_demosaic_matches_opencv(pattern):
    # torch's edge-aware rule against the numpy ISP (OpenCV's Bayer*2RGB_EA on 16-bit codes):
    # within the codes' rounding; and it is not the bilinear one (the comparison can fail)
    import dataclasses

    from fogsim.camera.camera_model import camera_preset
    from fogsim.camera.isp import process
    from fogsim.torch.capture import process_torch

    cam = camera_preset("automotive")
    isp = dataclasses.replace(cam.isp, sharpen_amount=0.0, bayer_pattern=pattern)
    cam = dataclasses.replace(cam, isp=isp)
    g = np.random.default_rng(1)
    y, x = np.mgrid[0:48, 0:80]
    raw = np.clip(0.3 + 0.2 * np.sin(x / 3.0) + 0.2 * (x > 40) + 0.2 * (y > 20) + 0.1 * g.random((48, 80)),
                  0, 1).astype(np.float32)
    ref = process(raw, isp)
    out = process_torch(torch.from_numpy(raw)[None, None].double(), cam)[0].permute(1, 2, 0).numpy()
    assert np.abs(out - ref).max() <= 1e-4
    bil = process(raw, dataclasses.replace(isp, demosaic_method="bilinear"))
    assert np.abs(bil - ref).max() > 0.02
