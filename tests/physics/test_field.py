"""Heterogeneous 3-D fog fields (fogsim.physics.field): the medium protocol, the integrators'
accuracy, sampling, generators, advection, files, and the image plan with a field."""

from __future__ import annotations

import itertools
import math
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fogsim.errors import FogsimInputError
from fogsim.physics import ExponentialHeightFog, Fog, FogMedium
from fogsim.physics.field import (
    FieldSequence,
    FogField,
    advect,
    fbm_banks,
    ground_fog,
    valley_fog,
    valley_terrain,
    visibility_gradient,
    worley_patches,
)
from fogsim.physics.fog import lidar_backscatter_per_m_sr

FOG = Fog.from_mor(120.0)
LO, HI = (-50.0, -40.0, -1.0), (60.0, 45.0, 30.0)
ORIGIN = np.array([0.0, 0.0, 1.5])


def _dirs(n: int, rng: np.random.Generator) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _noise_field(seed: int = 0, shape=(9, 11, 13), steps=None) -> FogField:
    dens = np.random.default_rng(seed).random(shape).astype(np.float32) * 2.0
    return FogField(FOG, dens, LO, HI, steps=steps)


def _trilinear_ref(field: FogField, pts: np.ndarray) -> np.ndarray:
    """Independent reference: scipy map_coordinates (Mitsuba's gridvolume convention)."""
    from scipy.ndimage import map_coordinates

    lo, hi = np.asarray(field.bounds_min_m), np.asarray(field.bounds_max_m)
    u = (pts - lo) / (hi - lo)
    nz, ny, nx = field.shape
    coords = np.stack([u[:, 2] * nz - 0.5, u[:, 1] * ny - 0.5, u[:, 0] * nx - 0.5])
    v = map_coordinates(field.density.astype(np.float64), coords, order=1, mode="nearest")
    return np.where(np.all((u >= 0) & (u <= 1), axis=1), v, 0.0)


def _clip(o, u, d, lo=LO, hi=HI):
    """[tn, tf] of the ray [0, d] inside the box (slab test, the reference; tf <= tn: misses)."""
    tn, tf = 0.0, float(d)
    for a in range(3):
        if u[a] != 0:
            with np.errstate(over="ignore"):  # sub-normal components: the slab is at infinity
                t0, t1 = sorted(((lo[a] - o[a]) / u[a], (hi[a] - o[a]) / u[a]))
            tn, tf = max(tn, t0), min(tf, t1)
        elif not lo[a] <= o[a] <= hi[a]:
            return 0.0, 0.0
    return tn, tf


def _clipped_length(o, u, d, lo=LO, hi=HI):
    tn, tf = _clip(o, u, d, lo, hi)
    return max(tf - tn, 0.0)


# -- the protocol ----------------------------------------------------------------------------------
def test_a_field_is_a_fog_medium_and_the_path_tracers_grid():
    from fogsim.render.media import GridFog

    f = _noise_field()
    assert isinstance(f, FogMedium) and GridFog is FogField
    assert (f.albedo, f.hg_g, f.angstrom_exponent) == (FOG.albedo, FOG.hg_g, FOG.angstrom_exponent)
    assert not f.is_homogeneous and f.ground_fog() is FOG and f.top_m == HI[2]
    pts = np.random.default_rng(0).uniform(np.array(LO) - 5, np.array(HI) + 5, (400, 3))
    ext = f.extinction_per_m(pts)
    assert ext.shape == (400,) and np.all(ext >= 0)
    np.testing.assert_allclose(ext, FOG.sigma_t_per_m * _trilinear_ref(f, pts), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(f.backscatter_per_m_sr(pts), lidar_backscatter_per_m_sr(ext, FOG.backscatter_k))
    assert f.extinction_per_m(pts.reshape(20, 20, 3)).shape == (20, 20)
    assert f.extinction_per_m(np.array([0.0, 0.0, 1.0])).shape == ()
    np.testing.assert_allclose(f.sigma_t_at(pts), ext)


def test_faces_are_inside_and_beyond_them_is_clear_air():
    f = _noise_field()
    faces = np.array([[LO[0], 0, 5], [HI[0], 0, 5], [0, LO[1], 5], [0, HI[1], 5], [0, 0, LO[2]], [0, 0, HI[2]]])
    assert np.all(f.density_at(faces) > 0)
    eps = 1e-9
    outside = faces + np.array([[-eps, 0, 0], [eps, 0, 0], [0, -eps, 0], [0, eps, 0], [0, 0, -eps], [0, 0, eps]])
    assert np.all(f.density_at(outside) == 0)


def test_wavelength_scales_by_the_angstrom_law():
    haze = Fog.from_mor(500.0, angstrom_exponent=1.0)
    f = FogField(haze, _noise_field().density, LO, HI)
    u = _dirs(20, np.random.default_rng(1))
    d = np.full(20, 40.0)
    ratio = (905.0 / 550.0) ** -1.0
    np.testing.assert_allclose(f.optical_depth_along(ORIGIN, u, d, 905.0),
                               f.optical_depth_along(ORIGIN, u, d) * ratio, rtol=1e-12)
    np.testing.assert_allclose(f.extinction_per_m(ORIGIN, 905.0), f.extinction_per_m(ORIGIN) * ratio)


# -- homogeneous fields are the Fog -------------------------------------------------------------
_unit = st.one_of(
    st.sampled_from([(1.0, 0, 0), (-1.0, 0, 0), (0, 1.0, 0), (0, -1.0, 0), (0, 0, 1.0), (0, 0, -1.0),
                     (0.6, 0.8, 0), (0, 0.6, -0.8), (0.6, 0, 0.8)]),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
        lambda v: math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) > 0.1))


