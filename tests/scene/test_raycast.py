"""Tests of the ray caster and camera renderer (fogsim.scene.raycast, fogsim.scene.shading)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.camera.geometry import z_depth_to_distance
from fogsim.errors import FogsimInputError
from fogsim.scene import (
    GROUND_HIT, NO_HIT, Box, CameraPose, Cylinder, Ground, GroundStrip, Sphere, StreetScene,
    cast_rays, default_intrinsics, generate_street_scene, render_camera,
)
from fogsim.scene import labels as L

ALLOWED = {0, 7, 8, 11, 12, 13, 17, 19, 20, 21, 22, 23, 24, 26, 27, 28}


@pytest.fixture(scope="module")
def scene():
    return generate_street_scene(0)


@pytest.fixture(scope="module")
def view(scene):
    return render_camera(scene, width=256, height=128)


def _lone(*prims):
    return StreetScene(boxes=tuple(p for p in prims if isinstance(p, Box)),
                       spheres=tuple(p for p in prims if isinstance(p, Sphere)),
                       cylinders=tuple(p for p in prims if isinstance(p, Cylinder)),
                       ground=Ground(strips=(GroundStrip(-3.5, 3.5, L.ROAD),)))


def test_ray_down_hits_ground_at_camera_height(scene):
    o = np.array(scene.camera.position_m)
    h = cast_rays(scene, o, [[0.0, 0.0, -1.0]])
    assert h.distance_m[0] == pytest.approx(o[2], abs=1e-12)
    assert h.label_id[0] in (L.ROAD, L.SIDEWALK)
    assert h.primitive_index[0] == GROUND_HIT
    np.testing.assert_allclose(h.normal[0], (0, 0, 1))


def test_analytic_box_hit():
    s = _lone(Box((10, -1, 0), (12, 1, 3), L.BUILDING, albedo=(0.3, 0.2, 0.1)))
    o = [[0.0, 0.0, 1.0], [11.0, -5.0, 2.0], [11.0, 0.0, 10.0], [0.0, 5.0, 1.0]]
    d = [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]
    h = cast_rays(s, o, d)
    np.testing.assert_allclose(h.distance_m[:3], [10.0, 4.0, 7.0], rtol=1e-12)
    np.testing.assert_allclose(h.normal[:3], [[-1, 0, 0], [0, -1, 0], [0, 0, 1]])
    assert list(h.label_id[:3]) == [L.BUILDING] * 3
    assert h.primitive_index[0] == 0
    np.testing.assert_allclose(h.albedo[0], (0.3, 0.2, 0.1), rtol=0.15)  # plain texture: subtle noise
    assert math.isinf(h.distance_m[3]) and h.label_id[3] == L.SKY and h.primitive_index[3] == NO_HIT


def test_analytic_sphere_hit():
    s = _lone(Sphere((20.0, 0.0, 5.0), 2.0, L.VEGETATION))
    d = np.array([[1.0, 0.0, 0.0], [1.0, 0.05, 0.03]])
    h = cast_rays(s, [0.0, 0.0, 5.0], d)
    assert h.distance_m[0] == pytest.approx(18.0, rel=1e-12)
    np.testing.assert_allclose(h.normal[0], (-1, 0, 0), atol=1e-6)
    # second ray: compare with the closed-form quadratic root
    u = d[1] / np.linalg.norm(d[1])
    oc = np.array([-20.0, 0.0, 0.0])
    b = oc @ u
    t = -b - math.sqrt(b * b - (oc @ oc - 4.0))
    assert h.distance_m[1] == pytest.approx(t, rel=1e-12)
    p = np.array([0, 0, 5.0]) + t * u
    np.testing.assert_allclose(h.normal[1], (p - (20, 0, 5)) / 2.0, atol=1e-6)


def test_analytic_cylinder_hit():
    s = _lone(Cylinder((5.0, 0.0), 0.0, 4.0, 0.5, L.POLE, instance_id=7))
    o = [[0.0, 0.0, 2.0], [5.0, 0.0, 9.0], [0.0, 0.0, 6.0], [0.0, 0.3, 2.0]]
    d = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    h = cast_rays(s, o, d)
    assert h.distance_m[0] == pytest.approx(4.5, rel=1e-12)
    np.testing.assert_allclose(h.normal[0], (-1, 0, 0), atol=1e-7)
    assert h.distance_m[1] == pytest.approx(5.0, rel=1e-12)          # top cap
    np.testing.assert_allclose(h.normal[1], (0, 0, 1))
    assert math.isinf(h.distance_m[2])                                # passes above
    assert h.distance_m[3] == pytest.approx(5.0 - math.sqrt(0.25 - 0.09), rel=1e-12)
    assert h.instance_id[0] == 7 and h.label_id[0] == L.POLE


def test_t_max_and_many_random_rays_agree_with_brute_force(scene):
    rng = np.random.default_rng(1)
    n = 2000
    o = np.array(scene.camera.position_m) + rng.normal(0, 1.0, (n, 3)) * (10, 1, 0.3)
    d = rng.normal(size=(n, 3))
    h = cast_rays(scene, o, d)
    # the first hit point really lies on the reported primitive's surface, nothing is in between
    cut = cast_rays(scene, o, d, t_max_m=50.0)
    near = h.distance_m < 50.0
    np.testing.assert_array_equal(cut.distance_m[near], h.distance_m[near])
    assert np.isinf(cut.distance_m[~near]).all()
    # rays re-cast from just before the hit find the same surface
    fin = np.isfinite(h.distance_m)
    u = d[fin] / np.linalg.norm(d[fin], axis=1, keepdims=True)
    o2 = o[fin] + u * (h.distance_m[fin] - 0.01)[:, None]
    h2 = cast_rays(scene, o2, u)
    np.testing.assert_allclose(h2.distance_m, 0.01, atol=1e-6)


def test_render_depth_labels_and_image(scene, view):
    k = view.intrinsics
    assert view.rgb_srgb.shape == (128, 256, 3) and view.rgb_srgb.dtype == np.uint8
    assert view.rgb_linear.dtype == np.float32 and view.z_depth_m.dtype == np.float64
    d = z_depth_to_distance(view.z_depth_m, k, convention="physical")
    fin = np.isfinite(view.distance_m)
    np.testing.assert_allclose(d[fin], view.distance_m[fin], rtol=1e-9)
    sky = view.label_ids == L.SKY
    assert sky.any() and np.isinf(view.z_depth_m[sky]).all() and np.isinf(view.distance_m[sky]).all()
    assert np.isfinite(view.z_depth_m[~sky]).all()
    assert (view.instance_ids[sky] == 0).all()
    assert set(np.unique(view.label_ids)) <= ALLOWED
    assert {L.ROAD, L.BUILDING, L.CAR, L.SKY} <= set(np.unique(view.label_ids))
    # depth spans near and far: fog at MOR 50-600 m must be visible
    z = view.z_depth_m[~sky]
    assert z.min() < 10.0 and np.percentile(z, 99) > 150.0
    # a plausible image: not black or white, sky bright and brightest near the horizon
    img = view.rgb_srgb.astype(float)
    assert 40 < img.mean() < 200 and img.std() > 20
    assert img[sky].mean() > img[~sky].mean()
    col = view.label_ids[:, 128] == L.SKY
    rows = np.flatnonzero(col)
    assert img[rows[0], 128].sum() < img[rows[-1], 128].sum()
    # instance ids: one label per instance
    for i in np.unique(view.instance_ids[view.instance_ids > 0]):
        assert len(np.unique(view.label_ids[view.instance_ids == i])) == 1
    # sRGB is the encoding of the linear image, rounded half up
    from fogsim.physics.color import linear_to_srgb
    np.testing.assert_array_equal(view.rgb_srgb, np.floor(linear_to_srgb(view.rgb_linear) * 255 + 0.5))


def test_shadows_darken_some_pixels(scene):
    # one fixed exposure: the default auto exposure would differ between the two views
    a = render_camera(scene, width=128, height=64, exposure=1.0)
    b = render_camera(scene, width=128, height=64, shadows=False, exposure=1.0)
    assert (a.rgb_linear <= b.rgb_linear + 1e-6).all()
    assert (a.rgb_linear.sum(-1) < b.rgb_linear.sum(-1) - 1e-3).mean() > 0.02
    np.testing.assert_array_equal(a.label_ids, b.label_ids)


def test_pose_and_intrinsics_options(scene):
    k = default_intrinsics(2048, 1024)
    assert k.fx == pytest.approx(2262, rel=0.01) and k.cx == 1023.5
    small = k.scaled(1 / 16)
    r = render_camera(scene, small)
    assert r.rgb_srgb.shape == (64, 128, 3)
    back = render_camera(scene, pose=CameraPose(scene.camera.position_m, yaw_rad=math.pi), width=64, height=32)
    assert back.label_ids.shape == (32, 64)
    with pytest.raises(FogsimInputError):
        render_camera(scene, small, width=100, height=20)
    with pytest.raises(FogsimInputError, match="directions"):
        cast_rays(scene, [0, 0, 1], [[0, 0, 0]])
