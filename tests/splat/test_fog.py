"""fogsim.splat.fog: exact fog through splats (properties, Koschmieder, the ray caster) and the
screen-space approximation."""

import math

import numpy as np
import pytest

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.metrics.image import psnr
from fogsim.physics import Fog
from fogsim.physics.field import FogField
from fogsim.physics.heterogeneous import ExponentialHeightFog
from fogsim.physics.transmittance import transmittance
from fogsim.scene import CameraPose
from fogsim.splat.fog import _rgb_ratios, render_fog
from fogsim.splat.model import Splats, rgb_to_sh_dc
from fogsim.splat.render import encode_srgb8, render_splats

K = Intrinsics(fx=60.0, fy=60.0, cx=32.0, cy=16.0, width=65, height=33)
POSE = CameraPose((0.0, 0.0, 1.5))
A = np.array([0.7, 0.75, 0.8])


def _disc(d, color=(0.9, 0.2, 0.1), opacity=1.0, size=40.0):
    q = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)  # a disc in the plane x = d
    return Splats([[d, 0.0, 1.5]], [[size, size, 0.01]], [q], [opacity],
                  rgb_to_sh_dc([color])[:, None, :], None, "linear")


def _media(scale=1.0):
    box = ((-50.0, -60.0, 0.0), (150.0, 60.0, 40.0))
    return [Fog.from_beta(0.02 * scale), ExponentialHeightFog(Fog.from_beta(0.05 * scale), 4.0),
            FogField.from_function(Fog.from_beta(0.03 * scale), lambda x, y, z: 1.0 + 0.8 * np.sin(x / 7.0)
                                   * np.exp(-z / 15.0), *box, shape=(20, 24, 40))]


@pytest.mark.parametrize("medium", [Fog.clear(), Fog.clear().with_(angstrom_exponent=1.3),
                                    ExponentialHeightFog(Fog.clear(), 5.0),
                                    ExponentialHeightFog(Fog.clear().with_(angstrom_exponent=1.3), 5.0)]
                         + [_media(1.0)[2].with_(density=np.zeros((20, 24, 40), np.float32))],
                         ids=["fog", "angstrom", "height", "height-angstrom", "field"])
def test_zero_density_is_the_clear_render_exactly(built, medium):
    p = built.poses[0]
    bg = built.background(p)
    r = render_fog(built.splats, medium, built.intrinsics, p, airlight=A, background=bg, method="exact")
    clear = render_splats(built.splats, built.intrinsics, p, background=bg)
    np.testing.assert_array_equal(r.foggy_rgb_linear, clear.rgb_linear)
    np.testing.assert_array_equal(r.rgb_linear, clear.rgb_linear)
    np.testing.assert_array_equal(r.transmittance, 1.0)


@pytest.mark.parametrize("d, mor", [(20.0, 50.0), (50.0, 50.0), (80.0, 300.0)])
def test_opaque_splat_gives_koschmieder(d, mor):
    """One disc at distance d (background = airlight): every pixel is c t + A (1 - t) of its
    clear colour, t = exp(-beta D) on the pixel's own ray distance D = d / cos."""
    fog = Fog.from_mor(mor)
    s = _disc(d)
    r = render_fog(s, fog, K, POSE, airlight=A, background=A, method="exact")
    dirs, _ = POSE.pixel_rays(K, 65, 33)
    dist = d / dirs[..., 0]
    t = transmittance(dist, fog.sigma_t_per_m)[..., None]
    want = r.rgb_linear * t + A * (1 - t)
    np.testing.assert_allclose(r.foggy_rgb_linear, want, rtol=2e-6, atol=2e-7)
    c = r.alpha[16, 32]
    assert c == pytest.approx(0.99)
    assert r.transmittance[16, 32] == pytest.approx(0.99 * math.exp(-fog.sigma_t_per_m * d), rel=1e-6)
    if d == mor:  # Koschmieder: at the MOR the contrast falls to 5 %
        assert r.transmittance[16, 32] / c == pytest.approx(0.05, rel=1e-6)


