"""The capture pipeline (optics -> exposure -> sensor -> ISP) of fogsim.camera.camera_model."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.camera.camera_model import CameraModel, auto_exposure_s, camera_preset, capture, sample_camera
from fogsim.errors import FogsimInputError
from fogsim.physics.color import linear_to_srgb


def _smooth(h=96, w=160, lo=0.05, hi=1.0):
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    base = lo + (hi - lo) * (0.5 + 0.5 * np.sin(x / 23.0) * np.cos(y / 17.0))
    return np.stack([base, base * 0.9 + 0.05, base * 0.8 + 0.1], -1).astype(np.float32)


def test_ideal_camera_is_the_exposed_srgb_encoding():
    from fogsim.render.exposure import log_average_luminance

    rad = _smooth()
    res = capture(rad, "ideal", 0, luminance_scale_cd_m2=100.0)
    k = 0.18 / log_average_luminance(rad * 100.0)
    want = linear_to_srgb(np.clip(rad * 100.0 * k, 0, 1))
    inner = (slice(4, -4), slice(4, -4))  # demosaic borders
    assert np.abs(res.srgb[inner] - want[inner]).max() < 2.5 / 255
    assert res.raw_dn is None


def test_less_light_means_more_noise_and_longer_exposure():
    rad = np.full((64, 64, 3), 0.5, np.float32)
    cam = camera_preset("automotive")
    day = capture(rad, cam, 1, luminance_scale_cd_m2=2000.0)
    night = capture(rad, cam, 1, luminance_scale_cd_m2=0.05)
    inner = (slice(8, -8), slice(8, -8))
    cv_day = day.srgb[inner].std() / day.srgb[inner].mean()
    cv_night = night.srgb[inner].std() / night.srgb[inner].mean()
    assert cv_night > 3 * cv_day
    assert night.exposure_s == pytest.approx(cam.max_exposure_s) and night.iso > day.iso
    t_day, _ = auto_exposure_s(rad * 2000.0, cam)
    t_half, _ = auto_exposure_s(rad * 1000.0, cam)
    assert t_half == pytest.approx(2 * t_day, rel=1e-6)


def test_seeded_and_fixed_pattern():
    rad = np.full((48, 48, 3), 0.3, np.float32)
    cam = camera_preset("cityscapes")
    a = capture(rad, cam, 3, luminance_scale_cd_m2=0.2)
    b = capture(rad, cam, 3, luminance_scale_cd_m2=0.2)
    c = capture(rad, cam, 4, luminance_scale_cd_m2=0.2)
    assert np.array_equal(a.raw_dn, b.raw_dn) and not np.array_equal(a.raw_dn, c.raw_dn)


def test_saturated_lamps_bloom_dim_ones_do_not():
    rad = np.full((96, 96, 3), 0.2, np.float32)
    rad[46:50, 20:24] = 5000.0  # a lamp far above saturation
    rad[46:50, 70:74] = 0.6  # a bright but unsaturated patch
    cam = camera_preset("automotive").with_(sensor=None)  # no noise: see the optics only
    res = capture(rad, cam, 0, luminance_scale_cd_m2=1.0)
    ring_lamp = res.srgb[40:56, 14:30].mean()  # the lamp and its halo
    ring_dim = res.srgb[40:56, 64:80].mean()
    bg = res.srgb[5:15, 40:56].mean()
    assert ring_lamp > bg + 0.1 and ring_dim < bg + 0.05


def test_sample_camera_is_reproducible():
    a = sample_camera(np.random.default_rng(5))
    b = sample_camera(np.random.default_rng(5))
    c = sample_camera(np.random.default_rng(6))
    assert a == b and a != c


def test_bad_inputs():
    with pytest.raises(FogsimInputError, match="linear float"):
        capture(np.zeros((8, 8, 3), np.uint8), "ideal")
    with pytest.raises(FogsimInputError, match=">= 0"):
        capture(np.full((8, 8, 3), -1.0, np.float32), "ideal")
    with pytest.raises(FogsimInputError, match="expected one of"):
        capture(np.ones((8, 8, 3), np.float32), "nokia")
    with pytest.raises(FogsimInputError, match="exposure"):
        CameraModel(exposure=-1.0)


def test_capture_cli(tmp_path, capsys):
    pytest.importorskip("OpenEXR")
    from fogsim.cli.main import main
    from fogsim.io.images import read_rgb
    from fogsim.render.render import write_exr_rgb

    rad = _smooth() * 50.0
    write_exr_rgb(tmp_path / "in.exr", rad)
    out = tmp_path / "out.png"
    assert main(["capture", str(tmp_path / "in.exr"), "--camera-model", "automotive", "-o", str(out),
                 "--raw", str(tmp_path / "raw.npy"), "--dn", str(tmp_path / "dn.png"), "--json"]) == 0
    assert read_rgb(out).shape == (96, 160, 3)
    assert np.load(tmp_path / "raw.npy").shape == (96, 160)
    assert '"camera": "automotive"' in capsys.readouterr().out
    assert main(["capture", str(out), "-o", str(tmp_path / "x.png")]) == 2
    assert "--unprocess" in capsys.readouterr().err
    assert main(["capture", str(out), "--unprocess", "--camera-model", "phone", "-o", str(tmp_path / "p.png")]) == 0


def test_capture_camera_is_a_deprecated_spelling_of_camera_model(tmp_path, capsys):
    """``--camera`` is a camera JSON in every other command; capture's preset is --camera-model,
    the old spelling still works for one release, with one FutureWarning."""
    import warnings

    from fogsim.cli.main import main
    from fogsim.io.images import read_rgb, write_image

    write_image(tmp_path / "in.png", (_smooth() * 255).clip(0, 255).astype(np.uint8))
    argv = ["capture", str(tmp_path / "in.png"), "--unprocess", "--luminance-scale", "3000"]
    capsys.readouterr()
    assert main(argv + ["--camera", "phone", "-o", str(tmp_path / "old.png")]) == 0
    notes = capsys.readouterr().err.strip().splitlines()
    assert notes == ["fogsim capture: warning: --camera is deprecated and will be removed in fogsim "
                     "0.3; use --camera-model"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(argv + ["--camera-model", "phone", "-o", str(tmp_path / "new.png")]) == 0
    assert capsys.readouterr().err == ""
    np.testing.assert_array_equal(read_rgb(tmp_path / "old.png"), read_rgb(tmp_path / "new.png"))
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:  # argparse's own refusal of an unknown choice
        main(argv + ["--camera-model", "nope", "-o", str(tmp_path / "x.png")])
    assert exit_.value.code == 2 and "argument --camera-model: invalid choice" in capsys.readouterr().err


def test_render_camera_is_a_deprecated_spelling_of_camera_model(tmp_path):
    from fogsim.cli.main import build_parser

    parser = build_parser()
    old = parser.parse_args(["render", "--scenes", "1", "--camera", "Phone", "-o", str(tmp_path / "r")])
    new = parser.parse_args(["render", "--scenes", "1", "--camera-model", "phone", "-o", str(tmp_path / "r")])
    assert old.camera == new.camera == "phone"
    assert old.deprecations == ["--camera is deprecated and will be removed in fogsim 0.3; use --camera-model"]
    assert not getattr(new, "deprecations", None)


def _night(h=96, w=128):
    """A night frame in cd/m^2: a dim street (log-average ~0.3) and two 5000 cd/m^2 lamps."""
    rad = np.clip(_smooth(h, w, 0.05, 1.0) * 0.5, 0.0, None)
    rad[20:24, 30:34] = rad[20:24, 90:94] = 5000.0
    return rad


def test_a_night_render_in_cd_m2_is_taken_as_absolute():
    """The rule was "log-average above 1": a night street at 0.3 cd/m^2 with its lamps was
    taken as a relative image and brightened 3000 times (base ISO, 1 ms: a day picture)."""
    import warnings

    from fogsim.camera.camera_model import RelativeRadianceWarning

    cam = camera_preset("automotive")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        auto = capture(_night(), cam, 0)
    stated = capture(_night(), cam, 0, luminance_scale_cd_m2=1.0)
    assert auto.info["luminance_scale_cd_m2"] == 1.0 and np.array_equal(auto.raw_dn, stated.raw_dn)
    assert auto.exposure_s == pytest.approx(cam.max_exposure_s) and auto.iso > 10 * cam.sensor.base_iso
    dim = np.clip(_smooth(64, 64) * 0.5, 0, 1)  # no lamps, all <= 1: relative, and said
    with pytest.warns(RelativeRadianceWarning, match=r"taken as relative.*luminance_scale_cd_m2=1"):
        rel = capture(dim, cam, 0)
    assert rel.info["luminance_scale_cd_m2"] == 3000.0


def test_an_iso_without_an_exposure_time_gets_the_auto_exposure_for_that_iso():
    """The time was the base ISO's, so ISO 800 clipped every pixel."""
    cam = camera_preset("automotive")
    grey = np.full((64, 64, 3), 200.0, np.float32)  # cd/m^2
    base = capture(grey, cam, 0)
    high = capture(grey, cam, 0, iso=800.0)
    assert high.iso == 800.0 and high.info["clipped_fraction"] == 0.0
    assert high.exposure_s == pytest.approx(base.exposure_s * base.iso / 800.0, rel=1e-9)
    assert abs(float(high.srgb.mean()) - float(base.srgb.mean())) < 0.05  # the same brightness


def test_an_iso_below_base_is_the_base_iso_bloom_included():
    cam = camera_preset("automotive")
    a = capture(_night(), cam, 0, exposure_s=0.004)
    b = capture(_night(), cam, 0, exposure_s=0.004, iso=10.0)
    assert a.iso == b.iso == cam.sensor.base_iso and np.array_equal(a.srgb, b.srgb)


def test_sample_camera_draws_another_sensor_unit():
    """The sensor was the preset's in every draw (same fixed pattern), against the docs."""
    base = camera_preset("automotive")
    draws = [sample_camera(np.random.default_rng(s), base) for s in range(4)]
    seeds = {d.sensor.fixed_pattern_seed for d in draws}
    assert len(seeds) == 4 and base.sensor.fixed_pattern_seed not in seeds
    for d in draws:
        assert 0.7 * base.sensor.read_noise_e <= d.sensor.read_noise_e <= 1.4 * base.sensor.read_noise_e
        assert d.sensor.full_well_e == base.sensor.full_well_e  # the model's, not sampled
    assert sample_camera(np.random.default_rng(1), base) == draws[1]
