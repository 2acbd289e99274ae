"""Audit 24, night image model: the glow and the heads' halo never count one light's multiply
scattered light twice (the Poisson bound of two or more scatterings holds, NightConfig()'s
defaults are NIGHT's), every NightConfig field that changes the image is in the record (API
and CLI, the --lights file named), the fast light airlight keeps its documented bound at a
spot's cone edge and for a light outside the image, and `fogsim compose --help` describes
compose's own modes."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest

from fogsim import Fog
from fogsim.camera import Intrinsics
from fogsim.image import NIGHT, ImageGeometry, LightSource, NightConfig, fog_image
from fogsim.image.light_detection import detect_lights
from fogsim.image.night import (
    halo_irradiance,
    light_airlight_image,
    light_heads,
    lights_scattered_image,
    pixel_solid_angles,
)
from tests.checks import run_cli


def _one_lamp(n=401, f=50.0, dist=40.0):
    """One 3x3 px lamp head at the centre of an n x n image of +-76 deg (f = 50 px), sky behind."""
    c = (n - 1) / 2.0
    k = Intrinsics(fx=f, fy=f, cx=c, cy=c)
    img = np.zeros((n, n, 3), np.uint8)
    m = n // 2
    img[m - 1:m + 2, m - 1:m + 2] = 250
    d = np.full((n, n), np.inf)
    d[m - 1:m + 2, m - 1:m + 2] = dist
    return k, img, d


def _energy(k, d, lights, heads, beta, **kw):
    """The multiply-scattered energy in the image (green, image units x sr) of the glow / halo."""
    base = lights_scattered_image(d.shape, k, d, lights, beta, heads=heads, g=0.87, halo_g=0.87,
                                  white_nits=10.0, head_sources=False, halo=False, glow=False)
    img = lights_scattered_image(d.shape, k, d, lights, beta, heads=heads, g=0.87, halo_g=0.87,
                                 white_nits=10.0, head_sources=False, **kw)
    return float(((img - base)[..., 1] * pixel_solid_angles(d.shape, k)).sum())


def test_glow_and_halo_keep_the_poisson_bound_of_multiple_scattering():
    """A detected lamp (its head is the light) at T = 2: the glow and the halo both spread its
    light scattered two or more times; together they gave 0.708 of the head's irradiance
    against the bound 1 - e^-T - T e^-T = 0.594. With the glow on, the halo keeps only what
    the head shows beyond the light (nothing here): the sum is the glow's."""
    k, img, d = _one_lamp()
    lights = detect_lights(img, k, distance_m=d, white_nits=10.0)
    assert len(lights) == 1
    heads = light_heads(img, d, k, lights)
    e = float(heads.irradiance[0, 1])
    beta = 2.0 / 40.0
    T = beta * 40.0
    bound = 1.0 - math.exp(-T) - T * math.exp(-T)
    glow = _energy(k, d, lights, heads, beta, halo=False, glow=True) / e
    halo = _energy(k, d, lights, heads, beta, halo=True, glow=False) / e
    both = _energy(k, d, lights, heads, beta, halo=True, glow=True) / e
    assert 0.3 < glow < bound and 0.25 < halo < bound  # each alone: unchanged, below the bound
    assert both <= bound, (both, bound)
    assert both == pytest.approx(glow, rel=0.01)
    np.testing.assert_allclose(halo_irradiance(heads, lights, d, k, beta, nits_per_unit=10.0)[0], 0.0,
                               atol=1e-3 * e)


def test_a_head_the_glow_does_not_hold_keeps_its_halo():
    """A street lamp's downward spot sends nothing toward the camera: no glow; its head (what the
    camera sees of the lamp) keeps the whole halo with the glow on, and the sum stays below the
    bound of the head's light."""
    k, img, d = _one_lamp()
    lamp = LightSource((0.0, 0.0, 40.0), 5000.0, kind="spot", direction=(0, 1, 0),
                       cone_half_angle_rad=1.0, falloff_rad=0.25)
    heads = light_heads(img, d, k, [lamp])
    e = float(heads.irradiance[0, 1])
    assert e > 0
    beta = 0.05
    np.testing.assert_array_equal(halo_irradiance(heads, [lamp], d, k, beta, nits_per_unit=10.0),
                                  heads.irradiance)
    halo = _energy(k, d, [lamp], heads, beta, halo=True, glow=False)
    both = _energy(k, d, [lamp], heads, beta, halo=True, glow=True)
    assert both == pytest.approx(halo, rel=1e-6) and both / e <= 1 - 3 * math.exp(-2.0)


