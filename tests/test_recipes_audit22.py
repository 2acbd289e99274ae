"""Recipe names (fogsim.recipes.NamedRecipe.with_): chained changes all stay in the name, which
is what manifests record (FogResult.parameters()["config"], fog_points info["config"])."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from fogsim.image.pipeline import FOGGY_CITYSCAPES, NIGHT, PHYSICAL, fog_image
from fogsim.lidar import LIDAR_PHYSICAL, fog_points
from fogsim.physics import Fog


def test_chained_changes_stay_in_the_name():
    cfg = PHYSICAL.with_(refine="guided").with_(airlight=1.0)
    assert cfg.refine == "guided" and cfg.airlight == 1.0
    assert cfg.name == "physical+airlight=1.0,refine=guided"
    # the same recipe, whatever the order of the changes
    assert PHYSICAL.with_(airlight=1.0).with_(refine="guided").name == cfg.name
    assert PHYSICAL.with_(airlight=1.0, refine="guided").name == cfg.name
    # a later change of one field replaces its tag
    assert cfg.with_(refine="dbf").name == "physical+airlight=1.0,refine=dbf"


def test_fog_image_records_every_change_of_its_config():
    """config=PHYSICAL.with_(guided_radius=5), refine="guided" recorded 'physical+refine=guided'
    though guided_radius=5 applied."""
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    res = fog_image(img, distance_m=np.full((24, 32), 50.0), fog=Fog.from_mor(100.0),
                    config=PHYSICAL.with_(guided_radius=5), refine="guided")
    assert res.parameters()["config"] == "physical+guided_radius=5,refine=guided"


def test_fog_points_records_every_change_of_its_config():
    rng = np.random.default_rng(1)
    xyz = rng.uniform(-30, 30, (200, 3))
    xyz[:, 2] = rng.uniform(-2, 2, 200)
    pts = np.c_[xyz, rng.uniform(0.05, 1.0, 200)]
    res = fog_points(pts, Fog.from_mor(40.0), "hdl64", LIDAR_PHYSICAL.with_(lost="keep"),
                     return_mode="last", intensity_scale="unit", rng=0)
    assert res.info["config"] == "lidar_physical+lost=keep,return_mode=last"


def test_other_tags_and_awkward_values_survive():
    from fogsim.recipes import _name_tags

    night = PHYSICAL.with_(refine="guided")
    night = night.with_(night=NIGHT.night, name=night.name + "+night")  # as fog_image does
    assert night.with_(guided_radius=5).name == "physical+guided_radius=5,refine=guided+night"
    # a float written with an exponent keeps its '+'
    big = PHYSICAL.with_(airlight=1e20)
    assert big.name == "physical+airlight=1e+20"
    assert big.with_(refine="guided").name == "physical+airlight=1e+20,refine=guided"
    assert _name_tags("physical+a=1e+20,b=x+night") == ("physical", {"a": "1e+20", "b": "x"},
                                                         ["night"])


def test_array_values_and_unchanged_fields_are_left_out():
    cfg = PHYSICAL.with_(airlight=1.0, refine="guided")
    # an array replaces the scalar: its stale tag goes
    assert cfg.with_(airlight=(0.9, 0.9, 1.0)).name == "physical+refine=guided"
    # a change to the current value changes nothing
    assert PHYSICAL.with_(refine=PHYSICAL.refine).name == "physical"
    assert cfg.with_(refine="guided").name == cfg.name
    # an explicit name is taken as given
    assert cfg.with_(refine="dbf", name="mine").name == "mine"


def test_the_image_command_config_names():
    """fogsim image sets the estimated airlight (an array) with name=config.name: the name is
    still the base and the refinement."""
    from fogsim.cli.image_cmd import fog_config_from_args

    airlight = np.array([0.8, 0.8, 0.9])
    for mode, refine, name in (("physical", "guided", "physical+refine=guided"),
                               ("physical", None, "physical"),
                               ("reference", "dbf", "foggy_cityscapes+refine=dbf"),
                               ("reference", None, FOGGY_CITYSCAPES.name)):
        args = argparse.Namespace(mode=mode, refine=refine, night=False, lights=None)
        cfg, _ = fog_config_from_args(args, airlight)
        assert cfg.name == name
        np.testing.assert_array_equal(cfg.airlight, airlight)


@pytest.mark.parametrize("name", ["physical", "physical+refine=guided", "my_recipe+night",
                                  "my_recipe+2x"])
def test_names_without_changes_parse_back(name):
    from fogsim.recipes import _name_tags

    base, tags, bare = _name_tags(name)
    rebuilt = "+".join([base] + ([",".join(f"{k}={v}" for k, v in sorted(tags.items()))]
                                 if tags else []) + bare)
    assert rebuilt == name
