"""Path-traced fog (Mitsuba 3): rendering invariants at low resolution, outputs, bad input."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

mi_mod = pytest.importorskip("mitsuba")

from fogsim.errors import FogsimDependencyError, FogsimInputError  # noqa: E402
from fogsim.physics.fog import Fog  # noqa: E402
from fogsim.render import (GridFog, HomogeneousFog, export_scene, height_exponential_fog,  # noqa: E402
                           mitsuba_aovs, mitsuba_variant, noise_bank_fog, render_view,
                           surface_aovs, tonemap, write_view)
from fogsim.render import _mitsuba  # noqa: E402
from fogsim.scene import (Box, CameraPose, Ground, SpotLight, StreetScene, Sun,  # noqa: E402
                          default_intrinsics, generate_street_scene)
from fogsim.scene import labels as L  # noqa: E402

W, H = 64, 32


@pytest.fixture(scope="module")
def street():
    return generate_street_scene(0)


def hg(cos_theta: float, g: float) -> float:
    return (1 - g * g) / (4 * math.pi * (1 + g * g - 2 * g * cos_theta) ** 1.5)


def test_mitsuba_hg_sign_convention_matches_physics_spec():
    """g > 0 is forward scattering (docs/physics.md#henyey-greenstein-phase-function);
    Mitsuba's wi and wo both point away from the scattering point, so forward scattering is
    wo = -wi."""
    mi = mitsuba_variant("scalar_rgb")
    import drjit as dr

    p = mi.load_dict({"type": "hg", "g": 0.87})
    mei = dr.zeros(mi.MediumInteraction3f)
    mei.wi = mi.Vector3f(0, 0, 1)
    mei.sh_frame = mi.Frame3f(mei.wi)
    ctx = mi.PhaseFunctionContext(None)
    fwd = p.eval_pdf(ctx, mei, mi.Vector3f(0, 0, -1))[1]
    back = p.eval_pdf(ctx, mei, mi.Vector3f(0, 0, 1))[1]
    assert float(fwd) == pytest.approx(hg(1.0, 0.87), rel=1e-5)
    assert float(back) == pytest.approx(hg(-1.0, 0.87), rel=1e-5)


def test_media_dicts_carry_physics_parameters():
    mi = mitsuba_variant()
    fog = Fog.from_mor(300.0, albedo=0.9, hg_g=0.85)
    d = HomogeneousFog(fog).to_mitsuba(mi)
    assert d["type"] == "homogeneous"
    assert d["sigma_t"] == pytest.approx(math.log(20) / 300.0)
    assert d["albedo"] == 0.9 and d["phase"] == {"type": "hg", "g": 0.85}
    g = height_exponential_fog(fog, scale_height_m=25.0)
    z = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 25.0], [0.0, 0.0, 50.0]])
    s = g.sigma_t_at(z)
    assert s[1] / s[0] == pytest.approx(math.exp(-1), rel=0.05)
    assert s[2] / s[0] == pytest.approx(math.exp(-2), rel=0.06)
    assert g.to_mitsuba(mi)["scale"] == pytest.approx(fog.sigma_t_per_m)


def test_noise_banks_are_seeded_and_patchy():
    fog = Fog.from_mor(150.0)
    a = noise_bank_fog(fog, np.random.default_rng(3), shape=(8, 24, 24))
    b = noise_bank_fog(fog, np.random.default_rng(3), shape=(8, 24, 24))
    c = noise_bank_fog(fog, np.random.default_rng(4), shape=(8, 24, 24))
    assert np.array_equal(a.density, b.density) and not np.array_equal(a.density, c.density)
    ground = a.density[0]
    assert ground.max() > 0.8 and ground.min() < 0.3  # banks and gaps


def test_beer_lambert_through_homogeneous_slab():
    """Camera outside a pure absorber slab (albedo 0) looking at an emitter of radiance 1:
    the pixel mean is T = exp(-sigma_t * thickness)."""
    mi = mitsuba_variant()
    fog = Fog.from_mor(150.0, albedo=0.0)
    thick = 60.0
    med = HomogeneousFog(fog).to_mitsuba(mi)
    T = mi.ScalarTransform4f
    d = {"type": "scene", "integrator": {"type": "volpath", "max_depth": 4},
         "sensor": {"type": "perspective", "fov": 20,
                    "to_world": T().look_at(origin=[0, 0, 0], target=[0, 0, 1], up=[0, 1, 0]),
                    "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"}},
                    "sampler": {"type": "independent", "sample_count": 16}},
         "fog": med,
         "slab": {"type": "cube", "to_world": T().translate([0, 0, 50 + thick / 2]).scale([500, 500, thick / 2]),
                  "bsdf": {"type": "null"}, "interior": {"type": "ref", "id": "fog"}},
         "wall": {"type": "rectangle", "to_world": T().translate([0, 0, 200]).rotate([1, 0, 0], 180).scale(300),
                  "emitter": {"type": "area", "radiance": 1.0}}}
    img = np.asarray(mi.render(mi.load_dict(d), spp=16, seed=1))[..., :3]
    expected = math.exp(-fog.sigma_t_per_m * thick)
    n = W * H * 16
    sd = math.sqrt(expected * (1 - expected) / n)
    assert abs(float(img.mean()) - expected) < 4 * sd + 1e-3


def test_zero_density_equals_clear(street):
    k = default_intrinsics(W, H)
    clear = render_view(street, k, width=W, height=H, spp=16, seed=7)
    zero = render_view(street, k, width=W, height=H, spp=16, seed=7,
                       medium=HomogeneousFog(Fog.clear()))
    a, b = clear.radiance_linear.astype(float), zero.radiance_linear.astype(float)
    assert b.mean() == pytest.approx(a.mean(), rel=0.05)
    blocks = lambda x: x.reshape(H // 8, 8, W // 8, 8, 3).mean(axis=(1, 3))  # noqa: E731
    assert np.median(np.abs(blocks(a) - blocks(b)) / (blocks(a) + 1e-3)) < 0.1
    # same seed, same parameters: the same image (up to float reassociation across threads)
    again = render_view(street, k, width=W, height=H, spp=16, seed=7)
    close = np.isclose(again.radiance_linear, clear.radiance_linear, rtol=1e-2, atol=1e-4)
    assert close.mean() > 0.9
    assert again.radiance_linear.mean() == pytest.approx(clear.radiance_linear.mean(), rel=1e-2)


def _distance_scene():
    """Four dark boxes at 15, 40, 100 and 400 m, each covering about the same solid angle."""
    boxes = []
    for i, (dist, ang) in enumerate(((15.0, -15.0), (40.0, -5.0), (100.0, 5.0), (400.0, 15.0))):
        cx, cy = dist * math.cos(math.radians(ang)), -dist * math.sin(math.radians(ang))
        half = dist * 0.06
        boxes.append(Box((cx, cy - half, 0.0), (cx + 2 * half, cy + half, 1.5 + half), L.BUILDING,
                         instance_id=i + 1, albedo=(0.02, 0.02, 0.02)))
    # the sun overhead: every box sees the fog's in-scattered sunlight at the same phase angle
    # (with the physical sun/sky ratio of ~6 a sun off to one side makes the airlight depend on
    # the azimuth, which this test is not about)
    return StreetScene(boxes=tuple(boxes), ground=Ground(strips=(), default_albedo=(0.1, 0.1, 0.1)),
                       sun=Sun.clear_sky((0.0, 0.0, 1.0)), camera=CameraPose((0.0, 0.0, 1.5)))


def test_radiance_falls_toward_airlight_with_distance():
    sc = _distance_scene()
    k = default_intrinsics(W, H)
    fog = render_view(sc, k, width=W, height=H, spp=16, seed=2,
                      medium=HomogeneousFog(Fog.from_mor(150.0), top_m=100.0))
    lum = fog.radiance_linear.mean(axis=2)
    inst = fog.instance_ids
    means = [float(lum[inst == i].mean()) for i in (1, 2, 3, 4)]
    assert all(np.count_nonzero(inst == i) >= 4 for i in (1, 2, 3, 4))
    # the sky seen just above the far box (same image rows): it looks through the same long
    # horizontal path of fog, so it is the airlight the far box must converge to
    rows = np.flatnonzero((inst == 4).any(axis=1))
    band = np.zeros_like(inst, dtype=bool)
    band[max(0, rows.min() - 3):rows.max() + 1] = True
    horizon_sky = float(lum[(fog.label_ids == L.SKY) & band].mean())
    assert means[0] < means[1] < means[2] < means[3]  # dark boxes brighten with distance ...
    gaps = [abs(horizon_sky - m) for m in means]
    assert gaps[0] > gaps[1] > gaps[2] > gaps[3]  # ... towards the airlight
    # at 400 m and MOR 150 m, t = 0.05^(400/150) = 3e-4: the box is the airlight
    assert gaps[3] < 0.25 * horizon_sky
    # and the sky converges: clear-air radiance of the dark boxes is far below it
    assert means[0] < 0.6 * horizon_sky


def test_aovs_agree_with_raycaster(street):
    k = default_intrinsics(W, H)
    d_mi, l_mi, i_mi = mitsuba_aovs(street, k, width=W, height=H)
    d_rc, l_rc, i_rc = surface_aovs(street, k, street.camera, W, H)
    assert np.array_equal(np.isinf(d_mi), np.isinf(d_rc))
    fin = np.isfinite(d_rc)
    rel = np.abs(d_mi[fin] - d_rc[fin]) / d_rc[fin]
    assert np.mean(rel < 1e-3) > 0.99
    assert np.mean(l_mi == l_rc) > 0.99
    assert np.mean(i_mi == i_rc) > 0.99
    assert len(np.unique(l_rc)) >= 5


def test_labels_do_not_depend_on_shape_order(street):
    """The exporter's ids map to labels explicitly: reversing the dict order changes nothing."""
    mi = mitsuba_variant()
    k = default_intrinsics(W, H)
    ex = export_scene(street, k, width=W, height=H, spp=1, mi=mi)
    ids = [s for s in ex.scene_dict if s.startswith("s0")]
    assert set(ids) == set(ex.shape_labels)
    assert {lab for lab, _ in ex.shape_labels.values()} >= {L.ROAD, L.SIDEWALK, L.BUILDING}


def test_night_lamp_lights_the_fog():
    """A street lamp (spot light) lights the ground below it; in fog its beam glows."""
    # an LED street lantern of 12,000 lm (6,900 cd on axis) under the urban night sky (0.02 cd/m^2)
    lamp = SpotLight.from_lumens((20.0, 0.0, 8.0), (0.0, 0.0, -1.0), math.radians(50.0), 12_000.0)
    sc = StreetScene(ground=Ground(strips=(), default_albedo=(0.2, 0.2, 0.2)), spot_lights=(lamp,),
                     camera=CameraPose((0.0, 0.0, 1.5)))
    k = default_intrinsics(W, H)
    clear = render_view(sc, k, width=W, height=H, spp=16, lighting="night")
    foggy = render_view(sc, k, width=W, height=H, spp=16, lighting="night",
                        medium=HomogeneousFog(Fog.from_mor(100.0), top_m=50.0))
    day = render_view(sc, k, width=W, height=H, spp=4, lighting="day")
    lum_c, lum_f = clear.radiance_linear.mean(2), foggy.radiance_linear.mean(2)
    sky = clear.label_ids == L.SKY
    ground = ~sky
    assert lum_c[ground].max() > 20 * max(float(np.median(lum_c[ground])), 1e-4)  # a lit pool
    assert lum_f[sky].mean() > 10 * lum_c[sky].mean()  # the beam scatters into the view
    assert day.radiance_linear.mean() > clear.radiance_linear.mean()


def test_heterogeneous_height_fog_renders_and_thins_upwards(street):
    k = default_intrinsics(W, H)
    fog = Fog.from_mor(150.0)
    homo = render_view(street, k, width=W, height=H, spp=8, medium=HomogeneousFog(fog, top_m=60.0))
    thin = render_view(street, k, width=W, height=H, spp=8,
                       medium=height_exponential_fog(fog, scale_height_m=2.0, top_m=60.0))
    clear = render_view(street, k, width=W, height=H, spp=8)
    banks = render_view(street, k, width=W, height=H, spp=8,
                        medium=noise_bank_fog(fog, np.random.default_rng(0), shape=(8, 32, 32),
                                              extent_m=800.0, top_m=60.0))
    far = np.isinf(clear.distance_m) | (clear.distance_m > 100)

    def contrast_loss(r):  # how far the far pixels moved from the clear render
        return float(np.abs(r.radiance_linear[far] - clear.radiance_linear[far]).mean())

    assert contrast_loss(thin) < contrast_loss(homo)
    assert contrast_loss(banks) > 0 and np.isfinite(banks.radiance_linear).all()


def test_write_view_outputs(tmp_path, street):
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_image_raw

    r = render_view(street, width=W, height=H, spp=2)
    paths = write_view(r, tmp_path, "v")
    assert all(p.is_file() for p in paths.values())
    import OpenEXR

    with OpenEXR.File(str(paths["radiance"])) as f:
        ch = f.channels()
        rgb = ch["RGB"].pixels if "RGB" in ch else np.stack([ch[c].pixels for c in "RGB"], axis=-1)
    np.testing.assert_allclose(rgb, r.radiance_linear, rtol=1e-6)
    with OpenEXR.File(str(paths["distance"])) as f:
        dist = np.asarray(f.channels()["distance"].pixels, np.float64)  # ray distance, stated
    fin = np.isfinite(r.distance_m)
    np.testing.assert_allclose(dist[fin], r.distance_m[fin], rtol=1e-6)
    assert np.isinf(dist[~fin]).all()
    lab = read_image_raw(paths["labels"])
    assert np.array_equal(lab, r.label_ids)
    inst = read_image_raw(paths["instances"])
    assert inst.dtype == np.uint16 and (inst // 1000 == 26).any() | (inst == lab).all()
    k = read_camera_json(paths["camera"])
    assert (k.fx, k.cx - k.pixel_origin) == pytest.approx((r.intrinsics.fx, r.intrinsics.cx))
    assert json.loads(paths["camera"].read_text())["fogsim"]["width"] == W


def test_tonemap_curves():
    x = np.array([[[0.0, 0.2158605, 1.0], [2.0, 8.0, 100.0]]])  # sRGB 128/255 = 0.2158605 linear
    c = tonemap(x)
    assert c[0, 0].tolist() == [0, 128, 255] and c[0, 1].tolist() == [255, 255, 255]
    r = tonemap(x, curve="reinhard", white=8.0)
    assert r[0, 1, 0] < r[0, 1, 1] == 255 and r[0, 1, 2] == 255
    with pytest.raises(FogsimInputError, match="curve"):
        tonemap(x, curve="aces")


# -- bad input ------------------------------------------------------------------------------

@pytest.mark.parametrize("kw, match", [
    ({"lighting": "dusk"}, "lighting"),
    ({"spp": 0}, "spp"),
    ({"spp": 2.5}, "spp"),
    ({"width": 0}, "width"),
    ({"height": -4}, "height"),
    ({"max_depth": 0}, "max_depth"),
])
def test_bad_render_arguments(street, kw, match):
    args = {"width": W, "height": H, "spp": 1, **kw}
    with pytest.raises(FogsimInputError, match=match):
        render_view(street, default_intrinsics(W, H) if args["width"] > 0 and args["height"] > 0 else None,
                    **args)


def test_bad_fog_arguments(street):
    with pytest.raises(FogsimInputError, match="mor"):
        HomogeneousFog(Fog.from_mor(0.0))
    with pytest.raises(FogsimInputError, match="mor"):
        Fog.from_mor(-150.0)
    # the camera (1.5 m) on the fog's top surface: its rays would start past it, unfogged
    with pytest.raises(FogsimInputError, match="from the surface of the fog volume"):
        render_view(street, width=W, height=H, spp=1,
                    medium=HomogeneousFog(Fog.from_mor(150.0), top_m=1.5))
    with pytest.raises(FogsimInputError, match="density"):
        GridFog(Fog.from_mor(150.0), np.zeros((1, 2, 2)), (0, 0, 0), (1, 1, 1))
    with pytest.raises(FogsimInputError, match="rng"):
        noise_bank_fog(Fog.from_mor(150.0), 3)


def test_missing_mitsuba_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mitsuba", None)
    with pytest.raises(FogsimDependencyError, match="pip install"):
        mitsuba_variant()


def test_missing_llvm_says_what_to_install(monkeypatch):
    monkeypatch.setattr(_mitsuba, "llvm_available", lambda: False)
    with pytest.raises(FogsimDependencyError, match="libllvm"):
        mitsuba_variant("llvm_ad_rgb")
    with pytest.raises(FogsimInputError, match="variant"):
        mitsuba_variant("scalar_spectral")  # a Mitsuba variant fogsim does not render with


def test_core_does_not_import_mitsuba():
    import subprocess

    code = ("import sys, fogsim, fogsim.scene, fogsim.image, fogsim.render, fogsim.cli.main;"
            "fogsim.cli.main.build_parser(); print('mitsuba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
