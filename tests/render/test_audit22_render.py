"""Audit 22 (render): a camera above a shallow fog layer, the ground at the horizon, extinction
beyond float32, non-finite radiance, ``--fog height --fog-top``. Renders of a few pixels."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("mitsuba")

from fogsim.cli.main import main  # noqa: E402
from fogsim.datasets.render import run_render_dataset  # noqa: E402
from fogsim.errors import FogsimError, FogsimInputError  # noqa: E402
from fogsim.physics.field import FogField  # noqa: E402
from fogsim.physics.fog import Fog  # noqa: E402
from fogsim.physics.heterogeneous import ExponentialHeightFog  # noqa: E402
from fogsim.render import (HomogeneousFog, export_scene, height_exponential_fog,  # noqa: E402
                           mitsuba_aovs, mitsuba_variant, render_view, surface_aovs)
from fogsim.render import render as render_mod  # noqa: E402
from fogsim.render.mitsuba_scene import GROUND_EXTENT_M  # noqa: E402
from fogsim.scene import (Box, CameraPose, Ground, Sky, StreetScene, Sun,  # noqa: E402
                          default_intrinsics, generate_street_scene)
from fogsim.scene import labels as L  # noqa: E402

VARIANT = "scalar_rgb"
#: fogsim.render.media.LIMIT_PER_M (MOR 3 mm)
LIMIT_PER_M = 1.0e3


# -- 1. a camera above a shallow fog layer ---------------------------------------------------------

def _lamp_floor_scene(camera_z_m: float) -> StreetScene:
    """A black world (no sky, no sun) over an emissive floor of radiance 1 whose top is at
    z = 0.2 m; the camera looks straight down from ``camera_z_m``."""
    floor = Box((-20.0, -20.0, 0.0), (20.0, 20.0, 0.2), L.ROAD, albedo=(0.0, 0.0, 0.0),
                material="emissive", emission=(1.0, 1.0, 1.0))
    return StreetScene(boxes=(floor,), ground=Ground(strips=()),
                       sun=Sun((0.3, 0.2, 0.9), (0.0, 0.0, 0.0)), sky=Sky(zenith_luminance_cd_m2=0.0),
                       camera=CameraPose(position_m=(0.0, 0.0, camera_z_m), pitch_rad=-math.pi / 2))


@pytest.mark.parametrize("kind", ["homogeneous", "grid"])
def test_camera_above_a_fog_layer_sees_the_layers_transmittance(kind):
    """Absorbing fog (albedo 0) 1 m deep, the camera 2 m above it: each pixel sees the floor
    through ``0.8 / |d_z|`` m of fog, ``exp(-beta 0.8 / |d_z|)`` of its radiance (each path passes
    or is absorbed: a binomial mean). Was refused ("the camera must sit inside the fog")."""
    beta = 1.0
    fog = Fog.from_beta(beta, albedo=0.0, hg_g=0.0)
    if kind == "homogeneous":
        medium = HomogeneousFog(fog, top_m=1.0, extent_m=20.0)
    else:
        medium = FogField(fog, np.ones((2, 2, 2), np.float32), (-20.0, -20.0, -1.0), (20.0, 20.0, 1.0))
    scene = _lamp_floor_scene(3.0)
    w, h, spp = 8, 4, 128
    k = default_intrinsics(w, h, hfov_deg=10.0)
    r = render_view(scene, k, width=w, height=h, medium=medium, spp=spp, seed=3, variant=VARIANT)
    dirs, _ = scene.camera.pixel_rays(k, w, h)
    p = np.exp(-beta * 0.8 / np.abs(dirs[..., 2]))
    got = float(r.radiance_linear.astype(np.float64).mean())
    se = math.sqrt(float(np.mean(p * (1 - p))) / (w * h * spp))
    assert abs(got - float(p.mean())) <= 4 * se + 0.005, (got, float(p.mean()), se)
    # neither clear air (1) nor fog all the way from the camera (exp(-2.8) = 0.06)
    assert 0.3 < got < 0.6


def test_camera_above_a_ground_fog_field_starts_in_clear_air():
    from fogsim.physics.field_spec import field_from_spec

    scene = generate_street_scene(0)  # camera 1.5 m up
    field = field_from_spec("ground:top_m=1", Fog.from_mor(100.0), seed=0)
    ex = export_scene(scene, default_intrinsics(8, 4), width=8, height=4, spp=1, medium=field,
                      mi=mitsuba_variant(VARIANT))
    assert "medium" not in ex.scene_dict["sensor"]
    assert ex.scene_dict["fog_volume"]["interior"] == {"type": "ref", "id": "fog"}
    inside = export_scene(scene, default_intrinsics(8, 4), width=8, height=4, spp=1,
                          medium=HomogeneousFog(Fog.from_mor(100.0)), mi=mitsuba_variant(VARIANT))
    assert inside.scene_dict["sensor"]["medium"] == {"type": "ref", "id": "fog"}


@pytest.mark.parametrize("top_m", [1.5, 1.505, 1.495])
def test_camera_on_the_fog_top_is_refused_in_one_plain_line(top_m):
    """Rays start 1 cm ahead of the camera (near clip): a fog top that close would be missed."""
    with pytest.raises(FogsimInputError, match="from the surface of the fog volume") as e:
        export_scene(generate_street_scene(0), default_intrinsics(8, 4), width=8, height=4, spp=1,
                     medium=HomogeneousFog(Fog.from_mor(100.0), top_m=top_m),
                     mi=mitsuba_variant(VARIANT))
    msg = str(e.value)
    assert "\n" not in msg and "np.float64" not in msg and "(0, -1.75, 1.5) m" in msg


# -- 2. the ground near the horizon -----------------------------------------------------------------

def test_labels_and_distance_show_no_ground_beyond_the_exported_square():
    """A row of pixels 0.025 deg below the horizon hits the ray caster's infinite ground plane at
    3.4-3.7 km; the path tracer's ground ends at GROUND_EXTENT_M (3 km), so the image shows sky
    there: the distance and labels must say sky too (they said terrain at 3.4 km)."""
    w, h = 16, 8
    k = default_intrinsics(w, h)
    alpha = math.atan(0.5 / k.fy)  # row 4's centre, below the optical axis
    pose = CameraPose(position_m=(0.0, 0.0, 1.5), pitch_rad=alpha - math.atan(1.5 / 3400.0))
    scene = StreetScene(ground=Ground(strips=()), camera=pose)
    dist, lab, inst = surface_aovs(scene, k, pose, w, h)
    d_mi, lab_mi, inst_mi = mitsuba_aovs(scene, k, pose, width=w, height=h, variant=VARIANT)
    assert np.array_equal(np.isfinite(dist), np.isfinite(d_mi))
    assert np.array_equal(lab, lab_mi) and np.array_equal(inst, inst_mi)
    fin = np.isfinite(dist)
    assert np.allclose(dist[fin], d_mi[fin], rtol=1e-4)
    assert np.all(lab[4] == L.SKY) and np.all(np.isinf(dist[4]))  # the row beyond 3 km
    assert np.all(lab[5:] == L.TERRAIN) and np.all(dist[5:] < GROUND_EXTENT_M)


# -- 3. extinction beyond float32, non-finite radiance ------------------------------------------------

def test_extinction_beyond_the_render_limit_is_refused_before_rendering():
    scene = generate_street_scene(0)
    mi = mitsuba_variant(VARIANT)
    for medium in (HomogeneousFog(Fog.from_beta(1e39)), height_exponential_fog(Fog.from_beta(1e39)),
                   HomogeneousFog(Fog.from_beta(2 * LIMIT_PER_M))):
        with pytest.raises(FogsimInputError, match="sigma_t=.* expected at most 1000 /m"):
            export_scene(scene, default_intrinsics(8, 4), width=8, height=4, spp=1, medium=medium, mi=mi)
    from fogsim.render.media import MAX_RENDER_SIGMA_T_PER_M

    assert MAX_RENDER_SIGMA_T_PER_M == LIMIT_PER_M
    # the limit itself renders (a grid's reference may be large when its density is small)
    export_scene(scene, default_intrinsics(8, 4), width=8, height=4, spp=1, mi=mi,
                 medium=HomogeneousFog(Fog.from_beta(LIMIT_PER_M)))
    export_scene(scene, default_intrinsics(8, 4), width=8, height=4, spp=1, mi=mi,
                 medium=FogField(Fog.from_beta(1e5), np.full((2, 2, 2), 1e-3, np.float32),
                                 (-100.0, -100.0, -1.0), (100.0, 100.0, 50.0)))


def test_render_dataset_refuses_a_fog_beyond_the_limit_before_any_frame(tmp_path):
    with pytest.raises(FogsimInputError, match="sigma_t=1e\\+39 /m"):
        run_render_dataset(tmp_path / "out", scenes=1, media=[Fog.from_beta(1e39)], lightings=["day"],
                           spp=1, width=4, height=2, variant=VARIANT, progress=False)
    assert not (tmp_path / "out" / "manifest.jsonl").exists()


def _nan_renderer(real):
    def render(mi, loaded, spp, seed):
        mean, var, dof = real(mi, loaded, spp, seed)
        mean = mean.copy()
        mean[0, 0, 1] = np.nan  # what Mitsuba returns after "Invalid sample value" warnings
        return mean, var, dof
    return render


def test_non_finite_radiance_fails_the_view_and_the_frame(tmp_path, monkeypatch):
    monkeypatch.setattr(render_mod, "_render_scalar", _nan_renderer(render_mod._render_scalar))
    scene = StreetScene(ground=Ground(strips=()))
    with pytest.raises(FogsimError, match="1 of 24 radiance values are not finite"):
        render_view(scene, default_intrinsics(4, 2), width=4, height=2, spp=1, variant=VARIANT)
    s = run_render_dataset(tmp_path, scenes=1, media=[Fog.from_mor(100.0)], lightings=["day"], spp=1,
                           width=4, height=2, variant=VARIANT, progress=False)
    assert s["failed"] == 1 and s["done"] == 0
    assert "not finite" in s["failures"][0]["error"]
    rec = [json.loads(x) for x in (tmp_path / "manifest.jsonl").read_text().splitlines()]
    assert rec and all(r["status"] != "ok" for r in rec)


# -- 6. --fog height --fog-top ----------------------------------------------------------------------

def test_fog_height_takes_fog_top(tmp_path, monkeypatch, capsys):
    import fogsim.datasets.render as ds

    seen = {}

    def fake(out, **kw):
        seen.update(kw)
        return {"failures": [], "failed": 0, "done": 1}

    monkeypatch.setattr(ds, "run_render_dataset", fake)
    argv = ["render", "--scenes", "1", "--mor", "100", "--fog", "height", "--fog-top", "80",
            "-o", str(tmp_path), "--no-progress"]
    assert main(argv) == 0
    (m,) = seen["media"]
    assert isinstance(m, ExponentialHeightFog) and seen["fog"] == "height"
    assert m.top_m == 80.0 and m.scale_height_m == 40.0 and m.ground_fog().mor_m == pytest.approx(100.0)
    capsys.readouterr()
    # --fog-top without any height fog
    assert main(["render", "--scenes", "1", "--fog-top", "80", "-o", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--fog height" in err and "--height-fog" in err
