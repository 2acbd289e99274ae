"""White-furnace tests of the path-traced truth (Mitsuba 3 ``volpath`` through fogsim's exporter).

A furnace: a uniform sky of radiance 1 all around (below the horizon too), a white Lambertian
ground (albedo 1), no sun, and a fog of single-scattering albedo 1. Nothing absorbs light, so the
radiance is exactly 1 in every direction at every point, whatever the optical thickness, the phase
function or the density distribution. A renderer that truncates paths (``max_depth=16``) loses the
light of long scattering chains and renders the furnace too dark in dense fog (0.84 at optical
thickness 6, 0.34 at 12); the default unbounded paths must stay at 1. So must Russian roulette:
Mitsuba's ends 5 % of the paths at every event in white fog, and from the 2nd event (the old
``rr_depth=2``) it left the furnace at 0.55 at thickness 48 and 0.01 in the renderer's default
fog volume at MOR 10 m; the default ``rr_depth="auto"`` starts it after the fog's light has left.

The tests go through :func:`fogsim.render.render_view`, the call that ``fogsim render`` makes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("mitsuba")

from fogsim.physics.field import FogField  # noqa: E402
from fogsim.physics.fog import Fog  # noqa: E402
from fogsim.render import HomogeneousFog, height_exponential_fog, render_view  # noqa: E402
from fogsim.render.mitsuba_scene import DEFAULT_MAX_DEPTH  # noqa: E402
from fogsim.scene import CameraPose, Ground, Sky, StreetScene, Sun, default_intrinsics  # noqa: E402

W, H = 16, 8
SPP = 64


def furnace_scene() -> StreetScene:
    """Uniform white sky (1, 1, 1), white ground, a sun that gives no light."""
    return StreetScene(ground=Ground(strips=(), default_albedo=(1.0, 1.0, 1.0)),
                       sun=Sun((0.3, 0.2, 0.9), (0.0, 0.0, 0.0)),
                       sky=Sky(cie_type=5, zenith_luminance_cd_m2=1.0, tint_zenith_rgb=(1, 1, 1),
                               tint_horizon_rgb=(1, 1, 1)),
                       camera=CameraPose(position_m=(0.0, 0.0, 5.0), yaw_rad=0.0, pitch_rad=0.0))


def fog_of_thickness(tau: float, top_m: float = 10.0) -> Fog:
    """Albedo-1 fog whose layer of ``top_m`` is ``tau`` thick vertically (camera at mid height:
    ``tau / 2`` up and down, ``tau`` sideways to the box's sides at ``extent_m = top_m``)."""
    return Fog.from_beta(tau / top_m, albedo=1.0, hg_g=0.87)


def mean_radiance(medium, spp: int = SPP, **kw) -> tuple[float, float]:
    """Mean radiance over the image and its standard error (pixels are independent estimates)."""
    scene = furnace_scene()
    r = render_view(scene, default_intrinsics(W, H), width=W, height=H, medium=medium, spp=spp,
                    seed=1, **kw)
    x = r.radiance_linear.astype(np.float64)
    assert np.isfinite(x).all()
    return float(x.mean()), float(x.mean(axis=2).std() / math.sqrt(W * H))


def assert_furnace(medium, spp: int = SPP, **kw) -> None:
    """Mean radiance 1 within 4 standard errors (and 1 %: the sky map is float32)."""
    m, se = mean_radiance(medium, spp=spp, **kw)
    assert abs(m - 1.0) <= 4 * se + 0.01, f"furnace {m:.4f} +- {se:.4f}, expected 1"


def test_default_is_unbounded_paths():
    assert DEFAULT_MAX_DEPTH == -1


def test_clear_furnace_is_one():
    # no medium: ground albedo 1 under a uniform sky of 1 is exactly 1 (sky pixels and ground pixels)
    assert_furnace(None)


@pytest.mark.parametrize("tau", [1.0, 6.0, 12.0, 24.0, 48.0])
def test_homogeneous_furnace_is_one_at_any_thickness(tau):
    assert_furnace(HomogeneousFog(fog_of_thickness(tau), top_m=10.0, extent_m=10.0))


def default_volume_furnace(mor_m: float, **kw) -> tuple[float, float]:
    """The furnace in the renderer's default fog volume (200 m layer, +-3 km) around a camera
    1.5 m up, as ``fogsim render`` places it; 8 x 4 px, 32 spp."""
    scene = dataclasses.replace(furnace_scene(), camera=CameraPose(position_m=(0.0, -1.75, 1.5)))
    r = render_view(scene, default_intrinsics(8, 4), width=8, height=4, spp=32, seed=2,
                    medium=HomogeneousFog(Fog.from_mor(mor_m), center_xy_m=(0.0, -1.75)), **kw)
    x = r.radiance_linear.astype(np.float64)
    assert np.isfinite(x).all()
    return float(x.mean()), float(x.mean(axis=2).std() / math.sqrt(32))


@pytest.mark.parametrize("mor_m", [25.0, 10.0])
def test_default_fog_volume_furnace_is_one_in_dense_fog(mor_m):
    """MOR 10 m: vertical optical thickness 60 to the layer's top, ~4100 events for the light to
    get out (fogsim's Fog defaults: albedo 1, g 0.87)."""
    m, se = default_volume_furnace(mor_m)
    assert abs(m - 1.0) <= 4 * se + 0.01, f"furnace {m:.4f} +- {se:.4f}, expected 1"


def test_early_russian_roulette_fails_the_furnace():
    """The tests above can fail: roulette from the 2nd event (the old default) keeps almost none
    of the long paths that carry dense fog's light."""
    with pytest.warns(RuntimeWarning, match="rr_depth=2"):
        m, se = mean_radiance(HomogeneousFog(fog_of_thickness(48.0), top_m=10.0, extent_m=10.0), rr_depth=2)
    assert m + 4 * se < 0.9
    with pytest.warns(RuntimeWarning, match="rr_depth=2"):
        m, se = default_volume_furnace(10.0, rr_depth=2)
    assert m + 4 * se < 0.5


def test_truncated_paths_fail_the_furnace():
    """The test above can fail: a path limit of 16 loses a sixth of the light at thickness 6
    (what the renderer did before unbounded paths became the default); at 12 it keeps ~1/3."""
    medium = HomogeneousFog(fog_of_thickness(12.0), top_m=10.0, extent_m=10.0)
    m, se = mean_radiance(medium, max_depth=16)
    assert m + 4 * se < 0.8


def test_heterogeneous_field_furnace_is_one():
    """A lumpy 3-D field (density 0 .. 1, up to thickness ~10 across the box) conserves energy too:
    the heterogeneous medium's delta tracking with the majorant must not lose or add light."""
    rng = np.random.default_rng(3)
    dens = rng.uniform(0.0, 1.0, size=(6, 8, 8)).astype(np.float32)
    field = FogField(Fog.from_beta(1.0, albedo=1.0, hg_g=0.6), dens, (-10.0, -10.0, -1.0), (10.0, 10.0, 10.0))
    assert_furnace(field, spp=256)


def test_height_fog_furnace_is_one():
    medium = height_exponential_fog(fog_of_thickness(8.0), scale_height_m=4.0, top_m=10.0, extent_m=10.0)
    assert_furnace(medium, spp=128)


def test_absorbing_fog_is_darker_than_the_furnace_by_the_expected_amount():
    """Albedo < 1 must darken the furnace; with albedo 0 the radiance along a horizontal ray is the
    transmittance to the box side: exp(-tau) of the clear furnace (camera on the axis, box side at
    10 m, 2 m away from the ground/top: the central pixel row looks at the side)."""
    fog = Fog.from_beta(0.1, albedo=0.0, hg_g=0.0)
    scene = furnace_scene()
    spp = 1024
    r = render_view(scene, default_intrinsics(W, H), width=W, height=H,
                    medium=HomogeneousFog(fog, top_m=10.0, extent_m=10.0), spp=spp, seed=1)
    # the two central pixels look almost horizontally at the side x = +10 m
    centre = float(r.radiance_linear[H // 2 - 1:H // 2 + 1, W // 2 - 1:W // 2 + 1].mean())
    # each path is absorbed or escapes (radiance 0 or 1): a binomial mean of 4 * spp paths, whose
    # standard deviation at 64 spp (0.03, 8 %) was larger than the old 5 % tolerance (the test
    # passed or failed with the variant's sample sequence)
    p = math.exp(-1.0)
    assert abs(centre - p) <= 4.0 * math.sqrt(p * (1 - p) / (4 * spp)) + 0.01, centre


def test_light_is_additive_sun_plus_sky_equals_both():
    """Light transport is linear in the sources: the fog lit by the sun alone plus the fog lit by
    the sky alone is the fog lit by both (within the renders' standard errors). A black sky is
    left out of the scene (an all-black envmap has no sampling distribution)."""
    from fogsim.scene import generate_street_scene
    from fogsim.scene.sky import Sky

    scene = generate_street_scene(0)
    med = HomogeneousFog(Fog.from_mor(100.0), center_xy_m=scene.camera.position_m[:2])
    parts = {"both": scene,
             "sun": dataclasses.replace(scene, sky=Sky(zenith_luminance_cd_m2=0.0)),
             "sky": dataclasses.replace(scene, sun=Sun(scene.sun.direction, (0.0, 0.0, 0.0)))}
    stats = {}
    for name, sc in parts.items():
        r = render_view(sc, default_intrinsics(W, H), width=W, height=H, medium=med, spp=32, seed=2)
        x = r.radiance_linear.astype(np.float64)
        assert np.isfinite(x).all(), name
        stats[name] = (x.mean(), x.mean(axis=2).std() / math.sqrt(W * H))
    diff = stats["sun"][0] + stats["sky"][0] - stats["both"][0]
    se = math.sqrt(sum(s[1] ** 2 for s in stats.values()))
    assert stats["sun"][0] > 0 and stats["sky"][0] > 0
    assert abs(diff) <= 4 * se, (stats, diff, se)
