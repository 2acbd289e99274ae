"""Photometric light levels: spot flux -> candela, lamps in lux, the CIE sky, sun/sky ratio."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.scene import CameraPose, Ground, PointLight, SpotLight, StreetScene, Sun, render_camera
from fogsim.scene.model import SPOT_BEAM_FRACTION, spot_falloff, spot_solid_angle
from fogsim.scene.shading import _lamp_irradiance
from fogsim.scene.sky import (NIGHT_SKY, Sky, clear_sky_zenith_luminance, diffuse_horizontal_lux,
                              envmap_directions, horizontal_illuminance_factor, luminance,
                              relative_luminance, sky_envmap, sun_normal_illuminance_lux)


def mitsuba_spot_falloff(theta, cutoff, beam):
    """Mitsuba 3 ``spot`` plugin's falloff, written out independently: 1 inside ``beam_width``,
    ``(cutoff - theta) / (cutoff - beam_width)`` up to ``cutoff_angle``, 0 outside."""
    t = np.asarray(theta, float)
    return np.where(t <= beam, 1.0, np.where(t < cutoff, (cutoff - t) / (cutoff - beam), 0.0))


@pytest.mark.parametrize("deg", [10.0, 20.0, 40.0, 60.0, 80.0])
def test_spot_solid_angle_is_the_integral_of_mitsubas_falloff(deg):
    c = math.radians(deg)
    t = np.linspace(0.0, c, 200_001)
    f = mitsuba_spot_falloff(t, c, SPOT_BEAM_FRACTION * c)
    numeric = 2 * math.pi * np.trapezoid(f * np.sin(t), t)
    assert spot_solid_angle(c) == pytest.approx(numeric, rel=1e-7)
    assert np.allclose(spot_falloff(t, c), f)


def test_from_lumens_gives_flux_back():
    s = SpotLight.from_lumens((0, 0, 8), (0, 0, -1), math.radians(60), 12_000.0)
    assert s.lumens == pytest.approx(12_000.0)
    assert float(luminance(s.intensity_cd)) == pytest.approx(12_000.0 / spot_solid_angle(math.radians(60)))
    p = PointLight.from_lumens((0, 0, 3), 1000.0)
    assert float(luminance(p.intensity_cd)) == pytest.approx(1000.0 / (4 * math.pi))
    with pytest.raises(FogsimInputError, match="lumens"):
        SpotLight.from_lumens((0, 0, 8), (0, 0, -1), 1.0, -5.0)


def test_presets_are_in_catalogue_ranges():
    lamp = SpotLight.street_lamp((0, 0, 8))
    assert 10_000 <= lamp.lumens <= 20_000
    beam = SpotLight.low_beam((0, 0, 0.6), (1, 0, 0))
    assert 1_000 <= beam.lumens <= 1_500
    assert 10_000 <= float(luminance(beam.intensity_cd)) <= 30_000  # ECE R112 peak range
    tail = SpotLight.taillight((0, 0, 0.8), (-1, 0, 0))
    assert 4 <= float(luminance(tail.intensity_cd)) <= 12  # ECE R7
    assert tail.intensity_cd[0] > 10 * tail.intensity_cd[1]  # red


def test_mitsuba_spot_has_the_profile_we_integrate():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    from fogsim.render.mitsuba_scene import _spot

    s = SpotLight((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), math.radians(40.0), (1.0, 1.0, 1.0))
    em = mi.load_dict(_spot(mi, s))
    for deg in (0.0, 20.0, 32.0, 35.0, 38.0, 41.0):
        t = math.radians(deg)
        it = mi.Interaction3f()
        it.p = mi.Point3f(math.sin(t), 0.0, -math.cos(t))  # 1 m away, theta off axis
        _ds, spec = em.sample_direction(it, mi.Point2f(0.5, 0.5))
        assert spec[0] == pytest.approx(float(spot_falloff(t, s.cone_half_angle_rad)), abs=1e-5)


def test_lamp_of_i_candela_gives_i_over_d2_lux():
    scene = StreetScene(point_lights=(PointLight((0.0, 0.0, 4.0), (500.0, 500.0, 500.0)),),
                        spot_lights=(SpotLight((10.0, 0.0, 5.0), (0.0, 0.0, -1.0), math.radians(30),
                                               (2000.0, 2000.0, 2000.0)),))
    pts = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    nrm = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    e = _lamp_irradiance(scene, pts, nrm, lambda p, u, t: np.zeros(len(p), bool), shadows=True)
    # the point light: 500 / 4^2 (the spot, 10 m away at 51 deg off the cone, adds nothing)
    assert e[0] == pytest.approx([500.0 / 16.0] * 3, rel=1e-9)
    # below the spot: 2000 cd / 5^2, plus the point light at 10.77 m, 68 deg off the normal
    d = math.hypot(10.0, 4.0)
    assert e[1] == pytest.approx([2000.0 / 25.0 + 500.0 * (4.0 / d) / d ** 2] * 3, rel=1e-9)


def test_ray_caster_lamp_luminance_on_the_ground():
    """Camera looking straight down at the ground below a 400 cd lamp 4 m up: the ground (albedo
    0.5, plain) has luminance 0.5 * (400 / 16) / pi, the night sky switched off."""
    dark = Sky(cie_type=5, zenith_luminance_cd_m2=0.0)
    scene = StreetScene(ground=Ground(strips=(), default_albedo=(0.5, 0.5, 0.5), default_texture=None),
                        point_lights=(PointLight((0.0, 0.0, 4.0), (400.0, 400.0, 400.0)),),
                        night_sky=dark, camera=CameraPose((0.3, 0.0, 10.0), pitch_rad=-math.pi / 2))
    v = render_camera(scene, width=9, height=9, lighting="night", exposure=1.0,
                      ambient_occlusion=False)
    centre = float(v.rgb_linear[4, 4].mean())
    assert centre == pytest.approx(0.5 * 25.0 / math.pi, rel=0.06)  # plain texture: +-5 % noise
    assert v.exposure == 1.0


# ---- the CIE general sky ------------------------------------------------------------------

def _dir(zenith_deg, azimuth_deg):
    z, a = math.radians(zenith_deg), math.radians(azimuth_deg)
    return np.array([math.sin(z) * math.cos(a), math.sin(z) * math.sin(a), math.cos(z)])


@pytest.mark.parametrize("zs", [20.0, 45.0, 70.0])
def test_type_12_is_the_cie_1973_clear_sky(zs):
    """CIE S 011 type 12 = the CIE (1973) clear sky: L/Lz = (0.91 + 10 exp(-3 chi) + 0.45 cos^2
    chi)(1 - exp(-0.32 / cos Z)) / ((0.91 + 10 exp(-3 Zs) + 0.45 cos^2 Zs)(1 - exp(-0.32)))."""
    sun = _dir(zs, 0.0)
    f = lambda x: 0.91 + 10 * math.exp(-3 * x) + 0.45 * math.cos(x) ** 2  # noqa: E731
    for z, a in [(0, 0), (30, 90), (60, 180), (80, 45), (zs, 0.0), (85, 0)]:
        d = _dir(z, a)
        chi = math.acos(float(np.clip(d @ sun, -1, 1)))
        ref = f(chi) * (1 - math.exp(-0.32 / math.cos(math.radians(z)))) / (
            f(math.radians(zs)) * (1 - math.exp(-0.32)))
        assert float(relative_luminance(d, sun, 12)) == pytest.approx(ref, rel=2e-3)


def test_type_1_is_close_to_the_moon_spencer_overcast_sky():
    sun = _dir(40.0, 0.0)
    # horizon 1/3 of the zenith as Moon & Spencer's (1 + 2 cos Z) / 3; in between the standard's
    # steep gradation deviates by up to 0.08 (at Z = 75 deg: 0.424 vs 0.506)
    assert float(relative_luminance(_dir(90.0, 10.0), sun, 1)) == pytest.approx(1 / 3, rel=5e-3)
    for z in (0, 30, 60, 75, 85):
        ref = (1 + 2 * math.cos(math.radians(z))) / 3
        assert float(relative_luminance(_dir(z, 123.0), sun, 1)) == pytest.approx(ref, abs=0.09)
    # the overcast sky's horizontal illuminance: E = 7 pi / 9 Lz (Moon & Spencer)
    assert horizontal_illuminance_factor(sun, 1) == pytest.approx(7 * math.pi / 9, rel=0.01)
    assert horizontal_illuminance_factor(sun, 5) == pytest.approx(math.pi, rel=1e-3)


def test_clear_sky_levels_and_direct_to_diffuse_ratio():
    h = math.radians(60.0)
    e_dn = sun_normal_illuminance_lux(h)
    assert e_dn == pytest.approx(100_000.0, rel=0.03)  # ~100 klx at high sun
    e_d = diffuse_horizontal_lux(h)
    ratio = e_dn * math.sin(h) / e_d
    assert ratio == pytest.approx(5.69, abs=0.02)
    assert 4.0 <= ratio <= 8.0  # measured clear skies at high sun (Darula & Kittler; Littlefair)
    sun = _dir(30.0, 0.0)
    lz = clear_sky_zenith_luminance(sun)
    assert 3_000 < lz < 7_000  # kcd/m^2 range of clear skies at 60 deg (Karayel et al.: 4.4)
    # the sky integrates to the diffuse illuminance
    assert lz * horizontal_illuminance_factor(sun) == pytest.approx(e_d, rel=1e-9)
    s = Sun.clear_sky(sun)
    assert float(luminance(s.illuminance_lux)) == pytest.approx(e_dn, rel=1e-9)
    assert float(luminance(Sky().radiance((0.0, 0.0, 1.0), sun))) == pytest.approx(lz, rel=1e-9)
    assert float(luminance(NIGHT_SKY.radiance((0.3, 0.0, 0.95), sun))) == pytest.approx(0.02)


def test_envmap_brightest_pixel_is_at_the_sun():
    for sun in (_dir(35.0, 40.0), _dir(60.0, -120.0), _dir(20.0, 170.0)):
        m = sky_envmap(Sky(), sun, rows=64)
        i, j = np.unravel_index(np.argmax(luminance(m)), m.shape[:2])
        d = envmap_directions(64)[i, j]
        assert math.degrees(math.acos(float(np.clip(d @ sun, -1, 1)))) < 4.0
        assert m.shape == (64, 128, 3) and m.dtype == np.float32


def test_mitsuba_envmap_eval_follows_the_sun():
    """Mitsuba's own envmap lookup, with the exporter's bitmap and to_world, is brightest towards
    the sun and equals the sky model away from it."""
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    from fogsim.render.mitsuba_scene import sky_bitmap

    sun = _dir(40.0, 65.0)
    scene = StreetScene(sun=Sun.clear_sky(sun))
    env = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(sky_bitmap(scene)),
                        "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], 90)})

    def ev(d):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*[-float(c) for c in d])
        return np.array(env.eval(si))

    towards, away = ev(sun), ev(_dir(40.0, 65.0 + 180.0))
    assert luminance(towards) > 3 * luminance(away)
    for d in (_dir(60.0, -100.0), _dir(10.0, 20.0), _dir(80.0, 200.0)):
        assert ev(d) == pytest.approx(scene.sky.radiance(d, sun), rel=0.02)


def test_sky_validation():
    with pytest.raises(FogsimInputError, match="cie_type"):
        Sky(cie_type=16)
    with pytest.raises(FogsimInputError, match="zenith_luminance_cd_m2"):
        Sky(zenith_luminance_cd_m2=-1.0)
    with pytest.raises(FogsimInputError, match="tint_zenith_rgb"):
        Sky(tint_zenith_rgb=(0.0, 0.0, 0.0))
    with pytest.raises(FogsimInputError, match="sky"):
        StreetScene(sky=(1.0, 1.0, 1.0))