@settings(max_examples=300, deadline=None)
@given(o=st.tuples(st.floats(-80, 90), st.floats(-70, 75), st.floats(-20, 50)), u=_unit,
       d=st.one_of(st.just(0.0), st.just(math.inf), st.floats(0.0, 300.0)),
       value=st.floats(0.01, 5.0), steps=st.sampled_from([None, 1, 7, 64]))
def test_a_constant_field_is_the_homogeneous_fog_on_any_ray(o, u, d, value, steps):
    u = np.asarray(u, float) / np.linalg.norm(u)
    o = np.asarray(o, float)
    f = FogField.constant(FOG, LO, HI, value=value, steps=steps)
    tau = float(f.optical_depth_along(o, u, d))
    want = FOG.sigma_t_per_m * float(np.float32(value)) * _clipped_length(o, u, d)
    assert tau == pytest.approx(want, rel=1e-6, abs=1e-12)


def test_inside_the_box_a_constant_field_equals_fog_exactly():
    f = FogField.constant(FOG, (-500, -500, -100), (500, 500, 400))
    rng = np.random.default_rng(2)
    u = _dirs(2000, rng)
    d = rng.uniform(0, 90, 2000)
    d[:5] = 0.0
    for steps in (None, 64):
        np.testing.assert_allclose(f.with_steps(steps).optical_depth_along(ORIGIN, u, d),
                                   FOG.optical_depth_along(ORIGIN, u, d), rtol=1e-12, atol=0)


def test_grazing_rays_along_faces_and_edges_see_the_face():
    f = FogField.constant(FOG, LO, HI, value=1.0)
    s = FOG.sigma_t_per_m
    # along the top face, along an edge, and just above the top (clear)
    assert float(f.optical_depth_along((0, 0, HI[2]), (1, 0, 0), 1e3)) == pytest.approx(s * HI[0])
    assert float(f.optical_depth_along((LO[0], LO[1], 5.0), (0, 0, 1), 1e3)) == pytest.approx(s * (HI[2] - 5.0))
    assert float(f.optical_depth_along((0, 0, HI[2] + 1e-9), (1, 0, 0), 1e3)) == 0.0
    # from outside through the box, and a ray that misses it
    assert float(f.optical_depth_along((-200, 0, 5), (1, 0, 0), np.inf)) == pytest.approx(s * (HI[0] - LO[0]))
    assert float(f.optical_depth_along((-200, 0, 5), (-1, 0, 0), np.inf)) == 0.0


# -- accuracy ----------------------------------------------------------------------------------------
def test_exact_integrator_is_the_integral_of_the_trilinear_field():
    """Against a 20000-point midpoint rule, over the clipped segment, of an independent trilinear
    evaluation (scipy)."""
    f = _noise_field(3)
    rng = np.random.default_rng(4)
    o = rng.uniform(np.array(LO) - 20, np.array(HI) + 20, (12, 3))
    o[:4] = ORIGIN
    u = _dirs(12, rng)
    u[4] = (1.0, 0, 0)  # axis-parallel, from outside
    u[5] = (0.0, 0.0, -1.0)
    d = rng.uniform(20, 250, 12)
    tau = f.optical_depth_along(o, u, d)
    n = 20000
    for i in range(12):
        tn, tf = _clip(o[i], u[i], d[i])
        if tf <= tn:
            assert tau[i] == 0.0
            continue
        s = tn + (np.arange(n) + 0.5) / n * (tf - tn)
        ref = FOG.sigma_t_per_m * _trilinear_ref(f, o[i] + s[:, None] * u[i]).sum() * (tf - tn) / n
        assert tau[i] == pytest.approx(ref, rel=1e-6, abs=1e-12)