@pytest.mark.parametrize("kind", [0, 1, 2], ids=["fog", "height", "field"])
def test_monotone_in_density(built, kind):
    p = built.poses[0]
    bg = built.background(p)
    prev_t = prev_dev = None
    for scale in (0.25, 0.5, 1.0, 2.0):
        r = render_fog(built.splats, _media(scale)[kind], built.intrinsics, p, airlight=A, background=bg,
                       method="exact")
        dev = np.abs(r.foggy_rgb_linear - A).sum(axis=-1)
        if prev_t is not None:
            assert (r.transmittance <= prev_t + 1e-6).all()
            assert (r.transmittance < prev_t - 1e-4).mean() > 0.5
            # closer to the airlight (everywhere but in pixels that mix colours on both sides of
            # A, where the terms of sum_i w_i (c_i - A) exp(-tau_i) can cancel)
            assert (dev <= prev_dev + 1e-5).mean() > 0.99
            assert dev.mean() < prev_dev.mean()
        prev_t, prev_dev = r.transmittance, dev


def _ray_caster_fog(built, pose, medium):
    ref = built.reference(pose)
    bg = built.background(pose)
    dirs, _ = pose.pixel_rays(built.intrinsics, built.intrinsics.width, built.intrinsics.height)
    o = np.asarray(pose.position_m)
    sky = ~np.isfinite(ref.distance_m)
    t = np.exp(-medium.optical_depth_along(o, dirs, ref.distance_m))[..., None]
    t_inf = np.exp(-medium.optical_depth_along(o, dirs, np.full(sky.shape, np.inf)))[..., None]
    return np.where(sky[..., None], bg * t_inf + A * (1 - t_inf), ref.rgb_linear * t + A * (1 - t))


# measured (256 x 128, stride 2): homogeneous MOR 300/100/30 m 26.5/32.4/43.3 dB, height fog
# 33.7 dB; the clear view (no fog) is 18.9 dB: fog hides the splats' edge blur, so the bars rise
@pytest.mark.parametrize("medium, bar", [(Fog.from_mor(300.0), 25.0), (Fog.from_mor(100.0), 30.5),
                                         (Fog.from_mor(30.0), 41.0),
                                         (ExponentialHeightFog(Fog.from_mor(50.0), 5.0), 31.5)],
                         ids=["mor300", "mor100", "mor30", "height"])
def test_exact_form_matches_ray_caster_fog(built, medium, bar):
    p = built.poses[0]
    r = render_fog(built.splats, medium, built.intrinsics, p, airlight=A, background=built.background(p),
                   method="exact")
    ref = _ray_caster_fog(built, p, medium)
    assert psnr(encode_srgb8(r.foggy_rgb_linear), encode_srgb8(ref)) > bar


def test_table_matches_direct_optical_depth(built):
    """The tabulated tau of non-homogeneous media at the splats' distances vs the medium's own
    optical_depth_along (one disc: the pixel transmittance is alpha F(d) + (1 - alpha) F(inf))."""
    for medium in _media(1.0)[1:]:
        s = _disc(60.0, size=40.0)
        r = render_fog(s, medium, K, POSE, airlight=A, background=A, method="exact")
        dirs, _ = POSE.pixel_rays(K, 65, 33)
        o = np.asarray(POSE.position_m)
        f = np.exp(-medium.optical_depth_along(o, dirs, 60.0 / dirs[..., 0]))
        f_inf = np.exp(-medium.optical_depth_along(o, dirs, np.full((33, 65), np.inf)))
        want = r.alpha * f + (1 - r.alpha) * f_inf  # the disc, and the fog seen past its edge
        np.testing.assert_allclose(r.transmittance, want, atol=1.5e-3)  # measured max 7e-4


