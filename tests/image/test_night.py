"""The night and dense-fog image model: the light airlight image (table vs exact), the lamps'
heads and their small-angle halo, glow, blur, surface attenuation, the NIGHT config through
fog_image, and the CLI end to end."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from fogsim import Fog
from fogsim.camera import Intrinsics
from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.image import (
    NIGHT,
    PHYSICAL,
    ImageGeometry,
    LightSource,
    NightConfig,
    fog_image,
)
from fogsim.image.night import (
    LightHeads,
    forward_halo_image,
    glow_image,
    head_light_sources,
    light_airlight_image,
    light_heads,
    light_heads_direct,
    lights_with_heads,
    multiple_scattering_blur,
    normals_from_depth,
    pixel_solid_angles,
    surface_attenuation,
)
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


def _head_scene():
    """A dark street 60 m deep, a sky above; a lamp head smaller than a pixel in front of the sky
    (the pixel's depth is the sky's), one on the wall and one hidden behind a near post."""
    h, w = 60, 80
    k = Intrinsics(80.0, 80.0, 39.5, 29.5)
    dist = np.full((h, w), 60.0)
    dist[:20] = np.inf
    J = np.full((h, w, 3), 0.3)
    lamps = [LightSource((-10.0, -8.0, 40.0), 1.0, kind="spot", direction=(0, 1, 0),
                         cone_half_angle_rad=1.0, name="lamp"),  # pixel (13.5, 19.5): sky behind
             LightSource((10.0, 2.0, 50.0), 1.0, name="wall lamp"),  # pixel (32.7, 55.5)
             LightSource((0.0, 0.0, 30.0), 100.0, name="hidden")]  # pixel (29.5, 39.5)
    J[13:15, 19:21] = 40.0  # a 2 x 2 px head at (13.5, 19.5)
    J[33, 55] = 25.0
    J[29:31, 39:41] = 50.0  # the lamp's pixels in front of the hidden light: a nearer post
    dist[27:33, 37:43] = 10.0
    J[45, 70] = 80.0  # a bright pixel no light is near
    return h, w, k, dist, J, lamps


def test_light_heads_finds_measures_and_attenuates_the_heads():
    h, w, k, dist, J, lamps = _head_scene()
    heads = light_heads(J, dist, k, lamps, threshold=5.0)
    assert isinstance(heads, LightHeads)
    own = heads.owner_map
    assert set(map(tuple, np.argwhere(own == 0))) == {(13, 19), (13, 20), (14, 19), (14, 20)}
    assert set(map(tuple, np.argwhere(own == 1))) == {(33, 55)}
    assert (own == 2).sum() == 0 and own[45, 70] == -1  # hidden; no light near
    np.testing.assert_allclose(heads.background[:2], 0.3)
    np.testing.assert_allclose(heads.radiance[13, 19], 39.7)
    om = pixel_solid_angles((h, w), k)
    np.testing.assert_allclose(heads.irradiance[0], 39.7 * om[13:15, 19:21].sum())
    np.testing.assert_allclose(heads.irradiance[2], 0.0)
    np.testing.assert_allclose(pixel_solid_angles((h, w), k, heads.rows, heads.cols), om[heads.rows, heads.cols])
    # direct light: the background at the pixel's depth, the head at its own
    beta = 0.05
    t = np.exp(-beta * dist)
    lin = J * t[..., None] + light_heads_direct(heads, t, beta)
    d0 = float(np.linalg.norm(lamps[0].position_m))
    assert lin[13, 19, 1] == pytest.approx(0.3 * t[13, 19] + 39.7 * np.exp(-beta * d0))
    assert lin[33, 55, 1] == pytest.approx(0.3 * t[33, 55] + 24.7 * np.exp(-beta * np.linalg.norm(lamps[1].position_m)))
    np.testing.assert_array_equal(lin[45, 70], J[45, 70] * t[45, 70])
    # no fog: t = 1 and e^0 = 1, nothing changes; the correction only touches the heads' pixels
    assert np.abs(light_heads_direct(heads, np.ones((h, w)), 0.0)).max() < 1e-12
    out = np.zeros((h, w, 3))
    assert light_heads_direct(heads, t, beta, out=out) is out and (np.abs(out).sum(-1) > 0).sum() == 5
    # 8-bit input: decoded around the lights, clipped pixels at the assumed luminance
    img8 = np.full((h, w, 3), 40, np.uint8)
    img8[13:15, 19:21] = 255
    h8 = light_heads(img8, dist, k, lamps[:1], threshold=0.9, saturated_linear=2e4)
    assert h8.radiance_px.shape == (4, 3) and h8.radiance_px[0, 1] == pytest.approx(2e4 - h8.background[0, 1])
    empty = light_heads(J, dist, k, [], threshold=5.0)
    assert empty.rows.size == 0 and empty.irradiance.shape == (0, 3)


def test_head_sources_add_only_what_the_lights_do_not_send():
    _, _, k, dist, J, lamps = _head_scene()
    heads = light_heads(J, dist, k, lamps, threshold=5.0)
    src = head_light_sources(heads, lamps)
    # the downward spot sends nothing toward the camera: its head adds all it shows
    d0 = float(np.linalg.norm(lamps[0].position_m))
    assert [s.name for s in src] == ["head of lamp", "head of wall lamp"]
    np.testing.assert_allclose(src[0].intensity_cd, heads.irradiance[0] * d0 * d0)
    # a point light as bright as its head (what detect_lights measures) gets nothing extra
    i1 = heads.irradiance[1] * np.linalg.norm(lamps[1].position_m) ** 2
    same = [lamps[0], LightSource(lamps[1].position_m, tuple(i1 * 1.0001), name="wall lamp"), lamps[2]]
    assert [s.name for s in head_light_sources(heads, same)] == ["head of lamp"]
    merged = lights_with_heads(heads, lamps)
    assert len(merged) == 4 and merged[1].kind == "point"  # the point's head joins it; the spot's is extra
    np.testing.assert_allclose(merged[1].intensity_cd, np.asarray(lamps[1].intensity_cd) + src[1].intensity_cd)
    assert merged[3].name == "head of lamp"


def test_forward_halo_image_energy_limits_and_exact_profile():
    """The halo splat: 0 without fog, its energy below the source's irradiance times the halo
    fraction (itself below the two-or-more-scatterings probability), and at full resolution equal
    to the exact profile at every pixel's angle."""
    from fogsim.camera.geometry import ray_directions
    from fogsim.physics.multiple_scattering import (
        forward_halo_fraction,
        forward_halo_profile,
    )

    h, w = 241, 241
    k = Intrinsics(300.0, 300.0, 120.0, 120.0)
    pos = np.array([[0.0, 0.0, 40.0]])
    E = np.array([[1.0, 2.0, 3.0]])
    assert forward_halo_image((h, w), k, pos, E, 0.0).max() == 0.0
    beta = 0.05
    halo = forward_halo_image((h, w), k, pos, E, beta, g=0.87, downsample=1)
    energy = float((halo[..., 0] * pixel_solid_angles((h, w), k)).sum())
    T = beta * 40.0
    frac = float(forward_halo_fraction(T, 0.87))
    assert energy <= frac <= 1 - np.exp(-T) * (1 + T)
    assert energy > 0.5 * frac  # the image holds the halo's core (+-0.38 rad)
    np.testing.assert_allclose(halo[..., 2] / halo[..., 0], 3.0, rtol=1e-5)
    dirs = ray_directions((h, w), k)
    th = np.arccos(np.clip(dirs[..., 2], -1, 1))
    exact = forward_halo_profile(th, T, 0.87, smoothing_rad=2.0 / 4096)
    ring = th > 0.01
    rel = np.abs(halo[..., 0] - exact)[ring] / exact[ring]
    assert np.quantile(rel, 0.99) < 0.01 and rel.max() < 0.02, (np.quantile(rel, 0.99), rel.max())
    # the coarse splat (downsample 4) keeps the energy
    coarse = forward_halo_image((h, w), k, pos, E, beta, g=0.87, downsample=4)
    assert float((coarse[..., 0] * pixel_solid_angles((h, w), k)).sum()) == pytest.approx(energy, rel=0.02)