def test_fixed_step_march_converges_to_the_exact_integral():
    f = _noise_field(5, shape=(16, 16, 16))
    rng = np.random.default_rng(6)
    u = _dirs(300, rng)
    d = np.full(300, np.inf)
    exact = f.optical_depth_along(ORIGIN, u, d)
    errs = [np.abs(f.with_steps(n).optical_depth_along(ORIGIN, u, d) - exact).mean() / exact.mean()
            for n in (8, 32, 128, 512)]
    assert errs[0] < 0.1 and errs[-1] < 2e-3
    assert all(b < a for a, b in itertools.pairwise(errs))
    assert errs[-1] < errs[0] / 15  # at least first order (second order for smooth parts)


@pytest.mark.parametrize("top", [40.0, math.inf])
def test_ground_fog_matches_the_height_fog_closed_form_and_converges(top):
    hf = ExponentialHeightFog(FOG, scale_height_m=8.0, top_m=top)
    rng = np.random.default_rng(7)
    u = _dirs(200, rng)
    u[:, 2] = np.abs(u[:, 2])  # above the ground (the field ends at the ground)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    d = rng.uniform(0.0, 250.0, 200)
    want = hf.optical_depth_along(ORIGIN, u, d)
    errs = []
    for nz in (32, 64, 128, 256):
        g = ground_fog(hf, extent_m=300.0, nz=nz)
        errs.append(float(np.max(np.abs(g.optical_depth_along(ORIGIN, u, d) - want) / np.maximum(want, 1e-12))))
        dz = (g.bounds_max_m[2] - g.bounds_min_m[2]) / nz
        assert errs[-1] < 0.3 * (dz / hf.scale_height_m) ** 2 + 1e-6  # the second-order bound
    assert errs[-1] < errs[0] / 20  # O(dz^2): 64x from 32 to 256 in theory


def test_ground_fog_from_a_fog_and_scale_height():
    g = ground_fog(FOG, 20.0, 100.0, nz=16, extent_m=50.0)
    assert g.kind == "height" and g.bounds_min_m[2] == 0.0 and g.bounds_max_m[2] == 100.0
    np.testing.assert_allclose(g.density[:, 0, 0], np.exp(-((np.arange(16) + 0.5) * 100 / 16) / 20.0), rtol=1e-6)
    with pytest.raises(FogsimInputError, match="scale_height_m"):
        ground_fog(FOG)


# -- sampling ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("steps", [None, 64])
def test_sampled_distances_follow_the_transmittance(steps):
    f = fbm_banks(FOG, np.random.default_rng(8), shape=(12, 24, 24), extent_m=150.0, top_m=40.0)
    f = f.with_steps(steps)
    u = np.array([0.8, 0.0, 0.6])
    n = 40000
    s = f.sample_distance_m(np.tile(ORIGIN, (n, 1)), np.tile(u, (n, 1)), np.random.default_rng(9))
    exit_m = _clipped_length(ORIGIN, u, np.inf, f.bounds_min_m, f.bounds_max_m)
    assert np.all((s <= exit_m * (1 + 1e-9)) | np.isinf(s))
    exact = f.with_steps(None)
    for d in (5.0, 20.0, 45.0, exit_m):
        want = 1.0 - math.exp(-float(exact.optical_depth_along(ORIGIN, u, d)))
        tol = 4 * math.sqrt(want * (1 - want) / n) + (1e-3 if steps is None else 6e-3)
        assert (s <= d).mean() == pytest.approx(want, abs=tol)


def test_sampling_lands_where_the_cumulative_depth_is_the_target():
    """The inversion is exact: tau(0, s) = -ln(1 - xi) for the same xi."""
    f = _noise_field(10)
    rng = np.random.default_rng(11)
    u = _dirs(500, rng)
    s = f.sample_distance_m(ORIGIN, u, np.random.default_rng(12))
    xi = np.random.default_rng(12).random(500)
    hit = np.isfinite(s)
    assert hit.any() and (~hit).any()
    np.testing.assert_allclose(f.optical_depth_along(ORIGIN, u[hit], s[hit]), -np.log1p(-xi[hit]), rtol=1e-9)
    # rays that escape have less optical depth to the exit than their target
    assert np.all(f.optical_depth_along(ORIGIN, u[~hit], np.inf) <= -np.log1p(-xi[~hit]) + 1e-12)


def test_sampling_clear_or_missing_is_inf_and_seeded():
    f = _noise_field()
    u = _dirs(10, np.random.default_rng(13))
    far = np.array([1e4, 0.0, 0.0])
    assert np.all(np.isinf(f.sample_distance_m(far, np.tile([1.0, 0, 0], (10, 1)), np.random.default_rng(0))))
    assert np.all(np.isinf(f.with_(fog=Fog.clear()).sample_distance_m(ORIGIN, u, np.random.default_rng(0))))
    a = f.sample_distance_m(ORIGIN, u, np.random.default_rng(7))
    np.testing.assert_array_equal(a, f.sample_distance_m(ORIGIN, u, np.random.default_rng(7)))
    with pytest.raises(FogsimInputError, match="Generator"):
        f.sample_distance_m(ORIGIN, u, 7)


