"""What the path tracer is given for each fog volume: the height grid's top and resolution, the
Angstrom exponent of voxel fog, a fog box standing on the ground, and the ground's extent."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.physics.fog import Fog
from fogsim.physics.heterogeneous import ExponentialHeightFog
from fogsim.render.media import DEFAULT_TOP_M, height_exponential_fog


def test_a_stated_top_is_kept_and_an_open_one_reaches_eight_scale_heights():
    """--fog-top 1000 m was cut to 200 m (its record said 1000); an open top stopped at 200 m
    whatever the scale height (H = 400 m: 57 % of the vertical optical depth dropped)."""
    hf = ExponentialHeightFog(Fog.from_mor(600.0), scale_height_m=400.0, top_m=1000.0)
    assert height_exponential_fog(hf).bounds_max_m[2] == 1000.0
    open_top = ExponentialHeightFog(Fog.from_mor(600.0), scale_height_m=400.0)
    assert height_exponential_fog(open_top).bounds_max_m[2] == pytest.approx(3200.0)
    low = ExponentialHeightFog(Fog.from_mor(600.0), scale_height_m=10.0)
    assert height_exponential_fog(low).bounds_max_m[2] == DEFAULT_TOP_M
    assert height_exponential_fog(hf, top_m=300.0).bounds_max_m[2] == 300.0  # an explicit cap


@pytest.mark.parametrize("h_m", [2.0, 5.0, 40.0])
def test_the_height_grid_resolves_its_scale_height(h_m):
    """64 voxels over 200 m (3.1 m each) made H = 2 m fog 10-16 % too transparent: the grid's
    optical depth along a slanted ray is now within 0.5 % of the exponential's."""
    hf = ExponentialHeightFog(Fog.from_mor(100.0), scale_height_m=h_m)
    g = height_exponential_fog(hf)
    nz = g.density.shape[0]
    assert (g.bounds_max_m[2] - g.bounds_min_m[2]) / nz <= min(h_m / 8, 2.0) + 1e-9
    o = np.array([[0.0, 0.0, 1.5]])
    d = np.array([[math.cos(0.05), 0.0, -math.sin(0.05)]])  # down to the ground at 30 m
    dist = np.array([1.5 / math.sin(0.05) - 1e-6])
    grid = float(g.optical_depth_along(o, d, dist)[0])
    exact = float(hf.optical_depth_along(o, d, dist)[0])
    assert grid == pytest.approx(exact, rel=5e-3)


class _T:
    def __init__(self, seen):
        self.seen = seen

    def translate(self, v):
        self.seen["translate"] = v
        return self

    def scale(self, v):
        self.seen["scale"] = v
        return self


def _mi(seen):
    class _Mi:
        @staticmethod
        def ScalarTransform4f():
            return _T(seen)

        @staticmethod
        def VolumeGrid(a):
            seen["grid"] = np.array(a)
            return "grid"

    return _Mi


@pytest.mark.parametrize("build", ["height", "banks"])
def test_voxel_fog_exports_its_angstrom_exponent(build):
    """Height fog and banks exported one grey extinction: an Angstrom exponent of 1.3 was in the
    record but not in the render (16 % and 33 % off in R and B)."""
    from fogsim.render.media import make_fog_medium

    fog = Fog.from_mor(80.0, angstrom_exponent=1.3)
    g = make_fog_medium(build, fog, rng=np.random.default_rng(0))
    seen: dict = {}
    d = g.to_mitsuba(_mi(seen))
    grid = seen["grid"]
    assert grid.shape == (*g.density.shape, 3)
    rel = np.asarray(fog.sigma_t_rgb()) / fog.sigma_t_per_m
    np.testing.assert_allclose(grid, g.density[..., None] * rel, rtol=1e-6)
    assert d["scale"] == fog.sigma_t_per_m
    grey: dict = {}
    make_fog_medium(build, Fog.from_mor(80.0), rng=np.random.default_rng(0)).to_mitsuba(_mi(grey))
    assert grey["grid"].shape[-1] == 1


def test_a_field_on_the_ground_is_exported_with_a_layer_below_it():
    """A fog box whose bottom face lay on the ground plane let camera rays pass the null face and
    miss the coplanar road: road pixels showed the sky (3879 cd/m^2 for 337 clear)."""
    from fogsim.physics.field import ground_fog

    f = ground_fog(Fog.from_mor(300.0), scale_height_m=40.0)
    assert f.bounds_min_m[2] == 0.0
    p = f.padded_below()
    assert p.bounds_min_m[2] < 0.0 and p.bounds_max_m == f.bounds_max_m
    assert p.density.shape[0] == f.density.shape[0] + 1
    pts = np.array([[5.0, 0.0, z] for z in (0.05, 0.5, 3.0, 20.0)])
    np.testing.assert_allclose(p.sigma_t_at(pts), f.sigma_t_at(pts), rtol=1e-6)


def test_the_ground_is_as_wide_in_fog_as_in_clear_air():
    """The ground ended at the fog volume's box (+-600 m for a field): ground the labels and
    depth marked at 0.7-2 km rendered as sky in the foggy view of a pair."""
    pytest.importorskip("mitsuba")
    from fogsim.render import export_scene, mitsuba_variant
    from fogsim.scene import default_intrinsics, generate_street_scene

    mi = mitsuba_variant()
    street = generate_street_scene(0)
    k = default_intrinsics(32, 16)
    clear = export_scene(street, k, width=32, height=16, spp=1, mi=mi)
    from fogsim.render.media import make_fog_medium

    banks = make_fog_medium("banks", Fog.from_mor(300.0), rng=np.random.default_rng(0))
    assert banks.bounds_max_m[0] < 1500  # a box narrower than the clear ground
    foggy = export_scene(street, k, width=32, height=16, spp=1, mi=mi, medium=banks)

    def ground_x(ex):
        xs = []
        for key, v in ex.scene_dict.items():
            if key.startswith("s") and v.get("type") == "rectangle":
                m = np.asarray(v["to_world"].matrix)
                xs.append(abs(float(m[0, 0])) + abs(float(m[0, 3])))
        return max(xs)

    assert ground_x(foggy) == pytest.approx(ground_x(clear))
    assert foggy.scene_dict["fog_volume"]["to_world"] is not None


def test_clear_air_with_an_angstrom_exponent_exports_a_clean_grid():
    from fogsim.physics.field import FogField

    f = FogField(Fog(0.0, angstrom_exponent=1.3), np.ones((2, 2, 2), np.float32), (0, 0, -1), (1, 1, 1))
    seen: dict = {}
    d = f.to_mitsuba(_mi(seen))
    assert np.isfinite(seen["grid"]).all() and d["scale"] == 0.0