def test_angstrom_fog_is_bluer_and_greys_match():
    s = _disc(60.0)
    grey = render_fog(s, Fog.from_mor(80.0), K, POSE, airlight=1.0, method="exact")
    haze = render_fog(s, Fog.from_mor(80.0, angstrom_exponent=1.0), K, POSE, airlight=1.0, method="exact")
    g, h = grey.foggy_rgb_linear[16, 32], haze.foggy_rgb_linear[16, 32]
    assert h[1] == pytest.approx(g[1], rel=1e-6)       # 550 nm is the reference wavelength
    assert h[2] > g[2] and h[0] < g[0]                  # blue is extinguished more


def test_screen_space_vs_exact():
    """One opaque splat per pixel: the blend is nearly exact; semi-transparent splats and a
    finite depth clamp against the sky are where it fails."""
    fog = Fog.from_mor(200.0)
    near, far = _disc(20.0, (0.9, 0.1, 0.1), 1.0, size=1.0), _disc(90.0, (0.1, 0.9, 0.1), 1.0)
    for opacity, bar in ((1.0, 0.02), (0.5, 0.05)):
        front = _disc(20.0, (0.9, 0.1, 0.1), opacity, size=1.0)
        s = Splats.concatenate([front, far])
        ex = render_fog(s, fog, K, POSE, airlight=A, background=A, method="exact")
        ss = render_fog(s, fog, K, POSE, airlight=A, background=A, method="screen_space")
        err = np.abs(ex.foggy_rgb_linear - ss.foggy_rgb_linear).max()
        if opacity == 1.0:
            assert err > 0.0  # the disc's edge mixes two depths in one pixel
            centre = np.abs(ex.foggy_rgb_linear[16, 32] - ss.foggy_rgb_linear[16, 32]).max()
            assert centre < 0.02
        else:
            assert err > bar  # semi-transparent: one expected depth cannot attenuate both
    # the sky: exact airlight; a 500 m clamp lets the sky through at MOR 2 km
    thin = Fog.from_mor(2000.0)
    bg = np.array([0.2, 0.3, 0.9])
    ex = render_fog(near, thin, K, POSE, airlight=A, background=bg, method="exact")
    ss = render_fog(near, thin, K, POSE, airlight=A, background=bg, method="screen_space",
                    max_distance_m=500.0)
    np.testing.assert_allclose(ex.foggy_rgb_linear[0, 0], A, atol=1e-6)
    assert np.abs(ss.foggy_rgb_linear[0, 0] - A).max() > 0.1
    assert near is not None and far is not None


def test_bad_fog_inputs(built):
    p = built.poses[0]
    with pytest.raises(FogsimInputError, match="method"):
        render_fog(built.splats, Fog.from_mor(100.0), built.intrinsics, p, airlight=A, method="x")
    with pytest.raises(FogsimInputError, match="airlight"):
        render_fog(built.splats, Fog.from_mor(100.0), built.intrinsics, p, airlight=[1, 2], method="exact")
    with pytest.raises(FogsimInputError, match="medium"):
        render_fog(built.splats, 0.01, built.intrinsics, p, airlight=A, method="exact")


@pytest.mark.parametrize("mor", [20.0, 150.0, 1000.0])
def test_grey_fast_path_equals_the_per_channel_exp(built, mor):
    # grey homogeneous fog continues exp(-sigma d) across a splat's pixels by a Taylor step; a
    # (numerically) grey Angstrom fog takes the exact per-channel exp path: the two must agree
    p = built.poses[0]
    bg = built.background(p)
    fast = render_fog(built.splats, Fog.from_mor(mor), built.intrinsics, p, airlight=0.8, background=bg,
                      method="exact")
    slow = render_fog(built.splats, Fog.from_mor(mor, angstrom_exponent=1e-12), built.intrinsics, p,
                      airlight=0.8, background=bg, method="exact")
    assert np.abs(fast.foggy_rgb_linear - slow.foggy_rgb_linear).max() <= 2e-7 * max(
        1.0, float(np.abs(slow.foggy_rgb_linear).max()))
    assert np.abs(fast.transmittance - slow.transmittance).max() <= 2e-7