# -- batches and errors ------------------------------------------------------------------------------
def test_any_batch_shape():
    f = _noise_field()
    rng = np.random.default_rng(14)
    u = _dirs(24, rng).reshape(4, 6, 3)
    d = rng.uniform(0, 50, (4, 6))
    tau = f.optical_depth_along(ORIGIN, u, d)
    assert tau.shape == (4, 6)
    np.testing.assert_allclose(tau.ravel(), f.optical_depth_along(np.tile(ORIGIN, (24, 1)), u.reshape(-1, 3),
                                                                  d.ravel()))
    np.testing.assert_allclose(f.optical_depth_along(ORIGIN, u, 30.0),
                               f.optical_depth_along(ORIGIN, u, np.full((4, 6), 30.0)))
    ro = np.broadcast_to(ORIGIN, (4, 6, 3))  # read-only, broadcast views are fine
    np.testing.assert_array_equal(f.optical_depth_along(ro, u, d), tau)
    assert f.optical_depth_along(ORIGIN, np.zeros((0, 3)), np.zeros(0)).shape == (0,)
    assert f.optical_depth_along(ORIGIN, (1.0, 0, 0), 10.0).shape == ()


@pytest.mark.parametrize("u, d, match", [((1.0, 1.0, 0.0), 5.0, "unit"), ((1.0, 0, 0), -1.0, "distances"),
                                         ((1.0, 0, 0), math.nan, "distances")])
def test_bad_rays_are_refused(u, d, match):
    with pytest.raises(FogsimInputError, match=match):
        _noise_field().optical_depth_along(ORIGIN, u, d)


@pytest.mark.parametrize("kw, match", [
    ({"density": np.ones((1, 2, 2))}, "density"), ({"density": np.ones((2, 2))}, "density"),
    ({"density": -np.ones((2, 2, 2))}, "density"), ({"density": np.full((2, 2, 2), np.nan)}, "density"),
    ({"density": np.ones((2, 2, 2), complex)}, "density"), ({"bounds_max_m": (1, 1, -5)}, "bounds"),
    ({"bounds_max_m": (1, 1)}, "bounds"), ({"steps": 0}, "steps"), ({"steps": 2.5}, "steps"),
    ({"fog": 0.01}, "Fog")])
def test_bad_fields_are_refused(kw, match):
    args = {"fog": FOG, "density": np.ones((2, 2, 2)), "bounds_min_m": (0, 0, 0), "bounds_max_m": (1, 1, 1)}
    args.update(kw)
    with pytest.raises(FogsimInputError, match=match):
        FogField(**args)


def test_the_grid_is_not_written_through_the_field():
    d = np.ones((2, 3, 4), np.float32)
    f = FogField(FOG, d, LO, HI)
    assert d.flags.writeable and not f.density.flags.writeable


def test_mean_extinction_is_the_volume_mean_of_the_trilinear_field():
    f = _noise_field(15, shape=(4, 5, 6))
    n = 60  # a fine midpoint grid over the box
    x, y, z = ((np.arange(n) + 0.5) / n * (h - lo) + lo for lo, h in zip(LO, HI))
    pts = np.stack(np.meshgrid(x, y, z, indexing="ij"), -1).reshape(-1, 3)
    assert f.mean_extinction_per_m() == pytest.approx(f.extinction_per_m(pts).mean(), rel=2e-3)
    assert f.mean_fog().sigma_t_per_m == pytest.approx(f.mean_extinction_per_m())


def test_stated_describes_the_field_with_a_content_digest():
    a, b = _noise_field(0), _noise_field(1)
    sa = a.stated()
    assert sa["type"] == "FogField" and sa["fog"] == {"mor_m": 120.0} and sa["shape"] == [9, 11, 13]
    assert sa["digest"] == _noise_field(0).stated()["digest"] != b.stated()["digest"]
    import json

    json.dumps(sa)
    assert "steps" in a.with_steps(64).stated()


