"""The one image plan: named configs, media of any kind, and every entry point giving the same pixels."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fogsim.camera.geometry import ray_directions, up_component, z_depth_to_distance
from fogsim.camera.intrinsics import Intrinsics
from fogsim.cli.main import main as fogsim_main
from fogsim.errors import FogsimInputError
from fogsim.image.compose import compose_fog
from fogsim.image.guided_filter import guided_filter
from fogsim.image.pipeline import (CONFIGS, FOGGY_CITYSCAPES, FOGGY_SYNSCAPES, PHYSICAL, FogConfig,
                                   ImageGeometry, fog_image, get_config)
from fogsim.io.images import read_rgb, write_image
from fogsim.physics import ExponentialHeightFog, Fog
from fogsim.physics.transmittance import transmittance

H, W = 24, 40
K = Intrinsics(fx=30.0, fy=31.0, cx=19.5, cy=11.0, pixel_origin=0)


def _scene(seed: int = 0):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    z = rng.uniform(2.0, 400.0, (H, W))
    z[:3] = np.inf  # sky
    return img, z


def test_named_configs():
    assert set(CONFIGS) == {"physical", "foggy_cityscapes", "foggy_cityscapes_dbf", "foggy_synscapes",
                            "night"}
    assert get_config(None) is PHYSICAL and get_config("foggy_synscapes") is FOGGY_SYNSCAPES
    assert (FOGGY_CITYSCAPES.mode, FOGGY_CITYSCAPES.distance_convention, FOGGY_CITYSCAPES.refine) == \
        ("reference", "reference", "guided")
    assert PHYSICAL.with_(refine="guided").name == "physical+refine=guided"
    with pytest.raises(FogsimInputError, match="config="):
        get_config("foggy")
    with pytest.raises(FogsimInputError, match="refine="):
        FogConfig(refine="median")


@pytest.mark.parametrize("config", ["physical", "foggy_cityscapes", "foggy_synscapes"])
def test_each_config_is_its_recipe(config):
    img, z = _scene()
    cfg = get_config(config)
    fog = Fog.from_beta(0.01)
    res = fog_image(img, ImageGeometry.from_depth(z, K), fog, cfg)
    d = z_depth_to_distance(z, K, cfg.distance_convention)
    t = transmittance(d, 0.01)
    if cfg.refine == "guided":
        t = guided_filter(t, img, radius=20, eps=1e-3)
    np.testing.assert_array_equal(res.transmittance, t)
    np.testing.assert_array_equal(res.foggy, compose_fog(img, t, res.airlight.value, mode=cfg.mode))
    assert res.parameters()["config"] == config


def test_keyword_shorthands_are_the_same_plan():
    img, z = _scene(1)
    new = fog_image(img, ImageGeometry.from_depth(z, K), Fog.from_mor(120.0), FOGGY_CITYSCAPES)
    old = fog_image(img, z, intrinsics=K, mor_m=120.0, mode="reference")
    np.testing.assert_array_equal(new.foggy, old.foggy)
    as_dict = fog_image(img, ImageGeometry.from_depth(z, K), {"type": "Fog", "mor_m": 120.0},
                        FOGGY_CITYSCAPES)
    np.testing.assert_array_equal(new.foggy, as_dict.foggy)
    with pytest.warns(FutureWarning, match='mode="linear"') as caught:
        lin = fog_image(img, z, intrinsics=K, mor_m=120.0, mode="linear")
    assert sum(issubclass(w.category, FutureWarning) for w in caught) == 1  # once per call
    np.testing.assert_array_equal(lin.foggy, fog_image(img, ImageGeometry.from_depth(z, K),
                                                       Fog.from_mor(120.0)).foggy)
    with pytest.raises(FogsimInputError, match="not both"):
        fog_image(img, ImageGeometry.from_depth(z, K), Fog.from_mor(120.0), depth_m=z)
    with pytest.raises(FogsimInputError, match="fog once"):
        fog_image(img, ImageGeometry.from_depth(z, K), Fog.from_mor(120.0), mor_m=100.0)


def test_height_fog_is_the_closed_form_along_each_pixel_ray():
    img, z = _scene(2)
    ground = Fog.from_mor(60.0, angstrom_exponent=0.8)
    hf = ExponentialHeightFog(ground, scale_height_m=6.0)
    geo = ImageGeometry.from_depth(z, K, camera_height_m=2.0, camera_pitch_rad=0.1)
    res = fog_image(img, geo, hf, PHYSICAL.with_(airlight=0.9))
    d = z_depth_to_distance(z, K, "physical")
    up = up_component(ray_directions((H, W), K), 0.1)
    # independent: sigma(h0) (1 - exp(-d u/H)) / (u/H) above the ground, plus sigma_g times the
    # length below it (the profile is the ground's there), scaled per channel by the Angstrom law
    s0 = ground.sigma_t_per_m * math.exp(-2.0 / 6.0)
    k = up / 6.0
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        s_ground = np.where(up < 0, -2.0 / up, np.inf)  # where the ray crosses z = 0
        above = np.minimum(d, s_ground)
        tau = np.where(np.abs(k) < 1e-12, s0 * above, s0 * -np.expm1(-above * k) / k)
        tau = np.where(np.isinf(above), np.where(k > 0, s0 / np.where(k > 0, k, 1), np.inf), tau)
        tau = tau + np.where(d > s_ground, ground.sigma_t_per_m * (d - s_ground), 0.0)
    assert (d > s_ground).any()  # some rays reach below the ground
    ratio = ground.sigma_t_rgb() / ground.sigma_t_per_m
    np.testing.assert_allclose(res.transmittance, np.exp(-tau[..., None] * ratio), rtol=1e-9, atol=1e-300)
    assert res.transmittance[0].min() > 0  # the sky shines through a shallow ground fog
    assert res.parameters()["medium"]["type"] == "ExponentialHeightFog"


def test_a_grid_medium_goes_through_the_same_plan():
    from fogsim.render.media import height_exponential_fog

    img, z = _scene(3)
    z = np.minimum(z, 150.0)  # finite: the voxel box is +-300 m
    hf = ExponentialHeightFog(Fog.from_mor(80.0), scale_height_m=10.0)
    grid = height_exponential_fog(hf, extent_m=300.0, top_m=200.0, nz=512)
    geo = ImageGeometry.from_depth(z, K)
    a = fog_image(img, geo, hf, PHYSICAL.with_(airlight=0.8))
    b = fog_image(img, geo, grid, PHYSICAL.with_(airlight=0.8))
    up = slice(0, 11)  # rows above the horizon (below it the synthetic depth is under the ground)
    np.testing.assert_allclose(a.transmittance[up], b.transmittance[up], atol=2e-3)


def test_camera_and_lidar_of_one_sample_share_one_fog():
    from fogsim.augment import UniformMOR
    from fogsim.integrations.lidar_augmentor import LidarFogAugmentor

    fog = UniformMOR(50.0, 200.0).sample_fog(np.random.default_rng(5))
    img, z = _scene(4)
    cam = fog_image(img, ImageGeometry.from_depth(z, K), fog)
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-30, 30, (500, 3)), rng.uniform(0, 1, 500)]
    sample = {"points": pts, "fog": cam.medium.stated()}
    out = LidarFogAugmentor(UniformMOR(300.0, 600.0), seed=1)(sample)
    assert out["fog_params"]["mor_m"] == pytest.approx(fog.mor_m, rel=1e-12)
    assert out["fog"] == fog.stated()


def test_cli_speaks_one_vocabulary(tmp_path, capsys):
    img, z = _scene(5)
    write_image(tmp_path / "c.png", img)
    np.save(tmp_path / "z.npy", z)
    base = ["image", str(tmp_path / "c.png"), "--depth", str(tmp_path / "z.npy"),
            "--intrinsics", "30,31,19.5,11"]
    assert fogsim_main(base + ["--mor", "150", "--contrast", "0.02", "-o", str(tmp_path / "v_{mor}.png")]) == 0
    assert (tmp_path / "v_150.png").is_file()  # the visibility as stated, not 114.9
    assert fogsim_main(base + ["--mor", "80", "--height-fog", "5", "--fog-top", "30",
                               "-o", str(tmp_path / "h.png")]) == 0
    want = fog_image(img, ImageGeometry.from_depth(z, Intrinsics(30, 31, 19.5, 11, pixel_origin=0)),
                     ExponentialHeightFog(Fog.from_mor(80.0), 5.0, top_m=30.0))
    np.testing.assert_array_equal(read_rgb(tmp_path / "h.png"), want.foggy)
    capsys.readouterr()
    assert fogsim_main(base + ["--mor", "80", "--mode", "linear", "-o", str(tmp_path / "l.png")]) == 0
    assert "warning: --mode linear is deprecated" in capsys.readouterr().err
    assert fogsim_main(base + ["--mor", "80", "--mode", "physical", "-o", str(tmp_path / "p.png")]) == 0
    np.testing.assert_array_equal(read_rgb(tmp_path / "l.png"), read_rgb(tmp_path / "p.png"))


def test_folders_name_media_as_stated(tmp_path):
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    img, z = _scene(6)
    write_image(imgs / "a.png", img)
    deps.mkdir()
    np.save(deps / "a.npy", z)
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"fx": 30.0, "fy": 31.0, "cx": 19.5, "cy": 11.0}))
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(tmp_path / "o"), "--beta", "0.01",
                      "0.02", "--camera", str(cam), "--no-progress"])
    assert rc == 0
    assert (tmp_path / "o" / "beta_0.01" / "a.png").is_file()
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(tmp_path / "h"), "--mor", "80",
                      "--height-fog", "10", "--camera", str(cam), "--no-progress"])
    assert rc == 0 and (tmp_path / "h" / "mor_80_height10" / "a.png").is_file()
