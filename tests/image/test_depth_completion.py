"""Stereoscopic depth completion (Wang et al. CVPR 2008 as Foggy Cityscapes uses it) and SLIC.

Synthetic tests need no data: a stereo pair of two walls (one fronto-parallel, one slanted) under a
sky, rendered with exact integer-rounded disparities, with holes punched into the disparity. Golden
tests compare with the Octave run of the reference on hamburg_000000_046078 (../shared/data).
"""

from __future__ import annotations

import numpy as np
import pytest
from skimage.measure import label as cc_label

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image.depth_completion import (
    apply_segment_planes,
    assign_invisible_planes,
    complete_depth_nearest,
    complete_depth_stereoscopic,
    depth_invalid_segments,
    fit_segment_planes,
    photo_consistency_mask,
    refill_nonpositive_segments,
)
from fogsim.image.slic import slic_achanta, slic_grid_seeds
from tests.conftest import shared_path

FRAME = "hamburg_000000_046078"


# ------------------------------------------------------------------------------------------------
# synthetic stereo scene

def make_scene(h: int = 256, w: int = 512, seed: int = 0):
    """Left wall at 10 m (disparity 10 px), right wall slanted (disparity linear in x), sky on top."""
    rng = np.random.default_rng(seed)
    cam = Intrinsics(fx=500.0, fy=500.0, cx=w / 2, cy=h / 2, pixel_origin=1, baseline_m=0.2)
    bf = cam.baseline_m * cam.fx
    x = np.broadcast_to(np.arange(w)[None, :], (h, w))
    y = np.broadcast_to(np.arange(h)[:, None], (h, w))
    sky = y < h // 4
    wall_a = ~sky & (x < w // 2)
    wall_b = ~sky & ~wall_a
    disp = np.zeros((h, w))
    disp[wall_a] = 10.0
    disp[wall_b] = 4.0 + 8.0 * (x[wall_b] - w // 2) / w  # a 3-D plane: disparity linear in x
    p = np.where(sky, 1, np.floor(disp * 256 + 0.5) + 1).astype(np.uint16)
    d_q = (p.astype(np.float64) - 1) / 256
    with np.errstate(divide="ignore"):
        depth = np.where(sky, np.inf, bf / d_q)
    base = np.zeros((h, w, 3))
    base[sky] = (200, 210, 225)
    base[wall_a] = (170, 60, 50)
    base[wall_b] = (50, 80, 170)
    left = np.clip(base + rng.normal(0, 18, (h, w, 3)), 0, 255).astype(np.uint8)
    right = rng.integers(0, 256, (h, w, 3)).astype(np.uint8)  # disoccluded: random colours
    xr = np.floor(x - d_q + 0.5).astype(np.intp)
    zbuf = np.full((h, w), -1.0)
    for yy, xx in zip(*np.nonzero(xr >= 0)):  # forward warp, nearer surface wins
        r = xr[yy, xx]
        if d_q[yy, xx] > zbuf[yy, r]:
            zbuf[yy, r] = d_q[yy, xx]
            right[yy, r] = left[yy, xx]
    holes = np.zeros((h, w), dtype=bool)
    holes[120:180, 60:150] = True   # inside wall A
    holes[110:200, 330:440] = True  # inside wall B
    p_holed = p.copy()
    p_holed[holes] = 0
    return dict(left=left, right=right, p=p_holed, depth=depth, holes=holes, wall_a=wall_a,
                wall_b=wall_b, sky=sky, cam=cam)


@pytest.fixture(scope="module")
def scene():
    return make_scene()


@pytest.fixture(scope="module")
def completed(scene):
    s = scene
    return {planes: complete_depth_stereoscopic(s["left"], s["right"], s["p"], s["cam"], rng=0,
                                                planes=planes)
            for planes in ("depth", "inverse_depth")}


def _rel(d, truth, m):
    return np.abs(d[m] - truth[m]) / truth[m]


def test_synthetic_holes_recover_planes(scene, completed):
    s = scene
    ref = completed["depth"]
    assert ref.info["invisible_segments"] > 0 and ref.info["visible_segments"] > 0
    assert not np.isnan(ref.depth_m).any()
    # the fronto-parallel wall has constant depth: planes in depth are exact
    assert _rel(ref.depth_m, s["depth"], s["holes"] & s["wall_a"]).max() < 1e-9
    # the slanted wall is linear in inverse depth only: depth planes bend slightly
    rel_b = _rel(ref.depth_m, s["depth"], s["holes"] & s["wall_b"])
    assert np.median(rel_b) < 0.01 and np.percentile(rel_b, 99) < 0.1
    inv = completed["inverse_depth"]
    assert inv.info["planes"] == "inverse_depth"
    assert np.percentile(_rel(inv.depth_m, s["depth"], s["holes"] & s["wall_b"]), 99) < 1e-6
    # better than the nearest-neighbour baseline on the slanted wall
    near = complete_depth_nearest(s["p"], s["cam"])
    rel_n = _rel(near.depth_m, s["depth"], s["holes"] & s["wall_b"])
    assert rel_b.mean() < 0.5 * rel_n.mean()


def test_synthetic_sky_stays_infinite(scene, completed):
    s = scene
    d = completed["depth"].depth_m
    inner_sky = s["sky"].copy()
    inner_sky[s["sky"].sum(axis=0).max() - 24:, :] = False  # away from skyline segments
    assert np.isinf(d[inner_sky]).all()
    walls = s["wall_a"] | s["wall_b"]
    assert np.isfinite(d[walls]).mean() > 0.98


def test_synthetic_counts_and_masks(scene, completed):
    s = scene
    r = completed["depth"]
    info = r.info
    assert info["K"] == int(r.labels.max()) + 1
    assert info["visible_segments"] + info["invisible_segments"] == info["K"]
    assert info["n_invalid"] == int(s["holes"].sum())
    assert r.unreliable[s["holes"]].all() and info["n_unreliable"] == int(r.unreliable.sum())
    assert info["n_nonpositive"] == 0 and not r.is_depth_invalid.any()
    assert set(info["timings_s"]) >= {"slic", "mask", "ransac", "assignment", "total"}


def test_seed_determinism_synthetic(scene):
    s = scene
    a = complete_depth_stereoscopic(s["left"], s["right"], s["p"], s["cam"], rng=7)
    b = complete_depth_stereoscopic(s["left"], s["right"], s["p"], s["cam"],
                                    rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.depth_m, b.depth_m)


def test_float_depth_input_matches_raw(scene, completed):
    s = scene
    depth = s["depth"].copy()
    depth[s["holes"]] = np.nan
    r = complete_depth_stereoscopic(s["left"], s["right"], depth, s["cam"], rng=0)
    assert r.info["n_invalid"] == completed["depth"].info["n_invalid"]
    assert r.info["K"] == completed["depth"].info["K"]
    assert _rel(r.depth_m, s["depth"], s["holes"] & s["wall_a"]).max() < 1e-9


def test_clamped_plane_and_refill_nonpositive():
    # two segments; known rows 1..28 lie on a steep plane whose extrapolation below is < 0
    h, w = 40, 40
    yy, xx = np.mgrid[1:h + 1, 1:w + 1].astype(np.float64)
    truth = 130.0 - 4.0 * yy  # 126 m at Y=1, 18 m at Y=28, -30 m at Y=40
    labels = np.zeros((h, w), dtype=np.int64)
    labels[:, 20:] = 1
    unrel = yy > 28
    raw = np.where(unrel, np.inf, truth)
    pl = fit_segment_planes(raw, unrel, labels, rng=0)
    assert pl.visible.all() and not pl.at_infinity.any()
    out = apply_segment_planes(raw, unrel, labels, pl.coef, pl.at_infinity)
    np.testing.assert_allclose(out[~unrel], truth[~unrel])
    # the reference clamps at 0: fog-free holes
    # (docs/reference_algorithms.md#quirks-kept-and-physical-options item 2)
    np.testing.assert_array_equal(out[truth <= 0], 0.0)
    inv = depth_invalid_segments(out, labels)
    assert inv.all()
    fixed, n = refill_nonpositive_segments(out, raw, labels, inv)
    assert n == int(unrel.sum())  # the plane-set pixels of both segments
    assert (fixed > 0).all()
    np.testing.assert_allclose(fixed[unrel], 18.0)  # the nearest known row, Y = 28
    np.testing.assert_array_equal(fixed[~unrel], out[~unrel])


def test_inverse_depth_plane_beyond_horizon_is_clamped_and_refilled():
    # a ground plane: disparity 0.5 * (Y - 10) px-ish, i.e. inverse depth linear in Y, <= 0 above Y=10
    h, w = 40, 40
    yy, xx = np.mgrid[1:h + 1, 1:w + 1].astype(np.float64)
    inv_depth = 0.01 * (yy - 10.0)
    labels = np.zeros((h, w), dtype=np.int64)
    unrel = yy <= 12  # the top rows are unknown; the plane extrapolates to <= 0 there
    raw = np.where(unrel, np.inf, 1.0 / np.where(unrel, 1.0, inv_depth))
    pl = fit_segment_planes(raw, unrel, labels, rng=0, planes="inverse_depth")
    np.testing.assert_allclose(pl.coef[0], [0.0, 0.01, -0.1], atol=1e-12)
    out, clamped = apply_segment_planes(raw, unrel, labels, pl.coef, pl.at_infinity,
                                        mode="inverse_depth", return_clamped=True)
    np.testing.assert_array_equal(clamped, yy <= 10)
    assert np.isinf(out[yy <= 10]).all()
    np.testing.assert_allclose(out[(yy > 10) & unrel], 1.0 / inv_depth[(yy > 10) & unrel])
    fixed, n = refill_nonpositive_segments(out, raw, labels, None, clamped)
    assert n == int(unrel.sum()) and np.isfinite(fixed).all()


@pytest.mark.parametrize("dl, expected", [(5.0, [0, 0, 0, 3]), (3.0, [0, 0, 3, 3])])
def test_greedy_assignment_propagates_through_invisible_segments(dl, expected):
    # K = 4 on 100x100: S = 50, (lambda/S)^2 = 0.04. Segment 1 (invisible) takes visible 0 (cost 4).
    # Segment 2: visible 3 costs dl^2 + 4, visible 0 costs 36, the matched segment 1 costs 16.
    lab = np.array([[50.0, 0, 0], [50.0, 0, 0], [50.0, 0, 0], [50.0 + dl, 0, 0]])
    cen = np.array([[0.0, 0.0], [10.0, 0.0], [30.0, 0.0], [40.0, 0.0]])
    vis = np.array([True, False, False, True])
    src = assign_invisible_planes(lab, cen, vis, (100, 100))
    np.testing.assert_array_equal(src, expected)


def test_ransac_recovers_plane_with_outliers():
    rng = np.random.default_rng(1)
    h, w = 30, 40
    yy, xx = np.mgrid[1:h + 1, 1:w + 1].astype(np.float64)
    truth = 0.3 * xx - 0.2 * yy + 40.0
    depth = truth.copy()
    out = rng.random((h, w)) < 0.35
    depth[out] += rng.uniform(5, 30, out.sum())
    labels = np.zeros((h, w), dtype=np.int64)
    pl = fit_segment_planes(depth, np.zeros((h, w), bool), labels, rng=0)
    assert pl.visible[0] and not pl.at_infinity[0]
    np.testing.assert_allclose(pl.coef[0], [0.3, -0.2, 40.0], atol=1e-9)


def test_segment_at_infinity_by_count():
    h, w = 20, 20
    depth = np.full((h, w), 30.0)
    depth[:11] = np.inf  # 220 infinite vs 180 finite reliable pixels
    pl = fit_segment_planes(depth, np.zeros((h, w), bool), np.zeros((h, w), np.int64), rng=0)
    assert pl.at_infinity[0] and pl.at_infinity_by_count == 1 and pl.ransac_iterations == 0


def test_invisible_segment_rule():
    h, w = 10, 10
    unrel = np.zeros((h, w), bool)
    unrel.ravel()[:41] = True  # 59 known < 0.6 * 100
    pl = fit_segment_planes(np.full((h, w), 5.0), unrel, np.zeros((h, w), np.int64), rng=0)
    assert not pl.visible[0] and np.isnan(pl.coef[0]).all()


def test_photo_consistency_rules():
    h, w = 1, 4
    left = np.full((h, w, 3), 100, np.uint8)
    right = np.full((h, w, 3), 100, np.uint8)
    right[0, 1] = (111, 100, 100)   # 11 levels off: consistent
    right[0, 2] = (113, 100, 100)   # 13 levels off: not
    d = np.array([[0.5, 0.0, 0.0, 0.0]])  # X=1: round(0.5) = 1 (half away from zero): inside
    inv = np.array([[False, False, False, True]])
    m = photo_consistency_mask(left, right, d, inv)
    assert m.tolist() == [[False, False, True, True]]
    d2 = np.array([[1.5, 0.0, 0.0, 0.0]])  # X=1: round(-0.5) = -1: outside the right image
    assert photo_consistency_mask(left, right, d2, inv)[0, 0]


def test_slic_segments_connected_and_large(scene):
    labels = slic_achanta(scene["left"])
    k = int(labels.max()) + 1
    sizes = np.bincount(labels.ravel())
    assert sizes.shape[0] == k and sizes.min() > (labels.size // 2048) >> 2
    # every label is one 4-connected region
    assert int(cc_label(labels + 1, connectivity=1, background=0).max()) == k
    step, sx, sy = slic_grid_seeds(1024, 2048, 2048)
    assert step == 32 and sx.shape == (2048,) and (sx[0], sy[0]) == (16, 16)


@pytest.mark.parametrize("call, match", [
    (lambda s: complete_depth_stereoscopic(s["left"][..., 0], s["right"], s["p"], s["cam"]), "left"),
    (lambda s: complete_depth_stereoscopic(s["left"], s["right"][:10], s["p"], s["cam"]), "right"),
    (lambda s: complete_depth_stereoscopic(s["left"], s["right"], s["p"][:10], s["cam"]), "depth"),
    (lambda s: complete_depth_stereoscopic(s["left"], s["right"], s["p"].astype(np.int32), s["cam"]),
     "depth"),
    (lambda s: complete_depth_stereoscopic(s["left"], s["right"], s["p"], s["cam"], preset="x"), "preset"),
    (lambda s: complete_depth_stereoscopic(s["left"], s["right"], s["p"], s["cam"], planes="x"), "planes"),
    (lambda s: complete_depth_stereoscopic(s["left"], s["right"], s["p"], s["cam"], rng="a"), "rng"),
    (lambda s: complete_depth_stereoscopic(
        s["left"], s["right"], s["p"], Intrinsics(fx=500.0, fy=500.0, cx=1.0, cy=1.0)), "baseline"),
    (lambda s: complete_depth_stereoscopic(s["left"], s["right"], -np.ones(s["p"].shape), s["cam"]),
     "depth"),
    (lambda s: slic_achanta(s["left"], n_segments=0), "n_segments"),
    (lambda s: photo_consistency_mask(s["left"], s["right"], np.zeros(s["p"].shape),
                                      np.zeros((3, 3), bool)), "invalid"),
    (lambda s: complete_depth_nearest(s["p"]), "intrinsics"),
])
def test_bad_input(scene, call, match):
    with pytest.raises(FogsimInputError, match=match) as exc:
        call(scene)
    assert "\n" not in str(exc.value)


# ------------------------------------------------------------------------------------------------
# golden: hamburg_000000_046078 against the Octave run of the reference

@pytest.fixture(scope="module")
def hamburg():
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_image_raw, read_rgb

    root = shared_path("cityscapes", FRAME)
    left = read_rgb(root / f"{FRAME}_leftImg8bit.png")
    right = read_rgb(root / f"{FRAME}_rightImg8bit.png")
    p = read_image_raw(root / f"{FRAME}_disparity.png")
    cam = read_camera_json(root / f"{FRAME}_camera.json")
    ref = np.load(root / "reference" / f"{FRAME}_depth_stereoscopic_float64.npz")["depth_map"]
    res = complete_depth_stereoscopic(left, right, p, cam, rng=0)
    return dict(left=left, right=right, p=p, cam=cam, ref=ref, res=res)


@pytest.mark.golden
def test_hamburg_exact_counts(hamburg):
    info = hamburg["res"].info
    assert info["n_unreliable"] == 492_010
    assert info["n_invalid"] == 360_456
    assert info["K"] == 2052
    assert (info["visible_segments"], info["invisible_segments"]) == (1608, 444)
    assert info["at_infinity_by_count"] == 76


@pytest.mark.golden
def test_hamburg_slic_labels(hamburg):
    labels = hamburg["res"].labels
    sizes = np.bincount(labels.ravel())
    assert sizes.shape[0] == 2052
    assert (int(sizes.min()), int(sizes.max())) == (266, 2452)


@pytest.mark.golden
def test_hamburg_statistical_acceptance(hamburg):
    """Acceptance thresholds at beta = 0.01 with the guided filter (never the maximum).

    docs/reference_algorithms.md#agreement-and-tolerances
    """
    from fogsim.image.pipeline import fog_image

    h = hamburg
    d, ref = h["res"].depth_m, h["ref"]
    t = fog_image(h["left"], d, beta=0.01, intrinsics=h["cam"], mode="reference").transmittance
    tr = fog_image(h["left"], ref, beta=0.01, intrinsics=h["cam"], mode="reference").transmittance
    dt = np.abs(t - tr)
    assert dt.mean() <= 0.01
    assert np.percentile(dt, 99) <= 0.2
    assert np.mean(np.isfinite(d) != np.isfinite(ref)) <= 0.01
    t8, r8 = np.floor(255 * t + 0.5), np.floor(255 * tr + 0.5)
    assert np.mean(np.abs(t8 - r8) > 1) <= 0.10
    same = (d == ref) | (np.isinf(d) & np.isinf(ref))
    assert 1 - same.mean() <= 0.30
    with np.errstate(invalid="ignore"):
        assert np.mean(np.abs(d - ref) / ref > 0.01) <= 0.20


@pytest.mark.golden
def test_hamburg_seed_determinism(hamburg):
    h = hamburg
    again = complete_depth_stereoscopic(h["left"], h["right"], h["p"], h["cam"], rng=0)
    np.testing.assert_array_equal(again.depth_m, h["res"].depth_m)


@pytest.mark.golden
def test_hamburg_nearest_variant(hamburg):
    h = hamburg
    r = complete_depth_nearest(h["p"], h["cam"])
    assert r.info["n_invalid"] == 360_456
    assert not np.isnan(r.depth_m).any()
    assert np.isinf(r.depth_m).sum() >= 483_108 - 360_456


@pytest.mark.golden
def test_hamburg_refill_nonpositive(hamburg):
    h = hamburg
    base = h["res"]
    if base.info["n_nonpositive"] == 0:
        pytest.skip("seed 0 leaves no plane clamped at 0 on this frame")
    with pytest.warns(UserWarning, match="refilled"):
        r = complete_depth_stereoscopic(h["left"], h["right"], h["p"], h["cam"], rng=0,
                                        refill_nonpositive=True)
    assert (r.depth_m > 0).all()
    assert r.info["n_refilled"] >= base.info["n_nonpositive"]
    kept = ~base.is_depth_invalid
    np.testing.assert_array_equal(r.depth_m[kept], base.depth_m[kept])


def test_no_visible_segment_falls_back_to_nearest(scene):
    # an unrelated right image: every pixel fails the colour check, so no segment is visible
    s = scene
    right = np.random.default_rng(5).integers(0, 256, s["left"].shape).astype(np.uint8)
    with pytest.warns(UserWarning, match="no visible segment"):
        r = complete_depth_stereoscopic(s["left"], right, s["p"], s["cam"], rng=0)
    assert r.info["fallback"] == "nearest" and r.info["visible_segments"] == 0
    np.testing.assert_array_equal(r.depth_m, complete_depth_nearest(s["p"], s["cam"]).depth_m)
