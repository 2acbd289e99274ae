"""Regressions of the 3-D fog field audit: file-name safety of a field's kind, the LiDAR table's
accuracy on the default generator grids, the camera fast path's stated bound, ground fog on the
road, spec options (gradient's clear far end, tuple options, defaults, messages), records."""

from __future__ import annotations

import json
import os
import warnings

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.physics import Fog, fbm_banks, ground_fog, medium_from_dict, medium_label, worley_patches
from fogsim.physics.field import FogField
from fogsim.physics.field_spec import field_from_spec

FOG = Fog.from_mor(80.0)


# -- 1: a field's kind names output folders and files ----------------------------------------
@pytest.mark.parametrize("kind", ["a/../../../ESCAPED", "..", "x\\y", "", "a" * 65, "a b", 5])
def test_a_kind_that_is_not_a_plain_name_is_refused(kind):
    with pytest.raises(FogsimInputError, match="kind=") as e:
        FogField(FOG, np.ones((2, 2, 2), np.float32), (0, 0, 0), (1, 1, 1), kind=kind)
    assert "\n" not in str(e.value)


def test_a_plain_kind_is_kept():
    assert FogField(FOG, np.ones((2, 2, 2)), (0, 0, 0), (1, 1, 1), kind="my_fog-2").kind == "my_fog-2"


def test_an_npz_whose_stored_kind_is_a_path_is_refused_naming_the_file(tmp_path):
    f = FogField(FOG, np.ones((2, 2, 2), np.float32), (-50, -50, 0), (50, 50, 10))
    object.__setattr__(f, "kind", "x/../../../../EVIL")  # as a file written by another program
    path = tmp_path / "evil.npz"
    f.to_npz(path)
    with pytest.raises(FogsimInputError, match="evil.npz.*kind"):
        FogField.from_npz(path)
    with pytest.raises(FogsimInputError, match="evil.npz"):
        field_from_spec(str(path), FOG, 0)


def test_kind_is_not_a_spec_option():
    with pytest.raises(FogsimInputError, match="unknown option 'kind'"):
        field_from_spec("banks:kind=a/../../../ESCAPED,extent_m=100,top_m=20", FOG, 0)


def test_medium_label_cleans_what_it_puts_in_a_name():
    f = field_from_spec("banks:extent_m=100,top_m=20,shape=4x8x8", FOG, 0)
    g = FogField.with_steps(f, 8)  # a plain grid
    for m in (f, g):
        object.__setattr__(m, "kind", "a/../../b")  # past every check: the label has no path
        label = medium_label(m)
        assert "/" not in label and "\\" not in label and not label.startswith(".")
    assert medium_label(field_from_spec("banks:shape=4x8x8,extent_m=100", FOG, 0)) == \
        "mor_80_banks_extent_m100_shape4x8x8_seed0"


# -- 2: the LiDAR table on the default generator grids ---------------------------------------
def _hdl64_scan(cols=900):
    el = np.deg2rad(np.linspace(-24.9, 2.0, 64))
    az = np.linspace(-np.pi, np.pi, cols, endpoint=False)
    E, A = np.meshgrid(el, az, indexing="ij")
    u = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    r = np.minimum(np.where(u[:, 2] < -1e-3, -1.73 / np.minimum(u[:, 2], -1e-3), 80.0), 80.0)
    r *= np.random.default_rng(0).uniform(0.7, 1.0, r.shape)
    return u * r[:, None]