def test_grey_table_fast_path_equals_the_per_channel_exp(built):
    # tabulated media: the grey path continues exp(-tau) by a Taylor step, the numerically grey
    # Angstrom medium takes exp per channel; both read the same table
    p = built.poses[0]
    bg = built.background(p)
    fast = render_fog(built.splats, ExponentialHeightFog(Fog.from_mor(40.0), 8.0), built.intrinsics, p,
                      airlight=0.8, background=bg, method="exact")
    slow = render_fog(built.splats, ExponentialHeightFog(Fog.from_mor(40.0, angstrom_exponent=1e-12), 8.0),
                      built.intrinsics, p, airlight=0.8, background=bg, method="exact")
    assert np.abs(fast.foggy_rgb_linear - slow.foggy_rgb_linear).max() <= 2e-7 * max(
        1.0, float(np.abs(slow.foggy_rgb_linear).max()))


class _Tabulated:
    """A medium seen only through the FogMedium protocol (so render_fog tabulates it)."""

    def __init__(self, medium):
        self._m = medium

    def __getattr__(self, name):
        return getattr(self._m, name)


@pytest.mark.parametrize("medium, z_cam", [
    (ExponentialHeightFog(Fog.from_beta(0.05), 4.0), 1.5),
    (ExponentialHeightFog(Fog.from_beta(0.05), 4.0, top_m=2.5), 1.5),       # rays up leave the top
    (ExponentialHeightFog(Fog.from_beta(0.08), 6.0, ground_height_m=-1.0, top_m=3.0), 6.0),  # from above
    (ExponentialHeightFog(Fog.from_beta(0.05, angstrom_exponent=1.3), 3.0), 1.5)],
    ids=["plain", "top", "above-top", "angstrom"])
def test_height_fog_closed_form_equals_the_medium(medium, z_cam):
    """Height fog is evaluated in closed form per splat (no table): one disc, the transmittance is
    alpha F(d) + (1 - alpha) F(inf) with the medium's own optical depth, to rounding."""
    pose = CameraPose((0.0, 0.0, z_cam))
    s = Splats([[60.0, 0.0, 1.5]], [[40.0, 40.0, 0.01]], [(math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)],
               [1.0], rgb_to_sh_dc([(0.9, 0.2, 0.1)])[:, None, :], None, "linear")
    r = render_fog(s, medium, K, pose, airlight=A, background=A, method="exact")
    dirs, _ = pose.pixel_rays(K, 65, 33)
    o = np.asarray(pose.position_m)
    f = np.exp(-medium.optical_depth_along(o, dirs, 60.0 / dirs[..., 0]))
    f_inf = np.exp(-medium.optical_depth_along(o, dirs, np.full((33, 65), np.inf)))
    want = r.alpha * f + (1 - r.alpha) * f_inf
    assert np.ptp(want) > 0.05  # the case is not trivial
    np.testing.assert_allclose(r.transmittance, want, atol=2e-6)  # float32 output