def test_night_config_defaults_are_the_night_model():
    """NightConfig() had glow and blur on (the terms that lowered the scores, and the glow on top
    of the halo): its defaults are NIGHT's."""
    assert NightConfig() == NIGHT.night
    assert not NightConfig().glow and not NightConfig().blur
    assert NightConfig().light_heads and NightConfig().multiple_scattering


def _night_inputs():
    h, w = 64, 96
    img = np.full((h, w, 3), 15, np.uint8)
    img[20:23, 40:43] = 255
    k = Intrinsics(fx=60.0, fy=60.0, cx=47.5, cy=31.5)
    z = np.full((h, w), 40.0)
    z[:10] = np.inf
    return img, k, z


def test_parameters_record_every_night_field():
    """white_nits, glow, blur and phase change the image; the four records were identical (the
    config was named "night" and parameters() left the NightConfig out)."""
    img, k, z = _night_inputs()
    lights = [LightSource((0, -3, 25), 5000)]
    variants = (NIGHT.night, dataclasses.replace(NIGHT.night, white_nits=100.0),
                dataclasses.replace(NIGHT.night, glow=True, blur=True),
                dataclasses.replace(NIGHT.night, phase="isotropic"))
    recs, names = [], []
    for nc in variants:
        cfg = NIGHT.with_(night=nc)
        r = fog_image(img, ImageGeometry.from_depth(z, k), Fog.from_mor(60.0), cfg, lights=lights)
        p = r.parameters()
        assert p["night"] == dataclasses.asdict(nc)
        json.dumps(p)  # a plain record
        recs.append(json.dumps(p, sort_keys=True))
        names.append(p["config"])
    assert len(set(recs)) == 4
    assert names == ["night", "night+night.white_nits=100.0", "night+night.blur=True,night.glow=True",
                     "night+night.phase=isotropic"]
    day = fog_image(img, ImageGeometry.from_depth(z, k), Fog.from_mor(60.0)).parameters()
    assert day["night"] is None


def test_nested_recipe_names_parse_back():
    from fogsim.recipes import _name_tags

    cfg = NIGHT.with_(night=dataclasses.replace(NIGHT.night, glow=True)).with_(refine="guided")
    assert cfg.name == "night+night.glow=True,refine=guided"
    assert _name_tags(cfg.name) == ("night", {"night.glow": "True", "refine": "guided"}, [])
    assert _name_tags("physical+a=1e+20,b=x+night") == ("physical", {"a": "1e+20", "b": "x"}, ["night"])


def test_cli_night_records_differ_and_name_the_lights_file(tmp_path, capsys):
    img, k, z = _night_inputs()
    cv2.imwrite(str(tmp_path / "n.png"), img)
    np.save(tmp_path / "z.npy", z)
    (tmp_path / "l1.json").write_text(json.dumps([{"position_m": [0, -3, 25], "intensity_cd": 5000}]))
    common = ["image", tmp_path / "n.png", "--depth", tmp_path / "z.npy", "--intrinsics", "60,60,47.5,31.5",
              "--mor", "60", "--night", "-o", tmp_path / "o.png", "--json"]
    recs = {}
    for extra in ([], ["--glow"], ["--blur"], ["--white-nits", "100"], ["--lights", tmp_path / "l1.json"]):
        rc, out, _ = run_cli(common + extra, capsys)
        assert rc == 0
        rec = json.loads(out.strip().splitlines()[-1])
        rec.pop("seconds")
        recs[" ".join(map(str, extra))] = rec
    assert len({json.dumps(r, sort_keys=True) for r in recs.values()}) == 5
    assert recs["--glow"]["night"]["glow"] is True and recs["--glow"]["config"] == "night+night.glow=True"
    assert recs["--blur"]["night"]["blur"] is True
    assert recs["--white-nits 100"]["night"]["white_nits"] == 100.0
    assert recs[""]["config"] == "night" and "lights_file" not in recs[""]
    assert recs[f"--lights {tmp_path / 'l1.json'}"]["lights_file"] == str(tmp_path / "l1.json")


def test_compose_mode_help_describes_compose(capsys):
    """compose has no geometry: its --mode help spoke of the exact geometry, the 1-based grid and
    fx for both axes."""
    rc, out, _ = run_cli(["compose", "--help"], capsys)
    assert rc == 0
    text = " ".join(out.split())
    assert "physical: compose in linear light; reference: on sRGB code values (default)" in text
    assert "1-based" not in text and "geometry" not in text
    rc, out, _ = run_cli(["image", "--help"], capsys)
    assert "1-based grid" in " ".join(out.split())  # fogsim image keeps the geometry's description