# -- files ---------------------------------------------------------------------------------------------
def test_npz_round_trip(tmp_path):
    f = fbm_banks(Fog.from_mor(80.0, hg_g=0.8, contrast=0.02), np.random.default_rng(16), shape=(4, 8, 8)).with_steps(32)
    p = tmp_path / "field.npz"
    f.to_npz(p)
    g = FogField.from_npz(p)
    assert g.density.tobytes() == f.density.tobytes() and g.density.dtype == np.float32
    assert (g.bounds_min_m, g.bounds_max_m, g.kind, g.steps) == (f.bounds_min_m, f.bounds_max_m, "banks", 32)
    assert g.fog == f.fog and g.fog.stated() == f.fog.stated() and g.stated() == f.stated()
    q = tmp_path / "noext"  # any name: the writer writes into a file object, not numpy's suffixing
    f.to_npz(q)
    assert FogField.from_npz(q).digest() == f.digest()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["field.npz", "noext"]  # no temporaries left


def _write(path, **arrays):
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _good(f: FogField) -> dict:
    import json

    meta = {"format": "fogsim.FogField", "version": 1, "fog": f.fog.stated(), "kind": f.kind, "steps": None}
    return {"density": f.density, "bounds_min_m": np.asarray(f.bounds_min_m), "bounds_max_m": np.asarray(f.bounds_max_m),
            "meta": np.frombuffer(json.dumps(meta).encode(), np.uint8)}


