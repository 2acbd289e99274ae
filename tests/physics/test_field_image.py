"""The fast camera path of a FogField (fogsim.physics._field_image.optical_depth_image): coarse ray
tables blended in the image plane, against the field's exact integrator, its march and the
closed form of the height fog (docs/heterogeneous.md#fast-camera-path)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.physics import ExponentialHeightFog, Fog
from fogsim.physics._field_image import optical_depth_image
from fogsim.physics.field import (
    FogField,
    fbm_banks,
    ground_fog,
    visibility_gradient,
    worley_patches,
)

FOG = Fog.from_mor(120.0)
LO, HI = (-50.0, -40.0, -1.0), (60.0, 45.0, 30.0)
CAM = np.array([0.0, 0.0, 1.5])


def camera(h: int = 128, w: int = 192, row0: int | None = None, f: float = 2262.0, height: float = 1.5,
           cap: float = 300.0):
    """A window (rows row0 .. row0 + h, the middle w columns) of a 2048 x 1024 pinhole camera
    (focal length f px; the bench's) at (0, 0, height) looking along +x (z up): unit directions
    (h, w, 3) and the distances to a flat ground (capped at ``cap``; the sky, inf, above the
    horizon). By default the window straddles the horizon."""
    row0 = 512 - h // 2 if row0 is None else row0
    y = (np.arange(w) - (w - 1) / 2) / f
    z = -(np.arange(row0, row0 + h) - 511.5) / f
    u = np.stack(np.broadcast_arrays(np.ones((h, w)), -y[None, :], z[:, None]), axis=-1)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    with np.errstate(divide="ignore"):
        d = np.where(u[..., 2] < 0, np.minimum(height / -u[..., 2], cap), np.inf)
    return np.array([0.0, 0.0, height]), np.ascontiguousarray(u), d


def random_rays(h: int, w: int, rng: np.random.Generator, coherent: bool = True):
    """Directions (h, w, 3): an image-like fan, or independent random ones; distances with the sky
    (inf) and zeros mixed in."""
    if coherent:
        el = np.linspace(-0.6, 0.6, h)[:, None]
        az = np.linspace(-0.9, 0.9, w)[None, :]
        u = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el) + 0 * az], -1)
    else:
        u = rng.normal(size=(h, w, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    d = rng.uniform(0.0, 120.0, (h, w))
    d[rng.random((h, w)) < 0.2] = np.inf
    d[rng.random((h, w)) < 0.05] = 0.0
    return np.ascontiguousarray(u), d


def noise_field(seed: int = 0, shape=(9, 11, 13)) -> FogField:
    dens = np.random.default_rng(seed).random(shape).astype(np.float32) * 2.0
    return FogField(FOG, dens, LO, HI)


def t_err(tau: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    e = np.abs(np.exp(-tau) - np.exp(-ref))
    return float(e.max()), float(np.quantile(e, 0.99))


ORIGINS = [CAM, np.array([-80.0, 10.0, 5.0]), np.array([0.0, 0.0, 100.0]), np.array([60.0, 0.0, 30.0])]


@pytest.mark.parametrize("value", [1.0, 0.37])
@pytest.mark.parametrize("o", ORIGINS, ids=["inside", "outside", "above", "on-corner-edge"])
@pytest.mark.parametrize("coherent", [True, False])
def test_constant_field_is_exact_for_every_ray(value, o, coherent):
    """sigma times the ray's path in the box, to rounding: camera inside, outside, above the box
    and on its edge; rays missing the box, upward, of zero length and to the sky."""
    f = FogField.constant(FOG, LO, HI, value)
    rng = np.random.default_rng(1)
    for stride, samples in ((1, 8), (4, 64), (7, 3), (64, 16)):
        u, d = random_rays(37, 53, rng, coherent)
        ref = f.optical_depth_along(o, u, d)  # exact for a constant field (1e-15)
        got = optical_depth_image(f, o, u, d, stride=stride, samples=samples)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0.0)
        assert np.all(got[ref == 0.0] == 0.0)


def test_constant_field_sky_is_sigma_times_the_exit_distance():
    f = FogField.constant(FOG, LO, HI)
    o, u, d = camera(40, 60, f=40.0)  # wide: the rays leave through the top and the sides
    sky = np.isinf(d)
    assert sky.any() and (~sky).any()
    tau = optical_depth_image(f, o, u, d)
    _, exit_ = _box_exit(o, u)
    np.testing.assert_allclose(tau[sky], FOG.sigma_t_per_m * exit_[sky], rtol=1e-12)
    np.testing.assert_allclose(tau[~sky], FOG.sigma_t_per_m * np.minimum(d, exit_)[~sky], rtol=1e-12)


def _box_exit(o, u):
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (np.asarray(LO) - o) / u
        t1 = (np.asarray(HI) - o) / u
    return np.maximum(np.minimum(t0, t1), 0).max(-1), np.maximum(t0, t1).min(-1)


@pytest.mark.parametrize("o", ORIGINS[:2], ids=["inside", "outside"])
@pytest.mark.parametrize("samples", [1, 7, 64])
def test_stride_one_is_the_march_of_the_same_steps(o, samples):
    """Every pixel its own coarse ray: the field's samples-step march (to the float32 rounding of
    the march's sums)."""
    f = noise_field()
    u, d = random_rays(31, 29, np.random.default_rng(2), coherent=False)
    want = f.with_steps(samples).optical_depth_along(o, u, d)
    got = optical_depth_image(f, o, u, d, stride=1, samples=samples)
    np.testing.assert_allclose(got, want, rtol=2e-6, atol=1e-12)


def test_sky_is_the_total_through_the_box():
    """inf: the ray's optical depth to its box exit -- the same as any distance beyond the exit."""
    f = noise_field(3)
    o, u, d = camera(48, 64)
    sky = np.isinf(d)
    far = np.where(sky, 1e6, d)
    for stride in (1, 4):
        a = optical_depth_image(f, o, u, d, stride=stride)
        b = optical_depth_image(f, o, u, far, stride=stride)
        np.testing.assert_array_equal(a, b)
    exact = f.optical_depth_along(o, u, d)
    assert t_err(optical_depth_image(f, o, u, d)[sky], exact[sky])[0] < 2e-3


def test_ground_fog_matches_the_height_fog_closed_form():
    """A voxelised exponential ground fog (H = 8 m, top 40 m, nz = 128, 6 km wide) through windows
    of the camera (the sky, the horizon, the road 9 .. 18 m and 4.5 .. 6 m ahead): within 5e-4 of
    the closed-form transmittance, no further from it than the exact integral of the same voxels
    (+ 1e-4; their difference is the voxelisation, docs/heterogeneous.md#accuracy), and within
    5e-3 relative in optical depth."""
    hf = ExponentialHeightFog(FOG, scale_height_m=8.0, top_m=40.0)
    g = ground_fog(hf, nz=128)
    for row0 in (0, 448, 700, 896):
        o, u, d = camera(128, 192, row0)
        want = hf.optical_depth_along(o, u, d)
        # the closed form's layer has no sides: keep the rays that leave it through the top
        # inside the field's box (3 km)
        keep = np.isfinite(d) | (u[..., 2] * 3000.0 > 40.0 * np.hypot(u[..., 0], u[..., 1]))
        got = optical_depth_image(g, o, u, d)[keep]
        e_img = t_err(got, want[keep])[0]
        e_exact = t_err(g.optical_depth_along(o, u, d)[keep], want[keep])[0]
        assert e_img < 5e-4 and e_img < e_exact + 1e-4, (row0, e_img, e_exact)
        rel = np.abs(got - want[keep]) / want[keep]
        assert rel.max() < 5e-3, (row0, rel.max())


def _bench_field():
    return fbm_banks(Fog.from_mor(150.0), np.random.default_rng(0), shape=(32, 64, 64), extent_m=300.0,
                     top_m=120.0)


def test_error_decreases_with_smaller_stride_and_more_samples():
    f = _bench_field()
    o, u, d = camera(128, 192, f=300.0)
    exact = f.optical_depth_along(o, u, d)

    def err(stride, samples):
        e = np.abs(np.exp(-optical_depth_image(f, o, u, d, stride=stride, samples=samples)) - np.exp(-exact))
        return float(e.mean()), float(e.max())

    by_stride = [err(s, 256) for s in (16, 8, 4, 2)]
    by_samples = [err(1, n) for n in (8, 16, 32, 64, 128)]
    for errs in (by_stride, by_samples):
        means = [m for m, _ in errs]
        assert all(b < a for a, b in itertools.pairwise(means)), errs
        assert errs[-1][1] < errs[0][1], errs


@pytest.mark.parametrize("name", ["fbm_banks", "worley_patches", "ground_fog", "visibility_gradient"])
def test_as_accurate_as_the_64_step_march(name):
    """The default (stride 4, 64 samples) against the exact integrator, on each generator's field,
    through the horizon and the road, and a street of facades (depth edges): max and p99
    |t - t_exact| within twice the 64-step march's (+ 2e-4 and 1e-4), and the max within 1e-3."""
    fog = Fog.from_mor(150.0)
    rng = np.random.default_rng(4)
    f = {"fbm_banks": lambda: _bench_field(),
         "worley_patches": lambda: worley_patches(fog, rng, extent_m=300.0),
         "ground_fog": lambda: ground_fog(fog, 8.0, 40.0, extent_m=600.0),
         "visibility_gradient": lambda: visibility_gradient(Fog.from_mor(100.0), Fog.from_mor(600.0),
                                                            extent_m=300.0)}[name]()
    o, u, d = camera(160, 256)
    _, u_low, d_low = camera(160, 256, 700)
    for uu, dist in ((u, d), (u, _facades(u)), (u_low, d_low)):
        exact = f.optical_depth_along(o, uu, dist)
        e_img = t_err(optical_depth_image(f, o, uu, dist), exact)
        e_march = t_err(f.with_steps(64).optical_depth_along(o, uu, dist), exact)
        assert e_img[0] < 2 * e_march[0] + 2e-4 and e_img[0] < 1e-3, (e_img, e_march)
        assert e_img[1] < 2 * e_march[1] + 1e-4, (e_img, e_march)


def _facades(u: np.ndarray) -> np.ndarray:
    """Distances to facades 10 .. 150 m ahead (3 .. 40 m tall, 16 columns wide), the ground below,
    the sky above."""
    w = u.shape[1]
    rng = np.random.default_rng(5)
    nb = -(-w // 16)
    D = np.repeat(rng.uniform(10, 150, nb), 16)[None, :w]
    h = np.repeat(rng.uniform(3, 40, nb), 16)[None, :w]
    ux, uz = u[..., 0], u[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        ground = np.where(uz < 0, 1.5 / -uz, np.inf)
        facade = np.where((1.5 + D * uz / ux <= h) & (ux > 0), D / ux, np.inf)
    return np.minimum(ground, facade)


def test_wavelength_scales_like_the_field():
    fog = Fog.from_mor(120.0).with_(angstrom_exponent=1.3)
    f = FogField(fog, noise_field().density, LO, HI)
    o, u, d = camera(24, 32, f=30.0)
    ref = optical_depth_image(f, o, u, d)
    ratio = f.optical_depth_along(o, u[5, 5], 50.0, 450.0) / f.optical_depth_along(o, u[5, 5], 50.0)
    np.testing.assert_allclose(optical_depth_image(f, o, u, d, 450.0), ref * ratio, rtol=1e-12)


@pytest.mark.parametrize("shape", [(1, 1), (1, 17), (13, 1), (5, 3), (2, 2), (9, 40)])
@pytest.mark.parametrize("stride", [1, 3, 4, 100])
def test_shapes(shape, stride):
    f = noise_field()
    u, d = random_rays(*shape, np.random.default_rng(6))
    got = optical_depth_image(f, CAM, u, d, stride=stride)
    assert got.shape == shape and got.dtype == np.float64 and np.isfinite(got).all() and (got >= 0).all()
    if stride == 1:
        np.testing.assert_allclose(got, f.with_steps(64).optical_depth_along(CAM, u, d), rtol=2e-6, atol=1e-12)
    assert optical_depth_image(f, CAM, u[:0], d[:0]).shape == (0, shape[1])


def test_deterministic_and_input_untouched():
    f = _bench_field()
    o, u, d = camera(64, 96, f=150.0)
    u0, d0 = u.copy(), d.copy()
    a = optical_depth_image(f, o, u, d)
    b = optical_depth_image(f, o, u, d)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(u, u0)
    np.testing.assert_array_equal(d, d0)
    # non-contiguous inputs and a list origin give the same result
    c = optical_depth_image(f, o.tolist(), np.asfortranarray(u), np.asfortranarray(d))
    np.testing.assert_array_equal(a, c)


def test_zero_distance_and_rays_missing_the_box():
    f = noise_field()
    o = np.array([0.0, 0.0, 100.0])  # above the box
    u, d = random_rays(20, 30, np.random.default_rng(7), coherent=False)
    got = optical_depth_image(f, o, u, d)
    ref = f.optical_depth_along(o, u, d)
    assert np.all(got[ref == 0.0] == 0.0) and np.all(got[d == 0.0] == 0.0)
    assert (got[ref > 0] > 0).all()


def test_bad_input():
    f = noise_field()
    u, d = random_rays(4, 5, np.random.default_rng(8))
    with pytest.raises(FogsimInputError, match="unit vectors"):
        optical_depth_image(f, CAM, 2 * u, d)
    for bad in (-1.0, np.nan):
        dd = d.copy()
        dd[1, 2] = bad
        with pytest.raises(FogsimInputError, match="distance_m"):
            optical_depth_image(f, CAM, u, dd)
    with pytest.raises(FogsimInputError, match="origin_m"):
        optical_depth_image(f, [0.0, np.inf, 0.0], u, d)
    with pytest.raises(FogsimInputError, match="origin_m"):
        optical_depth_image(f, [0.0, 0.0], u, d)
    with pytest.raises(FogsimInputError, match="shapes"):
        optical_depth_image(f, CAM, u, d[:, :-1])
    with pytest.raises(FogsimInputError, match="shapes"):
        optical_depth_image(f, CAM, u.reshape(-1, 3), d.reshape(-1))
    for kw in ({"stride": 0}, {"samples": 0}, {"stride": 2.0}, {"samples": True}):
        with pytest.raises(FogsimInputError):
            optical_depth_image(f, CAM, u, d, **kw)
    with pytest.raises(FogsimInputError, match="FogField"):
        optical_depth_image(FOG, CAM, u, d)
