"""Bad input to the scene model, the street generator and the ray caster's camera is refused with a
one-line FogsimInputError naming the parameter; good input in numpy types is accepted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.scene import (
    Box, CameraPose, Cylinder, Ground, GroundStrip, LaneMarking, PointLight, Sphere, SpotLight,
    StreetScene, Sun, default_intrinsics, generate_street_scene, render_camera,
)
from fogsim.scene import labels as L
from fogsim.scene import model as M
from fogsim.scene import street as S
from tests.checks import refused


def _refused(name: str, fn, *args, **kw) -> str:
    return refused(fn, *args, match=name, **kw)


# --- materials and lights: physical ranges (bug 6) --------------------------------------------

@pytest.mark.parametrize("albedo", [(-0.5, 0.5, 0.5), (5.0, 0.5, 0.5), (0.5, 1.01, 0.5)])
def test_albedo_outside_0_1_is_refused(albedo):
    _refused("albedo", Box, (0, 0, 0), (1, 1, 1), L.CAR, albedo=albedo)
    _refused("albedo", Sphere, (0, 0, 0), 1.0, L.CAR, albedo=albedo)
    _refused("albedo", Cylinder, (0, 0), 0.0, 1.0, 0.2, L.POLE, albedo=albedo)
    _refused("albedo", GroundStrip, -1.0, 1.0, L.ROAD, albedo)
    _refused("albedo", LaneMarking, 0.0, albedo=albedo)
    _refused("default_albedo", Ground, strips=(), default_albedo=albedo)


def test_albedo_bounds_are_accepted():
    assert Box((0, 0, 0), (1, 1, 1), L.CAR, albedo=(0.0, 1.0, 0.5)).albedo == (0.0, 1.0, 0.5)


def test_negative_emission_and_light_levels_are_refused():
    _refused("emission", Box, (0, 0, 0), (1, 1, 1), L.POLE, material="emissive", emission=(-1, 0, 0))
    _refused("intensity_cd", PointLight, (0, 0, 4), (-100.0, 100.0, 100.0))
    _refused("intensity_cd", SpotLight, (0, 0, 8), (0, 0, -1), 0.5, (1.0, -1.0, 1.0))
    _refused("illuminance_lux", Sun, (0, 0, 1), (-1e5, 1e5, 1e5))
    _refused("scale", Sun.clear_sky, (0.3, 0.2, 0.9), -1.0)
    _refused("lumens", PointLight.from_lumens, (0, 0, 4), -5.0)
    # zero is a physical value (a lamp that is off)
    assert PointLight((0, 0, 4), (0, 0, 0)).intensity_cd == (0.0, 0.0, 0.0)


def test_negative_values_no_longer_reach_the_ray_caster():
    # an albedo of -0.5 used to shade to negative radiance; now the scene cannot be built
    with pytest.raises(FogsimInputError, match="albedo"):
        StreetScene(boxes=(Box((10, -1, 0), (12, 1, 3), L.BUILDING, albedo=(-0.5, -0.5, -0.5)),))


# --- Ground / GroundStrip fields (bug 7) -----------------------------------------------------

def test_ground_fields_are_validated():
    _refused("default_label_id", Ground, strips=(), default_label_id=999)
    _refused("default_label_id", Ground, strips=(), default_label_id=True)
    _refused("default_texture", Ground, strips=(), default_texture="bogus")
    _refused("x_min_m", Ground, strips=(), x_min_m=float("nan"))
    _refused("x_max_m", Ground, strips=(), x_max_m=math.inf)
    _refused("x_min_m", Ground, strips=(), x_min_m=10.0, x_max_m=5.0)
    _refused("strips", Ground, strips=(Box((0, 0, 0), (1, 1, 1), L.ROAD),))
    _refused("markings", Ground, strips=(), markings=("lane",))
    _refused("height_m", GroundStrip, -1.0, 1.0, L.SIDEWALK, height_m=math.inf)
    _refused("height_m", GroundStrip, -1.0, 1.0, L.SIDEWALK, height_m=-0.1)
    _refused("y_max_m", GroundStrip, -1.0, math.inf, L.SIDEWALK)
    _refused("width_m", LaneMarking, 0.0, width_m=math.nan)
    _refused("y_m", LaneMarking, math.inf)


def test_valid_ground_still_renders_its_default_label():
    g = Ground(strips=(), default_label_id=L.SIDEWALK, default_texture=None)
    v = render_camera(StreetScene(ground=g), width=4, height=2)
    assert v.label_ids[-1].tolist() == [L.SIDEWALK] * 4  # (was label 231 for id 999)


# --- numpy scalars are numbers (bug 30, scene part) -------------------------------------------

def test_numpy_scalars_are_accepted_and_stored_as_python_numbers():
    s = Sphere(np.array([1.0, 2.0, 3.0]), np.float32(0.5), np.int64(L.CAR), instance_id=np.int32(3))
    assert (s.radius_m, s.label_id, s.instance_id) == (0.5, L.CAR, 3)
    assert type(s.label_id) is int and type(s.instance_id) is int and type(s.radius_m) is float
    c = Cylinder((0, 0), np.float32(0), np.float64(2), np.float32(0.25), L.POLE)
    assert (c.z_min_m, c.z_max_m, c.radius_m) == (0.0, 2.0, 0.25)
    spot = SpotLight((0, 0, 8), (0, 0, -1), np.float32(0.5), (1, 1, 1))
    assert type(spot.cone_half_angle_rad) is float
    _refused("radius_m", Sphere, (0, 0, 0), True, L.CAR)
    _refused("instance_id", Box, (0, 0, 0), (1, 1, 1), L.CAR, instance_id=-1)
    _refused("instance_id", Box, (0, 0, 0), (1, 1, 1), L.CAR, instance_id=2**31)


# --- spots, poses (bug 29, scene part) -------------------------------------------------------

@pytest.mark.parametrize("cone", [0, 0.0, -1.0, math.pi, math.nan, "a"])
def test_spot_cone_outside_0_pi_is_refused(cone):
    _refused("cone_half_angle_rad", M.spot_solid_angle, cone)
    _refused("cone_half_angle_rad", M.spot_falloff, 0.1, cone)
    _refused("cone_half_angle_rad", SpotLight, (0, 0, 8), (0, 0, -1), cone, (1, 1, 1))
    _refused("cone_half_angle_rad", SpotLight.from_lumens, (0, 0, 8), (0, 0, -1), cone, 100.0)


def test_spot_solid_angle_is_unchanged_for_valid_cones():
    c = math.radians(60.0)
    b = M.SPOT_BEAM_FRACTION * c
    assert M.spot_solid_angle(c) == 2 * math.pi * (1 + (math.sin(b) - math.sin(c)) / (c - b))


def test_camera_pose_position_is_bounded():
    _refused("position_m", CameraPose, (1e300, 0, 1))
    _refused("position_m", CameraPose, (0, -2 * M.MAX_POSITION_M, 1))
    _refused("yaw_rad", CameraPose, yaw_rad="left")
    assert CameraPose((M.MAX_POSITION_M, 0, 1)).position_m[0] == M.MAX_POSITION_M


def test_render_camera_refuses_a_pose_that_is_not_a_camera_pose():
    scene = StreetScene()
    msg = _refused("pose", render_camera, scene, pose=(0, 0, 1), width=4, height=2)
    assert "CameraPose" in msg
    _refused("scene", render_camera, "street", width=4, height=2)
    _refused("intrinsics", render_camera, scene, (100.0, 100.0), width=4, height=2)


def test_street_scene_fields_are_typed():
    _refused("boxes", StreetScene, boxes=(Sphere((0, 0, 0), 1.0, L.CAR),))
    _refused("ground", StreetScene, ground=())
    _refused("camera", StreetScene, camera=(0, 0, 1))
    _refused("sun", StreetScene, sun=(0, 0, 1))
    _refused("length_m", StreetScene, length_m=-1.0)


# --- render_camera's image size (bug 12) ----------------------------------------------------

@pytest.mark.parametrize("kw, name", [({"width": 0}, "width"), ({"height": 0}, "height"),
                                      ({"width": -3, "height": 2}, "width"),
                                      ({"width": 4.0, "height": 2}, "width"),
                                      ({"width": True, "height": 2}, "width")])
def test_render_camera_refuses_sizes_below_one(kw, name):
    scene = StreetScene()
    _refused(name, render_camera, scene, **kw)
    _refused(name, render_camera, scene, default_intrinsics(8, 4), **kw)


def test_render_camera_sizes_default_to_the_calibration():
    scene = StreetScene()
    assert render_camera(scene, default_intrinsics(6, 3)).rgb_srgb.shape == (3, 6, 3)
    assert render_camera(scene, width=5, height=1).rgb_srgb.shape == (1, 5, 3)


# --- generate_street_scene (bugs 13, 14, 17, 28) ---------------------------------------------

@pytest.mark.parametrize("length", [20, 25, 29.5, 30])
def test_every_documented_length_builds(length):
    scene = generate_street_scene(0, length_m=length)
    assert scene.length_m == length
    lights = [b for b in scene.boxes if b.label_id == L.TRAFFIC_LIGHT]
    assert all(b.max_m[0] <= length + 0.2 for b in lights)


def test_lengths_from_30_m_give_the_scenes_they_gave():
    # traffic lights draw from [30, length] as before for every length >= 30: nothing else moves
    a, b = generate_street_scene(4, length_m=30.0), generate_street_scene(4, length_m=30)
    assert a == b


@pytest.mark.parametrize("kw, name", [
    ({"far_m": math.inf}, "far_m"), ({"far_m": 1e12}, "far_m"), ({"far_m": math.nan}, "far_m"),
    ({"far_m": 50.0}, "far_m"), ({"length_m": 1e12}, "length_m"), ({"length_m": math.inf}, "length_m"),
    ({"length_m": 19.9}, "length_m"), ({"length_m": "120"}, "length_m"),
    ({"road_width_m": "7"}, "road_width_m"), ({"parked_car_density": math.nan}, "parked_car_density"),
])
def test_unbounded_or_bad_extents_are_refused(kw, name):
    msg = _refused(name, generate_street_scene, 0, **kw)
    if name in ("far_m", "length_m"):
        assert f"{S.MAX_FAR_M:g}" in msg or f"{S.MAX_LENGTH_M:g}" in msg


def test_far_m_within_its_range_is_accepted():
    assert generate_street_scene(0, length_m=20, far_m=200.0).ground.x_max_m == 260.0


@pytest.mark.parametrize("seed", [-1, True, 1.5, "0", None])
def test_bad_seeds_are_refused(seed):
    _refused("seed", generate_street_scene, seed)


@pytest.mark.parametrize("name", ["n_pedestrians", "n_driving_cars"])
@pytest.mark.parametrize("value", [math.nan, -1, 2.7, True, "3", S.MAX_COUNT + 1])
def test_counts_must_be_ints_ge_0(name, value):
    _refused(name, generate_street_scene, 0, **{name: value})


def test_counts_accept_numpy_ints_and_zero():
    assert generate_street_scene(1, n_pedestrians=np.int64(3)) == generate_street_scene(1, n_pedestrians=3)
    scene = generate_street_scene(1, n_driving_cars=0, n_pedestrians=0)
    assert not [s for s in scene.spot_lights if s.kind == "headlight"]  # parked cars are off
    assert not [c for c in scene.cylinders if c.label_id == L.PERSON]
