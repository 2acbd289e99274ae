"""Tests of the street scene model and its generator (fogsim.scene.model, .street, .labels)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.scene import (
    LABELS, Box, CameraPose, Cylinder, Sphere, StreetScene, colorize_labels, default_intrinsics,
    generate_street_scene,
)
from fogsim.scene import labels as L

ALLOWED = {0, 7, 8, 11, 12, 13, 17, 19, 20, 21, 22, 23, 24, 26, 27, 28}


def test_same_seed_same_scene_and_generator_accepted():
    a = generate_street_scene(3)
    b = generate_street_scene(3)
    assert a == b
    assert a.to_dict() == b.to_dict()
    g1 = generate_street_scene(np.random.default_rng(3))
    assert g1.boxes == a.boxes and g1.seed is None and a.seed == 3


def test_different_seeds_differ():
    scenes = [generate_street_scene(s) for s in range(4)]
    sigs = {tuple(round(b.max_m[2], 6) for b in s.boxes if b.label_id == L.BUILDING) for s in scenes}
    assert len(sigs) == 4
    assert len({len(s.boxes) for s in scenes}) > 1


def test_scene_content_plausible():
    s = generate_street_scene(0)
    labels = {p.label_id for p in s.primitives()} | {g.label_id for g in s.ground.strips}
    assert labels <= ALLOWED
    for need in (L.ROAD, L.SIDEWALK, L.BUILDING, L.POLE, L.VEGETATION, L.CAR, L.PERSON):
        assert need in labels, LABELS[need].name
    far = max(p.max_m[0] for p in s.boxes if p.label_id == L.BUILDING)
    assert far >= 150.0
    # stuff has instance 0, every thing instance has one label and is > 0
    for p in s.primitives():
        if p.label_id in (L.BUILDING, L.VEGETATION, L.WALL, L.FENCE):
            assert p.instance_id == 0
        if p.label_id in (L.CAR, L.PERSON, L.TRUCK, L.BUS):
            assert p.instance_id > 0
    inst = s.instance_labels()
    cars = [i for i, lab in inst.items() if lab == L.CAR]
    assert len(cars) >= 5 and len(set(cars)) == len(cars)
    # each car instance is one compact object (not two cars sharing an id)
    for i in cars:
        parts = [p for p in s.boxes if p.instance_id == i]
        xs = [v for p in parts for v in (p.min_m[0], p.max_m[0])]
        assert max(xs) - min(xs) < 6.0
    # lights: street lamps point down, headlights exist
    kinds = {sp.kind for sp in s.spot_lights}
    assert "street_lamp" in kinds and "headlight" in kinds
    assert all(sp.direction[2] < -0.99 for sp in s.spot_lights if sp.kind == "street_lamp")
    assert s.sun.direction[2] > 0
    # no primitive contains the default camera
    cx, cy, cz = s.camera.position_m
    for b in s.boxes:
        assert not all(lo <= c <= hi for lo, c, hi in zip(b.min_m, (cx, cy, cz), b.max_m))


def test_dict_round_trip_through_json():
    s = generate_street_scene(5, length_m=60.0)
    d = json.loads(json.dumps(s.to_dict()))
    s2 = StreetScene.from_dict(d)
    assert s2 == s
    with pytest.raises(FogsimInputError):
        StreetScene.from_dict({"boxes": []})


def test_primitive_validation():
    with pytest.raises(FogsimInputError, match="min_m"):
        Box((0, 0, 0), (1, -1, 1), L.BUILDING)
    with pytest.raises(FogsimInputError, match="label_id"):
        Box((0, 0, 0), (1, 1, 1), 99)
    with pytest.raises(FogsimInputError, match="material"):
        Sphere((0, 0, 0), 1.0, L.CAR, material="plastic")
    with pytest.raises(FogsimInputError, match="radius_m"):
        Cylinder((0, 0), 0.0, 1.0, -1.0, L.POLE)
    with pytest.raises(FogsimInputError, match="seed"):
        generate_street_scene("a")
    with pytest.raises(FogsimInputError, match="length_m"):
        generate_street_scene(0, length_m=5.0)


def test_camera_pose_rotation_axes():
    k = default_intrinsics(9, 5)
    pose = CameraPose((0, 0, 1.5))
    d, f = pose.pixel_rays(k, 9, 5)
    np.testing.assert_allclose(d[2, 4], (1, 0, 0), atol=1e-12)   # principal point looks along +x
    assert d[2, 8, 1] < 0 and d[4, 4, 2] < 0                      # right -> -y, down -> -z
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, rtol=1e-12)
    up = CameraPose((0, 0, 1.5), yaw_rad=math.pi / 2, pitch_rad=0.1)
    np.testing.assert_allclose(up.pixel_rays(k, 9, 5)[0][2, 4], (0, math.cos(0.1), math.sin(0.1)), atol=1e-12)
    r = up.rotation()
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_colorize_labels_palette():
    ids = np.array([[7, 26], [23, 99]], np.uint8)
    c = colorize_labels(ids)
    assert c.dtype == np.uint8 and c.shape == (2, 2, 3)
    assert tuple(c[0, 0]) == (128, 64, 128) and tuple(c[0, 1]) == (0, 0, 142)
    assert tuple(c[1, 0]) == (70, 130, 180) and tuple(c[1, 1]) == (0, 0, 0)
    assert set(LABELS) == ALLOWED
    with pytest.raises(FogsimInputError, match="label_ids"):
        colorize_labels(ids.astype(np.int32))


def test_pixel_rays_on_a_subgrid_equal_the_full_grid():
    from fogsim.scene import CameraPose, default_intrinsics

    pose = CameraPose((1.0, -2.0, 1.6), yaw_rad=0.35, pitch_rad=-0.09)
    k = default_intrinsics(64, 32)
    full, f_full = pose.pixel_rays(k, 64, 32)
    rows, cols = np.array([0, 5, 31]), np.array([0, 3, 17, 63])
    sub, f_sub = pose.pixel_rays(k, 64, 32, rows=rows, cols=cols)
    np.testing.assert_array_equal(sub, full[rows][:, cols])
    np.testing.assert_array_equal(f_sub, f_full[rows][:, cols])
    with pytest.raises(FogsimInputError, match="rows, cols"):
        pose.pixel_rays(k, 64, 32, rows=np.array([32]))
    with pytest.raises(FogsimInputError, match="rows, cols"):
        pose.pixel_rays(k, 64, 32, cols=np.array([1.5]))