def test_night_config_heads_and_halo():
    assert NightConfig().light_heads and NightConfig().multiple_scattering
    assert NIGHT.night.light_heads and NIGHT.night.multiple_scattering
    for bad in ({"head_threshold": 0.0}, {"head_size_m": -1.0}, {"halo_cut_rad": 2.0},
                {"head_saturated_nits": 0.0}):
        with pytest.raises(FogsimInputError):
            NightConfig(**bad)


def test_fog_image_night_heads_keep_a_sub_pixel_lamp_bright():
    """A saturated lamp smaller than its pixels in front of the sky: with the heads term it is
    attenuated by its own distance (30 m) and stays visible through MOR 60 m fog; without it the
    sky's transmittance (0) removes it. The halo brightens its surroundings."""
    z = np.full((H, W), np.inf)
    z[120:] = np.linspace(40.0, 6.0, H - 120)[:, None]
    img = np.full((H, W, 3), 10, np.uint8)
    img[59:61, 99:101] = 255
    li = LightSource(((99.5 - K.cx) / K.fx * 30.0, (59.5 - K.cy) / K.fy * 30.0, 30.0), 5.0)
    geo = ImageGeometry.from_depth(z, K)
    fog = Fog.from_mor(60.0)
    kw = {"detect_lights": False, "glow": False, "blur": False, "white_nits": 2000.0}  # nothing else clips
    off = NightConfig(**kw, light_heads=False, multiple_scattering=False)
    on = NightConfig(**kw)
    a = fog_image(img, geo, fog, NIGHT.with_(airlight=0.05, night=off), lights=[li]).foggy
    b = fog_image(img, geo, fog, NIGHT.with_(airlight=0.05, night=on), lights=[li])
    assert b.parameters()["night_light_heads"] == 1
    # the clipped head counts at the display white (a lower bound): e^(-beta 30 m) of it
    from fogsim.physics.color import linear_to_srgb

    want = 255 * float(linear_to_srgb(np.exp(-fog.sigma_t_per_m * 30.0)))
    assert abs(int(b.foggy[59, 99, 1]) - want) <= 12 and int(a[59, 99, 1]) < want - 60
    sat = fog_image(img, geo, fog, NIGHT.with_(airlight=0.05, night=NightConfig(**kw, head_saturated_nits=2e5)),
                    lights=[li]).foggy
    assert sat[59, 99].min() == 255  # at the detection's assumed 2e5 cd/m^2 it stays clipped
    # the halo brightens the lamp's surroundings a little, more than the airlight alone
    heads_only = fog_image(img, geo, fog, NIGHT.with_(airlight=0.05, night=NightConfig(
        **kw, multiple_scattering=False)), lights=[li]).foggy
    ring = np.ones((20, 20), bool)
    ring[8:12, 8:12] = False
    near_b, near_h = b.foggy[50:70, 90:110][ring].astype(int), heads_only[50:70, 90:110][ring].astype(int)
    assert near_b.max() < 255 and near_b.sum() > near_h.sum() and (near_b >= near_h).all()


def test_blur_with_zero_fog_is_the_identity_on_the_sky():
    # tau = 0 * inf was NaN on sky pixels, and the blur's blend mixed them (up to 157 codes)
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (32, 48, 3), dtype=np.uint8)
    k = Intrinsics(50.0, 50.0, 23.5, 15.5)
    d = np.full((32, 48), 15.0)
    d[:8] = np.inf
    r = fog_image(img, ImageGeometry.from_distance(d, k), Fog.clear(),
                  NIGHT.with_(night=NightConfig(blur=True)), lights=[])
    np.testing.assert_array_equal(r.foggy, img)


@pytest.mark.parametrize("nits", [1e-200, 1e300])
def test_white_nits_outside_any_scene_is_refused(nits):
    # 1e-200 cd/m^2 overflowed the image's scale into black pixels
    with pytest.raises(FogsimInputError, match="white_nits"):
        NightConfig(white_nits=nits)
