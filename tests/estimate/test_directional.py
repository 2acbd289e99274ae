"""fogsim.estimate.directional: the directional fit with the wide-angle extinction."""

import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.estimate.disentangle import airlight_basis
from fogsim.estimate.directional import estimate_fog_directional, surface_extent_rad
from fogsim.physics.multiple_scattering import hg_cone_fraction, wide_angle_factor
from fogsim.scene import default_intrinsics, generate_street_scene
from fogsim.scene.raycast import render_camera
from tests.estimate.conftest import render_cache


@pytest.fixture(scope="module")
def view():
    scene = generate_street_scene(1)
    k = default_intrinsics(128, 64)
    r = render_camera(scene, k, width=128, height=64)
    dirs, _ = scene.camera.pixel_rays(k, 128, 64)
    clear = np.asarray(r.rgb_linear, np.float64)
    return clear, np.asarray(r.distance_m, np.float64), dirs, 1.0 / k.fx


def _model(clear, d, dirs, pix, beta, g):
    """The fit's own image model: SH airlight (bright above, brighter toward +x), SH dimming."""
    Y = airlight_basis(dirs, "directional")
    a = np.zeros((9, 3))
    a[0] = (0.8, 0.85, 0.9)
    a[1], a[3] = 0.1, 0.15
    s = np.zeros(9)
    s[0], s[3] = 0.6, 0.1
    eta = np.ones(d.shape) if g is None else wide_angle_factor(surface_extent_rad(d, pix), g)
    t = np.where(np.isfinite(d), np.exp(-beta * eta * np.where(np.isfinite(d), d, 0.0)), 0.0)[..., None]
    return (Y @ s)[..., None] * clear * t + (Y @ a) * (1 - t)


@pytest.mark.parametrize("beta, g", [(0.01, 0.87), (0.03, 0.87), (0.02, None)])
def test_recovers_its_own_model(view, beta, g):
    clear, d, dirs, pix = view
    foggy = _model(clear, d, dirs, pix, beta, g)
    e = estimate_fog_directional(foggy, d, clear, dirs, pixel_angle_rad=pix, phase_g=g)
    assert e.beta_per_m == pytest.approx(beta, rel=0.01)
    assert e.mor_m == pytest.approx(math.log(20) / e.beta_per_m)
    assert e.airlight_coeffs[0] == pytest.approx([0.8, 0.85, 0.9], abs=0.01)
    assert not e.at_bound
    if g is not None:  # extended surfaces fade with a smaller, wide-angle extinction
        assert e.wide_angle_beta_per_m < 0.9 * e.beta_per_m


def test_trimmed_refit_removes_fireflies(view):
    # a few very bright pixels (a path tracer's fireflies: 0.2 % of the pixels at 30x their value)
    # rule a least-squares fit; the default refit without the worst 0.5 % recovers beta, a
    # single fit does not
    clear, d, dirs, pix = view
    foggy = _model(clear, d, dirs, pix, 0.02, 0.87)
    rng = np.random.default_rng(0)  # measured: one fit -21 % (other seeds -6 .. -14 %), trimmed 0.0 %
    idx = rng.choice(foggy.shape[0] * foggy.shape[1], size=16, replace=False)
    f = foggy.reshape(-1, 3).copy()
    f[idx] *= 30.0
    f = f.reshape(foggy.shape)
    one = estimate_fog_directional(f, d, clear, dirs, pixel_angle_rad=pix, trim=0.0)
    trimmed = estimate_fog_directional(f, d, clear, dirs, pixel_angle_rad=pix)
    assert abs(one.beta_per_m / 0.02 - 1) > 0.1
    assert trimmed.beta_per_m == pytest.approx(0.02, rel=0.01)
    assert trimmed.n_pixels < one.n_pixels
    with pytest.raises(FogsimInputError, match="trim"):
        estimate_fog_directional(f, d, clear, dirs, pixel_angle_rad=pix, trim=0.6)


