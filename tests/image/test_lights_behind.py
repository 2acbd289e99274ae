"""A light behind the start of the view rays (cos gamma < 0) in dense fog: its single-scattered
airlight is tiny (below e^{-T_sv}), but the closed form's prefactor e^{-T_sv cos gamma} times a
difference of two nearly equal table values made it huge or negative (a lamp 500 m behind in
MOR 30 m fog saturated the image). Such rays are now integrated by quadrature."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim import Fog
from fogsim.camera import Intrinsics
from fogsim.image import NIGHT, ImageGeometry, LightSource, fog_image
from fogsim.image.night import light_airlight_image
from fogsim.physics.point_airlight import BEHIND_TABLE_MAX, airlight_quadrature, point_light_airlight


def _quad(beta, d_sv, d_vp, gamma, g, nodes=256):
    light = [d_sv * math.cos(gamma), d_sv * math.sin(gamma), 0.0]
    return float(airlight_quadrature(beta, light, [1.0, 0.0, 0.0], d_vp, g=g, nodes=nodes))


@pytest.mark.parametrize("g", [0.0, 0.87])
def test_point_light_behind_matches_the_quadrature(g):
    worst = {"table": 0.0, "exact": 0.0}
    for beta in (0.01, 0.1):
        for d_sv in (20.0, 100.0, 500.0, 1000.0):
            for gamma in (1.7, 2.2, 2.8, 3.1):
                for d_vp in (10.0, 100.0, math.inf):
                    want = _quad(beta, d_sv, d_vp, gamma, g)
                    for exact in (False, True):
                        got = float(point_light_airlight(beta, d_sv, d_vp, gamma, g=g, exact=exact))
                        assert got >= 0.0 and math.isfinite(got), (beta, d_sv, gamma, d_vp, got)
                        err = abs(got - want) / max(want, 1e-300)
                        key = "exact" if exact else "table"
                        worst[key] = max(worst[key], err)
    # before: errors of 1e+11 .. 1e+70 (and negative values) for -T_sv cos(gamma) > 3; now the
    # table's own accuracy where it is used (-T_sv cos(gamma) <= BEHIND_TABLE_MAX), else exact
    assert worst["table"] < 5e-3 and worst["exact"] < 1e-6, worst


def test_the_table_and_the_quadrature_meet_at_the_threshold():
    # just inside the table's range and just outside: the same physics, within the table's error
    beta, d_sv = 0.05, 40.0
    for d_vp in (15.0, math.inf):
        for side in (-1e-6, 1e-6):
            cosg = -(BEHIND_TABLE_MAX + side) / (beta * d_sv)
            gamma = math.acos(cosg)
            got = float(point_light_airlight(beta, d_sv, d_vp, gamma))
            assert got == pytest.approx(_quad(beta, d_sv, d_vp, gamma, 0.0), rel=3e-3)


def test_large_a1_closed_form_in_front_and_behind():
    # A1 = T_sv sin(gamma) > 64 (the light over 64 optical depths away): the leading asymptotic
    # term, now with A0's exponent folded in (expm1 differences times e^{+T_sv |cos gamma|}
    # cancelled to 0 or blew up). Its relative error is sec^2(gamma / 2) - 1 at most in front.
    beta, d_sv = 0.5, 300.0
    for gamma in (0.6, 1.2, 1.9, 2.9):
        for d_vp in (50.0, math.inf):
            got = float(point_light_airlight(beta, d_sv, d_vp, gamma))
            want = _quad(beta, d_sv, d_vp, gamma, 0.0, nodes=512)
            assert math.isfinite(got) and got >= 0.0
            assert got == pytest.approx(want, rel=1.0 / math.cos(gamma / 2) ** 2 - 1 + 1e-3), gamma


def _lamp_image(method):
    k = Intrinsics(60.0, 60.0, 31.5, 15.5)
    dist = np.full((32, 64), 20.0)
    dist[:8] = np.inf
    lamp = LightSource(position_m=(0.0, -5.0, -500.0), intensity_cd=1e4)  # 500 m behind
    return k, dist, lamp, light_airlight_image((32, 64), k, dist, [lamp], 0.1, g=0.87, method=method)


@pytest.mark.parametrize("method", ["table", "exact"])
def test_light_airlight_image_of_a_lamp_behind(method):
    k, dist, lamp, img = _lamp_image(method)
    assert np.isfinite(img).all() and (img >= 0).all()
    # every pixel is the quadrature's (a lamp 500 m behind in MOR 30 m: below 1e-20 cd/m^2)
    r, c = 20, 10
    o = np.array([(c - k.cx) / k.fx, (r - k.cy) / k.fy, 1.0])
    want = float(airlight_quadrature(0.1, lamp.position_m, o, dist[r, c], intensity=1e4, g=0.87, nodes=128))
    assert img.max() < 1e-15
    assert img[r, c, 1] == pytest.approx(want, rel=0.02, abs=1e-30)


def test_a_lamp_far_behind_does_not_light_the_foggy_image():
    # before: mean code 50 -> 164 (MOR 30 m, a 10 kcd lamp 500 m behind the camera)
    k = Intrinsics(60.0, 60.0, 31.5, 15.5)
    img = np.full((32, 48, 3), 40, np.uint8)
    geom = ImageGeometry.from_distance(np.full((32, 48), 20.0), k)
    cfg = NIGHT.with_(airlight=0.2)
    without = fog_image(img, geom, Fog.from_mor(30.0), cfg, lights=[]).foggy.astype(int)
    for z_m in (-500.0, -1000.0, -60.0):
        lamp = LightSource(position_m=(0.0, -5.0, z_m), intensity_cd=1e4)
        with_lamp = fog_image(img, geom, Fog.from_mor(30.0), cfg, lights=[lamp]).foggy.astype(int)
        assert np.abs(with_lamp - without).max() <= 1, z_m


@pytest.mark.parametrize("value", ["5000", True, [1000, 2000, "3000"], 1e13, [1.0, 2.0, 1e300]])
def test_light_intensities_must_be_plain_numbers_in_range(value):
    # strings and booleans were taken as numbers (true -> 1 cd); 1e100 cd turned a NIGHT image
    # black and 1e308 crashed the estimator with ZeroDivisionError
    from fogsim.errors import FogsimInputError
    from fogsim.image.lights import lights_from_dicts

    with pytest.raises(FogsimInputError, match=r"light 0: intensity_cd"):
        lights_from_dicts([{"position_m": [0, -3, 20], "intensity_cd": value}])
    with pytest.raises(FogsimInputError, match=r"cone_half_angle_deg"):
        lights_from_dicts([{"position_m": [0, -3, 20], "intensity_cd": 10, "kind": "spot",
                            "cone_half_angle_deg": "30", "direction": [0, 0, 1]}])
    ok = lights_from_dicts([{"position_m": [0, -3, 20], "intensity_cd": [1e9, 1e9, 1e9]}])
    assert ok[0].luminous_intensity_cd == pytest.approx(1e9)