@pytest.mark.parametrize("make", [fbm_banks, worley_patches], ids=["banks", "patches"])
def test_default_lidar_beams_meet_the_documented_accuracy_on_the_default_grids(make):
    # the table traced one direction per voxel of lateral spacing (25 m on banks' defaults) and
    # range nodes 20 m apart: near-horizontal beams erred by 0.125 / 0.16 in tau (docs: 2.3e-3)
    field = make(Fog.from_mor(60.0), np.random.default_rng(0))
    pts = _hdl64_scan()
    t = np.eye(4)
    t[2, 3] = 1.73
    te, ae = field.lidar_beams(pts, t, 1.0, method="exact")
    ta, aa = field.lidar_beams(pts, t, 1.0)  # "auto": the checked table here
    np.testing.assert_array_equal(ta, field.lidar_beams(pts, t, 1.0, method="table")[0])
    e = np.abs(ta - te)
    assert e.max() <= 3e-3, e.max()  # measured 8.8e-4 (banks), 2.3e-3 (patches)
    assert np.abs(np.exp(-2 * ta) - np.exp(-2 * te)).max() <= 2e-3
    np.testing.assert_allclose(aa, ae, rtol=2e-3)


def test_a_constant_field_is_exact_through_the_checked_table():
    field = FogField.constant(FOG, (-100, -100, -1), (100, 100, 30))
    pts = _hdl64_scan(200)
    t = np.eye(4)
    t[2, 3] = 1.73
    te = field.lidar_beams(pts, t, 1.0, method="exact")[0]
    np.testing.assert_allclose(field.lidar_beams(pts, t, 1.0, method="table")[0], te, rtol=1e-9, atol=1e-12)


# -- 3: the camera's fast path, its stated bound where cells are crossed at grazing angles ----
def test_fast_camera_path_stays_within_its_documented_bound_on_grazing_cells():
    from fogsim.image import fog_image
    from fogsim.image.pipeline import ImageGeometry, Intrinsics

    fld = worley_patches(Fog.from_mor(60.0), np.random.default_rng(3), extent_m=100.0, top_m=20.0,
                         shape=(10, 40, 40), patch_size_m=25)
    H, W, fx = 128, 256, 2000.0
    K = Intrinsics(fx=fx, fy=fx, cx=(W - 1) / 2, cy=(H - 1) / 2)
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T[:3, 3] = (-200, 0, 5)
    dist = np.random.default_rng(0).uniform(0, 400, (H, W))
    geo = ImageGeometry.from_distance(dist, K, camera_to_world=T)
    ex = fld.optical_depth_along(geo.origin_m, geo.world_directions((H, W)), dist)
    res = fog_image(np.full((H, W, 3), 100, np.uint8), geo, fld, refine="none")
    err = np.abs(res.transmittance_raw - np.exp(-ex))
    assert err.max() <= 1.5e-2  # docs/heterogeneous.md#fast-camera-path: measured 1.1e-2 here
    assert np.quantile(err, 0.99) <= 5e-3


# -- 4: ground fog on the road (docs corrected; the bottom_m recipe they give) -----------------
def test_ground_fog_road_error_is_the_documented_one_and_the_bottom_m_recipe_removes_it():
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    fog = Fog.from_mor(80.0)
    hf = ExponentialHeightFog(fog, 8.0, top_m=40.0)
    o = np.array([0.0, 0.0, 1.5])
    uz = -np.geomspace(1e-3, 0.9, 200)
    u = np.stack([np.sqrt(1 - uz ** 2), np.zeros_like(uz), uz], -1)
    d = 1.5 / -uz
    m = d < 1400
    b = hf.optical_depth_along(o, u[m], d[m])
    for nz, plain, recipe in ((64, 4.5e-3, 6e-4), (128, 1.2e-3, 1.6e-4)):  # measured 3.9e-3 / 5.0e-4,
        gf = ground_fog(fog, 8.0, 40.0, nz=nz)                             # 9.9e-4 / 1.3e-4
        assert np.max(np.abs(gf.optical_depth_along(o, u[m], d[m]) - b) / b) <= plain
        gr = ground_fog(fog, 8.0, 40.0, nz=nz, bottom_m=-40.0 / (2 * nz - 1))
        assert gr.density_at(np.array([0.0, 0.0, 0.0])) == pytest.approx(1.0)  # the ground's density
        assert np.max(np.abs(gr.optical_depth_along(o, u[m], d[m]) - b) / b) <= recipe


