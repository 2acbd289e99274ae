"""fogsim.scene.cast_rays and the memory layout of its directions (layout audit, seventeenth
session): Fortran-order or reversed views changed distances in the last bit (einsum's summation
followed the layout), and directions of norm 1e200 or 1e-200 were refused as "non-zero"."""

from __future__ import annotations

import numpy as np

from fogsim.scene import cast_rays, generate_street_scene
from tests.checks import refused


def _dirs():
    d = np.random.default_rng(0).normal(size=(500, 3))
    d[:, 0] = np.abs(d[:, 0]) + 0.3
    return d


def test_cast_rays_is_bit_identical_for_every_layout():
    sc, d = generate_street_scene(0), _dirs()
    a = cast_rays(sc, (0, 0, 1.5), d)
    for v in (np.asfortranarray(d), d[:, ::-1][:, ::-1], d.T.copy().T, d[:, [0, 1, 2]],
              np.ascontiguousarray(d[::-1])[::-1]):
        b = cast_rays(sc, (0, 0, 1.5), v)
        assert np.array_equal(a.distance_m, b.distance_m, equal_nan=True)
        assert np.array_equal(a.label_id, b.label_id)


def test_cast_rays_normalises_huge_and_tiny_directions():
    sc, d = generate_street_scene(0), _dirs()
    a = cast_rays(sc, (0, 0, 1.5), d).distance_m
    hit = np.isfinite(a)
    for s in (1e200, 1e-200):
        b = cast_rays(sc, (0, 0, 1.5), d * s).distance_m
        assert np.array_equal(np.isfinite(b), hit)
        assert np.abs(b[hit] - a[hit]).max() < 1e-9
    refused(cast_rays, sc, (0, 0, 1.5), np.array([[0.0, 0, 0], [1, 0, 0]]), match="1 zero ray direction(s)")
    refused(cast_rays, sc, (0, 0, 1.5), np.array([[np.nan, 0, 0]]), match="NaN or inf found")