@pytest.mark.parametrize("change, match", [
    ({"density": None}, "missing density"), ({"meta": None}, "missing meta"),
    ({"density": np.ones((2, 2), np.float32)}, "density"), ({"density": np.ones((2, 2, 2), complex)}, "density"),
    ({"density": np.array([[["a", "b"], ["c", "d"]]] * 2)}, "density"),
    ({"density": np.full((2, 2, 2), np.nan, np.float32)}, "NaN"),
    ({"density": -np.ones((2, 2, 2), np.float32)}, "negative"),
    ({"density": np.ones((1, 2, 2), np.float32)}, "density"),
    ({"bounds_min_m": np.array([0.0, 0.0])}, r"bounds_min_m.*\(3,\)"),
    ({"bounds_max_m": np.array([-60.0, 1.0, 1.0])}, "bounds"),
    ({"bounds_max_m": np.array([np.inf, 1.0, 1.0])}, "bounds"),
    ({"meta": np.frombuffer(b"{not json", np.uint8)}, "meta"),
    ({"meta": np.frombuffer(b'{"format": "other"}', np.uint8)}, "meta"),
    ({"meta": np.frombuffer(b'{"format": "fogsim.FogField", "version": 1, "fog": {"mor_m": -3}}', np.uint8)},
     "fog"),
])
def test_hostile_npz_files_are_refused_in_one_line(tmp_path, change, match):
    arrays = _good(_noise_field())
    for k, v in change.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    p = tmp_path / "bad.npz"
    _write(p, **arrays)
    with pytest.raises(FogsimInputError, match=match) as e:
        FogField.from_npz(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_not_a_zip_or_missing_or_huge(tmp_path):
    p = tmp_path / "junk.npz"
    p.write_bytes(b"hello")
    with pytest.raises(FogsimInputError, match="junk.npz"):
        FogField.from_npz(p)
    with pytest.raises(FogsimInputError, match="no such file"):
        FogField.from_npz(tmp_path / "absent.npz")
    # a header declaring a huge grid is refused before anything is allocated
    big = tmp_path / "big.npz"
    arrays = _good(_noise_field())
    _write(big, **arrays)
    with zipfile.ZipFile(big) as z:
        members = {n: z.read(n) for n in z.namelist()}
    hdr = members["density.npy"]
    members["density.npy"] = hdr.replace(b"(9, 11, 13)", b"(9000, 11000, 13)")
    with zipfile.ZipFile(big, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    with pytest.raises(FogsimInputError, match="voxels"):
        FogField.from_npz(big)


# -- generators -------------------------------------------------------------------------------------
GENERATORS = {
    "fbm_banks": lambda rng: fbm_banks(FOG, rng, shape=(6, 16, 16), extent_m=200.0),
    "worley_patches": lambda rng: worley_patches(FOG, rng, shape=(6, 16, 16), extent_m=200.0, patch_size_m=40.0),
}


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_random_generators_are_seeded(name):
    make = GENERATORS[name]
    a, b, c = make(np.random.default_rng(3)), make(np.random.default_rng(3)), make(np.random.default_rng(4))
    assert a.density.tobytes() == b.density.tobytes() and a.density.tobytes() != c.density.tobytes()
    assert np.isfinite(a.density).all() and a.density.min() >= 0 and a.density.max() <= 1.0 + 1e-6
    assert a.density.std() > 0.05  # patchy
    with pytest.raises(FogsimInputError, match="Generator"):
        make(3)


def test_fbm_banks_is_the_path_tracers_noise_banks():
    from fogsim.render.media import noise_bank_fog

    a = noise_bank_fog(FOG, np.random.default_rng(5), shape=(8, 24, 24), center_xy_m=(10.0, -3.0))
    b = fbm_banks(FOG, np.random.default_rng(5), shape=(8, 24, 24), center_xy_m=(10.0, -3.0))
    assert a.density.tobytes() == b.density.tobytes() and a.bounds_min_m == b.bounds_min_m


def test_worley_patch_coverage():
    f = worley_patches(FOG, np.random.default_rng(6), coverage=0.3, softness=0.0, background=0.0,
                       shape=(8, 32, 32), extent_m=200.0, patch_size_m=50.0)
    assert (f.density > 0.5).mean() == pytest.approx(0.3, abs=0.02)
    assert f.kind == "worley"


def test_valley_fog_pools_in_the_valley():
    terrain = valley_terrain(depth_m=40.0, half_width_m=100.0, along="x")
    f = valley_fog(FOG, terrain, pool_height_m=15.0, transition_m=4.0, hill_fog=0.2, extent_m=300.0,
                   shape=(40, 48, 8))
    floor = f.density_at(np.array([[0.0, 0.0, 2.0], [50.0, 0.0, 10.0]]))
    above_pool = f.density_at(np.array([0.0, 0.0, 25.0]))
    hill_top = f.density_at(np.array([0.0, 280.0, float(terrain(0.0, 280.0)) + 0.5]))
    high_over_hill = f.density_at(np.array([0.0, 280.0, float(terrain(0.0, 280.0)) + 25.0]))
    assert np.all(floor > 0.95) and above_pool < 0.05
    assert 0.1 < hill_top < 0.3 and high_over_hill < 0.02
    assert f.kind == "valley" and f.bounds_min_m[2] < 0.0


def test_visibility_gradient_ramps_between_the_fogs():
    near, far = Fog.from_mor(50.0), Fog.from_mor(800.0)
    f = visibility_gradient(near, far, direction="x", start_m=0.0, end_m=300.0, extent_m=500.0)
    ext = f.extinction_per_m(np.array([[-100.0, 0, 1], [0.0, 0, 1], [150.0, 0, 1], [300.0, 0, 1], [450.0, 0, 1]]))
    assert ext[0] == pytest.approx(near.sigma_t_per_m, rel=1e-6)
    assert ext[-1] == pytest.approx(far.sigma_t_per_m, rel=1e-6)
    assert ext[2] == pytest.approx(math.sqrt(near.sigma_t_per_m * far.sigma_t_per_m), rel=0.02)  # geometric
    assert np.all(np.diff(ext) <= 0)
    diag = visibility_gradient(near, far, direction=(1.0, 1.0), shape=(2, 32, 32))
    assert diag.shape == (2, 32, 32)
    with pytest.raises(FogsimInputError, match="hg_g"):
        visibility_gradient(near, Fog.from_mor(800.0, hg_g=0.5))


# -- advection -----------------------------------------------------------------------------------------
def _blob(shape=(16, 32, 32), centre=(1.0, -9.0, 10.3)) -> FogField:
    lo, hi = (-40.0, -40.0, 0.0), (40.0, 40.0, 20.0)
    return FogField.from_function(FOG, lambda x, y, z: np.exp(-((x - centre[0]) ** 2 + (y - centre[1]) ** 2) / 60.0
                                                              - (z - centre[2]) ** 2 / 8.0),
                                  lo, hi, (16, 32, 32) if shape is None else shape)


def _centroid(f: FogField) -> np.ndarray:
    x, y, z = f.cell_centres()
    d = f.density.astype(np.float64)
    m = d.sum()
    return np.array([(d.sum(axis=(0, 1)) * x).sum(), (d.sum(axis=(0, 2)) * y).sum(), (d.sum(axis=(1, 2)) * z).sum()]) / m


@pytest.mark.parametrize("boundary", ["clamp", "zero", "periodic"])
def test_advection_moves_the_blob_and_conserves_mass(boundary):
    f = _blob()
    wind, dt = np.array([3.3, -1.7, 0.4]), 2.5
    g = advect(f, wind, dt, boundary=boundary)
    np.testing.assert_allclose(_centroid(g) - _centroid(f), wind * dt, atol=0.03 * 2.5)
    assert g.density.sum() == pytest.approx(f.density.sum(), rel=1e-5)
    assert g.density.max() < f.density.max()  # trilinear interpolation smooths (a little)
    assert (g.fog, g.bounds_min_m, g.kind) == (f.fog, f.bounds_min_m, f.kind)


def test_constant_field_stays_constant_and_zero_wind_is_the_identity():
    c = FogField.constant(FOG, LO, HI, value=0.7).with_(density=np.full((6, 7, 8), 0.7, np.float32))
    for boundary in ("clamp", "periodic"):
        g = advect(c, (5.0, -2.0, 0.3), 1.3, 0.8, boundary=boundary)
        np.testing.assert_array_equal(g.density, c.density)
    f = _noise_field()
    assert advect(f, (0.0, 0.0, 0.0), 10.0).density.tobytes() == f.density.tobytes()
    assert advect(f, (3.0, 1.0, 0.0), 0.0).density.tobytes() == f.density.tobytes()
    a, b = advect(f, (3.0, 1.0, -0.2), 0.7, 0.3), advect(f, (3.0, 1.0, -0.2), 0.7, 0.3)
    assert a.density.tobytes() == b.density.tobytes()


def test_periodic_shift_by_whole_cells_is_exact():
    f = _noise_field(17, shape=(4, 5, 6))
    vx, vy, vz = f.voxel_size_m
    g = advect(f, (2 * vx, -vy, 3 * vz), 1.0, boundary="periodic")
    np.testing.assert_allclose(g.density, np.roll(f.density, (3, -1, 2), axis=(0, 1, 2)), rtol=1e-6)


def test_zero_inflow_brings_clear_air():
    c = FogField.constant(FOG, LO, HI).with_(density=np.ones((4, 8, 8), np.float32))
    vx = c.voxel_size_m[0]
    g = advect(c, (3 * vx, 0, 0), 1.0, boundary="zero")
    assert np.all(g.density[:, :, :2] == 0) and np.all(g.density[:, :, 4:] == 1)


def test_a_uniform_wind_field_is_the_uniform_wind():
    f = _noise_field(18)
    w = np.array([2.2, -0.9, 0.3])
    for boundary in ("clamp", "zero", "periodic"):
        a = advect(f, w, 1.7, boundary=boundary)
        b = advect(f, np.broadcast_to(w, f.shape + (3,)), 1.7, boundary=boundary)
        np.testing.assert_allclose(a.density, b.density, rtol=1e-5, atol=1e-6)


def test_diffusion_spreads_and_conserves():
    f = _blob()
    small = advect(f, (0, 0, 0), 1.0, 0.5)  # explicit sub-steps
    large = advect(f, (0, 0, 0), 1.0, 50.0)  # the spectral solution
    for g in (small, large):
        assert g.density.sum() == pytest.approx(f.density.sum(), rel=1e-5)
        assert g.density.min() >= 0
    assert large.density.max() < small.density.max() < f.density.max()
    # both roads give the same diffusion where both apply
    from fogsim.physics.field import _diffuse

    d = f.density.astype(np.float64)
    h = f.voxel_size_m
    lam = 2.0 * sum(1 / v ** 2 for v in h)
    kt = 7.5 / lam  # 9 explicit steps would be needed: spectral; explicit steps by hand converge to it
    spectral = _diffuse(d, kt, h, False)
    errs = []
    for n in (4, 64):
        explicit = d
        for _ in range(n):
            explicit = _diffuse(explicit, kt / n, h, False)
        errs.append(np.abs(explicit - spectral).max() / d.max())
    assert errs[1] < 3e-3 and errs[1] < errs[0] / 4
    with pytest.raises(FogsimInputError, match=">= 0"):
        advect(f, (0, 0, 0), 1.0, -1.0)
    with pytest.raises(FogsimInputError, match="wind"):
        advect(f, (1.0, 0.0), 1.0)


def test_field_sequence_drifts_deterministically():
    f0 = _blob()
    seq = FieldSequence(f0, (2.0, 0.0, 0.0), diffusion_m2_per_s=0.1)
    times = [0.0, 0.5, 1.0, 1.5]
    frames = list(seq.frames(times))
    assert frames[0].density.tobytes() == advect(f0, (0, 0, 0), 0.0, 0.0).density.tobytes()
    for t, fr in zip(times, frames):
        assert _centroid(fr)[0] - _centroid(f0)[0] == pytest.approx(2.0 * t, abs=0.05)
    # the field at a time does not depend on which frames were asked for before
    again = FieldSequence(f0, (2.0, 0.0, 0.0), diffusion_m2_per_s=0.1)
    assert again.at(1.5).density.tobytes() == frames[-1].density.tobytes()
    # gusts are seeded
    g1 = FieldSequence(f0, (2.0, 0, 0), gust_m_per_s=1.0, rng=np.random.default_rng(1))
    g2 = FieldSequence(f0, (2.0, 0, 0), gust_m_per_s=1.0, rng=np.random.default_rng(1))
    g3 = FieldSequence(f0, (2.0, 0, 0), gust_m_per_s=1.0, rng=np.random.default_rng(2))
    late = g2.displacement_m(3.05)  # asked in another order
    np.testing.assert_array_equal(g1.displacement_m(1.0), g2.displacement_m(1.0))
    np.testing.assert_array_equal(g1.displacement_m(3.05), late)
    assert not np.allclose(g1.displacement_m(3.0), g3.displacement_m(3.0))
    assert g1.at(2.0).density.tobytes() == g2.at(2.0).density.tobytes()
    with pytest.raises(FogsimInputError, match="Generator"):
        FieldSequence(f0, (1.0, 0, 0), gust_m_per_s=1.0)


# -- the image plan --------------------------------------------------------------------------------
def test_fog_image_with_a_field():
    from fogsim.camera import Intrinsics
    from fogsim.image import ImageGeometry, fog_image

    H, W = 24, 40
    K = Intrinsics(fx=30.0, fy=31.0, cx=19.5, cy=11.0, pixel_origin=0)
    rng = np.random.default_rng(19)
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    d = rng.uniform(1.0, 150.0, (H, W))
    geo = ImageGeometry.from_distance(d, K)
    box = FogField.constant(FOG, (-400, -400, -200), (400, 400, 200))
    a = fog_image(img, geo, FOG)
    b = fog_image(img, geo, box)
    np.testing.assert_allclose(b.transmittance, a.transmittance, rtol=1e-6, atol=1e-12)
    assert np.abs(b.foggy.astype(int) - a.foggy.astype(int)).max() <= 1
    banks = fbm_banks(FOG, np.random.default_rng(20), shape=(8, 24, 24), extent_m=200.0, top_m=40.0)
    c = fog_image(img, geo, banks)
    assert c.transmittance.shape == (H, W) and np.all((c.transmittance > 0) & (c.transmittance <= 1))
    assert c.parameters()["medium"]["type"] == "FogField"
    # the image plan takes the fast camera path (tabulated rays, 64 samples): as close to the exact
    # integral as a 64-step march (docs/heterogeneous.md#fast-camera-path)
    exact = np.exp(-banks.optical_depth_along(geo.origin_m, geo.world_directions((H, W)), d))
    np.testing.assert_allclose(c.transmittance, exact, atol=2e-3)


def test_the_path_tracer_gets_the_grid_bytes_in_its_own_box():
    """mitsuba_medium: a heterogeneous medium, a gridvolume of the very float32 bytes over the
    field's own box (a stand-in for the mitsuba module records what it is given)."""
    seen: dict = {}

    class _T:
        def translate(self, v):
            seen["translate"] = v
            return self

        def scale(self, v):
            seen["scale"] = v
            return self

    class _Mi:
        ScalarTransform4f = _T

        @staticmethod
        def VolumeGrid(a):
            seen["grid"] = np.array(a)
            return "grid"

    f = worley_patches(Fog.from_mor(90.0, albedo=0.9, hg_g=0.8), np.random.default_rng(21), shape=(4, 8, 8))
    d = f.mitsuba_medium(_Mi, (-1, -1, -1), (1, 1, 1))
    assert d["type"] == "heterogeneous" and d["albedo"] == 0.9 and d["phase"] == {"type": "hg", "g": 0.8}
    assert d["scale"] == f.fog.sigma_t_per_m and d["sigma_t"]["filter_type"] == "trilinear"
    assert seen["grid"].dtype == np.float32 and seen["grid"][..., 0].tobytes() == f.density.tobytes()
    assert seen["translate"] == list(f.bounds_min_m)
    np.testing.assert_allclose(seen["scale"], np.subtract(f.bounds_max_m, f.bounds_min_m))


def test_optical_depth_profile_equals_optical_depth_along():
    """One DDA per ray recording at sorted distances = the per-distance integrals (to rounding),
    rays that miss the box, start inside and outside it, and inf."""
    from fogsim.physics import Fog
    from fogsim.physics.field import FogField

    rng = np.random.default_rng(5)
    f = FogField(Fog.from_beta(0.03), rng.random((6, 9, 11)).astype(np.float32), (-20.0, -30.0, 0.0),
                 (40.0, 30.0, 12.0))
    u = rng.normal(size=(7, 5, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    dist = np.array([0.0, 0.5, 3.0, 3.0, 10.0, 30.0, 80.0, np.inf])
    for origin in ((0.0, 0.0, 1.5), (-40.0, 0.0, 5.0), (10.0, 5.0, 30.0)):
        got = f.optical_depth_profile(origin, u, dist)
        want = f.optical_depth_along(origin, u[..., None, :], dist)
        assert got.shape == (7, 5, 8)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert f.optical_depth_profile((0.0, 0.0, 1.5), u, dist).max() > 0
    with pytest.raises(FogsimInputError, match="distances_m"):
        f.optical_depth_profile((0.0, 0.0, 1.5), u, [5.0, 1.0])
    with pytest.raises(FogsimInputError, match="origin_m"):
        f.optical_depth_profile(np.zeros((2, 3)), u, dist)
