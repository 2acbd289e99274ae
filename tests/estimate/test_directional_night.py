"""fogsim.estimate.estimate_fog_directional at night (``lights=``): the lights' scattered light
in the fit, on fogsim's own NIGHT fog and the path-traced night views of the render cache."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from fogsim import Fog
from fogsim.camera.geometry import ray_directions
from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.estimate.directional import estimate_fog_directional
from fogsim.image import NIGHT, ImageGeometry, fog_image
from fogsim.image.lights import emitter_lights, lights_from_scene, write_lights_json
from fogsim.scene import default_intrinsics, generate_street_scene, render_camera

W, H = 128, 64


@pytest.fixture(scope="module")
def night_street():
    scene = generate_street_scene(0)
    k = default_intrinsics(W, H)
    cam = render_camera(scene, k, lighting="night")
    return cam, k, lights_from_scene(scene)


def _night_foggy(cam, k, lights, mor_m):
    geo = ImageGeometry.from_distance(cam.distance_m, intrinsics=k)
    return fog_image(cam.rgb_srgb, geo, Fog.from_mor(mor_m), NIGHT, lights=lights, airlight=0.05).foggy


def _fit(cam, k, foggy, **kw):
    return estimate_fog_directional(foggy, cam.distance_m, cam.rgb_srgb, ray_directions((H, W), k),
                                    pixel_angle_rad=1.0 / k.fx, wide_angle=False, **kw)


def test_recovers_fogsims_own_night_fog_and_needs_the_lights(night_street):
    # NIGHT images (8-bit, lamps' airlight, heads and halo): the fit with the scene's lights
    # recovers beta; without them the lamps' glow is read as fog (or its absence)
    cam, k, lights = night_street
    with_l, without = [], []
    for mor in (40.0, 50.0, 100.0, 300.0):  # at 45-50 m a grid's node next to the truth costs more
        foggy = _night_foggy(cam, k, lights, mor)  # than a wrong minimum: each bracket is searched
        beta = math.log(20.0) / mor
        e = _fit(cam, k, foggy, lights=lights, intrinsics=k, white_nits=10.0)
        assert e.n_lights == len(lights) and e.n_heads > 0 and e.light_gain == 1.0
        with_l.append(e.beta_per_m / beta - 1.0)
        without.append(_fit(cam, k, foggy).beta_per_m / beta - 1.0)
    assert max(abs(v) for v in with_l) < 0.03, with_l
    assert max(abs(v) for v in without) > 0.25, without
    assert e.to_dict()["n_lights"] == len(lights)


def test_fitted_light_gain_recovers_intensities_off_by_a_factor(night_street):
    cam, k, lights = night_street
    foggy = _night_foggy(cam, k, lights, 80.0)
    beta = math.log(20.0) / 80.0
    half = [dataclasses.replace(li, intensity_cd=tuple(0.5 * c for c in li.intensity_cd)) for li in lights]
    fit = _fit(cam, k, foggy, lights=half, intrinsics=k, white_nits=10.0, light_gain="fit")
    assert fit.beta_per_m == pytest.approx(beta, rel=0.03)
    # the heads carry what the clear image shows of them, not the lights' intensities: the gain
    # lands between 1 and 2
    assert 1.2 < fit.light_gain < 2.2, fit.light_gain
    known = _fit(cam, k, foggy, lights=half, intrinsics=k, white_nits=10.0)
    assert abs(known.beta_per_m / beta - 1.0) > abs(fit.beta_per_m / beta - 1.0)


def test_night_options_are_checked(night_street):
    cam, k, lights = night_street
    foggy = cam.rgb_srgb
    with pytest.raises(FogsimInputError, match="intrinsics"):
        _fit(cam, k, foggy, lights=lights)
    with pytest.raises(FogsimInputError, match="light_gain"):
        _fit(cam, k, foggy, lights=lights, intrinsics=k, light_gain="free")
    with pytest.raises(FogsimInputError, match="white_nits"):
        _fit(cam, k, foggy, lights=lights, intrinsics=k, white_nits=0.0)
    with pytest.raises(FogsimInputError, match="head_margin_px"):
        _fit(cam, k, foggy, lights=lights, intrinsics=k, head_margin_px=-1)
    with pytest.raises(FogsimInputError, match="head_threshold"):
        _fit(cam, k, foggy, lights=lights, intrinsics=k, head_threshold=-1.0)


def test_night_cli_end_to_end(night_street, tmp_path, capsys):
    from fogsim.io.images import write_image

    cam, k, lights = night_street
    write_image(tmp_path / "f.png", _night_foggy(cam, k, lights, 60.0))
    write_image(tmp_path / "c.png", cam.rgb_srgb)
    np.save(tmp_path / "d.npy", cam.distance_m)
    write_lights_json(tmp_path / "lights.json", lights)
    (tmp_path / "cam.json").write_text(json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
    base = ["estimate", str(tmp_path / "f.png"), "--depth", str(tmp_path / "d.npy"), "--depth-kind",
            "distance", "--clear", str(tmp_path / "c.png"), "--camera", str(tmp_path / "cam.json"),
            "--method", "directional", "--no-wide-angle", "--no-fade"]
    assert main([*base, "--lights", str(tmp_path / "lights.json"), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["mor_m"] == pytest.approx(60.0, rel=0.03) and rec["n_lights"] == len(lights)
    # the night options belong to --method directional and to --lights
    for bad in (["--white-nits", "10"], ["--light-gain", "fit"]):
        assert main([*base, *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--lights" in err[0], err
    assert main(["estimate", str(tmp_path / "f.png"), "--depth", str(tmp_path / "d.npy"), "--depth-kind",
                 "distance", "--lights", str(tmp_path / "lights.json")]) == 2
    assert "--method directional" in capsys.readouterr().err


def test_emitter_lights_are_the_emitters_without_a_light():
    scene = generate_street_scene(0)
    em = emitter_lights(scene)
    assert em and all(li.luminous_intensity_cd == 0.0 for li in em)
    known = [np.asarray(li.position_m) for li in lights_from_scene(scene)]
    assert all(min(np.linalg.norm(np.asarray(e.position_m) - q) for q in known) >= 0.6 for e in em)


def test_path_traced_night_views_with_the_lights():
    """The night views of the Koschmieder study's render cache (street lamps and headlights,
    HG 0.87, 4096 spp): with the scene's lights most views are within 25 % (measured: 48 x 24
    median |error| 18.8 %, 12 of 18; 96 x 48 11.7 %, 17 of 18); without them the fit reads the
    lamps' glow as fog (65 % and 32 %; docs/estimate.md#night). The block-bootstrap interval with
    the model's error (fitted by day) holds the truth in 16 of 18 and 18 of 18."""
    from fogsim.estimate.validation import RENDER_CACHE, directional_recovery, render_cache_cases

    cases = list(render_cache_cases(RENDER_CACHE, "night"))
    if not cases:
        pytest.skip(f"no night renders in {RENDER_CACHE} (scripts/koschmieder_study.py --lighting night "
                    f"--size 48x24 --spp 4096 --cache {RENDER_CACHE})")
    by_size: dict[str, list] = {}
    for c in cases:
        by_size.setdefault(c["name"].rsplit("/", 1)[1], []).append(c)
    for size, cs in by_size.items():
        rows = directional_recovery(cs)
        lit = np.array([r["error"] for r in rows])
        dark = np.array([r["error"] for r in directional_recovery(cs, use_lights=False, ci="none")])
        assert sum(r["covered"] for r in rows) >= 15, (size, [r["covered"] for r in rows])
        wide = int(size.split("x")[0]) >= 96
        assert np.median(np.abs(lit)) < (0.16 if wide else 0.25), (size, lit)
        assert (np.abs(lit) < 0.25).mean() >= (0.85 if wide else 0.6), (size, lit)
        assert np.median(np.abs(dark)) > 2 * np.median(np.abs(lit)), (size, lit, dark)