def test_block_bootstrap_interval_holds_the_truth_under_noise(view):
    # independent pixel noise on the fit's own model, the model's error term off: the statistical
    # interval holds the truth in (nearly) every seed, holds the estimate, and widens with the noise
    # (measured: 10 of 10 seeds at sd 0.02 and 0.05, widths x1.010 and x1.022)
    clear, d, dirs, pix = view
    foggy = _model(clear, d, dirs, pix, 0.02, 0.87)
    widths = {}
    for sd in (0.02, 0.05):
        held, w = 0, []
        for seed in range(4):
            f = np.clip(foggy + np.random.default_rng(seed).normal(0.0, sd, foggy.shape), 0.0, None)
            e = estimate_fog_directional(f, d, clear, dirs, pixel_angle_rad=pix, model_error=0.0,
                                         n_boot=100, rng=np.random.default_rng(seed))
            lo, hi = e.beta_ci95
            assert lo <= e.beta_per_m <= hi
            assert e.mor_ci95 == pytest.approx((math.log(20) / hi, math.log(20) / lo))
            held += lo <= 0.02 <= hi
            w.append(hi / lo)
        assert held >= 3, sd
        widths[sd] = float(np.median(w))
    assert 1.0 < widths[0.02] < widths[0.05] < 1.2


def test_interval_options(view):
    clear, d, dirs, pix = view
    foggy = _model(clear, d, dirs, pix, 0.02, 0.87)
    exact = estimate_fog_directional(foggy, d, clear, dirs, pixel_angle_rad=pix, model_error=0.0)
    lo, hi = exact.beta_ci95
    assert lo == pytest.approx(0.02, rel=0.01) and hi == pytest.approx(0.02, rel=0.01)  # noise-free
    # the default adds the model's error (0.15 in ln beta) in quadrature: beta x exp(-+1.96 x 0.15)
    dflt = estimate_fog_directional(foggy, d, clear, dirs, pixel_angle_rad=pix)
    assert dflt.beta_ci95[0] == pytest.approx(dflt.beta_per_m * math.exp(-1.96 * 0.15), rel=0.01)
    assert dflt.beta_ci95[1] == pytest.approx(dflt.beta_per_m * math.exp(1.96 * 0.15), rel=0.01)
    assert dflt.to_dict()["mor_ci95"] == list(dflt.mor_ci95)
    none = estimate_fog_directional(foggy, d, clear, dirs, pixel_angle_rad=pix, ci="none")
    assert np.isnan(none.beta_ci95).all() and none.beta_per_m == dflt.beta_per_m
    for kw, match in (({"ci": "jacobian"}, "ci="), ({"n_boot": 5}, "n_boot"), ({"model_error": -1.0}, "model_error"),
                      ({"model_error": float("nan")}, "model_error")):
        with pytest.raises(FogsimInputError, match=match):
            estimate_fog_directional(foggy, d, clear, dirs, pixel_angle_rad=pix, **kw)


def test_wide_angle_factor_limits_and_monotone():
    a = np.array([0.0, 1e-4, 0.02, 0.1, 0.3, 1.0, 3.0])
    eta = wide_angle_factor(a, 0.87)
    assert eta[0] == pytest.approx(1.0) and eta[1] > 0.999
    assert (np.diff(eta) < 0).all() and eta[-1] < 0.01  # a surface filling the view: 1 - albedo
    assert wide_angle_factor(3.0, 0.87, albedo=0.6) == pytest.approx(0.4, abs=0.01)
    # one deflection stays inside when theta < alpha / (1 - u): at least the plain cone fraction
    assert 1 - wide_angle_factor(0.2, 0.87) > hg_cone_fraction(0.87, 0.2)
    assert wide_angle_factor(0.2, 0.0) > wide_angle_factor(0.2, 0.87)  # isotropic: less stays
    with pytest.raises(FogsimInputError, match="g="):
        wide_angle_factor(0.1, 1.0)
    with pytest.raises(FogsimInputError, match="extent_rad"):
        wide_angle_factor(-0.1, 0.5)