def _wide_spot_scene():
    h, w = 96, 160
    k = Intrinsics(fx=110.0, fy=110.0, cx=79.5, cy=47.5)
    d = np.full((h, w), np.inf)
    d[55:] = np.clip(1.4 / ((np.arange(55, h)[:, None] - 47.5) / 110.0) + 0 * np.arange(w), 0, 400)
    d[30:60, 100:130] = 25.0
    return k, d


@pytest.mark.parametrize("g", [0.0, 0.87])
def test_fast_light_airlight_holds_at_a_wide_spots_cone_edge(g):
    """A 60 deg street-lamp spot 5 m above the camera's height, seen in a wide image (one coarse
    cell 8 deg): the bicubic table leaked its light across the cone's silhouette, 7 % (HG) and
    69 % (isotropic) where the exact airlight is >= 1e-3 of the image's maximum (24 8-bit
    codes). The cells the edge crosses are now evaluated per pixel for that spot."""
    k, d = _wide_spot_scene()
    lamp = [LightSource((2, -5, 15), 8000, kind="spot", direction=(0, 1, 0),
                        cone_half_angle_rad=math.radians(60), falloff_rad=math.radians(15))]
    fast = light_airlight_image(d.shape, k, d, lamp, 0.06, g=g)
    exact = light_airlight_image(d.shape, k, d, lamp, 0.06, g=g, method="exact")
    m = exact[..., 1] >= 1e-3 * exact[..., 1].max()
    rel = np.abs(fast - exact)[..., 1][m] / exact[..., 1][m]
    assert rel.max() < 0.05, rel.max()
    from fogsim.image.compose import to_uint8
    from fogsim.physics.color import linear_to_srgb

    codes = np.abs(to_uint8(linear_to_srgb(fast[..., 1] / 10)).astype(int)
                   - to_uint8(linear_to_srgb(exact[..., 1] / 10)))
    assert codes.max() <= 1


@pytest.mark.parametrize("g", [0.0, 0.87])
def test_fast_light_airlight_near_a_light_outside_the_image(g):
    """Two lamps 60-80 deg off the axis of a +-36 deg image: the per-pixel near field (within five
    coarse-grid angles of a light) reaches into the image, but lights more than 69 deg off the
    axis got no near-field box, so the table's blend weight dropped up to 12 % of their light."""
    k, d = _wide_spot_scene()
    lamps = [LightSource((30, -3, 10), 8000), LightSource((-25, -5, 5), 8000)]
    fast = light_airlight_image(d.shape, k, d, lamps, 0.01, g=g)
    exact = light_airlight_image(d.shape, k, d, lamps, 0.01, g=g, method="exact")
    rel = np.abs(fast - exact)[..., 1] / exact[..., 1]
    assert rel.max() < 0.02, rel.max()


def test_fast_light_airlight_on_a_night_street():
    """The procedural night street (18 lights: 60 deg street lamps, headlights, taillights) at
    256 x 128: up to 86 % (HG) where the exact airlight is >= 1e-3 of the maximum, at the lamps'
    cone silhouettes and where a lamp's cone meets the facade behind it (within the ray-length
    nodes the log-D cubic reads)."""
    from fogsim.camera.geometry import z_depth_to_distance
    from fogsim.image.lights import lights_from_scene
    from fogsim.scene import generate_street_scene, render_camera

    sc = generate_street_scene(0, length_m=200.0)
    v = render_camera(sc, width=256, height=128, lighting="night", shadows=False, ambient_occlusion=False)
    lights = lights_from_scene(sc)
    d = z_depth_to_distance(v.z_depth_m, v.intrinsics)
    fog = Fog.from_mor(60.0)
    fast = light_airlight_image(d.shape, v.intrinsics, d, lights, fog.sigma_t_per_m, g=fog.hg_g)
    exact = light_airlight_image(d.shape, v.intrinsics, d, lights, fog.sigma_t_per_m, g=fog.hg_g, method="exact")
    m = exact[..., 1] >= 1e-3 * exact[..., 1].max()
    rel = np.abs(fast - exact)[..., 1][m] / exact[..., 1][m]
    assert rel.max() < 0.03 and np.quantile(rel, 0.99) < 0.015, (rel.max(), np.quantile(rel, 0.99))