# -- 5: a clear far end of a gradient ---------------------------------------------------------
@pytest.mark.parametrize("spec", ["gradient:far_mor_m=inf", "gradient:far_beta_per_m=0"])
def test_a_gradient_spec_takes_a_clear_far_end(spec):
    fog = Fog.from_mor(80.0, angstrom_exponent=0.7)
    f = field_from_spec(spec, fog, 0)
    assert f.extinction_per_m(np.array([500.0, 0.0, 1.0])) == 0.0
    assert f.extinction_per_m(np.array([-100.0, 0.0, 1.0])) == pytest.approx(fog.sigma_t_per_m)
    assert medium_from_dict(json.loads(json.dumps(f.stated()))).digest() == f.digest()


# -- 6: tuple options --------------------------------------------------------------------------
def test_tuple_options_are_written_with_x():
    f = field_from_spec("banks:shape=8x16x16,center_xy_m=10x-20,extent_m=50", FOG, 0)
    assert f.shape == (8, 16, 16)
    assert f.bounds_min_m[:2] == (-40.0, -70.0) and f.bounds_max_m[:2] == (60.0, 30.0)
    g = field_from_spec("gradient:far_mor_m=600,direction=1x1", FOG, 0)
    assert g.shape == (2, 128, 128)
    assert field_from_spec("gradient:far_mor_m=600,direction=-x", FOG, 0).shape == (2, 2, 128)
    for bad in ("banks:shape=8x16xa", "banks:shape=(8,16,16)"):
        with pytest.raises(FogsimInputError, match="8x16x16"):
            field_from_spec(bad, FOG, 0)


# -- 7: records of file specs -------------------------------------------------------------------
def test_a_relative_npz_spec_records_its_absolute_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fbm_banks(FOG, np.random.default_rng(0), shape=(4, 8, 8), extent_m=50.0, top_m=10.0).to_npz("rel.npz")
    rec = json.loads(json.dumps(field_from_spec("rel.npz", FOG, 0).stated()))
    assert rec["spec"] == os.path.join(str(tmp_path), "rel.npz")
    monkeypatch.chdir(tmp_path.parent)
    assert medium_from_dict(rec).digest() == rec["digest"]


# -- 8: bad densities say what is wrong -------------------------------------------------------
@pytest.mark.parametrize("value, words", [(-0.5, "min -0.5"), (1e300, "float32"), (np.nan, "8 NaN"),
                                          (np.inf, "infinite")])
def test_a_bad_density_message_says_what_is_wrong(value, words):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy cast warning on the way
        with pytest.raises(FogsimInputError, match=words) as e:
            FogField(FOG, np.full((2, 2, 2), value), (0, 0, 0), (1, 1, 1))
    assert "\n" not in str(e.value)


# -- 9 and minor: defaults and messages of specs ---------------------------------------------
def test_ground_spec_states_its_default_scale_height():
    assert field_from_spec("ground", FOG, 0).bounds_max_m[2] == pytest.approx(14 * 40.0)
    with pytest.raises(FogsimInputError, match=r"scale_height_m \(default 40\)"):
        field_from_spec("ground:nosuch=1", FOG, 0)


@pytest.mark.parametrize("spec, start", [("banks:coverage=1.5", "--fog-field coverage=1.5"),
                                         ("banks:extent_m=1e308", "--fog-field extent_m="),
                                         ("ground:scale_height_m=8,extent_m=1e308", "--fog-field extent_m="),
                                         ("valley:transition_m=1e308", "--fog-field transition_m="),
                                         ("banks:top_m=1e300", "--fog-field top_m=")])
def test_option_value_errors_of_a_spec_name_the_option_and_huge_values_are_bounded(spec, start):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy overflow warnings
        with pytest.raises(FogsimInputError) as e:
            field_from_spec(spec, FOG, 0)
    assert str(e.value).startswith(start), str(e.value)
