"""Regression tests of the estimation audit 23 (findings 1-10): each failed before its fix."""

from __future__ import annotations

import csv
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from tests.estimate.conftest import street
from tests.checks import run_cli as run


def _physical(seed, w, mor):
    from fogsim import Fog
    from fogsim.image import PHYSICAL, ImageGeometry, fog_image

    v = street(seed, w, w // 2)
    return fog_image(v.rgb_srgb, ImageGeometry.from_distance(v.distance_m), Fog.from_mor(mor),
                     PHYSICAL).foggy, v


# 1: the dark-channel profile and a far tail of wrong depth ----------------------------------

def _profile_scene(beta=0.01, tail=True, sky=0.95, seed=0):
    """sRGB Koschmieder image 64 x 128, distances 8-330 m, airlight 0.95, a sky band that shows
    ``sky``; ``tail``: a 16 x 8 patch whose depth says 470 m but which shows a surface at 10 m (a
    stereo disparity of 1-2 px matched wrongly)."""
    rng = np.random.default_rng(seed)
    d = np.tile(np.geomspace(8.0, 330.0, 128), (64, 1))
    J = rng.uniform(0.045, 0.7, (64, 128, 3))
    if tail:
        d[20:36, -8:] = 470.0
    t = np.exp(-beta * np.where(d > 400, 10.0, d))[..., None]
    img = J * t + 0.95 * (1 - t)
    d[:8] = np.inf
    img[:8] = sky
    return img, d


def test_far_tail_of_wrong_depth_does_not_drag_the_airlight():
    """Finding 1: 128 pixels (1.6 %) at a wrong far distance took the airlight from the sky's 0.95
    to 0.40 and beta to +204 % (the real Cityscapes frame from its raw disparity: MOR 81 m for
    300 m); the tail is left out and the estimate is that of the image without it."""
    from fogsim.estimate import estimate_fog

    kw = dict(space="srgb", ci="none", edge_margin_px=0, far_margin_px=0)
    ref = estimate_fog(*_profile_scene(tail=False), **kw)
    e = estimate_fog(*_profile_scene(tail=True), **kw)
    assert abs(e.beta_per_m / 0.01 - 1) < 0.10, e.beta_per_m
    assert abs(e.beta_per_m / ref.beta_per_m - 1) < 0.02
    assert abs(e.airlight_rgb[0] - 0.95) < 0.02
    assert e.bins["n_far_dropped"] == 128 and e.n_pixels == ref.n_pixels - 128
    assert e.distance_range_m[1] < 400


def test_the_far_tail_rule_keeps_a_consistent_profile():
    from fogsim.estimate.density import _far_tail

    q = np.array([0.2, 0.4, 0.6, 0.8, 0.9, 0.93])
    n = np.full(6, 100)
    assert _far_tail(q, q + 0.01, n) == 6             # on the profile: kept
    low = q.copy()
    low[-1] = 0.3
    few = np.array([100, 100, 100, 100, 100, 5])
    assert _far_tail(low, q, few) == 5                # far below it and below a nearer bin
    assert _far_tail(low, q, n) == 6                  # a sixth of the pixels: not a tail
    assert _far_tail(low, low + 0.1, few) == 6        # on the profile fitted through it


def test_fitted_airlight_far_from_the_sky_is_flagged():
    """Finding 1: an airlight fitted many prior standard deviations from the sky's is flagged
    (``airlight_off_prior``); a sky that shows the airlight is not."""
    from fogsim.estimate import estimate_fog

    kw = dict(space="srgb", ci="none", edge_margin_px=0, far_margin_px=0)
    ok = estimate_fog(*_profile_scene(tail=False), **kw)
    assert ok.airlight_source == "sky" and "airlight_off_prior" not in ok.flags
    off = estimate_fog(*_profile_scene(tail=False, sky=0.6), **kw)   # a dark sky: not the airlight
    assert off.airlight_source == "sky" and "airlight_off_prior" in off.flags


def test_airlight_prior_stays_quadratic_in_the_profile_fit():
    """Finding 1: the prior a ~ 1 +- sd was under the soft_l1 loss (its cost only linear in |a - 1|):
    one bin 0.6 below the profile took ``a`` to 0.40 and beta to +218 %; a quadratic prior holds
    it at 0.63 (+77 %; the far-tail rule above removes the rest)."""
    from fogsim.estimate.density import _fit_profile, _mean_t

    dq = np.tile(np.geomspace(10.0, 400.0, 12)[:, None], (1, 9))
    q = 1.0 - _mean_t(0.01, dq) * 0.95
    clean, _ = _fit_profile(q, np.full(12, 0.01), dq, prior_sd=0.05, dark_end=0.05)
    assert abs(clean[1] - 1.0) < 1e-3 and abs(np.exp(clean[0]) / 0.01 - 1) < 1e-3
    q[-1] -= 0.6
    x, _ = _fit_profile(q, np.full(12, 0.01), dq, prior_sd=0.05, dark_end=0.05)
    assert x[1] > 0.55 and np.exp(x[0]) / 0.01 - 1 < 1.0, x


# 2: FADE density keeps rising into dense fog --------------------------------------------------

@pytest.mark.parametrize("seed", [1002, 1003])
def test_fade_density_rises_from_mor_300_to_20_m(seed):
    """Finding 2: at the models' 512 x 256 the density fell again in dense fog (street 1003,
    physical: 1.687, 1.681, 1.635, 1.564 at 70, 50, 30, 20 m); the refitted models rise."""
    from fogsim import Fog
    from fogsim.estimate import fade_density
    from fogsim.image import FOGGY_CITYSCAPES, PHYSICAL, ImageGeometry, fog_image

    v = street(seed, 512, 256)
    geo = ImageGeometry.from_distance(v.distance_m)
    for cfg in (PHYSICAL, FOGGY_CITYSCAPES):
        dens = [fade_density(fog_image(v.rgb_srgb, geo, Fog.from_mor(m), cfg).foggy)
                for m in (300, 200, 100, 70, 50, 30, 20)]
        assert all(b > a for a, b in zip(dens, dens[1:])), (cfg.name, np.round(dens, 3))


# 3: the ranking page never overwrites its inputs ----------------------------------------------

def _md5(p):
    return hashlib.md5(Path(p).read_bytes()).hexdigest()


def test_ranking_rebuild_keeps_its_own_images(tmp_path):
    """Finding 3: a rebuild whose new image (listed first) shares a name with an image already in
    out/images overwrote it: the original was lost and one picture had two ids."""
    from fogsim.estimate.ranking import read_trials, write_ranking_page
    from fogsim.io.images import write_image

    rng = np.random.default_rng(0)
    (tmp_path / "a").mkdir()
    (tmp_path / "new").mkdir()
    for name in ("x.png", "y.png"):
        write_image(tmp_path / "a" / name, rng.integers(0, 256, (8, 8, 3), dtype=np.uint8))
    write_image(tmp_path / "new" / "x.png", rng.integers(0, 256, (8, 8, 3), dtype=np.uint8))
    page = tmp_path / "page"
    write_ranking_page([tmp_path / "a" / "x.png", tmp_path / "a" / "y.png"], page, n_pairs=1)
    old = {_md5(p) for p in (page / "images").glob("*.png")}
    new = _md5(tmp_path / "new" / "x.png")
    write_ranking_page([tmp_path / "new" / "x.png"] + sorted((page / "images").glob("*.png")),
                       page, n_pairs=3)
    imgs = read_trials(page)["images"]
    content = [_md5(page / im["src"]) for im in imgs]
    assert sorted(content) == sorted(old | {new})          # three pictures, each once
    by_id = dict(zip([im["id"] for im in imgs], content))
    assert by_id["x.png"] in old and by_id["y.png"] in old  # the page's own keep their ids


# 4: a failed FADE density is a flag, not a failed row -----------------------------------------

def test_fade_failure_flags_the_row_and_keeps_the_fit(tmp_path, capsys):
    """Finding 4: a row whose FADE density failed (a 6 px wide image) was counted failed but kept
    its estimate and mor_error; one image exited 2 though its fit had succeeded."""
    from fogsim.estimate import estimate_folder
    from fogsim.io.images import write_image, write_npy

    foggy, v = _physical(1, 256, 100)
    (tmp_path / "img").mkdir()
    (tmp_path / "depth").mkdir()
    write_image(tmp_path / "img" / "strip_mor_100.png", foggy[:, 100:106])
    write_npy(tmp_path / "depth" / "strip_mor_100.npy", v.distance_m[:, 100:106])
    write_image(tmp_path / "img" / "tiny_mor_100.png", foggy[:3, :3])
    write_npy(tmp_path / "depth" / "tiny_mor_100.npy", v.distance_m[:3, :3])
    rows = {r["file"]: r for r in estimate_folder(tmp_path / "img", tmp_path / "depth",
                                                  depth_kind="distance", truth="filenames",
                                                  progress=False, ci="none")}
    strip, tiny = rows["strip_mor_100.png"], rows["tiny_mor_100.png"]
    assert strip["error"] == "" and strip["mor_m"] != "" and strip["mor_error"] != ""
    assert strip["fade_density"] == "" and "fade_failed" in strip["flags"].split(";")
    assert tiny["error"] and tiny["mor_m"] == "" and tiny["mor_error"] == ""   # the fit failed
    rc, out, err = run(["estimate", tmp_path / "img" / "strip_mor_100.png", "--depth",
                        tmp_path / "depth" / "strip_mor_100.npy", "--depth-kind", "distance",
                        "--ci", "none", "--json"], capsys)
    assert rc == 0, err
    rec = json.loads(out)
    assert rec["mor_m"] > 0 and "fade_failed" in rec["flags"] and "fade_density" not in rec
    assert "--no-fade" in err


# 5: open intervals at both ends of the beta search --------------------------------------------

def test_interval_at_the_upper_bound_is_open():
    """Finding 5: a noise image (no fog model explains it) gave the zero-width 'MOR 0.406 m (95 %
    0.406-0.406 m)'; at the upper bound the beta interval runs to inf, the MOR's from 0."""
    from fogsim.estimate import estimate_fog

    v = street(1, 128, 64)
    noise = np.random.default_rng(0).integers(0, 256, (64, 128, 3), dtype=np.uint8)
    e = estimate_fog(noise, v.distance_m, clear=v.rgb_srgb, n_boot=20)
    assert "beta_at_bound" in e.flags
    assert e.beta_ci95[1] == np.inf and e.beta_ci95[0] <= e.beta_per_m
    assert e.mor_ci95[0] == 0.0 and e.mor_ci95[1] >= e.mor_m


def test_directional_interval_at_the_lower_bound_is_open():
    """Finding 5: a fog-free image gave 'MOR 2.996e+04 m (95 % 2.233e+04-4.02e+04 m)' with
    --method directional, ruling out the true infinite MOR."""
    from fogsim.camera.geometry import ray_directions
    from fogsim.estimate import estimate_fog_directional

    v = street(1, 128, 64)
    dirs = ray_directions(v.rgb_linear.shape[:2], v.intrinsics)
    e = estimate_fog_directional(v.rgb_linear, v.distance_m, v.rgb_linear, dirs,
                                 pixel_angle_rad=1 / v.intrinsics.fx, n_boot=20)
    assert e.at_bound and e.beta_ci95[0] == 0.0 and e.beta_ci95[1] >= e.beta_per_m
    assert e.mor_ci95[1] == np.inf and e.mor_ci95[0] <= e.mor_m


# 6: one median ---------------------------------------------------------------------------------

def test_cli_folder_median_is_the_median(tmp_path, capsys):
    """Finding 6: the CLI printed the upper middle value of an even number of errors
    (sorted(errs)[n // 2]) where the plot's title and numpy give their mean."""
    from fogsim.io.images import write_image, write_npy

    (tmp_path / "img").mkdir()
    (tmp_path / "depth").mkdir()
    for seed, mor in ((1, 60), (2, 150)):
        foggy, v = _physical(seed, 128, mor)
        write_image(tmp_path / "img" / f"s{seed}_mor_{mor}.png", foggy)
        write_npy(tmp_path / "depth" / f"s{seed}_mor_{mor}.npy", v.distance_m)
    rc, out, err = run(["estimate", "--folder", tmp_path / "img", "--depth-dir", tmp_path / "depth",
                        "--depth-kind", "distance", "--truth", "filenames", "--ci", "none",
                        "--no-fade", "--no-progress", "-o", tmp_path / "r.csv"], capsys)
    assert rc == 0, err
    errs = sorted(abs(float(r["mor_error"])) for r in csv.DictReader(open(tmp_path / "r.csv")))
    assert len(errs) == 2 and abs(errs[1] - errs[0]) > 0.002
    assert f"median |MOR error| {100 * (errs[0] + errs[1]) / 2:.1f} %" in out
    from fogsim.estimate.batch import median_abs_mor_error

    assert median_abs_mor_error([{"mor_error": e} for e in errs]) == pytest.approx(np.median(errs))


# 7: file names that are not UTF-8 --------------------------------------------------------------

def test_folder_report_keeps_a_non_utf8_name(tmp_path, capsys):
    """Finding 7: a folder run with a non-UTF-8 image name wrote no CSV ('internal error:
    UnicodeEncodeError ... surrogates not allowed'); the cell holds the name's own bytes."""
    from fogsim.io.images import write_image, write_npy

    foggy, v = _physical(1, 128, 100)
    (tmp_path / "img").mkdir()
    (tmp_path / "depth").mkdir()
    name = os.fsdecode(b"fog\xff")
    write_image(tmp_path / "img" / f"{name}.png", foggy)
    write_npy(tmp_path / "depth" / f"{name}.npy", v.distance_m)
    for report in ("r.csv", "r.json"):
        rc, out, err = run(["estimate", "--folder", tmp_path / "img", "--depth-dir",
                            tmp_path / "depth", "--depth-kind", "distance", "--ci", "none",
                            "--no-progress", "-o", tmp_path / report], capsys)
        assert rc == 0, err
    assert b"\nfog\xff.png," in (tmp_path / "r.csv").read_bytes()
    assert os.fsencode(json.loads((tmp_path / "r.json").read_text())[0]["file"]) == b"fog\xff.png"
    rc, out, err = run(["estimate", tmp_path / "img" / f"{name}.png", "--depth",
                        tmp_path / "depth" / f"{name}.npy", "--depth-kind", "distance", "--ci",
                        "none", "-o", tmp_path / "one.csv"], capsys)
    assert rc == 0, err
    assert b"fog\xff.png," in (tmp_path / "one.csv").read_bytes()


def test_ranking_page_takes_a_non_utf8_name(tmp_path):
    """Finding 7: write_ranking_page raised UnicodeEncodeError on a non-UTF-8 file name."""
    from fogsim.estimate.ranking import read_trials, write_ranking_page
    from fogsim.io.images import write_image

    img = np.zeros((8, 8, 3), np.uint8)
    bad = tmp_path / os.fsdecode(b"fog\xff.png")
    write_image(bad, img)
    write_image(tmp_path / "b.png", img + 50)
    write_ranking_page([bad, tmp_path / "b.png"], tmp_path / "page", n_pairs=2)
    ims = {im["id"]: im["src"] for im in read_trials(tmp_path / "page")["images"]}
    assert ims[os.fsdecode(b"fog\xff.png")] == "images/fog%FF.png"
    assert (tmp_path / "page" / "images" / os.fsdecode(b"fog\xff.png")).is_file()


# 8: "<!--" in a name ---------------------------------------------------------------------------

def test_ranking_page_with_comment_opener_in_a_name(tmp_path):
    """Finding 8: an image named 'a<!--b.png' made the embedded trial list invalid JSON
    ('<\\!--'); read_trials refused it and the browser showed 0/0 trials."""
    from fogsim.estimate.ranking import read_trials, write_ranking_page
    from fogsim.io.images import write_image

    img = np.zeros((8, 8, 3), np.uint8)
    for n in ("a<!--b.png", "c<script>.png"):
        write_image(tmp_path / n, img)
    page = write_ranking_page([tmp_path / "a<!--b.png", tmp_path / "c<script>.png"],
                              tmp_path / "page", n_pairs=2)
    text = page.read_text(encoding="utf-8")
    blob = text.split('id="fogsim-trials">')[1].split("</script>")[0]
    assert "<" not in blob
    assert sorted(im["id"] for im in read_trials(page)["images"]) == ["a<!--b.png", "c<script>.png"]


# 9: a +inf pixel is left out as a NaN one ------------------------------------------------------

def test_inf_pixel_is_left_out_like_nan():
    """Finding 9: one +inf pixel of a float linear image (no sky, no clear image) made the
    estimator's airlight NaN and the fit refuse ('airlight [nan, nan, nan]')."""
    from fogsim.estimate import estimate_fog

    v = street(1, 128, 64)
    d = np.where(np.isfinite(v.distance_m), v.distance_m, np.nan)
    t = np.exp(-0.03 * np.nan_to_num(d, nan=1e9))[..., None]
    img = v.rgb_linear * t + 0.8 * (1 - t)
    got = []
    for bad in (np.nan, np.inf):
        x = img.copy()
        x[5, 5] = bad
        e = estimate_fog(x, d, ci="none")
        assert e.airlight_source == "estimator" and np.isfinite(e.airlight_rgb).all()
        got.append(e.beta_per_m)
    assert got[0] == pytest.approx(got[1], rel=1e-9) and abs(got[1] / 0.03 - 1) < 0.1


# 10: linear EXR with --method directional -------------------------------------------------------

def _write_exr(path, a):
    OpenEXR = pytest.importorskip("OpenEXR")
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {"RGB": np.ascontiguousarray(a, np.float32)}) as f:
        f.write(str(path))


