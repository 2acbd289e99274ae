r"""Per-splat fog drawn by gsplat's CUDA rasteriser (optional: ``pip install fogsim[gsplat]`` on a
machine with CUDA).

The fog of ``method="per_splat"`` (:func:`fogsim.splat.fog.splat_fog_colors`) lives in the
splats' colours, so gsplat draws it without any change to its kernels: one
``gsplat.rasterization`` call composites six channels per splat, the clear colour :math:`c_i` and
the fogged one :math:`c_i F_i + A (1 - F_i)`; the background goes in behind the returned alpha,
:math:`T_N B` for the clear view and :math:`T_N (B F_\infty + A (1 - F_\infty))` for the foggy one
(:math:`F_\infty` exact per pixel, :func:`fogsim.splat.fog.background_transmittance` with stride 1).

Conventions (fogsim -> gsplat 1.5): world-to-camera ``viewmats`` from the pose (OpenCV camera
axes, as :mod:`fogsim.splat.render`); ``Ks`` with the principal point shifted by +0.5 px (gsplat
puts pixel (i, j)'s centre at (j + 0.5, i + 0.5), fogsim's ``pixel_origin=0`` at (j, i));
quaternions (w, x, y, z), linear scales and opacities as fogsim stores them; SH evaluated by
fogsim (``sh_degree=None``: the colours are final, linear); ``near_plane`` 0.2 m, ``eps2d`` 0.3,
``rasterize_mode="classic"`` (3DGS's forward pass, which :mod:`fogsim.splat.render` follows).

**Not run on this project's machines**: they have no CUDA. Its test
(``tests/splat/test_gsplat_backend.py``) compares it with fogsim's own per-splat render where
gsplat and CUDA are present, and is skipped elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.scene.model import CameraPose
from fogsim.splat.model import Splats

__all__ = ["GsplatFogRender", "gsplat_camera", "render_fog_gsplat"]


@dataclass(frozen=True)
class GsplatFogRender:
    """A view drawn by gsplat: (H, W, 3) float32 linear ``rgb_linear`` (clear) and
    ``foggy_rgb_linear``, (H, W) float32 ``alpha`` (:math:`1 - T_N`)."""

    rgb_linear: np.ndarray
    foggy_rgb_linear: np.ndarray
    alpha: np.ndarray


def gsplat_camera(intrinsics: Intrinsics, pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
    """gsplat's ``viewmats`` (4, 4) world-to-camera and ``Ks`` (3, 3) of a fogsim camera (module
    docstring: the principal point moves by +0.5 px to gsplat's pixel-centre convention).

    Examples
    --------
    >>> from fogsim.scene import CameraPose
    >>> v, k = gsplat_camera(Intrinsics(fx=100.0, fy=100.0, cx=31.5, cy=15.5), CameraPose())
    >>> (v[:3, :3] @ (1.0, 0.0, 0.0)).round(12).tolist(), float(k[0, 2]), float(k[1, 2])
    ([0.0, 0.0, 1.0], 32.0, 16.0)
    """
    wc = pose.rotation().T                                   # world -> camera (OpenCV axes)
    view = np.eye(4)
    view[:3, :3] = wc
    view[:3, 3] = -wc @ np.asarray(pose.position_m, np.float64)
    shift = 0.5 - intrinsics.pixel_origin
    k = np.array([[intrinsics.fx, 0.0, intrinsics.cx + shift],
                  [0.0, intrinsics.fy, intrinsics.cy + shift], [0.0, 0.0, 1.0]])
    return view, k


def _cuda_device(torch: Any, device: Any) -> Any:
    """``device`` as a ``torch.device`` of a CUDA device torch can use, else one line: gsplat's
    kernels exist only for CUDA (on another device gsplat 1.5 fails inside its JIT build)."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise FogsimInputError(f"render_fog_gsplat: device={device!r}: expected a torch CUDA device "
                               "such as 'cuda' or 'cuda:0'") from None
    if dev.type != "cuda":
        raise FogsimInputError(f"render_fog_gsplat: device={device!r}: gsplat's rasteriser runs only on "
                               "CUDA ('cuda', 'cuda:0'); use render_fog(..., method='per_splat') on "
                               "the CPU")
    if not torch.cuda.is_available():
        raise FogsimInputError("render_fog_gsplat: gsplat's rasteriser needs CUDA, and torch finds no "
                               "CUDA device here; use render_fog(..., method='per_splat') on the CPU")
    n = torch.cuda.device_count()
    if dev.index is not None and not dev.index < n:
        raise FogsimInputError(f"render_fog_gsplat: device={device!r}: torch finds {n} CUDA "
                               f"device{'s' if n != 1 else ''} (cuda:0 .. cuda:{n - 1})")
    return dev


