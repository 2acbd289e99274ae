"""fogsim.estimate.disentangle: the medium and airlight fitted across views, the clear scene recovered."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.estimate.disentangle import View, correspondences, defog, fit_medium, refog, view_transmittance
from fogsim.physics.fog import Fog
from fogsim.physics.heterogeneous import ExponentialHeightFog
from tests.estimate.conftest import A_TRUE, fog_sequence, street_sequence, write_sequence

@pytest.fixture(scope="module")
def clear_views():
    return list(street_sequence(160, 80))


_foggy = fog_sequence


@pytest.mark.parametrize("mor", [40.0, 120.0, 400.0])
def test_homogeneous_density_and_airlight_across_views(clear_views, mor):
    fog = Fog.from_mor(mor)
    fit = fit_medium(_foggy(clear_views, fog, noise=0.004))
    assert fit.method == "multi_view" and fit.n_points > 500
    assert fit.beta_per_m == pytest.approx(fog.sigma_t_per_m, rel=0.03)
    assert np.max(np.abs(np.asarray(fit.airlight_rgb) - A_TRUE)) < 0.01


def test_height_fog_ground_density_and_scale_height(clear_views):
    med = ExponentialHeightFog(Fog.from_mor(60.0), scale_height_m=8.0)
    fit = fit_medium(_foggy(clear_views, med, noise=0.003), medium="height")
    assert fit.beta_per_m == pytest.approx(med.sigma_t_ground_per_m, rel=0.05)
    assert fit.scale_height_m == pytest.approx(8.0, rel=0.1)
    assert np.max(np.abs(np.asarray(fit.airlight_rgb) - A_TRUE)) < 0.01
    assert isinstance(fit.medium, ExponentialHeightFog)


def test_noise_free_defog_is_exact_and_refog_closes_the_loop(clear_views):
    fog = Fog.from_mor(100.0)
    views = _foggy(clear_views, fog)
    fit = fit_medium(views)
    assert fit.beta_per_m == pytest.approx(fog.sigma_t_per_m, rel=1e-3)
    res = defog(views[1], fit)
    truth = clear_views[1][0]
    m = res.valid
    assert m.mean() > 0.5 and not m[~np.isfinite(clear_views[1][1].distance_m)].any()  # sky: unknown
    err = np.abs(res.clear_linear - truth)
    near = m & (res.transmittance >= 0.2)  # the airlight's error grows as (1 - t) / t
    assert np.median(err[m]) < 1e-3 and err[near].max() < 5e-3
    assert np.isnan(res.clear_linear[~m]).all()
    back = refog(res.clear_linear, res.transmittance, fit.airlight_rgb)
    assert np.allclose(back[m], np.asarray(views[1].image)[m], atol=1e-4)


def test_outliers_do_not_move_the_fit(clear_views):
    fog = Fog.from_mor(80.0)
    views = _foggy(clear_views, fog, noise=0.003)
    g = np.random.default_rng(5)
    bad = np.asarray(views[0].image).copy()
    mask = g.random(bad.shape[:2]) < 0.05  # 5 % of one view: moving objects, glints
    bad[mask] = g.random((int(mask.sum()), 3)) * 1.5
    views[0] = dataclasses.replace(views[0], image=bad)
    fit = fit_medium(views)
    assert fit.beta_per_m == pytest.approx(fog.sigma_t_per_m, rel=0.04)


def test_denser_fog_fits_a_larger_density(clear_views):
    betas = [fit_medium(_foggy(clear_views, Fog.from_mor(m), noise=0.003)).beta_per_m
             for m in (300.0, 100.0, 40.0)]
    assert betas[0] < betas[1] < betas[2]


def test_known_airlight_is_kept(clear_views):
    fit = fit_medium(_foggy(clear_views, Fog.from_mor(90.0), noise=0.003), airlight=A_TRUE)
    assert fit.airlight_rgb == pytest.approx(tuple(A_TRUE))
    assert fit.mor_m == pytest.approx(Fog.from_mor(90.0).mor_m, rel=0.03)


def test_correspondences_are_visible_points(clear_views):
    views = _foggy(clear_views, Fog.from_mor(100.0))
    c = correspondences(views, n_points=2000)
    assert c["seen"].sum(1).min() >= 2
    # each observation's distance is the distance from that camera to the world point
    o = c["origin"][None]
    d = np.linalg.norm(c["points_m"][:, None] - o, axis=-1)
    assert np.allclose(c["dist"][c["seen"]], d[c["seen"]])


def test_single_view_uses_the_estimator_and_refuses_height(clear_views):
    fog = Fog.from_mor(80.0)
    views = _foggy(clear_views, fog)
    fit = fit_medium(views[:1], clear=clear_views[0][0])
    assert fit.method == "single_view"
    assert fit.beta_per_m == pytest.approx(fog.sigma_t_per_m, rel=0.05)
    with pytest.raises(FogsimInputError, match="two or more views"):
        fit_medium(views[:1], medium="height")


def test_bad_inputs_have_one_line_errors(clear_views):
    views = _foggy(clear_views, Fog.from_mor(100.0))
    far = dataclasses.replace(views[1], pose=dataclasses.replace(views[1].pose, yaw_rad=math.pi))
    with pytest.raises(FogsimInputError, match="overlap"):
        fit_medium([views[0], far])
    with pytest.raises(FogsimInputError, match="metric"):
        fit_medium([dataclasses.replace(views[0], distance_m=np.asarray(views[0].distance_m) / 1000.0),
                    views[1]])
    with pytest.raises(FogsimInputError, match="shape"):
        fit_medium([dataclasses.replace(views[0], distance_m=np.ones((3, 3))), views[1]])
    with pytest.raises(FogsimInputError, match="medium"):
        fit_medium(views, medium="grid")
    with pytest.raises(FogsimInputError, match="View"):
        fit_medium([object()])
    nan = np.asarray(views[0].image).copy()
    nan[0, 0, 0] = np.nan
    with pytest.raises(FogsimInputError, match="finite"):
        fit_medium([dataclasses.replace(views[0], image=nan), views[1]])


def test_cli_sequence_end_to_end(clear_views, tmp_path):
    from fogsim.cli.main import main

    fog = Fog.from_mor(100.0)
    seq = write_sequence(_foggy(clear_views, fog), tmp_path)
    out = tmp_path / "out"
    assert main(["defog", "--sequence", str(seq), "--out", str(out), "--mor-out", "300"]) == 0
    rec = json.loads((out / "fit.json").read_text())
    assert rec["mor_m"] == pytest.approx(fog.mor_m, rel=0.03)
    assert rec["method"] == "multi_view" and len(rec["frames"]) == 3
    for fr in rec["frames"]:
        assert (out / fr["clear"]).is_file() and (out / fr["refogged"]["300"]).is_file()
    assert rec["use_sky"] is True and rec["denoise_px"] == 0
    # the sky and the same-surface mean reach the fit from the command line
    assert main(["defog", "--sequence", str(seq), "--out", str(tmp_path / "o3"), "--sky", "off",
                 "--denoise-px", "1"]) == 0
    rec3 = json.loads((tmp_path / "o3" / "fit.json").read_text())
    assert rec3["use_sky"] is False and rec3["denoise_px"] == 1
    assert rec3["mor_m"] == pytest.approx(fog.mor_m, rel=0.05)
    # a missing file is a one-line input error, exit 2
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"frames": [{"image": "nope.png", "depth": "d0.npy"}], "intrinsics": {
        "fx": 1, "fy": 1, "cx": 0, "cy": 0}}))
    assert main(["defog", "--sequence", str(bad), "--out", str(tmp_path / "o2")]) == 2


SUN = np.array([0.8, 0.5, 0.33]) / np.linalg.norm([0.8, 0.5, 0.33])


def _sunlit_views(clear_views, fog, sky_gain=1.0, seed=3):
    """Sun-lit fog: the airlight brighter towards the sun (a smooth function of the direction),
    the sky pixels ``sky_gain`` times it, Gaussian noise of 0.002."""
    from fogsim.camera.geometry import ray_directions

    g = np.random.default_rng(seed)
    views = []
    for lin, r in clear_views:
        t = view_transmittance(View(lin, r.distance_m, r.intrinsics, r.pose), fog)[..., None]
        w = ray_directions(lin.shape[:2], r.intrinsics) @ r.pose.rotation().T
        a = A_TRUE * (0.6 + 0.5 * (w @ SUN)[..., None] ** 2)
        img = np.where(np.isinf(r.distance_m)[..., None], sky_gain * a, lin * t + a * (1 - t))
        views.append(View(np.maximum(img + g.normal(0, 0.002, lin.shape), 0), r.distance_m,
                          r.intrinsics, r.pose))
    return views


def test_directional_airlight_recovers_what_a_constant_one_cannot(clear_views):
    from fogsim.estimate.disentangle import airlight_basis, view_airlight

    fog = Fog.from_mor(100.0)
    sun = SUN
    views = _sunlit_views(clear_views, fog)
    const = fit_medium(views)
    direc = fit_medium(views, airlight_model="directional")
    assert abs(direc.beta_per_m / fog.sigma_t_per_m - 1) < 0.03
    assert abs(direc.beta_per_m / fog.sigma_t_per_m - 1) < abs(const.beta_per_m / fog.sigma_t_per_m - 1)
    # the fitted airlight of each pixel of a view follows the true one
    av = view_airlight(views[1], direc)
    w = __import__("fogsim.camera.geometry", fromlist=["x"]).ray_directions(
        av.shape[:2], views[1].intrinsics) @ views[1].pose.rotation().T
    truth = A_TRUE * (0.6 + 0.5 * (w @ sun)[..., None] ** 2)
    # without the sky (the directional default) the surfaces' directions hold it, best where
    # the fog veils them (near surfaces show little airlight)
    surf = np.isfinite(views[1].distance_m)
    veil = 1 - view_transmittance(views[1], fog)
    err = np.abs(av - truth).max(-1)
    assert np.max(err[surf]) < 0.04 and np.sum((veil * err)[surf]) / np.sum(veil[surf]) < 0.015
    # this fog's sky shows the same airlight: with it the sky's directions are held too
    av_sky = view_airlight(views[1], fit_medium(views, airlight_model="directional", use_sky=True))
    assert np.max(np.abs(av_sky - truth)) < 0.02
    assert airlight_basis(w, "directional").shape == w.shape[:2] + (9,)
    with pytest.raises(FogsimInputError, match="airlight_model"):
        fit_medium(views, airlight_model="sh4")


def test_wide_angle_extinction_is_fitted_and_used_by_defog(clear_views):
    # fog whose extended surfaces fade with the wide-angle extinction eta beta (forward-scattering
    # fog, docs/estimate.md#path-traced-fog): phase_g recovers beta and defog inverts it exactly.
    # Plain Koschmieder is nearly unbiased here: across views a point's eta d changes with d at
    # the rate eta - alpha eta'(alpha) ~ 1 (eta falls about linearly in alpha ~ L / d), i.e.
    # moving the camera adds path near the camera, where little scattered light stays in the image
    fog = Fog.from_mor(100.0)
    views = []
    for lin, r in clear_views:
        v0 = View(lin, r.distance_m, r.intrinsics, r.pose)
        t = view_transmittance(v0, fog, phase_g=0.87)[..., None]
        views.append(View(lin * t + A_TRUE * (1 - t), r.distance_m, r.intrinsics, r.pose))
    assert (view_transmittance(views[1], fog, phase_g=0.87) > view_transmittance(views[1], fog) + 1e-3).mean() > 0.5
    fit = fit_medium(views, phase_g=0.87)
    assert fit.beta_per_m == pytest.approx(fog.sigma_t_per_m, rel=0.003)
    assert fit.info["phase_g"] == 0.87
    plain = fit_medium(views)
    assert plain.beta_per_m == pytest.approx(fog.sigma_t_per_m, rel=0.03)
    assert abs(plain.beta_per_m / fog.sigma_t_per_m - 1) > abs(fit.beta_per_m / fog.sigma_t_per_m - 1)
    # whereas one image reads the apparent extinction: the single-view estimate is well below beta
    one = fit_medium([views[1]], clear=clear_views[1][0])
    assert one.beta_per_m < 0.85 * fog.sigma_t_per_m
    res = defog(views[1], fit)
    lin = clear_views[1][0]
    m = res.valid
    assert m.mean() > 0.5
    np.testing.assert_allclose(res.clear_linear[m], lin[m], atol=0.02)
    with pytest.raises(FogsimInputError, match="phase_g"):
        fit_medium(views, phase_g=1.5)


def test_same_surface_mean_keeps_depth_edges_and_cuts_noise():
    from fogsim.estimate.disentangle import same_surface_mean

    g = np.random.default_rng(0)
    d = np.full((40, 60), 10.0)
    d[:, 30:] = 25.0                      # a depth edge
    d[:5] = np.inf                        # sky
    img = np.where((np.arange(60) < 30)[None, :, None], 0.2, 0.7) * np.ones((40, 60, 3))
    img[:5] = 0.9
    noisy = img + g.normal(0, 0.05, img.shape)
    out = same_surface_mean(noisy, d, 1)
    # no surface mixes with another at the edge or at the sky's border
    assert np.abs(same_surface_mean(img, d, 2) - img).max() < 1e-12
    # on each surface the noise variance falls by about the 9 neighbours
    inner = (slice(8, 38), slice(2, 28))
    assert np.var(out[inner] - img[inner]) < 0.15 * np.var(noisy[inner] - img[inner])
    assert np.array_equal(same_surface_mean(noisy, d, 0), noisy)
    with pytest.raises(FogsimInputError, match="radius_px"):
        same_surface_mean(noisy, d, 9)
    with pytest.raises(FogsimInputError, match="expected"):
        same_surface_mean(noisy[..., 0], d, 1)


def test_denoised_fit_of_noisy_views(clear_views):
    # 30 % relative noise per pixel (a path-traced view at ~1000 spp): the clear colour of each
    # point is fitted from the same noisy samples, which biases beta up; the same-surface mean
    # over 3 x 3 pixels removes most of it
    fog = Fog.from_mor(100.0)
    g = np.random.default_rng(2)
    views = []
    for lin, r in clear_views:
        v0 = View(lin, r.distance_m, r.intrinsics, r.pose)
        t = view_transmittance(v0, fog)[..., None]
        img = (lin * t + A_TRUE * (1 - t)) * (1 + 0.3 * g.standard_normal(lin.shape))
        views.append(View(np.maximum(img, 0), r.distance_m, r.intrinsics, r.pose))
    raw = fit_medium(views, colour_tolerance=None)
    den = fit_medium(views, colour_tolerance=None, denoise_px=1)
    e_raw = raw.beta_per_m / fog.sigma_t_per_m - 1
    e_den = den.beta_per_m / fog.sigma_t_per_m - 1
    assert e_raw > 0.08 and abs(e_den) < 0.07 and abs(e_den) < 0.5 * e_raw
    assert den.info["denoise_px"] == 1 and raw.info["denoise_px"] == 0
    with pytest.raises(FogsimInputError, match="denoise_px"):
        fit_medium(views, denoise_px=-1)
    with pytest.raises(FogsimInputError, match="denoise_px"):
        fit_medium(views[:1], denoise_px=1)


def test_directional_fit_leaves_out_a_sky_lit_otherwise(clear_views):
    # the fog next to the cameras (what the views' differences measure) lit less than the fog the
    # sky shows (a street canyon under a sun-lit layer, docs/defog.md): the sky pins the airlight
    # too bright and the density comes out far too low; the directional model leaves it out
    fog = Fog.from_mor(100.0)
    views = _sunlit_views(clear_views, fog, sky_gain=1.8)
    auto = fit_medium(views, airlight_model="directional")
    with_sky = fit_medium(views, airlight_model="directional", use_sky=True)
    assert auto.info["use_sky"] is False and with_sky.info["use_sky"] is True
    assert abs(auto.beta_per_m / fog.sigma_t_per_m - 1) < 0.03
    assert with_sky.beta_per_m / fog.sigma_t_per_m - 1 < -0.3
    assert fit_medium(views).info["use_sky"] is True   # constant airlight: Koschmieder's sky


def test_fits_the_views_cannot_constrain_are_flagged(clear_views):
    # MOR 3 m: every surface is seen through t ~ 0, so the views' differences carry no density
    # (the path-traced dense-fog case of docs/defog.md); MOR 100 m is not flagged
    fine = fit_medium(_foggy(clear_views, Fog.from_mor(100.0), noise=0.003))
    dense_views = _foggy(clear_views, Fog.from_mor(3.0), noise=0.003)
    dense = fit_medium(dense_views)
    assert fine.info["flags"] == []
    assert "weak_signal" in dense.info["flags"]
    assert "weak_signal" in fit_medium(dense_views[1:2]).info["flags"]   # one view: estimate_fog's


def test_cli_sequence_of_z_depth_frames_with_holes(clear_views, tmp_path):
    # z-depth frames with holes (0 = no measurement) failed: the holes became NaN before
    # z_depth_to_distance, which refuses NaN
    from fogsim.camera import distance_to_z_depth
    from fogsim.cli.main import main
    from fogsim.io.images import write_image
    from fogsim.physics.color import linear_to_srgb

    fog = Fog.from_mor(100.0)
    views = _foggy(clear_views, fog)
    k = views[0].intrinsics
    frames = []
    for i, v in enumerate(views):
        srgb = np.clip(np.rint(linear_to_srgb(np.clip(np.asarray(v.image), 0, 1)) * 65535), 0, 65535)
        write_image(tmp_path / f"f{i}.png", srgb.astype(np.uint16))
        z = distance_to_z_depth(np.where(np.isfinite(v.distance_m), v.distance_m, 1e6), k)
        z = np.where(np.isfinite(v.distance_m), z, np.inf)
        z[5:9, 10:20] = 0.0  # a hole
        np.save(tmp_path / f"d{i}.npy", z)
        p = v.pose
        frames.append({"image": f"f{i}.png", "depth": f"d{i}.npy", "depth_kind": "z",
                       "pose": {"position_m": list(p.position_m), "yaw_rad": p.yaw_rad,
                                "pitch_rad": p.pitch_rad, "roll_rad": p.roll_rad}})
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps({"intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
                                              "pixel_origin": k.pixel_origin}, "frames": frames}))
    assert main(["defog", "--sequence", str(seq), "--out", str(tmp_path / "out")]) == 0
    rec = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert rec["mor_m"] == pytest.approx(fog.mor_m, rel=0.05)


def test_refog_fills_the_unrecovered_pixels_from_the_foggy_view():
    # the re-rendered frames had pure-black holes where the clear scene was not recovered
    rng = np.random.default_rng(3)
    j = rng.uniform(0.05, 0.6, (6, 8, 3))
    a = np.array([0.8, 0.82, 0.85])
    t_in = rng.uniform(0.0, 0.9, (6, 8))
    t_in[0, 0] = 0.0                                          # sky
    i_in = j * t_in[..., None] + a * (1 - t_in[..., None])
    known = np.where((t_in >= 0.3)[..., None], j, np.nan)
    for t_out in (t_in * 0.5, np.minimum(t_in * 2.0, 1.0)):
        out = refog(known, t_out, a, foggy_linear=i_in, transmittance_in=t_in)
        assert np.isfinite(out).all()
        exact = j * t_out[..., None] + a * (1 - t_out[..., None])
        denser = (t_out <= t_in) | (t_in >= 0.3)
        np.testing.assert_allclose(out[denser], exact[denser], rtol=1e-5, atol=1e-6)
        thinner = ~denser                                     # unknown scene: the input's own fog
        np.testing.assert_allclose(out[thinner], i_in[thinner], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(out[0, 0], a, rtol=1e-6)
    assert np.isnan(refog(known, t_in, a)).any()              # without the view: NaN, as before
    with pytest.raises(FogsimInputError, match="both or neither"):
        refog(known, t_in, a, foggy_linear=i_in)
