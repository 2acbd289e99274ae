"""estimate_fog: recovery of known fog (exact model, fogsim's Foggy Cityscapes pipeline with two
refinements, the physical mode, the real Cityscapes frame, path-traced fog), its intervals, and
the bad-input contract."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from fogsim import Fog
from fogsim.errors import FogsimInputError
from fogsim.estimate import estimate_fog
from fogsim.estimate.validation import (
    cityscapes_cases,
    recovery,
    render_cache_cases,
    street_cases,
)
from fogsim.image.pipeline import PHYSICAL, ImageGeometry, fog_image
from tests.estimate.conftest import add_noise, cityscapes_root, render_cache, street


def _exact(beta=0.02, A=0.8, shape=(48, 64), seed=1):
    rng = np.random.default_rng(seed)
    d = np.tile(np.geomspace(5.0, 300.0, shape[1]), (shape[0], 1))
    J = rng.uniform(0.0, 0.6, shape + (3,))
    t = np.exp(-beta * d)[..., None]
    return J * t + A * (1 - t), J, d


@pytest.mark.parametrize("with_clear", [True, False])
def test_exact_model_is_recovered(with_clear):
    I, J, d = _exact()
    e = estimate_fog(I, d, clear=J if with_clear else None)
    assert abs(e.beta_per_m / 0.02 - 1) < (0.005 if with_clear else 0.05)
    assert e.beta_ci95[0] <= 0.02 <= e.beta_ci95[1]
    assert e.mor_m == pytest.approx(math.log(20) / e.beta_per_m)
    assert np.allclose(e.airlight_rgb, 0.8, atol=0.03)
    lo, hi = e.mor_ci95
    assert lo <= e.mor_m <= hi


def _views():
    return {s: street(s) for s in (0, 2)}


@pytest.mark.parametrize("config", ["foggy_cityscapes", "foggy_cityscapes_dbf"])
def test_foggy_cityscapes_pipeline_within_10_percent(config):
    # the guided-filter and DBF refinements of fogsim's Foggy Cityscapes configs, sRGB model
    rows = recovery(street_cases((0, 2), betas=(0.005, 0.01, 0.02, 0.06), configs=(config,),
                                 views=_views()), ci="none")
    errs = [r["error"] for r in rows]
    assert max(abs(e) for e in errs) < 0.10, errs


def test_physical_and_unrefined_within_3_percent():
    rows = recovery(street_cases((0,), betas=(0.005, 0.02, 0.06),
                                 configs=("physical", "foggy_synscapes"), views=_views()), ci="none")
    assert max(abs(r["error"]) for r in rows) < 0.03, [r["error"] for r in rows]


def test_without_clear_physical_mode_within_15_percent():
    rows = recovery(street_cases((0, 2), betas=(0.01, 0.02, 0.06), configs=("physical",),
                                 views=_views()), with_clear=False, ci="none")
    assert max(abs(r["error"]) for r in rows) < 0.15, [r["error"] for r in rows]


def test_without_clear_foggy_cityscapes_pipeline_within_10_percent():
    # the bar without the clear image: guided filter and DBF, streets 1 (bright far end,
    # formerly +12..+15 % at beta 0.005) and 3 (darker than the prior, formerly -12..-16 %);
    # measured now -7.1 .. -0.1 % (the far side of depth edges left out, docs/estimate.md)
    views = {s: street(s) for s in (1, 3)}
    rows = recovery(street_cases((1, 3), betas=(0.005, 0.01, 0.02),
                                 configs=("foggy_cityscapes", "foggy_cityscapes_dbf"), views=views),
                    with_clear=False, ci="none")
    errs = {(r["name"], r["beta"]): round(r["error"], 3) for r in rows}
    assert max(abs(e) for e in errs.values()) < 0.10, errs


def test_far_side_of_depth_edges_is_left_out():
    from fogsim.estimate.density import far_side_of_depth_edges

    d = np.full((6, 12), 10.0)
    d[:, 6:] = 40.0  # a far wall right of a near one
    d[0] = np.inf  # sky above both: beyond every surface, it makes no far side
    d[5, 0] = np.nan  # unknown depth is never the nearer surface
    far = far_side_of_depth_edges(d, 2)
    assert not far[:, :6].any()  # the near side is kept
    assert far[1:, 6:8].all() and not far[1:, 8:].any()  # the far side, within 2 px
    assert not far[0].any()  # the sky row: no far side (and left out as sky anyway)
    assert not far_side_of_depth_edges(d, 0).any()


@pytest.mark.golden
def test_real_cityscapes_frame_reference_outputs():
    # the reference MATLAB code's foggy outputs (guided filter beta 0.01 / 0.02, DBF 0.01) of the
    # real frame, with its completed depth: beta within 10 % with the clear image
    cases = list(cityscapes_cases(cityscapes_root()))
    assert len(cases) == 3
    rows = recovery(cases, ci="none")
    assert max(abs(r["error"]) for r in rows) < 0.10, [r["error"] for r in rows]
    no_clear = recovery(cases, with_clear=False, ci="none")  # measured +5.1..+6.7 %: the DCP's bias
    assert max(abs(r["error"]) for r in no_clear) < 0.10, [r["error"] for r in no_clear]


def _render_rows():
    return recovery(render_cache_cases(render_cache(), "day"), ci="none", min_bin_pixels=20)


def test_path_traced_fog_ordering():
    # what the 2-D fit does recover from unbiased path-traced fog (HG g = 0.87, albedo 1, a
    # sunlit layer 200 m deep): the order of the densities, per scene, and an apparent
    # extinction below the true one (docs/estimate.md#path-traced-fog)
    rows = _render_rows()
    by: dict = {}
    for r in rows:
        by.setdefault(r["name"], []).append((r["beta"], r["estimate"]))
    assert by
    for name, pts in by.items():
        pts.sort()
        est = [e for _, e in pts]
        assert all(b > a for a, b in itertools.pairwise(est)), (name, pts)
    ratios = [r["estimate"] / r["beta"] for r in rows]
    assert 0.1 < np.median(ratios) < 1.0


@pytest.mark.xfail(reason="path-traced sunlit fog is not a constant-airlight Koschmieder image: "
                   "the airlight varies 3-5x across the view and the surfaces' light dims, the "
                   "fit returns an apparent beta of 0.2-0.8 of the true one (docs/estimate.md"
                   "#path-traced-fog)", strict=False)
def test_path_traced_fog_within_25_percent():
    rows = _render_rows()
    assert max(abs(r["error"]) for r in rows) < 0.25


def test_intervals_cover_the_truth_in_most_seeded_trials():
    # physical fog (the model is exact) + Gaussian sensor noise of 2 codes; seeded trials over
    # scenes, densities and noise: the bootstrap interval holds the truth in >= 75 % of them
    hit = {True: [], False: []}
    for trial in range(8):
        rng = np.random.default_rng(trial)
        v = street(trial % 2, 256, 128)
        beta = (0.01, 0.02, 0.04)[trial % 3]
        r = fog_image(v.rgb_srgb, ImageGeometry.from_depth(v.z_depth_m, v.intrinsics),
                      Fog.from_beta(beta), PHYSICAL)
        noisy = add_noise(r.foggy, 2.0, rng)
        for with_clear in (True, False):
            e = estimate_fog(noisy, v.distance_m, clear=v.rgb_srgb if with_clear else None,
                             n_boot=100, rng=np.random.default_rng([7, trial]))
            hit[with_clear].append(e.beta_ci95[0] <= beta <= e.beta_ci95[1])
    assert np.mean(hit[True]) >= 0.75, hit
    assert np.mean(hit[False]) >= 0.75, hit


def test_bootstrap_is_seeded():
    I, _, d = _exact()
    a = estimate_fog(I, d, rng=np.random.default_rng(3))
    b = estimate_fog(I, d, rng=np.random.default_rng(3))
    c = estimate_fog(I, d, ci="jacobian")
    assert a.beta_ci95 == b.beta_ci95 and c.ci_method == "jacobian"
    assert c.beta_ci95[0] < c.beta_per_m < c.beta_ci95[1]


def test_invalid_depth_sky_and_saturation_are_left_out():
    v = street(0, 256, 128)
    r = fog_image(v.rgb_srgb, ImageGeometry.from_depth(v.z_depth_m, v.intrinsics),
                  Fog.from_beta(0.02), PHYSICAL)
    d = v.distance_m.copy()
    rng = np.random.default_rng(0)
    holes = rng.random(d.shape) < 0.2
    d[holes] = np.nan
    d[:5, :40] = -1.0
    d[5:8, :40] = 0.0
    d[8:10, :40] = -np.inf
    for clear in (v.rgb_srgb, None):
        e = estimate_fog(r.foggy, d, clear=clear, ci="none")
        assert abs(e.beta_per_m / 0.02 - 1) < (0.03 if clear is not None else 0.15)
        assert e.n_pixels <= int((np.isfinite(d) & (d > 0)).sum())
    # a saturated region (a white sky and bright fog at 255) does not break the fit
    sat = r.foggy.copy()
    sat[:30] = 255
    e = estimate_fog(sat, v.distance_m, clear=v.rgb_srgb, ci="none")
    assert abs(e.beta_per_m / 0.02 - 1) < 0.05


def test_estimate_is_json_friendly():
    I, J, d = _exact()
    rec = estimate_fog(I, d, clear=J).to_dict()
    text = json.dumps(rec)
    assert {"beta_per_m", "mor_m", "airlight_rgb", "beta_ci95", "residual", "n_pixels",
            "method"} <= set(json.loads(text))
    assert estimate_fog(I, d, clear=J).fog().sigma_t_per_m == pytest.approx(rec["beta_per_m"])


# -- hostile inputs: FogsimInputError naming the parameter ---------------------------------------

def _case():
    I, J, d = _exact()
    return (I * 255).astype(np.uint8), (J * 255).astype(np.uint8), d


@pytest.mark.parametrize("mutate, param", [
    (lambda I, J, d: (I, J, d[:, :-1]), "distance_m"),
    (lambda I, J, d: (I, J[:-1], d), "clear"),
    (lambda I, J, d: (I[..., 0], J, d), "foggy"),
    (lambda I, J, d: (I, J, np.full(d.shape, np.inf)), "distance_m"),  # sky only
    (lambda I, J, d: (I, J, np.full(d.shape, np.nan)), "distance_m"),
    (lambda I, J, d: (I, J, d / d.max()), "distance_m"),  # normalised depth
    (lambda I, J, d: (I, J, d > 10), "distance_m"),  # a mask, not metres
    (lambda I, J, d: (I[:0], J[:0], d[:0]), "foggy"),  # empty image
    (lambda I, J, d: (I, J, np.full(d.shape, 25.0)), "distance_m"),  # one distance: < 4 bins
])
def test_bad_inputs_name_the_parameter(mutate, param):
    I, J, d = mutate(*_case())
    for clear in (J, None):
        if param == "clear" and clear is None:
            continue
        with pytest.raises(FogsimInputError, match=rf"^{param}\b"):
            estimate_fog(I, d, clear=clear, ci="none")


def test_disparity_map_instead_of_distance_is_refused():
    v = street(0, 256, 128)
    disparity = 0.22 * 260.0 / v.z_depth_m  # baseline * fx / z: largest at the bottom (near road)
    with pytest.raises(FogsimInputError, match=r"^distance_m: .*disparity"):
        estimate_fog(v.rgb_srgb, disparity)
    with pytest.raises(FogsimInputError, match=r"^distance_m: .*disparity"):
        estimate_fog(v.rgb_srgb, disparity, clear=v.rgb_srgb)


@pytest.mark.parametrize("kw, param", [
    ({"space": "lab"}, "space"), ({"method": "magic"}, "method"), ({"ci": "exact"}, "ci"),
    ({"percentile": 80}, "percentile"), ({"bin_ratio": 1.0}, "bin_ratio"),
    ({"min_bin_pixels": 1}, "min_bin_pixels"), ({"rng": "seed"}, "rng"),
    ({"airlight": [1, 2]}, "airlight"), ({"sky_mask": np.zeros((3, 3), bool)}, "sky_mask"),
    ({"method": "clear_regression"}, "method"), ({"edge_margin_px": -1}, "edge_margin_px"),
    ({"prior_error": 2.0}, "prior_error"), ({"dark_end": 2.0}, "dark_end"),
    ({"far_margin_px": 1.5}, "far_margin_px"),
    ({"above_weight": 0}, "above_weight"),
])
def test_bad_parameters_name_themselves(kw, param):
    I, _, d = _case()
    with pytest.raises(FogsimInputError, match=rf"^{param}\b"):
        estimate_fog(I, d, **kw)


def test_float_images_follow_the_space():
    I, J, d = _exact()
    hdr = I * 5000.0  # linear radiance at any scale
    e = estimate_fog(hdr, d, clear=J * 5000.0, ci="none")
    assert abs(e.beta_per_m / 0.02 - 1) < 0.01 and np.allclose(e.airlight_rgb, 4000, rtol=0.02)
    with pytest.raises(FogsimInputError, match=r"^foggy: .*space='srgb'"):
        estimate_fog(hdr, d, space="srgb")
    with pytest.raises(FogsimInputError, match=r"^foggy: .*negative"):
        estimate_fog(-I, d)
