"""Audit 23 (physics core): the thick absorbing slab, a point light straight behind the ray, the
fog field's file round trip and digest, the medium API's messages, generator grid caps."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from fogsim import Fog
from fogsim.errors import FogsimError, FogsimInputError
from fogsim.physics import ExponentialHeightFog, medium_from_dict, medium_label
from fogsim.physics.field import FogField, fbm_banks, ground_fog, visibility_gradient
from fogsim.physics.field_spec import field_from_spec


# -- 1: slab_transmittance / slab_reflectance of a thick absorbing layer --------------------------
def _eddington_k(albedo, g):
    """k = sqrt(g1^2 - g2^2) of the delta-Eddington two-stream equations, and tau'/tau."""
    f = g * g
    wp = (1 - f) * albedo / (1 - albedo * f)
    gp = (g - f) / (1 - f)
    g1 = 0.25 * (7 - wp * (4 + 3 * gp))
    g2 = -0.25 * (1 - wp * (4 - 3 * gp))
    return math.sqrt(g1 * g1 - g2 * g2), 1 - albedo * f


@pytest.mark.parametrize("albedo, mu0", [(0.9, 1.0), (0.99, 1.0), (0.52, None), (0.9, None), (0.0, 0.5)])
def test_thick_absorbing_slab_stays_in_range_and_decays(albedo, mu0):
    from fogsim.physics.slab import slab_reflectance, slab_transmittance

    taus = [1.0, 10.0, 28.0, 60.0, 100.0, 150.0, 300.0, 500.0, 1000.0, 5000.0]
    ts = [slab_transmittance(t, albedo, 0.87, mu0) for t in taus]
    # before: T = -0.0625 (tau 150, albedo 0.9), 1.0 (tau 500: min(1, NaN)), -1e124 (5000, 0.99)
    assert all(0.0 <= t <= 1.0 for t in ts), ts
    assert all(b <= a for a, b in zip(ts, ts[1:])), ts
    assert ts[-1] < 1e-100
    r = [slab_reflectance(t, albedo, 0.87, 1.0 if mu0 is None else mu0) for t in taus]
    assert all(0.0 <= v <= 1.0 for v in r) and r[-1] == pytest.approx(r[-2], rel=1e-12)


def test_thick_absorbing_slab_decays_with_the_two_stream_eigenvalue():
    from fogsim.physics.slab import slab_transmittance

    # the diffuse light of a thick absorbing layer decays as e^{-k tau'} (the slower of the
    # beam's e^{-tau'/mu0} and the diffuse eigenmode)
    for albedo in (0.9, 0.99):
        k, scale = _eddington_k(albedo, 0.87)
        t1, t2 = slab_transmittance(400.0, albedo, 0.87, 1.0), slab_transmittance(500.0, albedo, 0.87, 1.0)
        assert math.log(t2 / t1) / 100.0 == pytest.approx(-k * scale, rel=1e-9)


def test_slab_against_high_precision_and_its_limits():
    from fogsim.physics.slab import slab_reflectance, slab_transmittance

    # the same Eddington equations integrated with a 300-digit matrix exponential (mpmath)
    assert slab_transmittance(150.0, 0.9, 0.87, 1.0) == pytest.approx(7.101330459831234e-17, rel=1e-12)
    assert slab_reflectance(150.0, 0.9, 0.87, 1.0) == pytest.approx(0.09679986972074935, rel=1e-12)
    assert slab_transmittance(30.0, 0.99, 0.87, 1.0) == pytest.approx(0.1392882999723885, rel=1e-12)
    # albedo 0: the direct beam only (before: 1.0 at tau 500)
    for tau in (1.0, 150.0, 500.0):
        assert slab_transmittance(tau, 0.0, 0.87, 0.5) == pytest.approx(math.exp(-2.0 * tau), rel=1e-12, abs=0)
        assert slab_reflectance(tau, 0.0, 0.87, 0.5) == 0.0
    # conservative: R + T = 1, also thick; the resonance k mu0 = 1 is regular
    for tau in (0.01, 3.0, 300.0, 1e6):
        assert slab_transmittance(tau, 1.0, 0.87, 0.7) + slab_reflectance(tau, 1.0, 0.87, 0.7) == \
            pytest.approx(1.0, abs=1e-12)
    k, _ = _eddington_k(0.0, 0.3)
    mus = [1.0 / k * (1 + e) for e in (-1e-6, 0.0, 1e-6)]
    vals = [slab_transmittance(2.0, 0.0 + 1e-3, 0.3, m) for m in mus]
    assert vals[0] == pytest.approx(vals[1], rel=1e-5) and vals[1] == pytest.approx(vals[2], rel=1e-5)