@pytest.mark.parametrize("method", ["exact", "per_splat"])
def test_height_fog_seen_from_hundreds_of_scale_heights_up(method):
    """An aerial camera 800 scale heights above ground fog (H = 1 m): e^{h / H} overflows a
    float64, the optical depth to the ground (sigma H / |u_z|) must not be lost (it was: 0 or NaN)."""
    hf = ExponentialHeightFog(Fog.from_beta(0.05), 1.0)
    pose = CameraPose((0.0, 0.0, 800.0), pitch_rad=-math.pi / 2 + 0.05)
    s = Splats([[40.0, 0.0, 0.0]], [[8000.0, 8000.0, 0.01]], [(1.0, 0.0, 0.0, 0.0)], [1.0],
               rgb_to_sh_dc([(0.9, 0.2, 0.1)])[:, None, :], None, "linear")  # a disc on the ground
    r = render_fog(s, hf, K, pose, airlight=A, background=A, method=method)
    dirs, _ = pose.pixel_rays(K, 65, 33)
    o = np.asarray(pose.position_m)
    f = np.exp(-hf.optical_depth_along(o, dirs, 800.0 / -dirs[..., 2]))
    want = r.alpha * f + (1 - r.alpha) * np.exp(-hf.optical_depth_along(o, dirs, np.full((33, 65), np.inf)))
    hit = r.alpha > 0.98  # 3DGS caps a splat's alpha at 0.99
    assert hit.mean() > 0.5 and np.all(np.isfinite(r.foggy_rgb_linear)) and np.all(np.isfinite(r.transmittance))
    assert 0.9 < f[hit].min() < f[hit].max() < 0.96  # ~ exp(-0.05 / |u_z|): not trivial
    np.testing.assert_allclose(r.transmittance[hit], want[hit], atol=1.5e-2 if method == "per_splat" else 2e-6)  # per splat: one F_i


def test_height_fog_closed_form_agrees_with_the_table(built):
    p = built.poses[0]
    bg = built.background(p)
    hf = ExponentialHeightFog(Fog.from_mor(40.0), 8.0)
    exact = render_fog(built.splats, hf, built.intrinsics, p, airlight=A, background=bg, method="exact")
    tab = render_fog(built.splats, _Tabulated(hf), built.intrinsics, p, airlight=A, background=bg,
                     method="exact")
    assert np.abs(exact.transmittance - tab.transmittance).max() < 2e-3
    assert np.abs(exact.foggy_rgb_linear - tab.foggy_rgb_linear).max() < 2e-3
    assert np.abs(exact.transmittance - tab.transmittance).max() > 0  # two different code paths


def _stack(dists, opacity=0.3, size=40.0, seed=0):
    rng = np.random.default_rng(seed)
    cols = rng.uniform(0.05, 0.95, (len(dists), 3))
    return [_disc(float(d), tuple(c), opacity, size) for d, c in zip(dists, cols)], cols


@pytest.mark.parametrize("medium", [
    Fog.from_mor(150.0), Fog.from_mor(12.0), Fog.from_mor(60.0, angstrom_exponent=1.3),
    ExponentialHeightFog(Fog.from_beta(0.05), 4.0),
    ExponentialHeightFog(Fog.from_beta(0.05), 4.0, top_m=2.5),
    ExponentialHeightFog(Fog.from_beta(0.08, angstrom_exponent=1.0), 1.0)],
    ids=["mor150", "mor12", "angstrom", "height", "height-top", "height-thin-angstrom"])
