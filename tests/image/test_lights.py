"""Single-scattered airlight of point and spot lights (Sun et al. 2005 and its quadrature
extension), the APSF, the slab transmittance, and the light sources (JSON, scene, detection)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import quad

from fogsim.camera import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image.light_detection import detect_lights
from fogsim.image.lights import LightSource, lights_from_scene, read_lights_json
from fogsim.physics.apsf import apsf, apsf_half_energy_angle
from fogsim.physics.point_airlight import (G_TABLE_SHAPE, _build_table, airlight_quadrature,
                                           cone_pieces, f_table, phase_g, phase_g_exact, phase_table,
                                           point_light_airlight, sun_f, sun_f_exact)
from fogsim.physics.slab import slab_reflectance, slab_transmittance

#: docs/night_fog.md#test-values (beta, D_sv, D_vp, gamma, L_a) for I0 = 1
SUN_TABLE = [(0.02, 10, 50, 0.3, 1.089479e-3), (0.05, 5, 100, 0.1, 1.762357e-2),
             (0.01, 30, 200, 1.0, 3.243732e-5), (0.1, 2, 10, 0.05, 1.949439e-1),
             (0.02, 10, 1e4, 0.3, 1.091493e-3)]


def _reference(beta, dsv, dvp, gamma, g=0.0, cone=None):
    """The defining integral by adaptive quadrature (x along the ray)."""
    s = np.array([dsv * math.cos(gamma), dsv * math.sin(gamma), 0.0])

    def f(x):
        p = np.array([x, 0.0, 0.0])
        v = p - s
        d = float(np.linalg.norm(v))
        cos_t = -v[0] / d  # propagation v/d, toward the camera -x
        ph = (1 - g * g) / (4 * math.pi * (1 + g * g - 2 * g * cos_t) ** 1.5)
        w = 1.0 if cone is None else cone(v / d)
        return beta * ph * w * math.exp(-beta * d) / d ** 2 * math.exp(-beta * x)

    pts = [dsv * math.cos(gamma)] if dsv * math.cos(gamma) < dvp else None
    return quad(f, 0.0, dvp, points=pts, epsabs=0, epsrel=1e-11, limit=400)[0]


@pytest.mark.parametrize("beta,dsv,dvp,gamma,want", SUN_TABLE)
def test_sun_table(beta, dsv, dvp, gamma, want):
    # exact F: the table's 7 digits; tabulated F: 5e-4 relative
    assert point_light_airlight(beta, dsv, dvp, gamma, exact=True) == pytest.approx(want, rel=1e-6)
    assert point_light_airlight(beta, dsv, dvp, gamma) == pytest.approx(want, rel=5e-4)
    q = airlight_quadrature(beta, [dsv * math.cos(gamma), dsv * math.sin(gamma), 0], [1, 0, 0], dvp)
    assert q == pytest.approx(want, rel=1e-6)


def test_f_limits_and_table_accuracy():
    v = np.linspace(0, math.pi / 2, 7)
    np.testing.assert_allclose(sun_f(0.0, v), v, atol=1e-12)
    np.testing.assert_allclose(sun_f_exact(0.0, v), v, atol=1e-12)
    assert np.all(sun_f(np.array([0.1, 3.0, 100.0]), 0.0) == 0)
    rng = np.random.default_rng(1)
    u = np.expm1(rng.uniform(0, math.log1p(64), 300))
    vv = rng.uniform(0.02, math.pi / 2, 300)
    np.testing.assert_allclose(sun_f(u, vv), sun_f_exact(u, vv), rtol=1e-3)


def test_f_table_near_u_zero():
    """F(u, pi/2) ~ pi/2 + u log u: the log(1 + u/u0) axis resolves it (the near field of a light
    and thin fog have A1 << 0.01)."""
    u = 10 ** np.linspace(-6, -1, 40)
    v = np.full(40, math.pi / 2 - 1e-3)
    np.testing.assert_allclose(sun_f(u, v), sun_f_exact(u, v), rtol=2e-4)


def test_hg_table_against_quadrature_and_g0_identity():
    """G_g(u, v) (the HG point light's closed form) against adaptive quadrature; the airlight of
    an HG point light from the table against the ray quadrature; g = 0 is F (the closed form)."""
    rng = np.random.default_rng(2)
    u = np.concatenate([np.expm1(rng.uniform(0, math.log1p(64), 200)), 10 ** rng.uniform(-6, -1, 50)])
    v = np.concatenate([rng.uniform(1e-4, math.pi / 2, 200), math.pi / 2 - 10 ** rng.uniform(-4, -0.5, 50)])
    for g, tol in ((0.87, 1e-4), (0.5, 1e-4), (-0.3, 1e-3)):  # measured 2.1e-5, 2.4e-5, 3.6e-4
        np.testing.assert_allclose(phase_g(u, v, g), phase_g_exact(u, v, g), rtol=tol)  # (g < 0: the
        # backward peak at v = pi/2, where the square-root axis is coarsest)
    np.testing.assert_allclose(phase_g_exact(u[:20], v[:20], 0.0), sun_f_exact(u[:20], v[:20]), rtol=1e-12)
    assert phase_table(0.0) == (f_table(), False)  # g = 0: the closed form's F itself
    g0 = _build_table(0.0, G_TABLE_SHAPE, True)  # the G builder at g = 0 on its own axis is F
    np.testing.assert_allclose(g0[:, -1], f_table()[:, -1], rtol=1e-5)  # 4e-6 at u ~ 2e-5: the last cell
    for beta, dsv, dvp, gam, _ in SUN_TABLE:
        assert point_light_airlight(beta, dsv, dvp, gam, g=0.0) == point_light_airlight(beta, dsv, dvp, gam)
    for g in (0.87, 0.3):
        for dvp in (math.inf, 30.0, 8.0):
            for gam in (2e-4, 1e-3, 0.01, 0.05, 0.3, 1.0, 2.5):
                light = [20 * math.cos(gam), 20 * math.sin(gam), 0]
                ref = airlight_quadrature(0.05, light, [1, 0, 0], dvp, g=g, nodes=400)
                assert point_light_airlight(0.05, 20, dvp, gam, g=g) == pytest.approx(float(ref), rel=5e-4)
        assert point_light_airlight(0.05, 20, 50.0, 0.3, g=g, exact=True) == pytest.approx(
            float(airlight_quadrature(0.05, [20 * math.cos(0.3), 20 * math.sin(0.3), 0], [1, 0, 0], 50.0, g=g)),
            rel=1e-9)
    # beyond the table (A1 > 64) an HG light is integrated by quadrature
    big = point_light_airlight(2.0, 40.0, 60.0, 1.2, g=0.87)
    assert big == pytest.approx(float(airlight_quadrature(2.0, [40 * math.cos(1.2), 40 * math.sin(1.2), 0],
                                                          [1, 0, 0], 60.0, g=0.87, nodes=400)), rel=1e-6)


def test_cone_pieces_against_full_range_quadrature():
    """A spot's ray cut at its cone crossings (outside: skipped; inner cone: weight 1; soft edge)
    against one fine rule over the whole ray with the weight at every node; with the table for
    the weight-1 pieces (the fast path); a ray that misses the cone is 0 at once."""
    rng = np.random.default_rng(3)
    err_q, err_t, missed = [], [], 0
    for t in range(150):
        light = rng.uniform([-10, -6, 2], [10, 1, 60])
        o = rng.normal(size=3)
        o[2] = abs(o[2]) + 0.5
        if t % 3 == 0:  # near the light's direction
            o = light / np.linalg.norm(light) + rng.normal(size=3) * 0.02
        axis = rng.normal(size=3) if t % 2 else np.array([rng.uniform(-.2, .2), rng.uniform(0, .2),
                                                           rng.choice([-1.0, 1.0])])
        cone = float(rng.choice([math.radians(10), math.radians(30), 1.0, 2.0]))
        kw = dict(g=float(rng.choice([0.0, 0.87])), spot_axis=axis, cone_half_angle_rad=cone,
                  falloff_rad=rng.uniform(0, 0.3) * cone)
        dvp = float(rng.choice([math.inf, rng.uniform(3, 80)]))
        ref = float(airlight_quadrature(0.05, light, o, dvp, nodes=3000, cone_split=False, **kw))
        pcs = cone_pieces(light, o, dvp, axis, cone, kw["falloff_rad"])
        if ref == 0:
            missed += 1
            assert len(pcs) == 0 and airlight_quadrature(0.05, light, o, dvp, **kw) == 0
            continue
        assert len(pcs) >= 1 and set(pcs[:, 2]) <= {1.0, 2.0} and np.all(np.diff(pcs[:, :2].ravel()) >= 0)
        err_q.append(abs(float(airlight_quadrature(0.05, light, o, dvp, nodes=48, **kw)) / ref - 1))
        err_t.append(abs(float(airlight_quadrature(0.05, light, o, dvp, nodes=48, table=True, **kw)) / ref - 1))
    assert missed > 20
    assert max(err_q) < 5e-4, max(err_q)  # measured 1.5e-4
    assert np.median(err_t) < 1e-4 and np.quantile(err_t, 0.95) < 2e-3 and max(err_t) < 0.03, \
        (np.median(err_t), max(err_t))  # a weight-1 piece far out on the ray: a small difference of G
    # a hard cone (a step in the integrand): the pieces are exact, one rule over the ray is not
    axis = np.array([0.0, -1.0, 0.0])
    kw = dict(g=0.8, spot_axis=axis, cone_half_angle_rad=math.radians(50), falloff_rad=0.0)
    light = [10 * math.cos(0.25), 10 * math.sin(0.25), 0]
    ref = _reference(0.03, 10, 80, 0.25, 0.8, lambda d: float(d @ axis >= math.cos(math.radians(50))))
    assert float(airlight_quadrature(0.03, light, [1, 0, 0], 80.0, **kw)) == pytest.approx(ref, rel=1e-5)
    unsplit = float(airlight_quadrature(0.03, light, [1, 0, 0], 80.0, nodes=400, cone_split=False, **kw))
    assert abs(unsplit / ref - 1) > 1e-4


def test_linear_in_intensity_and_in_beta_for_thin_fog():
    # thin fog: L_a -> beta I / (4 pi) int dx / d^2, linear in beta (A0 = beta^2 I/(2 pi T_sv sin g)
    # with T_sv = beta D_sv); the beta^2 of the paper's prefactor is not the thin-fog scaling
    a = point_light_airlight(0.01, 10, 40, 0.4, intensity=1.0)
    assert point_light_airlight(0.01, 10, 40, 0.4, intensity=7.0) == pytest.approx(7 * a, rel=1e-12)
    b1 = point_light_airlight(1e-5, 10, 40, 0.4, exact=True)
    b2 = point_light_airlight(2e-5, 10, 40, 0.4, exact=True)
    assert b2 / b1 == pytest.approx(2.0, rel=1e-3)


def test_airlight_grows_with_density_then_falls():
    betas = np.geomspace(1e-3, 3.0, 60)
    la = np.array([point_light_airlight(b, 20, 100, 0.3, exact=True) for b in betas])
    k = int(np.argmax(la))
    assert 0 < k < len(betas) - 1
    assert np.all(np.diff(la[: k + 1]) > 0) and np.all(np.diff(la[k:]) < 0)
    assert la[-1] < 1e-6 * la[k]  # extinguished: optical depth 60 to the light


def test_hg_quadrature_and_spot_against_reference():
    for g in (0.0, 0.5, 0.87):
        q = airlight_quadrature(0.03, [8 * math.cos(0.2), 8 * math.sin(0.2), 0], [1, 0, 0], 60.0, g=g,
                                nodes=96)
        assert q == pytest.approx(_reference(0.03, 8, 60, 0.2, g), rel=1e-6)
    # a spot pointing down (-y) with a soft cone, HG g = 0.8
    axis = np.array([0.0, -1.0, 0.0])
    cone, fall = math.radians(50), math.radians(10)
    co, ci = math.cos(cone), math.cos(cone - fall)

    def prof(d):
        c = float(d @ axis)
        if c >= ci:
            return 1.0
        if c <= co:
            return 0.0
        t = (c - co) / (ci - co)
        return t * t * (3 - 2 * t)

    q = airlight_quadrature(0.03, [10 * math.cos(0.25), 10 * math.sin(0.25), 0], [1, 0, 0], 80.0, g=0.8,
                            spot_axis=axis, cone_half_angle_rad=cone, falloff_rad=fall)
    assert q == pytest.approx(_reference(0.03, 10, 80, 0.25, 0.8, prof), rel=1e-5)  # pieces: smooth
    # a full cone is the point light
    full = airlight_quadrature(0.03, [10, 1, 0], [1, 0, 0], 50.0, spot_axis=axis)
    assert full == pytest.approx(point_light_airlight(0.03, math.hypot(10, 1), 50.0, math.atan2(1, 10),
                                                      exact=True), rel=1e-6)


def test_apsf_normalised_and_widens_with_thickness():
    th = np.linspace(0, math.pi, 40001)
    for T in (1.2, 2.0, 4.0):
        p = apsf(th, T, 0.87)
        assert np.trapezoid(p * 2 * math.pi * np.sin(th), th) == pytest.approx(1.0, abs=1e-3)
    widths = [apsf_half_energy_angle(T, 0.87) for T in (1.1, 1.5, 3.0, 8.0)]
    assert np.all(np.diff(widths) > 0)
    assert apsf_half_energy_angle(1.5, 0.95) < apsf_half_energy_angle(1.5, 0.5)  # forward: narrower


def test_slab_transmittance():
    assert slab_transmittance(0.0) == 1.0
    for tau in (0.5, 5.0, 50.0):
        assert slab_transmittance(tau, 1.0, 0.87, 0.7) + slab_reflectance(tau, 1.0, 0.87, 0.7) == \
            pytest.approx(1.0, abs=1e-9)
    ts = [slab_transmittance(t) for t in (1, 3, 10, 30)]
    assert np.all(np.diff(ts) < 0) and ts[0] > math.exp(-1)  # diffuse light gets through
    assert slab_transmittance(10, albedo=0.9) < slab_transmittance(10)
    # thick conservative Eddington limit: T -> (1/2 + 3 mu0 / 4) / (1 + 3/4 (1 - g') tau'), which
    # delta scaling makes (1/2 + 3 mu0 / 4) / (1 + 3/4 (1 - g) tau)
    assert slab_transmittance(200, 1.0, 0.87, 1.0) == pytest.approx(1.25 / (1 + 0.75 * 0.13 * 200), rel=0.02)


def test_lights_json_and_errors(tmp_path):
    p = tmp_path / "lights.json"
    p.write_text(json.dumps([{"position_m": [1, -2, 20], "intensity_cd": [3000, 2000, 1000]},
                             {"position_m": [0, -5, 10], "intensity_cd": 800, "kind": "spot",
                              "direction": [0, 2, 0], "cone_half_angle_deg": 60, "falloff_deg": 15}]))
    a, b = read_lights_json(p)
    assert a.kind == "point" and a.luminous_intensity_cd == pytest.approx(0.2126 * 3000 + 0.7152 * 2000 +
                                                                          0.0722 * 1000)
    assert b.direction == (0.0, 1.0, 0.0) and b.cone_half_angle_rad == pytest.approx(math.pi / 3)
    bad = {"[": "not valid JSON", json.dumps({"x": 1}): "missing field 'lights'",
           json.dumps([{"position_m": [0, 0, 1]}]): "light 0: missing field 'intensity_cd'",
           json.dumps([{"position_m": [0, 0], "intensity_cd": 1}]): "position_m",
           json.dumps([{"position_m": [0, 0, 1], "intensity_cd": -1}]): "intensity_cd",
           json.dumps([{"position_m": [0, 0, 1], "intensity_cd": 1, "colour": 1}]): "unknown field 'colour'",
           json.dumps([{"position_m": [0, 0, 1], "intensity_cd": 1, "kind": "spot"}]): "cone_half_angle_deg",
           json.dumps({"frame": "world", "lights": []}): "field 'camera'"}
    for text, msg in bad.items():
        p.write_text(text)
        with pytest.raises(FogsimInputError, match=str(p)) as exc:
            read_lights_json(p)
        assert msg in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(FogsimInputError, match="cannot read"):
        read_lights_json(tmp_path / "none.json")


def test_world_frame_json_and_scene_lights(tmp_path):
    from fogsim.scene.model import CameraPose, PointLight, SpotLight, StreetScene

    pose = CameraPose(position_m=(0.0, -1.75, 1.5))
    p = tmp_path / "l.json"
    p.write_text(json.dumps({"frame": "world", "camera": {"position_m": [0, -1.75, 1.5]},
                             "lights": [{"position_m": [20, -1.75, 5.5], "intensity_cd": 100}]}))
    (li,) = read_lights_json(p)
    np.testing.assert_allclose(li.position_m, (0.0, -4.0, 20.0), atol=1e-12)  # up is -y, forward z
    names = {f.name for f in PointLight.__dataclass_fields__.values()}
    ikey = "intensity_cd" if "intensity_cd" in names else "intensity_w_sr"
    sc = StreetScene(point_lights=(PointLight((20, -1.75, 5.5), **{ikey: (100, 100, 100)}),),
                     spot_lights=(SpotLight((10, 0, 6), (0, 0, -1), 1.0, **{ikey: (50, 50, 50)}),),
                     camera=pose)
    a, b = lights_from_scene(sc)
    np.testing.assert_allclose(a.position_m, (0.0, -4.0, 20.0), atol=1e-12)
    np.testing.assert_allclose(b.direction, (0.0, 1.0, 0.0), atol=1e-12)  # down in the camera frame
    assert b.kind == "spot"


def test_detection_finds_a_lamp_at_its_position():
    k = Intrinsics(500.0, 500.0, 160.0, 120.0)
    img = np.full((240, 320, 3), 15, np.uint8)
    z = np.full((240, 320), 40.0)
    # a lamp 25 m away at X = 2 m, Y = -1.5 m: pixel (160 + 40, 120 - 30)
    u, v = 160 + 500 * 2 / 25, 120 - 500 * 1.5 / 25
    img[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3] = 255
    z[int(v) - 3:int(v) + 4, int(u) - 3:int(u) + 4] = 25.0
    img[10:14, 10:14] = 255  # a bright patch on a non-light label
    labels = np.full((240, 320), 11, np.uint8)
    labels[int(v) - 3:int(v) + 4, int(u) - 3:int(u) + 4] = 19
    found = detect_lights(img, k, depth_m=z)
    assert len(found) == 2
    (li,) = detect_lights(img, k, depth_m=z, labels=labels)
    np.testing.assert_allclose(li.position_m, (2.0, -1.5, 25.0), atol=0.05)
    # 25 px of 2e5 cd/m^2 at 25 m, pixel solid angle 1/500^2
    assert li.luminous_intensity_cd == pytest.approx(25 * 2e5 / 500 ** 2 * li_dist2(li), rel=0.02)


def li_dist2(li: LightSource) -> float:
    return float(np.dot(li.position_m, li.position_m))
