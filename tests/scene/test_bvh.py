"""The ray caster's BVH: bounded depth whatever the primitives, and the same hits as testing every
primitive (fogsim.scene.raycast)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.scene import Box, Cylinder, Ground, Sphere, StreetScene, cast_rays, generate_street_scene
from fogsim.scene import labels as L
from fogsim.scene import raycast as R


def _coincident(n: int) -> StreetScene:
    return StreetScene(spheres=tuple(Sphere((10, 0, 1), 0.5, L.CAR) for _ in range(n)))


@pytest.mark.parametrize("n", [300, 2000])
def test_coincident_spheres_keep_the_tree_shallow_and_hit(n):
    # identical spheres tie every SAH split: the build splits them at the median instead of
    # peeling one off per level (a tree n deep overflowed the fixed 128-entry traversal stack and
    # corrupted memory; 1000 of them hit Python's recursion limit)
    scene = _coincident(n)
    depth = R._compile(scene).depth
    assert depth <= math.ceil(math.log2(n)) + 1
    h = cast_rays(scene, (20, 0, 1), [[-1, 0, 0]] * 4)
    np.testing.assert_array_equal(h.distance_m, 9.5)
    assert (h.label_id == L.CAR).all() and (h.primitive_index >= 0).all()


def _random_scene(rng: np.random.Generator, n: int = 240) -> StreetScene:
    boxes, spheres, cyls = [], [], []
    for _ in range(n):
        c = rng.uniform((-30, -15, 0), (30, 15, 6))
        s = rng.uniform(0.1, 2.5, 3)
        k = rng.integers(3)
        if k == 0:
            boxes.append(Box(tuple(c - s), tuple(c + s), L.BUILDING))
        elif k == 1:
            spheres.append(Sphere(tuple(c), float(s[0]), L.VEGETATION))
        else:
            cyls.append(Cylinder((float(c[0]), float(c[1])), float(c[2] - s[2]), float(c[2] + s[2]),
                                 float(s[0]), L.POLE))
    return StreetScene(boxes=tuple(boxes), spheres=tuple(spheres), cylinders=tuple(cyls),
                       ground=Ground(strips=()))


def _brute_force(scene: StreetScene, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest hit by casting against every primitive alone (and the bare ground plane)."""
    best = cast_rays(StreetScene(ground=scene.ground), o, d).distance_m.copy()
    idx = np.where(np.isfinite(best), R.GROUND_HIT, R.NO_HIT)
    for k, p in enumerate(scene.primitives()):
        lone = StreetScene(**{{Box: "boxes", Sphere: "spheres", Cylinder: "cylinders"}[type(p)]: (p,)},
                           ground=scene.ground)
        h = cast_rays(lone, o, d)
        t = np.where(h.primitive_index == 0, h.distance_m, np.inf)
        closer = t < best
        best[closer] = t[closer]
        idx[closer] = k
    return best, idx


def _rays(rng: np.random.Generator, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    o = rng.uniform((-40, -20, 0.2), (40, 20, 8), (n, 3))
    d = rng.normal(size=(n, 3))
    return o, d


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bvh_hits_equal_brute_force_on_random_scenes(seed):
    rng = np.random.default_rng(seed)
    scene = _random_scene(rng)
    o, d = _rays(rng)
    h = cast_rays(scene, o, d)
    t, idx = _brute_force(scene, o, d)
    assert np.isfinite(t).mean() > 0.5  # the rays do hit things
    np.testing.assert_array_equal(h.distance_m, t)
    np.testing.assert_array_equal(h.primitive_index, idx)


def test_median_fallback_below_the_sah_depth_limit(monkeypatch):
    # below _SAH_MAX_DEPTH nodes are split at the median: the depth is bounded by
    # limit + log2(n) for any scene, and the hits stay those of every primitive
    monkeypatch.setattr(R, "_SAH_MAX_DEPTH", 1)
    rng = np.random.default_rng(5)
    scene = _random_scene(rng, 150)
    n = len(scene.primitives())
    assert R._compile(scene).depth <= 1 + math.ceil(math.log2(n))
    o, d = _rays(rng, 200)
    h = cast_rays(scene, o, d)
    t, idx = _brute_force(scene, o, d)
    np.testing.assert_array_equal(h.distance_m, t)
    np.testing.assert_array_equal(h.primitive_index, idx)


def test_nearly_coincident_spheres_stay_bounded():
    # no exact tie, but SAH alone would still chain them: the depth limit bounds the tree
    n = 3000
    scene = StreetScene(spheres=tuple(Sphere((10 + 1e-9 * i * i, 0, 1), 0.5, L.CAR) for i in range(n)))
    assert R._compile(scene).depth <= R._SAH_MAX_DEPTH + math.ceil(math.log2(n))
    h = cast_rays(scene, (20, 0, 1), [[-1, 0, 0]])
    assert h.distance_m[0] == pytest.approx(20 - (10.5 + 1e-9 * (n - 1) ** 2), abs=1e-9)


def test_street_scene_hits_equal_brute_force():
    scene = generate_street_scene(3, length_m=30.0, far_m=60.0)
    rng = np.random.default_rng(7)
    o = np.array(scene.camera.position_m) + rng.normal(0, 1.0, (200, 3)) * (10, 2, 0.3)
    d = rng.normal(size=(200, 3))
    d[:, 0] = np.abs(d[:, 0])
    h = cast_rays(scene, o, d)
    # the raised ground strips are extra boxes after the primitives: brute force them as boxes too
    g = scene.ground
    strips = tuple(Box((g.x_min_m, s.y_min_m, 0.0), (g.x_max_m, s.y_max_m, s.height_m), s.label_id)
                   for s in g.strips if s.height_m > 0)
    flat = StreetScene(boxes=scene.boxes + strips, spheres=scene.spheres, cylinders=scene.cylinders,
                       ground=Ground(strips=()))
    t, _ = _brute_force(flat, o, d)
    np.testing.assert_array_equal(h.distance_m, t)
