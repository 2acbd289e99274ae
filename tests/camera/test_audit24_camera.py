"""Regressions of camera audit 24: no posterisation without highlight clipping (numpy = torch),
the capture record's clipped share and signal electrons, the camera's ISO in auto exposure (the
sensor's own ISO and exposure refused), the bloom level where the raw really clips, neutral
saturated highlights under a digital gain < 1, the sensor's temperature overflow, scalar
arguments, the capture command's messages and the torch doc."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from fogsim.camera.camera_model import CameraModel, bloom_level_cd_m2, camera_preset, capture
from fogsim.camera.isp import ISPParams, demosaic, process
from fogsim.camera.optics import OpticsParams
from fogsim.camera.sensor import SensorParams, capture_raw, sensor_exposure_lux_s, sensor_preset
from fogsim.camera.unprocess import sample_isp_params
from tests.checks import refused, run_cli

CCM = ((0.9, 0.2, -0.1), (-0.1, 1.2, -0.1), (0.05, -0.25, 1.2))


def _torch():
    return pytest.importorskip("torch")


def _t(rad):
    torch = _torch()
    return torch.from_numpy(np.ascontiguousarray(rad)).permute(2, 0, 1)[None].contiguous()


def _ramp(lamp: float | None):
    xx = np.mgrid[0:64, 0:96][1]
    m = (0.002 + 0.3 * xx / 95.0).astype(np.float32)  # a dark ramp, raw 0.002 .. 0.302
    if lamp is not None:
        m[32, 48] = lamp
    away = np.ones(m.shape, bool)
    away[28:37, 44:53] = False
    return m, away


# -- 1. no highlight clipping: one lamp must not posterise the image --------------------------------

@pytest.mark.parametrize("method", ["bilinear", "edge_aware", "vng"])
def test_a_lamp_above_white_does_not_posterise_the_rest(method):
    p = ISPParams(clip_highlights=False, demosaic_method=method, ccm_cam_to_srgb=CCM,
                  wb_gains_rgb=(1.9, 1.0, 1.5))
    dark, away = _ramp(None)
    lit, _ = _ramp(1e4)
    a, b = process(dark, p), process(lit, p)
    assert float(np.abs(a - b)[away].max()) * 255 < 0.05  # was 77 codes (3 levels left in a row)
    assert len(np.unique(b[5, :, 1])) == len(np.unique(a[5, :, 1])) > 60
    # the step function the fused ISP follows: values above white kept (bilinear, edge-aware)
    d = demosaic(lit, "RGGB", method)
    if method == "vng":  # 8-bit codes of [0, 1]: above white clipped, the rest as without the lamp
        assert float(d.max()) <= 1.0
    else:
        assert float(d[32, 48].max()) == pytest.approx(1e4, rel=1e-6)
        np.testing.assert_allclose(d[away], demosaic(dark, "RGGB", method)[away], atol=2e-5)


def test_float_demosaic_matches_the_torch_rules_above_white():
    torch = _torch()
    from fogsim.torch.capture import demosaic_bilinear, demosaic_edge_aware

    rng = np.random.default_rng(4)
    m = (rng.random((40, 52)) * 0.6).astype(np.float32)
    m[10, 11], m[25, 30], m[3, 50] = 5e3, 80.0, 2.5
    for pattern in ("RGGB", "GBRG"):
        for method, twin in (("bilinear", demosaic_bilinear), ("edge_aware", demosaic_edge_aware)):
            got = demosaic(m, pattern, method)
            want = twin(torch.from_numpy(m)[None, None], pattern)[0].permute(1, 2, 0).numpy()
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("method", ["bilinear", "edge_aware"])
def test_ideal_camera_without_clipping_numpy_equals_torch(method):
    _torch()
    from fogsim.torch.capture import capture_torch

    cam = CameraModel("ideal-noclip", isp=ISPParams(clip_highlights=False, demosaic_method=method))
    xx = np.mgrid[0:64, 0:96][1]
    rad = np.repeat((1.0 + 60.0 * xx / 95.0)[..., None], 3, -1).astype(np.float32)
    rad[32, 48] = 1e7
    _, away = _ramp(None)
    rn = capture(rad, cam, 0, luminance_scale_cd_m2=1, exposure_s=0.01)
    rt = capture_torch(_t(rad), cam, luminance_scale_cd_m2=1.0, exposure_s=0.01)
    d = np.abs(rn.srgb - rt["srgb"][0].permute(1, 2, 0).numpy())[away] * 255
    assert float(rn.raw_normalised.max()) > 1e4
    assert float(d.max()) < 0.01  # was 103.9 codes


# -- 2. the capture record ------------------------------------------------------------------------

def test_record_counts_full_well_sites_and_caps_the_signal():
    cam = camera_preset("automotive")
    r = capture(np.full((32, 32, 3), 1e5, np.float32), cam, 0, luminance_scale_cd_m2=1, exposure_s=0.01)
    fw = cam.sensor.full_well_e
    assert float((r.raw_dn < cam.sensor.white_level_dn).mean()) > 0.1  # read noise below white
    assert r.info["clipped_fraction"] == 1.0                           # was 0.817
    assert r.info["signal_electrons_mean"] == pytest.approx(fw, rel=1e-9)  # was 2.7e6 e-


def test_sensor_record_of_an_unsaturated_flat_field():
    p = sensor_preset("automotive-imx490").params
    h = np.full((64, 64), 0.4 * p.saturation_exposure_lux_s)
    res = capture_raw(h, p, np.random.default_rng(0))
    assert res.clipped_fraction == 0.0
    # PRNU averages out: the mean expected photo-electrons are k H (dark charge excluded)
    assert res.signal_electrons_mean == pytest.approx(0.4 * p.full_well_e, rel=3e-3)
    hi = capture_raw(np.full((64, 64), 2.0 * p.saturation_exposure_lux_s), p, np.random.default_rng(0))
    assert hi.clipped_fraction == 1.0 and hi.signal_electrons_mean == pytest.approx(p.full_well_e)


# -- 3. the ISO ------------------------------------------------------------------------------------

def test_camera_iso_is_honoured_with_auto_exposure():
    sp = sensor_preset("automotive-imx490").params
    rad = np.full((32, 32, 3), 50.0, np.float32)
    r = capture(rad, CameraModel("y", sensor=sp, iso=800.0), 0, luminance_scale_cd_m2=1)
    ref = capture(rad, CameraModel("z", sensor=sp), 0, luminance_scale_cd_m2=1, iso=800.0)
    assert r.iso == 800.0 and r.exposure_s == pytest.approx(ref.exposure_s, rel=1e-12)
    np.testing.assert_array_equal(r.raw_dn, ref.raw_dn)
    ideal = capture(rad, CameraModel("i", iso=400.0), 0, luminance_scale_cd_m2=1)
    assert ideal.iso == 400.0


def test_torch_camera_iso_is_honoured_with_auto_exposure():
    _torch()
    from fogsim.torch.capture import capture_torch

    sp = sensor_preset("automotive-imx490").params
    rad = np.full((32, 32, 3), 50.0, np.float32)
    cam = CameraModel("y", sensor=sp, iso=800.0)
    out = capture_torch(_t(rad), cam, luminance_scale_cd_m2=1.0)
    ref = capture(rad, cam, 0, luminance_scale_cd_m2=1)
    assert out["iso"].tolist() == [800.0]
    assert float(out["exposure_s"][0]) == pytest.approx(ref.exposure_s, rel=1e-9)


def test_the_sensor_own_iso_and_exposure_are_refused_in_a_camera():
    sp = sensor_preset("automotive-imx490").params
    msg = refused(CameraModel, "x", sensor=dataclasses.replace(sp, iso=800.0), match="sensor.iso=800")
    assert "CameraModel(iso=800)" in msg
    msg = refused(CameraModel, "x", sensor=dataclasses.replace(sp, exposure_s=0.01), exposure=0.01,
                  match="sensor.exposure_s=0.01")
    assert "CameraModel(exposure=0.01)" in msg
    refused(camera_preset("automotive").with_, sensor=dataclasses.replace(sp, iso=800.0), match="sensor.iso")


# -- 4. the bloom level is where the raw clips -----------------------------------------------------

def _bloom_case(f):
    isp = sample_isp_params(np.random.default_rng(3), tone_curve="srgb")
    cam = camera_preset("ideal").with_(optics=OpticsParams(bloom_threshold=1.0, bloom_fraction=0.5), isp=isp)
    t = 0.01
    l_unit = 0.78 / sensor_exposure_lux_s(1.0, t, cam.f_number, cam.lens_transmittance)
    rad = np.full((64, 64, 3), 0.05 * l_unit, np.float32)
    rad[28:36, 28:36] = f * l_unit
    return cam, t, l_unit, rad


def test_bloom_level_follows_the_white_balance():
    cam, t, l_unit, _ = _bloom_case(1.0)
    g_min = min(cam.isp.wb_gains_rgb)
    assert g_min == pytest.approx(1.325, abs=1e-3)
    assert bloom_level_cd_m2(cam, t, 100.0) == pytest.approx(g_min * l_unit, rel=2e-4)
    for f, clips in ((1.2, False), (1.5, True)):
        cam, t, _, rad = _bloom_case(f)
        r = capture(rad, cam, 0, luminance_scale_cd_m2=1, exposure_s=t)
        halo = float(r.srgb[14:20, 30:34].mean()) - float(r.srgb[2:6, 2:6].mean())
        assert bool((r.raw_normalised[30:34, 30:34] >= 1.0).any()) == clips
        assert (halo > 5e-4) == clips, (f, halo)  # 1.2: bloomed before the fix, nothing clipped


def test_torch_bloom_level_follows_the_white_balance():
    _torch()
    from fogsim.torch.capture import capture_torch

    for f, clips in ((1.2, False), (1.5, True)):
        cam, t, _, rad = _bloom_case(f)
        ref = capture(rad, cam, 0, luminance_scale_cd_m2=1, exposure_s=t).srgb
        got = capture_torch(_t(rad), cam, luminance_scale_cd_m2=1.0, exposure_s=t)["srgb"][0]
        got = got.permute(1, 2, 0).numpy()
        halo = float(got[14:20, 30:34].mean()) - float(got[2:6, 2:6].mean())
        assert (halo > 5e-4) == clips, (f, halo)
        assert float(np.abs(got - ref).max()) * 255 < 1.0, f


# -- 5. saturated highlights stay neutral ----------------------------------------------------------

@pytest.mark.parametrize("curve", ["srgb", "brooks"])
def test_saturated_raw_stays_neutral_with_a_green_gain_below_one(curve):
    p = ISPParams(wb_gains_rgb=(2.0, 0.9091, 1.676), ccm_cam_to_srgb=CCM, tone_curve=curve)
    assert p.highlight_level == pytest.approx(0.9091)
    out = process(np.ones((16, 16), np.float32), p)[8, 8]
    assert float(out.max() - out.min()) < 1e-6, out  # was (255, 239, 255): magenta
    over = process(np.full((16, 16), 3.0, np.float32), p)[8, 8]
    np.testing.assert_allclose(over, out, atol=1e-6)
    white = process(np.ones((16, 16), np.float32),
                    ISPParams(wb_gains_rgb=(2.0, 1.0, 1.6), ccm_cam_to_srgb=CCM))
    np.testing.assert_allclose(white[8, 8], 1.0, atol=1e-6)  # gains >= 1: still white


def test_torch_saturated_raw_stays_neutral():
    torch = _torch()
    from fogsim.torch.capture import process_torch

    p = ISPParams(wb_gains_rgb=(2.0, 0.9091, 1.676), ccm_cam_to_srgb=CCM, demosaic_method="edge_aware")
    raw = np.ones((16, 16), np.float32)
    got = process_torch(torch.from_numpy(raw)[None, None], CameraModel(isp=p))[0, :, 8, 8].numpy()
    assert float(got.max() - got.min()) < 1e-6, got
    np.testing.assert_allclose(got, process(raw, p)[8, 8], atol=1e-5)


# -- 6. the sensor's temperature ----------------------------------------------------------------

def test_temperature_that_overflows_the_dark_current_is_refused():
    msg = refused(SensorParams, temperature_c=1e4, match="temperature_c")
    assert "dark_current_doubling_k" in msg
    refused(SensorParams, dark_current_doubling_k=1e-3, temperature_c=30.0, match="temperature_c")
    # 1000 doublings pass the first check; times a 1e6 s exposure the dark charge overflows
    refused(SensorParams, temperature_c=25.0 + 6.5 * 1000, exposure_s=1e6, match="dark_current_e_per_s")
    ok = SensorParams(temperature_c=80.0)
    assert ok.dark_current_factor == pytest.approx(2.0 ** (55.0 / 6.5))


# -- 7. scalar arguments ---------------------------------------------------------------------------

def test_capture_takes_the_checked_exposure_and_refuses_strings():
    rad = np.full((16, 16, 3), 50.0, np.float32)
    a = capture(rad, "automotive", 0, exposure_s=np.array([0.01]))
    b = capture(rad, "automotive", 0, exposure_s=0.01)
    assert a.exposure_s == 0.01
    np.testing.assert_array_equal(a.raw_dn, b.raw_dn)
    refused(capture, rad, "automotive", 0, exposure_s="0.01", match="exposure_s")
    refused(capture, rad, "automotive", 0, exposure_s=np.array([0.01, 0.02]), match="exposure_s")
    refused(capture, rad, "automotive", 0, iso=np.array(["800"]), match="iso")


def test_torch_capture_refuses_strings_and_booleans_in_one_line():
    torch = _torch()
    from fogsim.torch.capture import capture_torch

    x = torch.full((1, 3, 16, 16), 50.0)
    cam = camera_preset("automotive")
    refused(capture_torch, x, cam, exposure_s="0.01", match="exposure_s='0.01'")
    refused(capture_torch, x, cam, iso=True, match="iso=True")
    refused(capture_torch, x, cam, exposure_s=np.array(["a"]), match="exposure_s")
    refused(capture_torch, x, cam, iso=torch.tensor([True]), match="iso")
    out = capture_torch(x, cam, exposure_s=np.array([0.01]))
    assert out["exposure_s"].tolist() == [0.01]


# -- 8. the capture command's messages ---------------------------------------------------------

def test_capture_command_names_its_flags_and_files(tmp_path, capsys):
    rad = tmp_path / "rad.npy"
    np.save(rad, np.full((16, 16, 3), 300.0, np.float32))
    out = tmp_path / "m.png"
    rc, _, err = run_cli(["capture", rad, "-o", out, "--luminance-scale", "1e300"], capsys)
    assert rc == 2 and f"{rad} x --luminance-scale:" in err and "expected a lower --luminance-scale" in err
    assert "luminance_scale_cd_m2" not in err
    rc, _, err = run_cli(["capture", rad, "-o", out, "--raw", out], capsys)
    assert rc == 2 and f"--raw {out}: the same file as -o {out}" in err and "densities" not in err
    rc, _, err = run_cli(["capture", rad, "--unprocess", "-o", out], capsys)
    assert rc == 2 and "--unprocess expects an 8-bit sRGB photo" in err and "cannot decode" not in err
    assert not out.exists()


def test_capture_command_iso_help_and_fixed_exposure(tmp_path, capsys):
    rc, help_text, _ = run_cli(["capture", "--help"], capsys)
    assert rc == 0 and "(default: auto" not in help_text
    assert "with --exposure-s it stays at the base" in " ".join(help_text.split())
    rad = tmp_path / "rad.npy"
    np.save(rad, np.full((16, 16, 3), 300.0, np.float32))
    argv = ["capture", rad, "-o", tmp_path / "o.png", "--exposure-s", "1e-5", "--json"]
    rc, out, err = run_cli(argv, capsys)
    assert rc == 0, err
    rec = json.loads(out.strip().splitlines()[-1])
    assert rec["iso"] == pytest.approx(camera_preset("automotive").sensor.base_iso)
    assert 0.0 <= rec["clipped_fraction"] <= 1.0 and rec["signal_electrons_mean"] >= 0.0


# -- 9. the torch doc --------------------------------------------------------------------------

def test_torch_doc_says_what_torch_supported_camera_does():
    _torch()
    from fogsim.torch.capture import torch_supported_camera

    cam = camera_preset("automotive").with_(isp=ISPParams(demosaic_method="vng"))
    assert torch_supported_camera(cam).isp.demosaic_method == "edge_aware"
    doc = (Path(__file__).resolve().parents[2] / "docs" / "camera_torch.md").read_text()
    text = " ".join(doc.split())
    assert "the demosaic set to bilinear" not in text
    assert "VNG demosaic replaced by the edge-aware one" in text
