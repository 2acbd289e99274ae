"""fogsim.splat.render: EWA projection, compositing against an independent numpy reference, and
agreement with the ray caster on the procedural scene it was built from."""

import math

import numpy as np
import pytest

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.metrics.image import psnr
from fogsim.scene import CameraPose
from fogsim.splat.model import Splats, quaternion_to_matrix, rgb_to_sh_dc
from fogsim.splat.render import render_splats

from .conftest import off_pose

K = Intrinsics(fx=60.0, fy=60.0, cx=32.0, cy=16.0, width=65, height=33)
POSE = CameraPose((0.0, 0.0, 0.0))


def _one(pos, scale, color=(0.8, 0.2, 0.1), opacity=1.0, rot=(1.0, 0, 0, 0), label=None):
    return Splats([pos], [scale], [rot], [opacity], rgb_to_sh_dc([color])[:, None, :],
                  None if label is None else [label], "linear")


def test_single_splat_ewa_footprint():
    """An isotropic splat straight ahead: alpha = o exp(-r^2 / 2 (f^2 s^2 / z^2 + 0.3))."""
    s = _one((10.0, 0.0, 0.0), (0.2, 0.2, 0.2), opacity=0.5)
    r = render_splats(s, K, POSE)
    var = (60.0 * 0.2 / 10.0) ** 2 + 0.3
    for dc in (0, 1, 3):
        want = 0.5 * math.exp(-0.5 * dc * dc / var)
        assert r.alpha[16, 32 + dc] == pytest.approx(want, rel=1e-5)
    assert r.distance_m[16, 32] == pytest.approx(10.0, rel=1e-9)
    np.testing.assert_allclose(r.rgb_linear[16, 32], 0.5 * np.array([0.8, 0.2, 0.1]), rtol=1e-5)
    assert r.alpha[0, 0] == 0 and np.isinf(r.distance_m[0, 0])


def test_alpha_clamp_early_termination_and_median():
    """Opaque splats: alpha clamps at 0.99, a third splat behind two is never reached."""
    parts = [_one((d, 0.0, 0.0), (2.0, 2.0, 2.0), color=c, opacity=o, label=l)
             for d, c, o, l in ((10.0, (1, 0, 0), 1.0, 7), (12.0, (0, 1, 0), 0.9, 8),
                                (14.0, (0, 0, 1), 1.0, 9))]
    r = render_splats(Splats.concatenate(parts), K, POSE, background=(5.0, 5.0, 5.0))
    px = r.rgb_linear[16, 32]
    # red 0.99, green 0.01 * 0.9 (T = 1e-3); blue would make T = 1e-5 < 1e-4: not composited
    np.testing.assert_allclose(px, np.array([0.99, 0.009, 0.0]) + 0.001 * 5.0, rtol=1e-4, atol=1e-6)
    assert r.median_distance_m[16, 32] == pytest.approx(10.0, rel=1e-4)
    assert r.label_ids[16, 32] == 7


def test_flat_disc_distance_is_ray_plane_intersection():
    """A disc in the plane x = 10 (normal +x): every covered pixel's distance is 10 / cos."""
    q = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)  # local z -> world x
    s = _one((10.0, 0.0, 0.0), (3.0, 3.0, 0.003), rot=q)
    r = render_splats(s, K, POSE)
    dirs, _ = POSE.pixel_rays(K, 65, 33)
    m = r.alpha > 0.5
    assert m.sum() > 300
    np.testing.assert_allclose(r.distance_m[m], 10.0 / dirs[m][:, 0], rtol=1e-6)


def _reference(splats, k, pose, w, h, bg):
    """Independent per-pixel numpy implementation of the same equations (3DGS conventions)."""
    wc = pose.rotation().T
    t = (splats.positions_m - pose.position_m) @ wc.T
    cov = wc @ splats.covariances() @ wc.T
    colors = splats.colors(pose.position_m)
    items = []
    limx = 1.3 * max(k.cx + 0.5, w - 0.5 - k.cx) / k.fx
    limy = 1.3 * max(k.cy + 0.5, h - 0.5 - k.cy) / k.fy
    for i in range(len(splats)):
        x, y, z = t[i]
        if z <= 0.2:
            continue
        tx, ty = np.clip(x / z, -limx, limx) * z, np.clip(y / z, -limy, limy) * z
        j = np.array([[k.fx / z, 0, -k.fx * tx / z ** 2], [0, k.fy / z, -k.fy * ty / z ** 2]])
        c2 = j @ cov[i] @ j.T + 0.3 * np.eye(2)
        mid = 0.5 * (c2[0, 0] + c2[1, 1])
        rad = math.ceil(3 * math.sqrt(mid + math.sqrt(max(0.1, mid * mid - np.linalg.det(c2)))))
        u, v = k.fx * x / z + k.cx, k.fy * y / z + k.cy
        items.append((z, i, np.array([u, v]), np.linalg.inv(c2), rad))
    items.sort(key=lambda it: it[0])
    out = np.zeros((h, w, 3))
    alpha = np.zeros((h, w))
    for row in range(h):
        for col in range(w):
            T = 1.0
            c = np.zeros(3)
            tcx, tcy = col // 16, row // 16
            for z, i, m, con, rad in items:
                x0, x1 = int((m[0] - rad) / 16), int((m[0] + rad + 15) / 16)
                y0, y1 = int((m[1] - rad) / 16), int((m[1] + rad + 15) / 16)
                if not (max(0, x0) <= tcx < x1 and max(0, y0) <= tcy < y1):
                    continue
                d = m - (col, row)
                power = -0.5 * (con[0, 0] * d[0] ** 2 + con[1, 1] * d[1] ** 2) - con[0, 1] * d[0] * d[1]
                a = min(0.99, splats.opacity[i] * math.exp(power))
                if power > 0 or a < 1 / 255:
                    continue
                if T * (1 - a) < 1e-4:
                    break
                c += colors[i] * a * T
                T *= 1 - a
            out[row, col] = c + T * bg
            alpha[row, col] = 1 - T
    return out, alpha


