"""Regressions for the audit of the image physical modes (camera geometry, poses, disparity)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.camera.geometry import disparity_to_depth, middlebury_disparity_to_depth


def test_infinite_disparity_is_an_unknown_pixel_not_zero_depth():
    d = np.array([np.inf, -np.inf, np.nan, 0.0, 2.0])
    z = disparity_to_depth(d, 0.5, 1000.0)
    assert np.isnan(z[:3]).all()
    assert z[3] == np.inf and z[4] == pytest.approx(250.0)
    assert np.isnan(middlebury_disparity_to_depth(np.inf, 0.5, 1000.0, 0.0))
    assert np.isnan(disparity_to_depth(np.inf, 0.5, 1000.0))
    assert disparity_to_depth(2.0, 0.5, 1000.0) == pytest.approx(250.0)
    assert math.isinf(disparity_to_depth(0.0, 0.5, 1000.0))


def _pitched_pose(pitch_rad: float, z_m: float) -> np.ndarray:
    """OpenCV camera axes -> world (x forward, y left, z up), pitched up, at height z_m."""
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    t = np.eye(4)
    t[:3, :3] = [[0.0, sp, cp], [-1.0, 0.0, 0.0], [0.0, -cp, sp]]
    t[2, 3] = z_m
    return t


def _scene():
    from fogsim.camera.intrinsics import Intrinsics

    img = np.full((8, 10, 3), 40, np.uint8)
    z = np.full((8, 10), 60.0)
    return img, z, Intrinsics(fx=10.0, fy=10.0, cx=4.5, cy=3.5)


def test_pose_records_its_own_pitch_and_height_and_matches_the_mount():
    from fogsim import Fog
    from fogsim.image.pipeline import ImageGeometry, fog_image
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    img, z, k = _scene()
    med = ExponentialHeightFog(Fog.from_mor(50.0), 5.0)
    posed = fog_image(img, ImageGeometry.from_depth(z, k, camera_to_world=_pitched_pose(0.3, 2.0)),
                      med, airlight=0.9)
    mounted = fog_image(img, ImageGeometry.from_depth(z, k, camera_height_m=2.0, camera_pitch_rad=0.3),
                        med, airlight=0.9)
    assert posed.parameters()["camera_pitch_rad"] == pytest.approx(0.3, abs=1e-12)
    assert posed.parameters()["camera_height_m"] == pytest.approx(2.0)
    assert mounted.parameters()["camera_pitch_rad"] == 0.3
    np.testing.assert_allclose(posed.transmittance, mounted.transmittance, rtol=1e-12)


@pytest.mark.parametrize("kw", [{"camera_height_m": 50.0}, {"camera_pitch_rad": 0.4},
                                {"camera_height_m": 50.0, "camera_pitch_rad": 0.4}])
def test_pose_with_height_or_pitch_is_refused(kw):
    from fogsim.errors import FogsimInputError
    from fogsim.image.pipeline import ImageGeometry

    _, z, k = _scene()
    with pytest.raises(FogsimInputError, match="camera_height_m=.*camera_pitch_rad=.*camera_to_world"):
        ImageGeometry.from_depth(z, k, camera_to_world=np.eye(4), **kw)
    # the defaults stated explicitly are the same geometry, not a conflict
    ImageGeometry.from_depth(z, k, camera_to_world=np.eye(4), camera_height_m=1.5, camera_pitch_rad=0.0)


def test_camera_height_is_measured_from_the_height_fogs_ground():
    from fogsim import Fog
    from fogsim.image.pipeline import ImageGeometry, fog_image
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    img, z, k = _scene()
    geo = ImageGeometry.from_depth(z, k, camera_height_m=1.5)
    low = fog_image(img, geo, ExponentialHeightFog(Fog.from_mor(50.0), 5.0), airlight=0.9)
    high = fog_image(img, geo, ExponentialHeightFog(Fog.from_mor(50.0), 5.0, ground_height_m=5.0),
                     airlight=0.9)
    np.testing.assert_allclose(high.transmittance, low.transmittance, rtol=1e-12, atol=0)
    assert np.array_equal(high.foggy, low.foggy)
    p = high.parameters()
    assert p["camera_height_m"] == 1.5 and p["camera_z_m"] == 6.5 and p["ground_height_m"] == 5.0
    # the extinction at the camera is that 1.5 m above the ground, not sigma_0 under it
    assert p["height_fog_sigma_t_camera_per_m"] == pytest.approx(
        low.parameters()["height_fog_sigma_t_camera_per_m"], rel=1e-12)
    assert p["height_fog_sigma_t_camera_per_m"] < 0.9 * p["height_fog_sigma_t_ground_per_m"]


def test_camera_height_is_measured_from_a_ground_field_specs_ground():
    from fogsim import Fog
    from fogsim.image.pipeline import ImageGeometry, fog_image, ground_height_m
    from fogsim.physics.field_spec import field_from_spec

    img, z, k = _scene()
    geo = ImageGeometry.from_depth(z, k, camera_height_m=1.5)
    fog = Fog.from_mor(30.0)
    at0 = fog_image(img, geo, field_from_spec("ground:scale_height_m=5", fog), airlight=0.9)
    at5 = fog_image(img, geo, field_from_spec("ground:scale_height_m=5,ground_height_m=5", fog),
                    airlight=0.9)
    np.testing.assert_allclose(at5.transmittance, at0.transmittance, atol=1e-9)
    assert at5.parameters()["camera_z_m"] == 6.5
    assert ground_height_m(Fog.from_mor(30.0)) == 0.0
    assert ground_height_m(field_from_spec("banks", fog)) == 0.0



def test_camera_height_is_measured_from_an_api_ground_fields_ground():
    from fogsim import Fog
    from fogsim.image.pipeline import ImageGeometry, fog_image
    from fogsim.physics.field import ground_fog

    img, z, k = _scene()
    geo = ImageGeometry.from_depth(z, k, camera_height_m=1.5)
    fog = Fog.from_mor(30.0)
    at0 = fog_image(img, geo, ground_fog(fog, 5.0, 40.0), airlight=0.9)
    at5 = fog_image(img, geo, ground_fog(fog, 5.0, 45.0, ground_height_m=5.0), airlight=0.9)
    np.testing.assert_allclose(at5.transmittance, at0.transmittance, atol=1e-9)
    assert at5.parameters()["camera_z_m"] == 6.5

def test_pose_is_in_world_coordinates_whatever_the_ground():
    from fogsim import Fog
    from fogsim.image.pipeline import ImageGeometry, fog_image
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    img, z, k = _scene()
    posed = ImageGeometry.from_depth(z, k, camera_to_world=_pitched_pose(0.0, 6.5))
    r = fog_image(img, posed, ExponentialHeightFog(Fog.from_mor(50.0), 5.0, ground_height_m=5.0),
                  airlight=0.9)
    p = r.parameters()
    assert p["camera_z_m"] == 6.5 and p["camera_height_m"] == pytest.approx(1.5)
    mounted = fog_image(img, ImageGeometry.from_depth(z, k, camera_height_m=1.5),
                        ExponentialHeightFog(Fog.from_mor(50.0), 5.0, ground_height_m=5.0), airlight=0.9)
    np.testing.assert_allclose(r.transmittance, mounted.transmittance, rtol=1e-12)


def test_a_posed_camera_below_a_raised_ground_sees_the_ground_extinction():
    from fogsim import Fog
    from fogsim.image.pipeline import ImageGeometry, fog_image
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    img, _, k = _scene()
    hf = ExponentialHeightFog(Fog.from_mor(100.0), 10.0, ground_height_m=20.0)
    geo = ImageGeometry.from_distance(np.full((8, 10), 40.0), k, camera_to_world=_pitched_pose(0.0, 1.5))
    res = fog_image(img, geo, hf)
    assert res.info["height_fog_sigma_t_camera_per_m"] == hf.sigma_t_ground_per_m
    assert res.info["camera_height_m"] == pytest.approx(-18.5)
    # every ray stays below the ground (level, at most 22 deg up, 40 m): the ground's fog
    np.testing.assert_allclose(res.transmittance, np.exp(-hf.sigma_t_ground_per_m * 40.0), rtol=1e-12)
