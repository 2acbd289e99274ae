"""fogsim.splat.gsplat_backend: the camera conventions handed to gsplat (checked here against
fogsim's own renderer), and the CUDA render itself where gsplat and CUDA exist (skipped
elsewhere: this project's machines and CI have no CUDA, so that test has not been run)."""

import math

import numpy as np
import pytest

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.physics import Fog
from fogsim.scene import CameraPose
from fogsim.splat.gsplat_backend import gsplat_camera, render_fog_gsplat
from fogsim.splat.model import Splats, rgb_to_sh_dc
from fogsim.splat.render import render_splats


def _cuda():
    try:
        import gsplat  # noqa: F401
        import torch
        return torch.cuda.is_available()
    except ImportError:
        return False


@pytest.mark.parametrize("origin", [0, 1])
def test_gsplat_camera_projects_where_fogsims_renderer_draws(origin):
    """A small round splat anywhere in view: its image's alpha-weighted centroid (fogsim's
    renderer) is where gsplat's pinhole model with these viewmats / Ks puts its centre, minus
    gsplat's half-pixel (pixel centres at j + 0.5), for a turned and tilted camera."""
    rng = np.random.default_rng(3)
    k = Intrinsics(fx=80.0, fy=75.0, cx=40.3 + origin, cy=20.6 + origin, pixel_origin=origin)
    pose = CameraPose((2.0, -1.0, 1.6), yaw_rad=0.3, pitch_rad=-0.1, roll_rad=0.05)
    view, kg = gsplat_camera(k, pose)
    for _ in range(5):
        pc = np.array([rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(8, 15)])  # camera frame
        pw = pose.rotation() @ pc + np.asarray(pose.position_m)
        s = Splats([pw], [[0.03, 0.03, 0.03]], [[1.0, 0, 0, 0]], [0.9],
                   rgb_to_sh_dc([[1.0, 1.0, 1.0]])[:, None, :], None, "linear")
        a = render_splats(s, k, pose, width=81, height=41).alpha.astype(np.float64)
        ys, xs = np.mgrid[0:41, 0:81]
        centroid = np.array([(a * xs).sum(), (a * ys).sum()]) / a.sum()
        cam = view[:3, :3] @ pw + view[:3, 3]
        np.testing.assert_allclose(cam, pc, atol=1e-9)
        uv = (kg @ cam)[:2] / cam[2] - 0.5       # gsplat pixel coordinates -> pixel centres at 0
        np.testing.assert_allclose(centroid, uv, atol=0.02)


def test_gsplat_missing_or_no_cuda_is_one_line():
    s = Splats([[10.0, 0.0, 1.5]], [[0.5, 0.5, 0.5]], [[1.0, 0, 0, 0]], [1.0],
               rgb_to_sh_dc([[0.5, 0.5, 0.5]])[:, None, :], None, "linear")
    if _cuda():
        pytest.skip("CUDA present: the render itself is tested below")
    import importlib.util

    match = "CUDA" if importlib.util.find_spec("gsplat") and importlib.util.find_spec("torch") else "gsplat"
    with pytest.raises(FogsimInputError, match=match) as e:
        render_fog_gsplat(s, Fog.from_mor(100.0), airlight=0.8, width=32, height=16)
    assert "\n" not in str(e.value)


@pytest.mark.skipif(not _cuda(), reason="gsplat with CUDA not available (this project's machines "
                                        "and CI have no CUDA)")
@pytest.mark.parametrize("medium", ["fog", "height"])
def test_gsplat_render_agrees_with_fogsims_per_splat_render(built, medium):  # pragma: no cover
    """The same splats, fog and camera through gsplat and through fogsim's own per-splat render.
    Not run on this project's machines (no CUDA); the bar is set from the conventions' agreement
    (same 3DGS forward pass; gsplat in float32), not measured."""
    from fogsim.metrics.image import psnr
    from fogsim.physics.heterogeneous import ExponentialHeightFog
    from fogsim.splat.fog import render_fog
    from fogsim.splat.render import encode_srgb8

    m = Fog.from_mor(80.0) if medium == "fog" else ExponentialHeightFog(Fog.from_mor(60.0), 6.0)
    p = built.poses[0]
    bg = built.background(p)
    a = np.array([0.7, 0.75, 0.8])
    ours = render_fog(built.splats, m, built.intrinsics, p, airlight=a, background=bg, method="per_splat")
    g = render_fog_gsplat(built.splats, m, built.intrinsics, p, airlight=a, background=bg)
    assert psnr(encode_srgb8(g.rgb_linear), encode_srgb8(ours.rgb_linear)) > 35.0
    assert psnr(encode_srgb8(g.foggy_rgb_linear), encode_srgb8(ours.foggy_rgb_linear)) > 35.0
    assert np.abs(g.alpha - ours.alpha).mean() < 0.01
    assert math.isfinite(float(g.foggy_rgb_linear.sum()))