def test_a_non_finite_slab_value_is_an_error_not_a_clip(monkeypatch):
    from fogsim.physics import slab

    monkeypatch.setattr(slab, "_eddington", lambda *a: (math.nan, math.nan))
    with pytest.raises(FogsimError, match="transmittance is nan"):
        slab.slab_transmittance(10.0, 0.9, 0.87, 1.0)
    with pytest.raises(FogsimError, match="reflectance is nan"):
        slab.slab_reflectance(10.0, 0.9, 0.87, 1.0)


# -- 2: a point light (nearly) straight behind the view ray ------------------------------------------
def _quadrature(beta, d_sv, d_vp, gamma, g):
    from fogsim.physics.point_airlight import airlight_quadrature

    return float(airlight_quadrature(beta, [d_sv, 0.0, 0.0], [math.cos(gamma), math.sin(gamma), 0.0], d_vp,
                                     g=g, nodes=256, min_gamma_rad=1e-12))


@pytest.mark.parametrize("g", [0.0, 0.87, -0.3])
def test_point_light_airlight_up_to_gamma_pi(g):
    from fogsim.physics.point_airlight import airlight_quadrature, point_light_airlight

    for gamma in (2.8, 3.0, 3.1, 3.13, 3.14, 3.141, 3.1415, math.pi - 1e-6):
        for d_vp in (3.0, 100.0, math.inf):
            want = _quadrature(0.05, 10.0, d_vp, gamma, g)
            got = float(point_light_airlight(0.05, 10.0, d_vp, gamma, g=g))
            fast = float(airlight_quadrature(0.05, [10.0, 0.0, 0.0], [math.cos(gamma), math.sin(gamma), 0.0],
                                             d_vp, g=g, table=True, min_gamma_rad=1e-12))
            # before: +94 % at gamma = 3.14, +339 % at 3.1415 (g = 0)
            assert got == pytest.approx(want, rel=2e-4), (gamma, d_vp)
            assert fast == pytest.approx(want, rel=2e-4), (gamma, d_vp)


def test_point_light_airlight_of_a_very_short_ray():
    from fogsim.physics.point_airlight import point_light_airlight

    for d_vp in (1e-6, 1e-3, 0.01):  # before: +16 % at 1 um (a difference of two table values)
        want = _quadrature(0.02, 10.0, d_vp, 0.5, 0.0)
        assert float(point_light_airlight(0.02, 10.0, d_vp, 0.5)) == pytest.approx(want, rel=1e-5)


@pytest.mark.parametrize("method", ["exact", "table"])
def test_light_airlight_image_of_a_lamp_straight_behind(method):
    from fogsim.camera import Intrinsics
    from fogsim.image.lights import LightSource
    from fogsim.image.night import light_airlight_image
    from fogsim.physics.point_airlight import airlight_quadrature

    k = Intrinsics(400.0, 400.0, 32.0, 32.0)
    lamp = LightSource(position_m=(0.0, 0.0, -10.0), intensity_cd=(1000.0, 1000.0, 1000.0))
    img = light_airlight_image((65, 65), k, np.full((65, 65), 100.0), [lamp], 0.05, method=method)[..., 1]
    cols = np.arange(26, 39)
    dirs = np.stack([(cols - 32.0) / 400.0, np.zeros(cols.size), np.ones(cols.size)], -1)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    want = airlight_quadrature(0.05, np.array([0.0, 0.0, -10.0]), dirs, np.full(cols.size, 100.0),
                               intensity=1000.0)
    # before: a spike of 0.229 (exact) or a black disc (table) where the truth is 0.0974 cd/m^2
    np.testing.assert_allclose(img[32, 26:39], want, rtol=1e-3)
    assert img.min() > 0.09


# -- 3, 4, 5: the field's .npz round trip, its digest, steps in records ------------------------------
def test_npz_keeps_the_ground_height(tmp_path):
    from fogsim.image import PHYSICAL, ImageGeometry, fog_image
    from fogsim.camera import Intrinsics
    from fogsim.image.pipeline import ground_height_m

    f = ground_fog(Fog.from_mor(60.0), 8.0, 40.0, ground_height_m=5.0, nz=32)
    p = tmp_path / "raised.npz"
    f.to_npz(p)
    g = FogField.from_npz(p)
    assert g.ground_height_m == 5.0 and g.digest() == f.digest()  # before: None
    assert f.stated()["ground_height_m"] == 5.0
    spec = field_from_spec(str(p), Fog.from_mor(60.0))
    assert ground_height_m(spec) == 5.0
    rebuilt = medium_from_dict(json.loads(json.dumps(spec.stated())))
    assert rebuilt.ground_height_m == 5.0
    # the image camera stands on that ground: the same fog from the generator and from the file
    k = Intrinsics(60.0, 60.0, 16.0, 8.0)
    geo = ImageGeometry.from_distance(np.full((16, 32), 100.0), k)
    clear = np.full((16, 32, 3), 60, np.uint8)
    cfg = PHYSICAL.with_(airlight=0.9)
    a = fog_image(clear, geo, f, cfg).foggy
    b = fog_image(clear, geo, spec, cfg).foggy
    np.testing.assert_array_equal(a, b)
    assert int(b[8, 16, 1]) > 150  # before: the camera under the box, the clear 60 shows


