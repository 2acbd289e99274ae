"""The night and dense-fog image model: the light airlight image (table vs exact), glow, blur,
surface attenuation, the NIGHT config through fog_image, and the CLI end to end."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from fogsim import Fog
from fogsim.camera import Intrinsics
from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.image import NIGHT, PHYSICAL, ImageGeometry, LightSource, NightConfig, fog_image
from fogsim.image.night import (glow_image, light_airlight_image, multiple_scattering_blur,
                                normals_from_depth, surface_attenuation)
from fogsim.physics.point_airlight import airlight_quadrature

K = Intrinsics(300.0, 300.0, 159.5, 89.5)
H, W = 180, 320


def _scene():
    z = np.full((H, W), 50.0)
    z[:60] = np.inf
    z[120:] = np.linspace(40.0, 6.0, H - 120)[:, None]
    from fogsim.camera.geometry import z_depth_to_distance

    return z, z_depth_to_distance(z, K)


LIGHTS = [LightSource((3.0, -4.0, 20.0), 4000.0), LightSource((-6.0, -5.0, 35.0), (3000, 2500, 1500)),
          LightSource((0.5, -1.0, 8.0), 800.0),
          LightSource((-2.0, -5.0, 15.0), 3000.0, kind="spot", direction=(0, 1, 0),
                      cone_half_angle_rad=1.0, falloff_rad=0.2),
          LightSource((8.0, -2.0, -5.0), 2000.0)]  # behind the camera


def test_table_matches_exact():
    _, d = _scene()
    ex = light_airlight_image((H, W), K, d, LIGHTS, 0.03, method="exact", nodes=96)
    tb = light_airlight_image((H, W), K, d, LIGHTS, 0.03, stride=4)
    rel = np.abs(tb - ex)[..., 1] / ex[..., 1]
    assert np.median(rel) < 3e-3 and np.quantile(rel, 0.99) < 0.06, (np.median(rel), rel.max())
    # a pixel of the exact image is the quadrature of the physics module
    r, c = 100, 40
    o = np.array([(c - K.cx) / K.fx, (r - K.cy) / K.fy, 1.0])
    want = sum(airlight_quadrature(0.03, li.position_m, o, d[r, c], intensity=li.intensity_cd[1],
                                   spot_axis=li.direction, cone_half_angle_rad=li.cone_half_angle_rad,
                                   falloff_rad=li.falloff_rad, nodes=96) for li in LIGHTS)
    assert ex[r, c, 1] == pytest.approx(float(want), rel=2e-4)  # points use the tabulated F


def test_fast_path_accuracy_at_the_default_stride():
    """The documented bound of the fast light airlight (docs/night_fog.md#fast-evaluation) against
    the exact per-pixel evaluation (HG: quadrature), at the default stride 16 with 12 points and a
    spot, isotropic and HG, and HG with narrow headlight cones; the light culling moves the sky by
    less than its bound (cull / K per light, below cull in all)."""
    from fogsim.camera.geometry import z_depth_to_distance

    h, w = 360, 640
    k = Intrinsics(700.0, 700.0, 319.5, 179.5)
    rng = np.random.default_rng(1)
    z = np.full((h, w), 40.0)
    z[:120] = np.inf
    z[220:] = np.linspace(40.0, 3.0, h - 220)[:, None]
    d = z_depth_to_distance(z, k)
    lights = [LightSource((rng.uniform(-15, 15), rng.uniform(-5, 1), rng.uniform(4, 60)),
                          rng.uniform(500, 5000)) for _ in range(12)]
    lights.append(LightSource((-2.0, -5.0, 15.0), 3000.0, kind="spot", direction=(0, 1, 0),
                              cone_half_angle_rad=1.0, falloff_rad=0.2))
    heads = [LightSource((x, -0.7, zz), 2e4, kind="spot", direction=(dx, 0.05, dz),
                         cone_half_angle_rad=np.radians(10), falloff_rad=np.radians(2))
             for x, zz, dx, dz in [(-1.5, 12, 0.05, -1), (1.5, 25, -0.1, -1), (2, 8, 0.0, 1), (0.5, 50, 0.0, -1)]]
    # measured (median, p99, max): isotropic 7.4e-4, 1.3 %, 3.4 %; HG 6.9e-4, 1.1 %, 1.9 %;
    # HG with headlights 5.0e-4, 1.0 %, 1.9 %
    for g, ls, worst in ((0.0, lights, 0.05), (0.87, lights, 0.05), (0.87, lights[:6] + heads, 0.05)):
        ex = light_airlight_image((h, w), k, d, ls, 0.05, g=g, method="exact")
        tb = light_airlight_image((h, w), k, d, ls, 0.05, g=g)
        assert tb.dtype == np.float64 and tb.shape == (h, w, 3)
        rel = np.abs(tb - ex)[..., 1] / ex[..., 1]
        assert np.median(rel) < 1.5e-3 and np.quantile(rel, 0.99) < 0.025 and rel.max() < worst, \
            (g, np.median(rel), np.quantile(rel, 0.99), rel.max())
    full = light_airlight_image((h, w), k, d, lights, 0.05, cull=0.0)
    tb = light_airlight_image((h, w), k, d, lights, 0.05)
    sky = np.isinf(d)
    assert (np.abs(tb - full)[sky] <= 1e-3 * full[sky] + 1e-12).all()
    with pytest.raises(FogsimInputError, match="cull"):
        light_airlight_image((h, w), k, d, lights, 0.05, cull=1.0)


def test_hg_is_the_default_phase():
    assert NightConfig().phase == "hg"
    with pytest.raises(FogsimInputError, match="phase"):
        NightConfig(phase="mie")


def test_apsf_thickness_nodes_and_glow_into_out():
    """The glow's cached APSF nodes interpolate the APSF to 0.4 % of its peak; glow_image(out=)
    adds into the given image."""
    from fogsim.image.night import GLOW_CHORD_NODES, _apsf_profiles
    from fogsim.physics.apsf import apsf

    th = 2.0 * np.arcsin(np.linspace(0.0, 1.0, GLOW_CHORD_NODES))
    Ts = np.array([1.1, 1.6, 2.5, 4.0, 7.0, 15.0])
    got = _apsf_profiles(Ts, 0.87)
    want = apsf(th, Ts, 0.87)
    assert want.shape == (6, GLOW_CHORD_NODES)
    assert (np.abs(got - want).max(axis=1) <= 4e-3 * want.max(axis=1)).all()
    one = apsf(th, 2.5, 0.87)  # vectorised == scalar (up to the series' truncation, 1e-14)
    np.testing.assert_allclose(want[2], one, rtol=0, atol=1e-12 * one.max())
    _, d = _scene()
    g = glow_image((H, W), K, d, LIGHTS, 0.06)
    base = np.full((H, W, 3), 0.5)
    out = glow_image((H, W), K, d, LIGHTS, 0.06, out=base)
    assert out is base
    np.testing.assert_allclose(base, 0.5 + g, rtol=1e-6)


def test_glow_blur_and_surface():
    _, d = _scene()
    g = glow_image((H, W), K, d, LIGHTS, 0.06)
    u, v = 159.5 + 300 * 3 / 20, 89.5 - 300 * 4 / 20
    assert g[int(v), int(u), 1] == g[..., 1].max() or g[int(v), int(u), 1] > 0.5 * g[..., 1].max()
    assert glow_image((H, W), K, d, LIGHTS, 0.0).max() == 0
    img = np.zeros((H, W, 3), np.float32)
    img[90, 160] = 1.0
    for tau in (0.5, 3.0):
        out = multiple_scattering_blur(img, np.full((H, W), tau), 300.0)
        assert out.sum() == pytest.approx(3.0, rel=0.02)  # energy-conserving
    assert multiple_scattering_blur(img, np.full((H, W), 3.0), 300.0)[90, 160, 0] < \
        multiple_scattering_blur(img, np.full((H, W), 0.5), 300.0)[90, 160, 0]
    n = normals_from_depth(np.full((H, W), 30.0), K)
    assert n.shape == (H, W, 3) and np.allclose(np.linalg.norm(n, axis=-1), 1)
    rho = surface_attenuation(d, K, LIGHTS, 0.03)
    assert np.all((rho > 0) & (rho <= 1)) and rho[:60].min() == 1.0 and rho[150].max() < 1


def test_fog_image_night():
    z, _ = _scene()
    img = np.full((H, W, 3), 25, np.uint8)
    geo = ImageGeometry.from_depth(z, K)
    fog = Fog.from_mor(80.0)
    base = fog_image(img, geo, fog, PHYSICAL.with_(refine="none", airlight=0.05))
    cfg = NIGHT.with_(airlight=0.05, night=NightConfig(glow=False, blur=False, detect_lights=False))
    none = fog_image(img, geo, fog, cfg)
    np.testing.assert_allclose(none.foggy.astype(int), base.foggy.astype(int), atol=1)  # no lights
    lit = fog_image(img, geo, fog, cfg, lights=LIGHTS)
    assert lit.foggy.mean() > base.foggy.mean() + 2
    assert lit.parameters()["night_lights"] == len(LIGHTS)
    # detection through the preset: a saturated lamp in the image
    img2 = img.copy()
    img2[70:74, 200:204] = 255
    det = fog_image(img2, geo, fog, NIGHT.with_(airlight=0.05))
    assert det.parameters()["lights_detected"] == 1
    with pytest.raises(FogsimInputError, match="physical"):
        NIGHT.with_(mode="reference")


def test_cli_night_end_to_end(tmp_path, capsys):
    img = np.full((H, W, 3), 20, np.uint8)
    img[70:74, 200:204] = 255
    cv2.imwrite(str(tmp_path / "c.png"), img)
    z, _ = _scene()
    np.save(tmp_path / "z.npy", z)
    (tmp_path / "L.json").write_text(json.dumps([li.to_dict() for li in LIGHTS]))
    common = ["image", tmp_path / "c.png", "--depth", tmp_path / "z.npy", "--intrinsics",
              "300,300,159.5,89.5", "--mor", "80", "--json"]
    assert main([str(a) for a in common + ["--night", "-o", tmp_path / "n.png"]]) == 0
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rec["config"] == "night" and rec["lights_detected"] == 1
    assert main([str(a) for a in common + ["--lights", tmp_path / "L.json", "-o", tmp_path / "l.png"]]) == 0
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rec["night_lights"] == len(LIGHTS) and (tmp_path / "l.png").exists()
    (tmp_path / "bad.json").write_text(json.dumps([{"position_m": [0, 0, 1], "intensity_cd": "x"}]))
    rc = main([str(a) for a in common + ["--lights", tmp_path / "bad.json", "-o", tmp_path / "b.png"]])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "bad.json: light 0" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "b.png").exists()
