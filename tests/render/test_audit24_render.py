"""Audit 24 (render): Russian roulette in dense fog (its depth in the API, the CLI and the resume
key), exact albedos, lamps that keep their catalogue flux, chromatic dense fog, the manifest's
fog of a field, damaged render-cache entries, lights beyond float32 and a fog face at the camera
refused up front. Renders of a few pixels (``scalar_rgb``)."""

from __future__ import annotations

import gc
import io
import json
import math
import re
import warnings

import numpy as np
import pytest

pytest.importorskip("mitsuba")

from fogsim.datasets.manifest import Manifest, params_hash  # noqa: E402
from fogsim.datasets.render import run_render_dataset  # noqa: E402
from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.physics.field_spec import field_from_spec  # noqa: E402
from fogsim.physics.fog import Fog  # noqa: E402
from fogsim.physics.heterogeneous import ExponentialHeightFog  # noqa: E402
from fogsim.render import HomogeneousFog, export_scene, mitsuba_variant, render_view  # noqa: E402
from fogsim.render import render as render_mod  # noqa: E402
from fogsim.render.cache import read_entry, write_entry  # noqa: E402
from fogsim.render.media import roulette_free_depth  # noqa: E402
from fogsim.render.mitsuba_scene import (MAX_RENDER_LIGHT, RR_DEPTH_AUTO_MAX,  # noqa: E402
                                         albedo_quantisation_error, quantise_albedo,
                                         resolve_rr_depth)
from fogsim.scene import (Box, CameraPose, Ground, PointLight, Sky, SpotLight,  # noqa: E402
                          StreetScene, Sun, default_intrinsics, generate_street_scene, render_camera)
from fogsim.scene import labels as L  # noqa: E402
from fogsim.scene.sky import luminance  # noqa: E402
from tests.checks import run_cli  # noqa: E402

VARIANT = "scalar_rgb"


# -- 1. Russian roulette: as late as the fog needs, in the API, the CLI and the resume key ---------

def test_auto_roulette_depth_follows_the_fog():
    # clear air: the throughput-driven roulette from the 2nd event; fog: after its light left it
    assert resolve_rr_depth(None, None) == resolve_rr_depth("auto", None) == 2
    assert resolve_rr_depth(None, HomogeneousFog(Fog.from_mor(150.0))) == 19
    assert resolve_rr_depth(None, HomogeneousFog(Fog.from_mor(10.0))) == 4098
    assert resolve_rr_depth(None, HomogeneousFog(Fog.from_mor(1.0))) == RR_DEPTH_AUTO_MAX
    assert resolve_rr_depth(7, HomogeneousFog(Fog.from_mor(10.0))) == 7
    # absorption shortens the walk: albedo 0.9 needs a few tens of events, not thousands
    assert roulette_free_depth(HomogeneousFog(Fog.from_mor(10.0, albedo=0.9))) < 80