def test_surface_extent_grows_away_from_edges():
    d = np.full((60, 30), 30.0)
    d[:, :10] = 8.0
    d[:3] = np.inf  # the sky: an edge too
    ext = surface_extent_rad(d, 0.01)
    assert ext[40, 29] > ext[40, 20] > ext[40, 11]
    assert ext[40, 10] == pytest.approx(0.005)  # at the edge: half a pixel
    assert ext[4, 20] < ext[20, 20]
    with pytest.raises(FogsimInputError, match="pixel_angle_rad"):
        surface_extent_rad(d, 0.0)


def test_bad_inputs(view):
    clear, d, dirs, pix = view
    with pytest.raises(FogsimInputError, match="foggy, clear"):
        estimate_fog_directional(clear[..., :2], d, clear, dirs, pixel_angle_rad=pix)
    with pytest.raises(FogsimInputError, match="directions"):
        estimate_fog_directional(clear, d, clear, dirs * 2, pixel_angle_rad=pix)
    with pytest.raises(FogsimInputError, match="beta_range"):
        estimate_fog_directional(clear, d, clear, dirs, pixel_angle_rad=pix, beta_range_per_m=(0.1, 0.01))
    bad = clear.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(FogsimInputError, match="finite"):
        estimate_fog_directional(bad, d, clear, dirs, pixel_angle_rad=pix)


def test_path_traced_fog_within_25_percent_in_most_views():
    # unbiased path-traced sunlit fog (HG 0.87, albedo 1, a 200 m layer), 6 streets x MOR 300 / 100
    # / 50 m at 4096 spp, per render size in the cache, with the default trim of 0.5 % of the
    # pixels: measured at 48 x 24 median |error| 9.5 %, 14 of 18 within 25 % (one fit: 17.9 %,
    # 11 of 18); at 96 x 48 13.0 %, 16 of 18 (one fit: 12.8 %, 14 of 18; the constant-airlight
    # estimate_fog: 50 %, 5 of 18). The block-bootstrap 95 % interval with the model's error
    # (fitted to the 48 x 24 views) holds the truth in 17 of 18 (48 x 24) and 16 of 18 (96 x 48)
    from fogsim.estimate.validation import (
        directional_recovery,
        recovery,
        render_cache_cases,
    )

    cache = render_cache()
    by_size = {}
    for c in render_cache_cases(cache, "day"):
        by_size.setdefault(c["name"].rsplit("/", 1)[-1], []).append(c)
    sizes = [s for s, cs in by_size.items() if len(cs) == 18]
    if not sizes:
        pytest.skip(f"no render size with all 18 day views in {cache}: {sorted(by_size)}")
    for size in sizes:
        cases = by_size[size]
        rows = directional_recovery(cases)
        e = np.array([r["error"] for r in rows])
        w = int(size.split("x")[0])
        assert sum(r["covered"] for r in rows) >= 16, (size, [r["covered"] for r in rows])
        assert np.median(np.abs(e)) < (0.20 if w < 96 else 0.16), (size, e)
        assert np.sum(np.abs(e) < 0.25) >= (12 if w < 96 else 15), (size, e)
        plain = directional_recovery(cases, phase_g=None, ci="none")
        assert np.median(np.abs(e)) < np.median(np.abs([r["error"] for r in plain])) - 0.05, size
        const = recovery(cases, ci="none", min_bin_pixels=20)
        assert np.median(np.abs(e)) < 0.5 * np.median(np.abs([r["error"] for r in const])), size


def test_camera_and_world_frame_directions_give_the_same_fit(view):
    # the degree-2 harmonics span a rotation-closed space: the frame of the directions does not
    # change the fitted beta (the coefficients rotate)
    from fogsim.camera.geometry import ray_directions
    from fogsim.scene import CameraPose

    clear, d, _, pix = view
    k = default_intrinsics(128, 64)
    pose = CameraPose((0.0, 0.0, 1.5), yaw_rad=0.4, pitch_rad=-0.1, roll_rad=0.05)
    world, _ = pose.pixel_rays(k, 128, 64)
    foggy = _model(clear, d, world, pix, 0.015, 0.87)
    a = estimate_fog_directional(foggy, d, clear, world, pixel_angle_rad=pix)
    b = estimate_fog_directional(foggy, d, clear, ray_directions((64, 128), k), pixel_angle_rad=pix)
    assert a.beta_per_m == pytest.approx(0.015, rel=0.01)
    assert b.beta_per_m == pytest.approx(a.beta_per_m, rel=1e-4)
    assert b.residual == pytest.approx(a.residual, rel=1e-3, abs=1e-9)