def test_directional_reads_linear_exr(tmp_path, capsys):
    """Finding 10: the docs recommend EXR for --method directional, but an EXR pair was refused
    ('cannot decode image') and a folder of EXR was 'no image (png, jpg, tif)'."""
    v = street(1, 128, 64)
    t = np.exp(-np.log(20) / 100 * np.where(np.isfinite(v.distance_m), v.distance_m, 1e9))[..., None]
    for sub in ("foggy", "clear", "depth"):
        (tmp_path / sub).mkdir()
    _write_exr(tmp_path / "foggy" / "a.exr", v.rgb_linear * t + 0.8 * (1 - t))
    _write_exr(tmp_path / "clear" / "a.exr", v.rgb_linear)
    np.save(tmp_path / "depth" / "a.npy", v.distance_m)
    k = v.intrinsics
    (tmp_path / "cam.json").write_text(json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
    common = ["--depth-kind", "distance", "--camera", tmp_path / "cam.json", "--method",
              "directional", "--no-wide-angle", "--ci", "none"]
    rc, out, err = run(["estimate", tmp_path / "foggy" / "a.exr", "--clear", tmp_path / "clear" / "a.exr",
                        "--depth", tmp_path / "depth" / "a.npy", "--json", *common], capsys)
    assert rc == 0, err
    assert abs(json.loads(out)["mor_m"] / 100 - 1) < 0.05
    rc, out, err = run(["estimate", "--folder", tmp_path / "foggy", "--depth-dir", tmp_path / "depth",
                        "--clear-dir", tmp_path / "clear", "--no-progress", "-o", tmp_path / "r.csv",
                        *common], capsys)
    assert rc == 0, err
    row = next(csv.DictReader(open(tmp_path / "r.csv")))
    assert row["file"] == "a.exr" and row["error"] == "" and abs(float(row["mor_m"]) / 100 - 1) < 0.05


def test_folder_finds_a_depth_file_whose_suffix_is_upper_case(tmp_path):
    """`fogsim estimate --folder` matched depth suffixes case-sensitively (F.NPY was not found for
    F.png), unlike `fogsim folders`; the name itself still has to match exactly."""
    from fogsim.estimate import estimate_folder
    from fogsim.io.images import write_image

    foggy, v = _physical(1, 128, 100)
    (tmp_path / "img").mkdir()
    (tmp_path / "depth").mkdir()
    write_image(tmp_path / "img" / "a_mor_100.png", foggy)
    with open(tmp_path / "depth" / "a_mor_100.NPY", "wb") as f:  # np.save would add .npy
        np.save(f, v.distance_m)
    write_image(tmp_path / "img" / "b_mor_100.png", foggy)
    np.save(tmp_path / "depth" / "B_mor_100.npy", v.distance_m)  # another name: not b's depth
    rows = {r["file"]: r for r in estimate_folder(tmp_path / "img", tmp_path / "depth",
                                                  depth_kind="distance", truth="filenames",
                                                  progress=False, ci="none", fade=False)}
    assert rows["a_mor_100.png"]["error"] == "" and rows["a_mor_100.png"]["mor_m"] != ""
    assert abs(float(rows["a_mor_100.png"]["mor_error"])) < 0.1
    assert rows["b_mor_100.png"]["error"] != ""


def test_folder_reads_a_distance_exr_by_its_channel_as_the_single_image_does(tmp_path, capsys):
    """Review: `estimate --folder` read an EXR `distance` channel (what fogsim render writes) as
    z-depth when given a camera (MOR 127 for 100), while the single-image command read it right."""
    import json as _json

    from fogsim.estimate import estimate_folder
    from fogsim.io.depth import write_exr_depth
    from fogsim.io.images import write_image

    foggy, v = _physical(1, 128, 100)
    (tmp_path / "img").mkdir()
    (tmp_path / "depth").mkdir()
    write_image(tmp_path / "img" / "a_mor_100.png", foggy)
    write_exr_depth(tmp_path / "depth" / "a_mor_100.exr", v.distance_m.astype(np.float32), channel="distance")
    cam = tmp_path / "cam.json"
    k = v.intrinsics
    cam.write_text(_json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "pixel_origin": k.pixel_origin}))
    row = estimate_folder(tmp_path / "img", tmp_path / "depth", camera=cam, truth="filenames",
                          progress=False, ci="none", fade=False)[0]
    rc, out, err = run(["estimate", tmp_path / "img" / "a_mor_100.png", "--depth", tmp_path / "depth" / "a_mor_100.exr",
                        "--camera", cam, "--ci", "none", "--no-fade", "--json"], capsys)
    assert rc == 0, err
    single = _json.loads(out)["mor_m"]
    assert abs(float(row["mor_m"]) / single - 1) < 1e-6
    assert abs(float(row["mor_error"])) < 0.1