def test_stacked_splats_match_the_per_splat_sum(medium):
    """Many semi-transparent discs per pixel, some within centimetres of each other (one distance
    cluster of the kernel's second-order expansion), some metres apart (several): the foggy colour
    equals sum_j w_j c_j F(d_j) + T_N F_inf bg + A (1 - sum_j w_j F_j - T_N F_inf), each F from the
    medium's own optical depth, to 1e-6 -- the clusters' neglected term is below that."""
    dists = np.sort(np.concatenate([20.0 + 0.013 * np.arange(8), 31.0 + 0.2 * np.arange(6),
                                    45.0 + 1.7 * np.arange(5)]))
    discs, cols = _stack(dists)
    bg = np.array([0.3, 0.4, 0.5])
    r = render_fog(Splats.concatenate(discs), medium, K, POSE, airlight=A, background=bg, method="exact")
    dirs, _ = POSE.pixel_rays(K, 65, 33)
    o = np.asarray(POSE.position_m)
    rho = np.asarray(_rgb_ratios(medium))  # Angstrom factors per channel (1 for grey fog)
    T = np.ones((33, 65))
    acc = np.zeros((33, 65, 3))
    wf = np.zeros((33, 65, 3))
    for s, c in zip(discs, cols):
        one = render_splats(s, K, POSE)
        a = one.alpha.astype(np.float64)
        dist = np.where(a > 0, one.distance_m, 0.0)
        tau = medium.optical_depth_along(o, dirs, dist)
        f = np.exp(-tau[..., None] * rho)
        w = (a * T)[..., None]
        acc += w * c * f
        wf += w * f
        T = T * (1 - a)
    assert T.min() > 1e-4  # no pixel stops early: every disc counts
    tau_inf = medium.optical_depth_along(o, dirs, np.full((33, 65), np.inf))
    f_inf = np.exp(-tau_inf[..., None] * rho)
    want = acc + T[..., None] * f_inf * bg + A * (1 - wf - T[..., None] * f_inf)
    np.testing.assert_allclose(r.foggy_rgb_linear, want, rtol=2e-7, atol=2e-7)
    assert np.abs(want - r.rgb_linear).max() > 0.05  # the fog matters


# --- method="per_splat": one transmittance per splat, to its centre, folded into its colour ---

@pytest.mark.parametrize("medium", [Fog.clear(), ExponentialHeightFog(Fog.clear(), 5.0),
                                    _media(1.0)[2].with_(density=np.zeros((20, 24, 40), np.float32))],
                         ids=["fog", "height", "field"])
def test_per_splat_zero_density_is_the_clear_render_exactly(built, medium):
    p = built.poses[0]
    bg = built.background(p)
    r = render_fog(built.splats, medium, built.intrinsics, p, airlight=A, background=bg, method="per_splat")
    np.testing.assert_array_equal(r.foggy_rgb_linear, r.rgb_linear)
    np.testing.assert_allclose(r.transmittance, 1.0, atol=1e-6)


@pytest.mark.parametrize("medium", [
    Fog.from_mor(150.0), Fog.from_mor(12.0), Fog.from_mor(60.0, angstrom_exponent=1.3),
    ExponentialHeightFog(Fog.from_beta(0.05), 4.0),
    ExponentialHeightFog(Fog.from_beta(0.08, angstrom_exponent=1.0), 1.0), _media(1.0)[2]],
    ids=["mor150", "mor12", "angstrom", "height", "height-thin-angstrom", "field"])