def test_npz_without_ground_height_reads_as_none(tmp_path):
    f = fbm_banks(Fog.from_mor(80.0), np.random.default_rng(0), extent_m=100.0, shape=(4, 8, 8))
    f.to_npz(tmp_path / "a.npz")
    g = FogField.from_npz(tmp_path / "a.npz")
    assert g.ground_height_m is None and "ground_height_m" not in g.stated()


def test_digest_covers_the_box_and_the_ground(tmp_path):
    fog = Fog.from_mor(80.0)
    a = fbm_banks(fog, np.random.default_rng(0), extent_m=200.0, shape=(8, 16, 16))
    b = a.with_(bounds_min_m=(0.0, 0.0, -1.0), bounds_max_m=(400.0, 400.0, 120.0))  # moved 200 m
    c = a.with_(ground_height_m=2.0)
    assert len({a.digest(), b.digest(), c.digest()}) == 3  # before: all equal
    assert medium_label(a) != medium_label(b)
    assert a.with_steps(64).digest() == a.digest()  # the integrator is not the field
    a.to_npz(tmp_path / "a.npz")
    b.to_npz(tmp_path / "b.npz")
    fa, fb = field_from_spec(str(tmp_path / "a.npz"), fog), field_from_spec(str(tmp_path / "b.npz"), fog)
    assert medium_label(fa) != medium_label(fb)
    rec = json.loads(json.dumps(fa.stated()))
    (tmp_path / "b.npz").replace(tmp_path / "a.npz")  # the file now holds the moved field
    with pytest.raises(FogsimInputError, match="digest"):
        medium_from_dict(rec)


def test_records_rebuild_the_exact_integrator_over_a_files_steps(tmp_path):
    fog = Fog.from_mor(80.0)
    fbm_banks(fog, np.random.default_rng(0), extent_m=100.0, shape=(8, 16, 16)).with_steps(64).to_npz(
        tmp_path / "s.npz")
    f = field_from_spec(str(tmp_path / "s.npz"), fog)
    assert f.steps == 64
    exact = f.with_steps(None)
    rec = json.loads(json.dumps(exact.stated()))
    assert "steps" in rec and rec["steps"] is None
    r = medium_from_dict(rec)
    assert r.steps is None and medium_label(r) == medium_label(exact)  # before: steps 64, _steps64
    o, u = np.array([-90.0, 3.0, 1.5]), np.array([1.0, 0.0, 0.0])
    assert float(r.optical_depth_along(o, u, 150.0)) == float(exact.optical_depth_along(o, u, 150.0))
    r64 = medium_from_dict(json.loads(json.dumps(f.stated())))
    assert r64.steps == 64


# -- 6: the medium API's errors -----------------------------------------------------------------
def _media():
    fog = Fog.from_mor(80.0)
    return [fog, ExponentialHeightFog(fog, 8.0), FogField.constant(fog, (-10, -10, 0), (10, 10, 10))]


@pytest.mark.parametrize("m", _media(), ids=["Fog", "ExponentialHeightFog", "FogField"])
def test_medium_api_errors_are_one_line(m):
    rng = np.random.default_rng(0)
    with pytest.raises(FogsimInputError, match=r"origins_m \(3, 3\), directions \(2, 3\).*do not broadcast"):
        m.optical_depth_along(np.zeros((3, 3)), np.tile([1.0, 0, 0], (2, 1)), np.ones(3))
    with pytest.raises(FogsimInputError, match=r"do not broadcast"):
        m.sample_distance_m(np.zeros((3, 3)), np.tile([1.0, 0, 0], (2, 1)), rng)
    with pytest.raises(FogsimInputError, match=r"^distances_m='abc'"):
        m.optical_depth_along(np.zeros(3), [1.0, 0, 0], "abc")
    with pytest.raises(FogsimInputError, match=r"^distances_m.*complex"):
        m.optical_depth_along(np.zeros(3), [1.0, 0, 0], 1j)
    with pytest.raises(FogsimInputError, match=r"^points_m='abc'"):
        m.extinction_per_m("abc")
    with pytest.raises(FogsimInputError, match=r"^points_m.*complex"):
        m.extinction_per_m(np.array([1j, 0, 0]))
    with pytest.raises(FogsimInputError, match=r"^distances_m: expected distances >= 0"):
        m.optical_depth_along(np.zeros(3), [1.0, 0, 0], -1.0)
    # what worked still works
    assert np.asarray(m.optical_depth_along(np.zeros((2, 3)) + [0, 0, 1], [1.0, 0, 0], [1.0, 2.0])).shape == (2,)