def test_render_view_records_the_roulette_depth_and_warns_when_too_early():
    scene = StreetScene(ground=Ground(strips=()), camera=CameraPose((0.0, 0.0, 1.5)))
    k = default_intrinsics(2, 2)
    med = HomogeneousFog(Fog.from_mor(10.0), top_m=20.0, extent_m=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the automatic depth is enough: no warning
        r = render_view(scene, k, width=2, height=2, spp=1, medium=med, variant=VARIANT)
    assert r.rr_depth == resolve_rr_depth(None, med) == 45  # tau 6.3 to the top of the 21 m box
    assert render_view(scene, k, width=2, height=2, spp=1, variant=VARIANT).rr_depth == 2
    with pytest.warns(RuntimeWarning, match=r"rr_depth=2: .* pass rr_depth .* at least \d+"):
        export_scene(scene, k, width=2, height=2, spp=1, medium=HomogeneousFog(Fog.from_mor(10.0)),
                     rr_depth=2, mi=mitsuba_variant(VARIANT))


def test_rr_depth_and_albedo_levels_are_in_the_resume_key(tmp_path, monkeypatch):
    import fogsim.datasets.render as ds

    kw = dict(scenes=1, mors=[150], lightings=["day"], spp=1, width=4, height=2, variant=VARIANT,
              progress=False)
    assert run_render_dataset(tmp_path, **kw)["done"] == 1
    rec = Manifest(tmp_path / "manifest.jsonl").load()["street_day_000000_000000"]
    assert rec["params"]["rr_depth"] == "auto" and rec["params"]["albedo_levels"] is None
    assert rec["rr_depth"] == {"clear": 2, "mor_150": 19}  # what each view rendered with
    todo = []  # from here on only which frames a run would render again

    def plan(fn, tasks, **k):
        todo.append([t["params"] for t in tasks])
        return []

    monkeypatch.setattr(ds, "run_tasks", plan)
    assert run_render_dataset(tmp_path, **kw)["skipped"] == 1 and todo[-1] == []
    run_render_dataset(tmp_path, **kw, rr_depth=2)  # another roulette: rendered again
    assert todo[-1][0]["rr_depth"] == 2
    run_render_dataset(tmp_path, **kw, albedo_levels=16)
    assert todo[-1][0]["albedo_levels"] == 16
    # a record of the renderer before these keys (roulette from 2, 16 albedo levels, its hash
    # without them) is not taken for a current frame
    old = dict(rec["params"])
    del old["rr_depth"], old["albedo_levels"]
    (tmp_path / "manifest.jsonl").write_text(json.dumps({**rec, "params": old, "params_hash": params_hash(old)}) + "\n")
    assert run_render_dataset(tmp_path, **kw)["skipped"] == 0 and len(todo[-1]) == 1


def test_cli_takes_rr_depth_and_albedo_levels(tmp_path, monkeypatch, capsys):
    import fogsim.datasets.render as ds

    seen = {}

    def fake(out, **kw):
        seen.update(kw)
        return {"failures": [], "failed": 0, "done": 1}

    monkeypatch.setattr(ds, "run_render_dataset", fake)
    base = ["render", "--scenes", "1", "-o", tmp_path, "--no-progress"]
    assert run_cli(base, capsys)[0] == 0
    assert seen["rr_depth"] == "auto" and seen["albedo_levels"] is None
    assert run_cli([*base, "--rr-depth", "500", "--albedo-levels", "16"], capsys)[0] == 0
    assert seen["rr_depth"] == 500 and seen["albedo_levels"] == 16
    for bad in (["--rr-depth", "0"], ["--rr-depth", "soon"], ["--albedo-levels", "1"]):
        rc, _, err = run_cli([*base, *bad], capsys)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and bad[0] in err


# -- 2. albedos exact by default -----------------------------------------------------------------

def _ground_view(albedo, **kw):
    """A flat ground of ``albedo`` under a uniform sky of radiance 1, seen from above: each
    channel's radiance is the albedo (Lambertian: rho E / pi with E = pi)."""
    scene = StreetScene(ground=Ground(strips=(), default_albedo=albedo, default_texture=None),
                        sun=Sun((0.3, 0.2, 0.9), (0.0, 0.0, 0.0)),
                        sky=Sky(cie_type=5, zenith_luminance_cd_m2=1.0, tint_zenith_rgb=(1, 1, 1),
                                tint_horizon_rgb=(1, 1, 1)),
                        camera=CameraPose((0.0, 0.0, 2.0), pitch_rad=-math.pi / 2 + 1e-4))
    r = render_view(scene, default_intrinsics(2, 2, hfov_deg=5.0), width=2, height=2, spp=256,
                    seed=3, variant=VARIANT, **kw)
    return r.radiance_linear.astype(np.float64).mean(axis=(0, 1))


def test_grey_road_keeps_its_albedo_and_hue():
    road = generate_street_scene(0).ground.strips
    road = [g for g in road if g.label_id == L.ROAD][0].albedo
    got = _ground_view(road)
    assert np.allclose(got, road, rtol=0.02), (got, road)  # 16 levels gave (0.091, 0.058, 0.091)
    snapped = _ground_view(road, albedo_levels=16)  # still there, on request
    assert np.allclose(snapped, quantise_albedo(road, 16), rtol=0.02)
    assert not np.allclose(snapped, road, rtol=0.1)


def test_default_export_has_the_scenes_albedos():
    scene = generate_street_scene(0)
    ex = export_scene(scene, default_intrinsics(8, 4), width=8, height=4, spp=1, mi=mitsuba_variant(VARIANT))
    exported = {tuple(np.round(b["reflectance"]["value"], 6)) for b in ex.scene_dict.values()
                if isinstance(b, dict) and b.get("type") == "diffuse" and "reflectance" in b}
    wanted = {tuple(np.round(g.albedo, 6)) for g in scene.ground.strips}
    assert wanted <= exported


def test_albedo_quantisation_error_states_the_bound():
    lo, hi = albedo_quantisation_error(16)
    assert lo == pytest.approx(-0.324, abs=0.002) and hi == pytest.approx(0.399, abs=0.002)
    lo, hi = albedo_quantisation_error(256)
    assert -0.023 < lo < -0.02 and 0.02 < hi < 0.023
    a = np.linspace(0.02, 1.0, 5000)
    for n in (16, 64, 256):
        lo, hi = albedo_quantisation_error(n)
        rel = quantise_albedo(a, n) / a - 1
        assert lo - 1e-9 <= rel.min() and rel.max() <= hi + 1e-9


# -- 3. lamps: the spot gives up the light of the lamp's glowing part ----------------------------

def _exposed_area(lens: Box, boxes) -> tuple[float, np.ndarray]:
    """Area (m^2) of ``lens``'s faces outside every other box, and its size."""
    lo, hi = np.asarray(lens.min_m), np.asarray(lens.max_m)
    size = hi - lo
    total = 2 * (size[0] * size[1] + size[1] * size[2] + size[0] * size[2])
    hidden = 0.0
    for other in boxes:
        if other is lens:
            continue
        olo, ohi = np.asarray(other.min_m), np.asarray(other.max_m)
        for ax in range(3):
            o = [a for a in range(3) if a != ax]
            for v in (lo[ax], hi[ax]):
                if olo[ax] < v < ohi[ax]:
                    ov = [max(0.0, min(hi[a], ohi[a]) - max(lo[a], olo[a])) for a in o]
                    hidden += ov[0] * ov[1]
    return total - hidden, size


def test_generated_lamps_keep_their_catalogue_light():
    scene = generate_street_scene(0)
    n = {"street_lamp": 0, "headlight": 0, "taillight": 0}
    for sp in scene.spot_lights:
        same = [b for b in scene.boxes if b.instance_id == sp.instance_id]
        lenses = [b for b in same if b.material == "emissive"]
        # the emitter nearest to the spot is the lamp's glowing part
        c = lambda b: 0.5 * (np.asarray(b.min_m) + np.asarray(b.max_m))  # noqa: E731
        lens = min(lenses, key=lambda b: float(np.linalg.norm(c(b) - np.asarray(sp.position_m))))
        lum = float(luminance(np.asarray(lens.emission)))
        area, size = _exposed_area(lens, same)
        if sp.kind == "taillight":  # rated in cd: spot + rear face on the lamp's axis (ECE R7: 4-12)
            face = size[1] * size[2]
            assert float(luminance(sp.intensity_cd)) + lum * face == pytest.approx(8.0, rel=1e-6)
        else:  # rated in lm: the glowing part's Lambertian flux is taken off the spot
            total = {"street_lamp": 12_000.0, "headlight": 1_200.0}[sp.kind]
            assert sp.lumens + math.pi * lum * area == pytest.approx(total, rel=1e-6)
            assert math.pi * lum * area < 0.1 * total
        n[sp.kind] += 1
    assert min(n.values()) > 0, n


def test_street_lamp_road_illuminance_path_tracer_matches_ray_caster():
    """A generated street lamp (pole, arm, head, spot) over a white road: the path tracer lights
    the road with the spot and the glowing head, the ray caster with the spot; they agree within a few %
    under the lamp and 6 m away (the glowing head used to add 27 % and 130 % at 12 m)."""
    sc0 = generate_street_scene(0)
    sp = sc0.spot_lights[0]
    assert sp.kind == "street_lamp"
    boxes = tuple(b for b in sc0.boxes if b.instance_id == sp.instance_id)
    cyl = tuple(c for c in sc0.cylinders if c.instance_id == sp.instance_id)
    x0, y0, _ = sp.position_m
    k = default_intrinsics(4, 4, hfov_deg=2.0)
    for off in (0.0, 6.0):
        sc = StreetScene(boxes=boxes, cylinders=cyl, spot_lights=(sp,), night_sky=Sky(zenith_luminance_cd_m2=0.0),
                         ground=Ground(strips=(), default_albedo=(1, 1, 1), default_texture=None),
                         camera=CameraPose((x0 + off, y0, 1.0), pitch_rad=-math.pi / 2 + 1e-4))
        r = render_view(sc, k, width=4, height=4, spp=512, lighting="night", seed=5, variant=VARIANT)
        e_pt = math.pi * float(luminance(r.radiance_linear.astype(np.float64)).mean())
        se = math.pi * float(np.sqrt((luminance(r.standard_error.astype(np.float64)) ** 2).sum()) / 16)
        rc = render_camera(sc, k, width=4, height=4, exposure=1.0, lighting="night")
        e_rc = math.pi * float(luminance(rc.rgb_linear.astype(np.float64)).mean())
        assert abs(e_pt - e_rc) <= 0.05 * e_rc + 3 * se, (off, e_pt, e_rc, se)


# -- 4. chromatic dense fog ----------------------------------------------------------------------

def test_chromatic_fog_denser_than_1_per_m_renders_its_transmittance():
    fog = Fog.from_beta(2.0, albedo=0.0, hg_g=0.0, angstrom_exponent=2.0)
    d = fog.mitsuba_medium(None)
    sig = np.asarray(d["sigma_t"]["value"])
    assert sig.max() == pytest.approx(1.0) and np.allclose(sig * d["scale"], fog.sigma_t_rgb())
    scene = StreetScene(ground=Ground(strips=(), default_albedo=(1.0, 1.0, 1.0)),
                        sun=Sun((0.3, 0.2, 0.9), (0.0, 0.0, 0.0)),
                        sky=Sky(cie_type=5, zenith_luminance_cd_m2=1.0, tint_zenith_rgb=(1, 1, 1),
                                tint_horizon_rgb=(1, 1, 1)),
                        camera=CameraPose(position_m=(0.0, 0.0, 5.0)))
    spp = 1024
    r = render_view(scene, default_intrinsics(2, 2, hfov_deg=0.5), width=2, height=2, spp=spp, seed=1,
                    medium=HomogeneousFog(fog, top_m=10.0, extent_m=1.0), variant=VARIANT)
    t = np.exp(-fog.sigma_t_rgb() * (1.0 - 0.01))  # to the box side 1 m ahead, from the near clip
    got = r.radiance_linear.astype(np.float64).mean(axis=(0, 1))
    assert np.all(np.abs(got - t) <= 4 * np.sqrt(t * (1 - t) / (4 * spp)) + 0.005), (got, t)


def test_cli_renders_dense_chromatic_fog(tmp_path, capsys):
    rc, out, err = run_cli(["render", "--scenes", "1", "--mor", "2.5", "--angstrom", "1", "--size",
                            "4x2", "--spp", "1", "--rr-depth", "64", "-o", tmp_path, "--no-progress"], capsys)
    assert rc == 0, err
    assert json.loads(out.strip().splitlines()[-1])["done"] == 1


# -- 5. the manifest says a field was rendered -----------------------------------------------------

def test_manifest_records_a_fog_field(tmp_path):
    field = field_from_spec("ground:scale_height_m=6,top_m=40", Fog.from_mor(150.0))
    s = run_render_dataset(tmp_path, scenes=1, media=[field], lightings=["day"], spp=1, width=4,
                           height=2, variant=VARIANT, progress=False)
    assert s["done"] == 1
    rec = Manifest(tmp_path / "manifest.jsonl").load()["street_day_000000_000000"]
    assert rec["params"]["fog"] == "field"
    with pytest.raises(FogsimInputError, match="^media: fog fields mixed"):
        run_render_dataset(tmp_path / "mixed", scenes=1, media=[field, Fog.from_mor(100.0)],
                           lightings=["day"], spp=1, width=4, height=2, variant=VARIANT, progress=False)


# -- 6. damaged render-cache entries ---------------------------------------------------------------

def test_damaged_cache_entries_warn_and_leak_no_file(tmp_path):
    good = tmp_path / "good.npz"
    write_entry(good, radiance=np.ones((2, 2, 3), np.float32), variant=np.array("scalar_rgb"))
    raw = good.read_bytes()
    npy = io.BytesIO()
    np.save(npy, np.ones(3))
    for name, data in (("npy", npy.getvalue()), ("truncated", raw[: len(raw) // 2])):
        p = tmp_path / f"{name}.npz"
        p.write_bytes(data)
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            assert read_entry(p, ("radiance",)) is None
            gc.collect()
        msgs = [str(x.message) for x in w]
        assert any("unreadable render cache entry" in m for m in msgs), msgs
        assert not [x for x in w if issubclass(x.category, ResourceWarning)], msgs
    assert read_entry(good, ("radiance",))["variant"] == "scalar_rgb"


def test_cache_entries_of_the_old_renderer_are_made_again(tmp_path):
    """An entry written before the renderer's revision was recorded holds the old roulette's,
    albedos' and lamps' render: stale, not a hit."""
    old = tmp_path / "old.npz"
    np.savez_compressed(old, radiance=np.ones((2, 2, 3), np.float32), variant=np.array("scalar_rgb"))
    with pytest.warns(RuntimeWarning, match="renderer revision 1, now 2"):
        assert read_entry(old, ("radiance",), revision=True) is None
    assert read_entry(old, ("radiance",))["variant"] == "scalar_rgb"  # unless asked: as before
    write_entry(old, radiance=np.ones((2, 2, 3), np.float32), variant=np.array("scalar_rgb"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_entry(old, ("radiance",), revision=True)["radiance"].shape == (2, 2, 3)


# -- 7. lights beyond float32, a fog face at the camera: refused before any frame --------------------

@pytest.mark.parametrize(("scene", "lighting", "name"), [
    (StreetScene(sun=Sun((0.3, 0.0, 0.9), (1e39,) * 3)), "day", "scene.sun.illuminance_lux"),
    (StreetScene(sky=Sky(zenith_luminance_cd_m2=1e300)), "day", "scene.sky"),
    (StreetScene(spot_lights=(SpotLight((5, 0, 8), (0, 0, -1), 1.0, (1e300,) * 3),)), "night",
     "scene.spot_lights[0].intensity_cd"),
    (StreetScene(point_lights=(PointLight((5, 0, 3), (1e20,) * 3),)), "night",
     "scene.point_lights[0].intensity_cd"),
    (StreetScene(boxes=(Box((5, -1, 0), (6, 1, 2), L.POLE, material="emissive", emission=(1e16,) * 3),)),
     "day", "emission"),
])
def test_lights_beyond_float32_are_refused_before_rendering(scene, lighting, name, monkeypatch):
    def no_render(*a, **k):
        raise AssertionError("rendered")

    monkeypatch.setattr(render_mod, "_render_scalar", no_render)
    with pytest.raises(FogsimInputError, match=re.escape(name) + ".*expected at most "
                       + re.escape(f"{MAX_RENDER_LIGHT:g}")) as e:
        render_view(scene, default_intrinsics(4, 2), width=4, height=2, spp=1, lighting=lighting,
                    variant=VARIANT)
    assert len(str(e.value).splitlines()) == 1


def test_fog_top_at_the_camera_is_refused_before_any_frame(tmp_path):
    with pytest.raises(FogsimInputError, match="lies 0 m from the surface of the fog volume"):
        run_render_dataset(tmp_path / "o", scenes=2, lightings=["day"], spp=1, width=4, height=2,
                           media=[ExponentialHeightFog(Fog.from_mor(150.0), 40.0, top_m=1.5)],
                           variant=VARIANT, progress=False)
    assert not (tmp_path / "o" / "manifest.jsonl").exists()