def test_against_numpy_reference_random_splats():
    rng = np.random.default_rng(3)
    n = 40
    pos = np.column_stack([rng.uniform(4, 30, n), rng.uniform(-6, 6, n), rng.uniform(-3, 3, n)])
    sh = rng.normal(size=(n, 9, 3)) * 0.4  # degree 2: view-dependent colours
    s = Splats(pos, np.exp(rng.normal(size=(n, 3)) - 1.0), rng.normal(size=(n, 4)),
               rng.uniform(0.2, 1.0, n), sh, None, "linear")
    k = Intrinsics(fx=40.0, fy=44.0, cx=23.3, cy=14.1, width=48, height=30)
    pose = CameraPose((0.5, -0.2, 0.1), yaw_rad=0.05, pitch_rad=-0.03, roll_rad=0.02)
    r = render_splats(s, k, pose, background=(0.1, 0.2, 0.3))
    ref, alpha = _reference(s, k, pose, 48, 30, np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(r.alpha, alpha, atol=2e-5)
    np.testing.assert_allclose(r.rgb_linear, ref, atol=2e-5)


def test_quaternion_matches_covariance():
    q = np.array([[0.9, 0.1, -0.3, 0.2]])
    q /= np.linalg.norm(q)
    rm = quaternion_to_matrix(q)[0]
    np.testing.assert_allclose(rm @ rm.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rm) == pytest.approx(1.0)


def test_bad_inputs():
    s = _one((10.0, 0.0, 0.0), (0.2, 0.2, 0.2))
    with pytest.raises(FogsimInputError, match="splats"):
        render_splats("not splats", K, POSE)
    with pytest.raises(FogsimInputError, match="background"):
        render_splats(s, K, POSE, background=np.zeros((2, 2, 3)))
    with pytest.raises(FogsimInputError, match="render size"):
        render_splats(s, K, POSE, width=10, height=10)


# measured at 256 x 128 (stride 2): build view 18.9 dB, off view 16.2 dB; silhouettes (one
# sample spacing of edge blur) dominate the error, the bars leave ~1.5 dB of margin
BUILD_PSNR_DB = 17.0
OFF_PSNR_DB = 14.5


def test_agrees_with_ray_caster(built):
    p0 = built.poses[0]
    for pose, bar in ((p0, BUILD_PSNR_DB), (off_pose(p0), OFF_PSNR_DB)):
        ref = built.reference(pose)
        r = render_splats(built.splats, built.intrinsics, pose, background=built.background(pose))
        assert psnr(r.rgb_srgb, ref.rgb_srgb) > bar
        hit = np.isfinite(ref.distance_m) & np.isfinite(r.median_distance_m)
        rel = np.abs(r.median_distance_m[hit] / ref.distance_m[hit] - 1)
        assert np.median(rel) < 1e-3
        assert (r.label_ids == ref.label_ids).mean() > 0.9
    # the build view is reproduced better than a view the splats were not built from
    r0 = render_splats(built.splats, built.intrinsics, p0, background=built.background(p0))
    assert r0.alpha[np.isfinite(built.reference(p0).distance_m)].mean() > 0.99


def test_horizon_radiance_is_the_sky_at_the_horizon(built):
    """The airlight of a procedural scene: the sky's radiance just above the horizon, which a level
    camera sees on the row of the principal point (its horizon); it scales with the exposure."""
    import dataclasses

    import numpy as np

    from fogsim.scene import CameraPose

    pose = CameraPose(built.poses[0].position_m)  # level, looking along +x
    k = built.intrinsics
    bg = built.background(pose)
    row = bg[int(round(k.cy - k.pixel_origin))].astype(np.float64)  # elevation about 0
    h = built.horizon_radiance()
    assert h.shape == (3,) and (h > 0).all()
    assert np.all(row.min(0) * 0.8 <= h) and np.all(h <= row.max(0) * 1.25)
    twice = dataclasses.replace(built, exposure=2 * built.exposure)
    np.testing.assert_allclose(twice.horizon_radiance(), 2 * h, rtol=1e-12)
    zenith = built.background(CameraPose(pose.position_m, pitch_rad=1.4))
    assert not np.allclose(zenith.mean((0, 1)), h, rtol=0.05)  # the horizon, not any sky