# -- 7: generator grids are capped like files -------------------------------------------------------
def test_generator_grids_are_capped_before_allocating():
    fog = Fog.from_mor(80.0)
    with pytest.raises(FogsimInputError, match=r"^nz=1000000000000 .*voxels; expected at most 134217728"):
        ground_fog(fog, 8.0, 40.0, nz=10 ** 12)  # before: a raw MemoryError
    with pytest.raises(FogsimInputError, match=r"^shape=2x1000000x1000000: .* voxels"):
        visibility_gradient(fog, Fog.from_mor(300.0), shape=(2, 10 ** 6, 10 ** 6))
    with pytest.raises(FogsimInputError, match=r"^--fog-field shape=600x600x600: 216000000 voxels"):
        field_from_spec("banks:shape=600x600x600", fog)
    with pytest.raises(FogsimInputError, match=r"^--fog-field nz="):
        field_from_spec("ground:nz=3000000000", fog)
    assert field_from_spec("banks:shape=4x8x8", fog).shape == (4, 8, 8)


# -- 8: messages ----------------------------------------------------------------------------------------
def test_fog_with_takes_mor_and_names_its_fields():
    fog = Fog.from_mor(80.0, albedo=0.9, hg_g=0.8)
    g = fog.with_(mor_m=30.0)
    assert g.mor_m == pytest.approx(30.0) and g.stated() == {"type": "Fog", "mor_m": 30.0, "albedo": 0.9,
                                                             "hg_g": 0.8}
    v = fog.with_(mor_m=30.0, contrast=0.02)
    assert v.stated_visibility_m == 30.0 and v.contrast == 0.02
    with pytest.raises(FogsimInputError, match=r"^Fog.with_: unknown field\(s\) mor; expected sigma_t_per_m"):
        fog.with_(mor=30.0)
    with pytest.raises(FogsimInputError, match="once"):
        fog.with_(mor_m=30.0, sigma_t_per_m=0.1)


def test_sampler_fog_fields_are_checked():
    from fogsim.augment import DiscreteMOR, FixedMOR, UniformMOR

    for s in (UniformMOR(100.0, 200.0), FixedMOR(100.0), DiscreteMOR([100.0, 200.0])):
        with pytest.raises(FogsimInputError, match=r"sample_fog: contrast= is the sampler's"):
            s.sample_fog(0, contrast=0.02)  # before: TypeError multiple values for 'contrast'
        with pytest.raises(FogsimInputError, match=r"unknown fog field\(s\) mor; expected albedo"):
            s.sample_fog(0, mor=5)
        assert s.sample_fog(0, albedo=0.8).albedo == 0.8


def test_spec_messages_name_the_option_the_user_gave():
    fog = Fog.from_mor(80.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # before: a RuntimeWarning (overflow in cast), then the grid
        with pytest.raises(FogsimInputError, match=r"^--fog-field gradient: far_mor_m=1e-300: "):
            field_from_spec("gradient:far_mor_m=1e-300", fog)
        with pytest.raises(FogsimInputError, match=r"^fog_far: extinction"):
            visibility_gradient(fog, Fog.from_mor(1e-300))
    # before: blamed top_m=1.4e+301, which the user never gave
    with pytest.raises(FogsimInputError, match=r"^--fog-field scale_height_m=1e\+300: the box's default top"):
        field_from_spec("ground:scale_height_m=1e300", fog)
    assert field_from_spec("ground:scale_height_m=1e300,top_m=50", fog).top_m == 50.0


def test_a_record_of_the_grid_only_digest_still_rebuilds():
    """Review: the digest now covers the box and the ground, and rebuilding refused every field
    record written before it (their digest is the grid's alone, and they carry no `steps`)."""
    from fogsim.physics import Fog
    from fogsim.physics.field_spec import field_from_spec, rebuild

    f = field_from_spec("banks:shape=4x8x8", Fog.from_mor(80.0), 0)
    old = dict(f.stated())
    old.pop("steps", None)
    old["digest"] = f.grid_digest()
    assert old["digest"] != f.digest()
    assert rebuild(old).digest() == f.digest()
    # a record of today's form keeps its full check
    new = dict(f.stated())
    new["digest"] = f.grid_digest()
    with pytest.raises(FogsimInputError, match="digest"):
        rebuild(new)