def test_wide_angle_factor_of_a_map_equals_the_exact_one():
    # a full image's angles go through a table of exact values (memory and time of one map):
    # it must agree with the per-angle quadrature
    from fogsim.physics.multiple_scattering import _WIDE_TABLE_NODES

    rng = np.random.default_rng(3)
    a = np.concatenate([[0.0], rng.uniform(0, 0.6, 3 * _WIDE_TABLE_NODES), np.geomspace(1e-6, 3.1, 500)])
    big = wide_angle_factor(a, 0.87, albedo=0.9)
    exact = np.concatenate([wide_angle_factor(c, 0.87, albedo=0.9) for c in np.array_split(a, 8)])
    assert a.size > _WIDE_TABLE_NODES > a.size / 8
    assert big[0] == 1.0
    np.testing.assert_allclose(big, exact, atol=2e-7)


def test_reported_airlight_is_the_veil_weighted_view_average(view):
    # a narrow camera sees a few directions: the harmonics' constant term (the all-sphere average)
    # extrapolates; the reported airlight is the fitted A(omega) averaged over the view's pixels,
    # each weighted by its veil 1 - t
    clear, d, dirs, pix = view
    beta = 0.02
    foggy = _model(clear, d, dirs, pix, beta, None)
    e = estimate_fog_directional(foggy, d, clear, dirs, pixel_angle_rad=pix, phase_g=None)
    a = np.zeros((9, 3))
    a[0] = (0.8, 0.85, 0.9)
    a[1], a[3] = 0.1, 0.15
    A = airlight_basis(dirs, "directional") @ a
    w = np.where(np.isfinite(d), 1 - np.exp(-beta * np.where(np.isfinite(d), d, 0.0)), 1.0)
    want = (w[..., None] * A).reshape(-1, 3).sum(0) / w.sum()
    assert e.airlight_rgb == pytest.approx(want, rel=0.02)
    assert abs(e.airlight_rgb[0] - e.airlight_coeffs[0, 0]) > 0.02  # not the constant term
    assert e.flags == ()


def test_sky_only_or_fogless_inputs_are_refused_or_flagged(view):
    clear, d, dirs, pix = view
    with pytest.raises(FogsimInputError, match="surface pixels"):
        estimate_fog_directional(clear, np.full(d.shape, np.inf), clear, dirs, pixel_angle_rad=pix)
    e = estimate_fog_directional(clear, d, clear, dirs, pixel_angle_rad=pix)  # "foggy" = clear
    assert e.at_bound and set(e.flags) == {"beta_at_bound", "weak_signal"}
    assert e.to_dict()["flags"] == list(e.flags)


def test_a_negative_airlight_is_flagged(view):
    # a fit whose airlight goes below 0 (e.g. lights given far too bright) reported MOR and a
    # negative airlight with only beta_at_bound, or nothing
    clear, d, dirs, pix = view
    t = np.where(np.isfinite(d), np.exp(-0.02 * np.where(np.isfinite(d), d, 0.0)), 0.0)[..., None]
    foggy = np.clip(clear * t - 0.05 * (1 - t) * clear.mean(), 0.0, None)  # darker than J t
    e = estimate_fog_directional(foggy, d, clear, dirs, pixel_angle_rad=pix, ci="none")
    assert min(e.airlight_rgb) < 0 and "airlight_negative" in e.flags
    ok = estimate_fog_directional(_model(clear, d, dirs, pix, 0.02, 0.87), d, clear, dirs,
                                  pixel_angle_rad=pix, ci="none")
    assert "airlight_negative" not in ok.flags