def test_night_folder_with_a_lights_folder(night_street, tmp_path, capsys):
    # a folder of night frames, each with its lights JSON; a frame whose lights file is missing
    # is a failed row, not a fatal error; [] is a frame without lights
    from fogsim.estimate.batch import estimate_folder
    from fogsim.io.images import write_image

    cam, k, lights = night_street
    for sub in ("foggy", "clear", "depth", "lights"):
        (tmp_path / sub).mkdir()
    for name, mor in (("a_mor_50", 50.0), ("b_mor_150", 150.0), ("c_mor_80", 80.0)):
        write_image(tmp_path / "foggy" / f"{name}.png", _night_foggy(cam, k, lights, mor))
        write_image(tmp_path / "clear" / f"{name}.png", cam.rgb_srgb)
        np.save(tmp_path / "depth" / f"{name}.npy", cam.distance_m)
    write_lights_json(tmp_path / "lights" / "a_mor_50.json", lights)
    write_lights_json(tmp_path / "lights" / "b_mor_150.json", lights)
    (tmp_path / "cam.json").write_text(json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
    kw = dict(clear_dir=tmp_path / "clear", camera=tmp_path / "cam.json", depth_kind="distance",
              truth="filenames", method="directional", progress=False, fade=False, wide_angle=False)
    rows = estimate_folder(tmp_path / "foggy", tmp_path / "depth", lights_dir=tmp_path / "lights", **kw)
    by = {r["file"]: r for r in rows}
    assert abs(by["a_mor_50.png"]["mor_error"]) < 0.05 and abs(by["b_mor_150.png"]["mor_error"]) < 0.05
    assert "no lights file" in by["c_mor_80.png"]["error"] and by["c_mor_80.png"]["mor_m"] == ""
    (tmp_path / "lights" / "c_mor_80.json").write_text("[]")  # no lights: the day fit
    rows = estimate_folder(tmp_path / "foggy", tmp_path / "depth", lights_dir=tmp_path / "lights", **kw)
    assert {r["file"]: r["error"] for r in rows}["c_mor_80.png"] == ""
    # the CLI
    rep = tmp_path / "r.csv"
    assert main(["estimate", "--folder", str(tmp_path / "foggy"), "--depth-dir", str(tmp_path / "depth"),
                 "--clear-dir", str(tmp_path / "clear"), "--camera", str(tmp_path / "cam.json"),
                 "--depth-kind", "distance", "--method", "directional", "--no-wide-angle",
                 "--lights-dir", str(tmp_path / "lights"), "--truth", "filenames", "--no-progress",
                 "--no-fade", "-o", str(rep)]) == 0
    assert "3 images, 3 estimated" in capsys.readouterr().out
    with pytest.raises(FogsimInputError, match="lights-dir"):
        estimate_folder(tmp_path / "foggy", tmp_path / "depth", lights_dir=tmp_path / "lights",
                        clear_dir=tmp_path / "clear", depth_kind="distance", progress=False)