def test_per_splat_stacked_splats_match_the_centre_sum(medium):
    """Semi-transparent discs stacked on every pixel: the foggy colour is sum_j w_j c'_j + T_N
    (bg F_inf + A (1 - F_inf)) with c'_j = c_j F_j + A (1 - F_j), F_j the medium's transmittance
    to the disc's centre -- the exact form with one F per splat -- and the transmittance output
    sum_j w_j F_j + T_N F_inf (F_inf on every pixel at this focal length: its grid is about 5 mrad)."""
    from fogsim.splat.fog import background_transmittance, splat_fog_colors

    dists = np.sort(np.concatenate([20.0 + 0.013 * np.arange(4), 31.0 + 0.2 * np.arange(4),
                                    45.0 + 1.7 * np.arange(4)]))
    discs, cols = _stack(dists)
    bg = np.array([0.3, 0.4, 0.5])
    r = render_fog(Splats.concatenate(discs), medium, K, POSE, airlight=A, background=bg,
                   method="per_splat")
    o = np.asarray(POSE.position_m)
    rho = np.asarray(_rgb_ratios(medium))
    centres = np.array([[d, 0.0, 1.5] for d in dists])
    f = np.exp(-medium.optical_depth_along(o, (centres - o) / dists[:, None], dists)[:, None] * rho)
    fogged, f_fn = splat_fog_colors(cols, centres, o, medium, A)
    np.testing.assert_allclose(f_fn, f, rtol=1e-12)
    np.testing.assert_allclose(fogged, cols * f + A * (1 - f), rtol=1e-12)
    T = np.ones((33, 65))
    acc = np.zeros((33, 65, 3))
    wf = np.zeros((33, 65))
    for j, (s, c) in enumerate(zip(discs, cols)):
        a = render_splats(s, K, POSE).alpha.astype(np.float64)
        w = a * T
        acc += w[..., None] * (c * f[j] + A * (1 - f[j]))
        wf += w * f[j, 1]
        T = T * (1 - a)
    assert T.min() > 1e-4
    dirs, _ = POSE.pixel_rays(K, 65, 33)
    f_inf = np.exp(-medium.optical_depth_along(o, dirs, np.full((33, 65), np.inf))[..., None] * rho)
    grid = background_transmittance(medium, K, POSE, 65, 33)
    assert grid.shape == ((1, 1, 1, 3) if isinstance(medium, Fog) else (33, 65, 1, 3))
    want = acc + T[..., None] * (bg * f_inf + A * (1 - f_inf))
    np.testing.assert_allclose(r.foggy_rgb_linear, want, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(r.transmittance, wf + T * f_inf[..., 1], atol=1e-6)
    assert np.abs(want - r.rgb_linear).max() > 0.05  # the fog matters


def test_per_splat_is_exact_at_a_splats_centre_and_errs_off_it():
    """One opaque disc facing the camera: at its centre pixel the ray distance is the centre's, so
    per-splat fog equals the exact form; off the centre the exact form attenuates with the pixel's
    longer ray (d / cos), per-splat fog with d: the difference grows with the angle."""
    fog = Fog.from_mor(40.0)
    s = _disc(50.0, size=40.0)
    ex = render_fog(s, fog, K, POSE, airlight=A, background=A, method="exact")
    ps = render_fog(s, fog, K, POSE, airlight=A, background=A, method="per_splat")
    np.testing.assert_allclose(ps.foggy_rgb_linear[16, 32], ex.foggy_rgb_linear[16, 32], atol=1e-6)
    np.testing.assert_array_equal(ps.rgb_linear, ex.rgb_linear)
    err = np.abs(ps.foggy_rgb_linear - ex.foggy_rgb_linear).max(axis=-1)
    assert err[16, 60] > err[16, 45] > err[16, 33] and err[16, 60] > 1e-3


# measured (256 x 128 fixture, 8-bit sRGB PSNR against the exact form): MOR 300 / 100 / 30 m
# 49.8 / 47.2 / 48.7 dB, height fog 46.8 dB, field 48.9 dB (max 2-4 codes)
@pytest.mark.parametrize("medium, bar", [(Fog.from_mor(300.0), 48.0), (Fog.from_mor(100.0), 45.5),
                                         (Fog.from_mor(30.0), 47.0),
                                         (ExponentialHeightFog(Fog.from_mor(50.0), 5.0), 45.0),
                                         (_media(1.0)[2], 47.0)],
                         ids=["mor300", "mor100", "mor30", "height", "field"])
def test_per_splat_is_close_to_the_exact_form(built, medium, bar):
    p = built.poses[0]
    bg = built.background(p)
    ex = render_fog(built.splats, medium, built.intrinsics, p, airlight=A, background=bg, method="exact")
    ps = render_fog(built.splats, medium, built.intrinsics, p, airlight=A, background=bg, method="per_splat")
    np.testing.assert_array_equal(ps.rgb_linear, ex.rgb_linear)
    np.testing.assert_array_equal(ps.distance_m, ex.distance_m)
    np.testing.assert_array_equal(ps.label_ids, ex.label_ids)
    assert ps.label_ids is not None
    e8, p8 = encode_srgb8(ex.foggy_rgb_linear), encode_srgb8(ps.foggy_rgb_linear)
    assert psnr(p8, e8) > bar
    assert not np.array_equal(p8, e8)  # an approximation: it is not the exact form
    assert np.abs(ps.transmittance - ex.transmittance).max() < 0.05


def test_splat_fog_colors_refuses_bad_shapes():
    from fogsim.splat.fog import splat_fog_colors

    with pytest.raises(FogsimInputError, match=r"\(n, 3\)"):
        splat_fog_colors(np.ones((4, 3)), np.ones((5, 3)), np.zeros(3), Fog.from_mor(100.0), A)
    with pytest.raises(FogsimInputError, match="medium"):
        splat_fog_colors(np.ones((4, 3)), np.ones((4, 3)), np.zeros(3), 0.01, A)
    with pytest.raises(FogsimInputError, match="ratios"):
        splat_fog_colors(np.ones((4, 3)), np.ones((4, 3)), np.zeros(3), Fog.from_mor(100.0), A, ratios=[1.0])
    with pytest.raises(FogsimInputError, match="finite"):
        splat_fog_colors(np.full((4, 3), np.nan), np.ones((4, 3)), np.zeros(3), Fog.from_mor(100.0), A)


def test_per_splat_worker_thread_gives_the_inline_result(built, monkeypatch):
    """A FogField computes its per-splat optical depths on a worker thread while the splats are
    projected (numba allowed two threads); a medium seen only through the protocol runs inline:
    the same frame."""
    import threading

    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one CPU: numba allows one thread, so nothing runs on a worker")
    threads = []
    along = FogField.optical_depth_along

    def spy(self, *args, **kwargs):
        threads.append(threading.current_thread().name)
        return along(self, *args, **kwargs)

    monkeypatch.setattr(FogField, "optical_depth_along", spy)
    p = built.poses[0]
    bg = built.background(p)
    field = _media(1.0)[2]
    before = numba.get_num_threads()
    numba.set_num_threads(2)
    try:
        a = render_fog(built.splats, field, built.intrinsics, p, airlight=A, background=bg,
                       method="per_splat")
        b = render_fog(built.splats, _Tabulated(field), built.intrinsics, p, airlight=A, background=bg,
                       method="per_splat")
    finally:
        numba.set_num_threads(before)
    assert threads[0].startswith("fogsim-splat-fog") and threads[-1] == threading.current_thread().name
    np.testing.assert_array_equal(a.foggy_rgb_linear, b.foggy_rgb_linear)
    np.testing.assert_array_equal(a.transmittance, b.transmittance)


def test_per_splat_worker_errors_reach_the_caller(built, monkeypatch):
    def broken(self, *args, **kwargs):
        raise FogsimInputError("optical depth refused")

    monkeypatch.setattr(FogField, "optical_depth_along", broken)
    with pytest.raises(FogsimInputError, match="optical depth refused"):
        render_fog(built.splats, _media(1.0)[2], built.intrinsics, built.poses[0], airlight=A,
                   method="per_splat")


def test_colours_of_selected_splats_equal_those_of_the_subset(built):
    from fogsim.splat.render import splat_colors

    idx = np.arange(0, len(built.splats), 7)
    o = np.asarray(built.poses[0].position_m)
    np.testing.assert_array_equal(splat_colors(built.splats, o, idx),
                                  splat_colors(built.splats.subset(idx), o))


def test_the_default_method_is_per_splat(built):
    p = built.poses[0]
    bg = built.background(p)
    fog = ExponentialHeightFog(Fog.from_mor(60.0), 5.0)
    d = render_fog(built.splats, fog, built.intrinsics, p, airlight=A, background=bg)
    ps = render_fog(built.splats, fog, built.intrinsics, p, airlight=A, background=bg, method="per_splat")
    ex = render_fog(built.splats, fog, built.intrinsics, p, airlight=A, background=bg, method="exact")
    np.testing.assert_array_equal(d.foggy_rgb_linear, ps.foggy_rgb_linear)
    assert not np.array_equal(d.foggy_rgb_linear, ex.foggy_rgb_linear)
