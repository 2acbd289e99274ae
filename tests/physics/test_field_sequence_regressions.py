"""Fog fields in time and from specs (an audit of the drifting and procedural fields)."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.physics import Fog
from fogsim.physics.field import FogField, advect, fbm_banks
from fogsim.physics.field_spec import field_from_spec, rebuild
from tests.checks import refused


def _banks():
    return fbm_banks(Fog.from_mor(80), np.random.default_rng(0), extent_m=300, top_m=60, shape=(8, 32, 32))


def test_zero_boundary_lets_clear_air_in_with_small_steps():
    # steps below half a voxel took the edge voxels' fog, as "clamp": a per-frame loop never
    # brought clear air in (600 steps of 0.1 s kept fog in the upwind column)
    f = _banks()  # 9.4 m voxels; a step of 0.3 m
    wind = (3.0, 1.0, 0.0)
    assert not np.array_equal(advect(f, wind, 0.1, boundary="zero").density,
                              advect(f, wind, 0.1, boundary="clamp").density)
    g = h = f
    for _ in range(300):
        g = advect(g, wind, 0.1, boundary="zero")
        h = advect(h, wind, 0.1, boundary="clamp")
    one = advect(f, wind, 30.0, boundary="zero")
    # the upwind face is clear air, as after one step (up to the scheme's numerical diffusion),
    # where the clamped inflow keeps the edge's fog
    assert g.density[:, :, 0].max() < 0.02 < h.density[:, :, 0].mean()
    assert one.density[:, :, 0].max() == 0.0
    assert g.density.mean() == pytest.approx(one.density.mean(), rel=0.02)
    c = FogField.constant(Fog.from_mor(80), (0, 0, 0), (10, 10, 10))  # 2 x 2 x 2 voxels of 5 m
    # a 1 m step (0.2 voxel): the edge voxel blends with the clear ghost cell beyond the face
    assert advect(c, (1.0, 0, 0), 1.0, boundary="zero").density[:, :, 0].max() == pytest.approx(0.8)


def test_per_voxel_wind_matches_the_uniform_wind_at_the_zero_boundary():
    f = _banks()
    w = np.zeros(f.density.shape + (3,))
    w[..., 0], w[..., 1] = 3.0, -2.0
    for dt in (0.1, 2.0, 40.0):
        a = advect(f, (3.0, -2.0, 0.0), dt, boundary="zero").density
        b = advect(f, w, dt, boundary="zero").density
        assert np.abs(a - b).max() < 1e-6


def test_a_field_file_takes_the_given_fog(tmp_path):
    # the stored fog won over --mor: "--mor 30 --fog-field b.npz" fogged at the file's MOR 80
    f = field_from_spec("banks", Fog.from_mor(80), seed=0)
    p = tmp_path / "b.npz"
    f.to_npz(p)
    g = field_from_spec(str(p), Fog.from_mor(30))
    assert g.fog.mor_m == pytest.approx(30.0) and np.array_equal(g.density, f.density)
    o, u = np.zeros((1, 3)), np.array([[1.0, 0, 0]])
    tau_f = f.optical_depth_along(o + [0, 0, 2], u, np.array([100.0]))
    tau_g = g.optical_depth_along(o + [0, 0, 2], u, np.array([100.0]))
    assert tau_g == pytest.approx(tau_f * 80 / 30)


def test_spec_errors_are_one_line():
    fog = Fog.from_mor(80)
    refused(field_from_spec, "banks:coverage=0.4,coverage=0.9", fog, match="'coverage' is given twice")
    refused(field_from_spec, "gradient:far_mor_m=abc", fog, match="far_mor_m='abc'")  # ValueError before
    refused(field_from_spec, "gradient:far_beta_per_m=-1", fog, match="far_beta_per_m=-1")


def test_gradient_keeps_the_reference_wavelength():
    fog = Fog.from_mor(80).with_(reference_wavelength_nm=905)  # refused before: "fog_near and fog_far differ"
    f = field_from_spec("gradient:far_mor_m=600", fog)
    assert f.fog.reference_wavelength_nm == 905


def test_rebuild_checks_the_recorded_digest(tmp_path):
    f = field_from_spec("banks", Fog.from_mor(80), seed=1)
    st = f.stated()
    assert rebuild(st).digest() == f.digest()
    refused(rebuild, {**st, "digest": "0" * 16}, match="the rebuilt grid has digest")
    # a file overwritten since the record was written
    p = tmp_path / "b.npz"
    f.to_npz(p)
    rec = field_from_spec(str(p), Fog.from_mor(80)).stated()
    field_from_spec("banks", Fog.from_mor(80), seed=2).to_npz(p)
    refused(rebuild, rec, match="the record says")