def render_fog_gsplat(splats: Splats, medium: Any, intrinsics: Intrinsics | None = None,
                      pose: CameraPose | None = None, *, airlight: Any, width: int | None = None,
                      height: int | None = None, background: ArrayLike | None = None,
                      device: str = "cuda", near_m: float = 0.2) -> GsplatFogRender:
    """The clear and the foggy view (per-splat fog) from one ``gsplat.rasterization`` call.

    Parameters as :func:`fogsim.splat.fog.render_fog` (``method="per_splat"``, ``near_m`` its near
    plane); ``device``: the
    torch CUDA device gsplat runs on (``"cuda"``, ``"cuda:1"`` or a ``torch.device``).

    Raises
    ------
    FogsimInputError
        One line when gsplat or CUDA is missing, or ``device`` is not a CUDA device torch has
        (gsplat's kernels exist only for CUDA).
    """
    from fogsim.splat.fog import _airlight, _medium, background_transmittance, splat_fog_colors
    from fogsim.splat.render import _background, _camera, near_plane, splat_colors

    intrinsics, pose, w, h = _camera(splats, intrinsics, pose, width, height)
    near_m = near_plane(near_m)
    med = _medium(medium)
    air = np.asarray(_airlight(airlight), np.float64)
    bg = _background(background, h, w).astype(np.float64)
    try:
        import gsplat
        import torch
    except ImportError as e:
        raise FogsimInputError(f"render_fog_gsplat needs gsplat and torch (pip install "
                               f"'fogsim[gsplat]' on a machine with CUDA): {e}") from None
    device = _cuda_device(torch, device)
    org = np.asarray(pose.position_m, np.float64)
    colors = splat_colors(splats, org).astype(np.float64)
    fogged, _ = splat_fog_colors(colors, splats.positions_m, org, med, air)
    view, k = gsplat_camera(intrinsics, pose)

    def t(a: np.ndarray) -> Any:
        return torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32, device=device)

    out, alphas, _ = gsplat.rasterization(
        t(splats.positions_m), t(splats.rotations), t(splats.scales), t(splats.opacity),
        t(np.concatenate([colors, fogged], axis=1)), t(view[None]), t(k[None]), w, h,
        near_plane=near_m, eps2d=0.3, sh_degree=None, packed=False, rasterize_mode="classic",
        render_mode="RGB")
    out = out[0].detach().cpu().numpy().astype(np.float64)          # (H, W, 6)
    a = alphas[0, ..., 0].detach().cpu().numpy().astype(np.float64)  # (H, W)
    tn = (1.0 - a)[..., None]
    f_inf = background_transmittance(med, intrinsics, pose, w, h, stride=1)
    f_inf = np.broadcast_to(f_inf[:, :, 0, :], (h, w, 3))
    clear = out[..., :3] + tn * bg
    foggy = out[..., 3:] + tn * (bg * f_inf + air * (1.0 - f_inf))
    return GsplatFogRender(rgb_linear=clear.astype(np.float32), foggy_rgb_linear=foggy.astype(np.float32),
                           alpha=a.astype(np.float32))
