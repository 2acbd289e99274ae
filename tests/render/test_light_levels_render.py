"""One photometric scale in both renderers, and the exposure that makes pictures of it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.render.exposure import (auto_exposure, ev100_from_luminance, exposure_from_ev,
                                    log_average_luminance, resolve_exposure)
from fogsim.render.render import tonemap
from fogsim.scene import labels as L


def test_auto_exposure_maps_the_log_average_to_the_key():
    rng = np.random.default_rng(0)
    y = np.exp(rng.normal(math.log(800.0), 1.0, size=(64, 64)))  # a day view, cd/m^2
    img = np.repeat(y[..., None], 3, axis=2)
    k = auto_exposure(img, key=0.18, low=0.0, high=100.0)
    assert k * float(np.exp(np.mean(np.log(1e-4 + y)))) == pytest.approx(0.18, rel=1e-9)
    # robust: a few lamps 10^6 times brighter move the exposure by < 3 %
    img2 = img.copy()
    img2[:3, :3] = 1e9
    assert auto_exposure(img2) == pytest.approx(auto_exposure(img), rel=0.03)
    # scale-invariant (up to delta = 1e-4 cd/m^2): a view 10^5 times darker, 10^5 times the exposure
    assert auto_exposure(img * 1e-5) == pytest.approx(1e5 * auto_exposure(img), rel=0.03)
    assert log_average_luminance(np.full((2, 2, 3), 5.0), low=0, high=100) == pytest.approx(5.0, rel=1e-4)
    # the clip-curve cap: the 99th percentile maps to at most 1
    kc = auto_exposure(img, white_percentile=99.0)
    assert kc <= k and kc * np.percentile(y, 99.0) <= 1.0 + 1e-9


def test_exposure_from_ev():
    assert exposure_from_ev(0.0) == pytest.approx(1 / 1.2)
    assert exposure_from_ev(15.0) == pytest.approx(1 / (1.2 * 2 ** 15))
    assert ev100_from_luminance(12.5 / 100 * 2 ** 10) == pytest.approx(10.0)
    with pytest.raises(FogsimInputError, match="ev100"):
        exposure_from_ev(float("nan"))


def test_tonemap_auto_and_bad_exposures():
    img = np.full((4, 4, 3), 3000.0)
    out = tonemap(img, exposure="auto")
    assert out.dtype == np.uint8 and 100 < int(out.mean()) < 140  # middle grey (0.18 -> 118)
    assert (tonemap(img, exposure=1.0) == 255).all()  # photometric radiance needs an exposure
    for bad in ("bright", -1.0, 0.0, float("inf")):
        with pytest.raises(FogsimInputError, match="exposure"):
            tonemap(img, exposure=bad)
    assert resolve_exposure(2.5, None) == 2.5


def test_ray_caster_default_exposure_is_auto():
    from fogsim.scene import generate_street_scene, render_camera

    sc = generate_street_scene(0)
    v = render_camera(sc, width=64, height=32)
    raw = render_camera(sc, width=64, height=32, exposure=1.0)
    assert v.exposure == pytest.approx(auto_exposure(raw.rgb_linear, white_percentile=99.0), rel=1e-4)
    assert 1e-5 < v.exposure < 1e-3  # a day view of ~10^3 cd/m^2
    assert np.allclose(v.rgb_linear, raw.rgb_linear * v.exposure, rtol=1e-5)
    night = render_camera(sc, width=64, height=32, lighting="night")
    assert night.exposure > 100 * v.exposure  # one radiometric scale: night is far darker
    assert 20 < night.rgb_srgb.mean() < 200


def test_ray_caster_and_path_tracer_agree_on_a_clear_day():
    """Mean radiance of a clear day view (ground and two buildings under the CIE clear sky and the
    clear-sky sun) within 4 % (measured: +1.8 %; the sky pixels +2 %, whose cause -- the path
    tracer's pixel filter over the circumsolar gradient -- is not pinned down). Albedos on the
    exporter's 16-level sRGB grid (no quantisation), no procedural textures, no ambient-occlusion
    hack in the ray caster, ground albedo ~ its bounce albedo (0.12)."""
    pytest.importorskip("mitsuba")
    from fogsim.render import render_view
    from fogsim.scene import (Box, CameraPose, Ground, GroundStrip, StreetScene, Sun,
                              default_intrinsics, render_camera)

    g, a1, a2 = (0.1329,) * 3, (0.3185, 0.3185, 0.2462), (0.1329, 0.2462, 0.3185)
    sc = StreetScene(boxes=(Box((20, -6, 0), (30, -2, 8), L.BUILDING, albedo=a1),
                            Box((15, 3, 0), (18, 6, 3), L.BUILDING, albedo=a2)),
                     ground=Ground(strips=(GroundStrip(-4, 4, L.ROAD, g),), default_albedo=g,
                                   default_texture=None),
                     sun=Sun.clear_sky((0.4, -0.3, 0.7)), camera=CameraPose((0, 0, 1.5), pitch_rad=-0.05))
    w, h = 64, 32
    k = default_intrinsics(w, h)
    rc = render_camera(sc, k, width=w, height=h, exposure=1.0, ambient_occlusion=False).rgb_linear
    pt = render_view(sc, k, width=w, height=h, spp=128, seed=1).radiance_linear
    assert 1000 < float(pt.mean()) < 20_000  # cd/m^2: a sunlit street
    assert float(rc.mean()) == pytest.approx(float(pt.mean()), rel=0.04)
