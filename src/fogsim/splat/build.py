r"""Splats of a procedural street: back-projected pixels of ray-cast views.

For every ``stride``-th pixel of each build view the ray caster (:func:`fogsim.scene.render_camera`
and :func:`fogsim.scene.cast_rays`) gives the hit point :math:`\mathbf{P}`, the surface normal
:math:`\mathbf{n}`, the shaded linear colour and the Cityscapes label. The splat is a flat disc on
the tangent plane that covers the pixel's footprint: with the pixel-step vectors of the ray
through the plane (unnormalised ray :math:`\mathbf{r} = R(x_n, y_n, 1)`, z-depth :math:`z`),

.. math:: \mathbf{e}_u = z\left(\mathbf{r}_u - \frac{\mathbf{n}\cdot\mathbf{r}_u}
   {\mathbf{n}\cdot\mathbf{r}}\,\mathbf{r}\right), \qquad
   \mathbf{r}_u = R\,(s/f_x, 0, 0)^T,

(and :math:`\mathbf{e}_v` likewise), the covariance is

.. math:: \Sigma = \sigma_f^2 (\mathbf{e}_u\mathbf{e}_u^T + \mathbf{e}_v\mathbf{e}_v^T)
   + (\epsilon\,\sqrt{|\mathbf{e}_u||\mathbf{e}_v|})^2\,\mathbf{n}\mathbf{n}^T,

:math:`\sigma_f` = ``footprint_sigma`` (in units of the sample spacing), :math:`\epsilon` =
``thickness``; each footprint vector is capped at ``max_elongation`` times the facing pixel size
(grazing road at the horizon). Scales and rotation come from its eigen-decomposition. Colours are
**linear** radiance times the build's exposure (``color_space="linear"``, unclipped: the sky and
lamps may exceed 1), SH degree 0. The sky is not splatted: it is the background
(:meth:`BuiltSplats.background`, the scene's sky radiance along each pixel ray, times the same
exposure), so a render of the splats compares pixel for pixel with the ray caster's view.

Later build views add splats only where the splats so far leave the pixel open (alpha < 0.5) or
put it at the wrong depth (median distance off by more than 5 % + 0.1 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_scalar
from fogsim.scene.model import CameraPose, StreetScene
from fogsim.splat.model import Splats, matrix_to_quaternion, rgb_to_sh_dc

__all__ = ["BuiltSplats", "splats_from_scene"]


@dataclass(frozen=True)
class BuiltSplats:
    """Splats built from a procedural scene, with what is needed to compare and light them.

    Attributes
    ----------
    splats : Splats
    scene : StreetScene
    intrinsics : Intrinsics
        The build camera (full resolution).
    poses : list of CameraPose
        The build views.
    exposure : float
        Factor on radiance (cd/m^2) of the colours and the background.
    lighting : str
        ``"day"`` or ``"night"``.
    """

    splats: Splats
    scene: StreetScene
    intrinsics: Intrinsics
    poses: list
    exposure: float
    lighting: str = "day"

    def background(self, pose: CameraPose, intrinsics: Intrinsics | None = None,
                   width: int | None = None, height: int | None = None) -> np.ndarray:
        """(H, W, 3) float32 linear sky radiance along the pixel rays of a view, times the exposure
        (the ray caster's sky, :meth:`fogsim.scene.sky.Sky.radiance`)."""
        k = intrinsics or self.intrinsics
        w = k.width if width is None else int_scalar(width, "width", lo=1)
        h = k.height if height is None else int_scalar(height, "height", lo=1)
        dirs, _ = pose.pixel_rays(k, w, h)
        return self._sky_radiance(dirs.reshape(-1, 3)).reshape(h, w, 3).astype(np.float32)

    def _sky_radiance(self, directions: np.ndarray) -> np.ndarray:
        """(N, 3) float64 radiance of the build's sky (day or night) along unit world directions
        (N, 3), times the exposure."""
        sky = self.scene.night_sky if self.lighting == "night" else self.scene.sky
        rad = sky.radiance(directions, np.asarray(self.scene.sun.direction, np.float64))
        return np.asarray(rad, np.float64) * self.exposure

    def horizon_radiance(self, elevation_deg: float = 1.0, n_azimuths: int = 72) -> np.ndarray:
        """(3,) linear radiance of the scene's sky at the horizon, times the exposure: the mean over
        ``n_azimuths`` directions ``elevation_deg`` above it (sun included in the sky model's
        brightening towards it, not its disc). Koschmieder's airlight is the horizon sky's radiance
        (objects in deep fog fade into it), so this is the airlight of a fog over this scene when
        none is given (``fogsim splat --airlight auto`` on a procedural street).

        ``n_azimuths`` is an int >= 1, ``elevation_deg`` a finite angle in [-90, 90] degrees."""
        n = int_scalar(n_azimuths, "n_azimuths", lo=1)
        el = np.radians(real_scalar(elevation_deg, "elevation_deg", lo=-90.0, hi=90.0,
                                    expected="a finite elevation in [-90, 90] degrees"))
        az = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        dirs = np.stack([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.full_like(az, np.sin(el))], 1)
        return self._sky_radiance(dirs).mean(axis=0)

    def reference(self, pose: CameraPose, intrinsics: Intrinsics | None = None,
                  width: int | None = None, height: int | None = None):
        """The ray caster's view (:func:`fogsim.scene.render_camera`) with the build's exposure."""
        from fogsim.scene.raycast import render_camera

        k = intrinsics or self.intrinsics
        return render_camera(self.scene, k, pose, width=k.width if width is None else width,
                             height=k.height if height is None else height,
                             exposure=self.exposure, lighting=self.lighting)


def _sub_intrinsics(k: Intrinsics, stride: int, w: int, h: int) -> tuple[Intrinsics, int, int, int]:
    off = stride // 2
    ws = len(range(off, w, stride))
    hs = len(range(off, h, stride))
    cx = (k.cx - k.pixel_origin - off) / stride
    cy = (k.cy - k.pixel_origin - off) / stride
    return Intrinsics(fx=k.fx / stride, fy=k.fy / stride, cx=cx, cy=cy, pixel_origin=0,
                      width=ws, height=hs), ws, hs, off


def _view_splats(scene: StreetScene, k: Intrinsics, pose: CameraPose, stride: int, exposure: float,
                 lighting: str, footprint_sigma: float, thickness: float, opacity: float,
                 max_elongation: float, shadows: bool) -> tuple[Splats, np.ndarray, np.ndarray, Intrinsics]:
    from fogsim.scene.raycast import cast_rays, render_camera

    ks, ws, hs, _ = _sub_intrinsics(k, stride, k.width, k.height)
    view = render_camera(scene, ks, pose, width=ws, height=hs, exposure=exposure, lighting=lighting,
                         shadows=shadows)
    dirs, _ = pose.pixel_rays(ks, ws, hs)
    d = dirs.reshape(-1, 3)
    org = np.asarray(pose.position_m, np.float64)
    hits = cast_rays(scene, org, d)
    t = view.distance_m.reshape(-1)
    keep = np.isfinite(t)
    rot = pose.rotation()
    # unnormalised rays and their per-sample steps (world frame)
    u = (np.arange(ws, dtype=np.float64) - ks.cx) / ks.fx
    v = (np.arange(hs, dtype=np.float64) - ks.cy) / ks.fy
    rc = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((hs, ws))), axis=-1).reshape(-1, 3)
    r = rc @ rot.T
    ru = rot @ np.array([1.0 / ks.fx, 0.0, 0.0])
    rv = rot @ np.array([0.0, 1.0 / ks.fy, 0.0])
    z = view.z_depth_m.reshape(-1)
    i = np.flatnonzero(keep)
    r, z, t_i = r[i], z[i], t[i]
    n = hits.normal[i].astype(np.float64)
    flip = np.einsum("ij,ij->i", n, r) > 0
    n[flip] *= -1.0
    nr = np.einsum("ij,ij->i", n, r)
    nr = np.where(np.abs(nr) < 1e-9, -1e-9, nr)
    facing = (z / math.sqrt(ks.fx * ks.fy))[:, None]
    cap = max_elongation * facing

    def step(rs: np.ndarray) -> np.ndarray:
        e = z[:, None] * (rs[None, :] - ((n @ rs) / nr)[:, None] * r)
        ln = np.linalg.norm(e, axis=1, keepdims=True)
        return e * np.minimum(1.0, cap / np.maximum(ln, 1e-12))

    eu, ev = step(ru), step(rv)
    thick = thickness * np.sqrt(np.linalg.norm(eu, axis=1) * np.linalg.norm(ev, axis=1))
    cov = footprint_sigma ** 2 * (eu[:, :, None] * eu[:, None, :] + ev[:, :, None] * ev[:, None, :])
    cov += (thick ** 2)[:, None, None] * n[:, :, None] * n[:, None, :]
    lam, vec = np.linalg.eigh(cov)
    neg = np.linalg.det(vec) < 0
    vec[neg, :, 0] *= -1.0
    scales = np.sqrt(np.maximum(lam, (1e-6 * facing) ** 2))
    quat = matrix_to_quaternion(vec)
    pos = org + d[i] * t_i[:, None]
    col = view.rgb_linear.reshape(-1, 3)[i].astype(np.float64)
    sh = rgb_to_sh_dc(col)[:, None, :]
    lab = view.label_ids.reshape(-1)[i]
    s = Splats(pos, scales, quat, np.full(i.size, opacity), sh, lab, "linear")
    return s, i, t_i, ks


def splats_from_scene(scene: StreetScene, poses: list[CameraPose] | CameraPose | None = None,
                      intrinsics: Intrinsics | None = None, *, width: int = 1024, height: int = 512,
                      stride: int = 2, exposure: float | str = "auto", lighting: str = "day",
                      footprint_sigma: float = 0.75, thickness: float = 0.02, opacity: float = 0.999,
                      max_elongation: float = 12.0, shadows: bool = True) -> BuiltSplats:
    """Splats of the visible surfaces of a procedural street (module docstring for the method).

    Parameters
    ----------
    scene : StreetScene
        E.g. :func:`fogsim.scene.generate_street_scene`.
    poses : CameraPose, list of CameraPose or None
        Build views (default the scene's camera).
    intrinsics : Intrinsics or None
        Build camera (default :func:`fogsim.scene.default_intrinsics` for ``width`` x ``height``).
    stride : int
        Every ``stride``-th pixel of each view becomes a splat (about W H / stride^2 splats a view).
    exposure : float or "auto"
        Factor on the radiance; ``"auto"``: the ray caster's auto exposure of the first view.
    lighting : {"day", "night"}
    footprint_sigma : float
        Gaussian standard deviation in units of the sample spacing (0.75: neighbours overlap so
        that an opaque surface leaves < 1 % of the background through).
    thickness : float
        Thickness of the discs relative to their size.
    opacity : float
        Splat opacity (3DGS clamps alpha at 0.99 anyway).
    max_elongation : float
        Cap of the footprint on grazing surfaces, in facing-pixel sizes.
    shadows : bool
        Shadows in the ray-cast colours.

    Returns
    -------
    BuiltSplats
    """
    from fogsim.scene.raycast import default_intrinsics, render_camera

    if not isinstance(scene, StreetScene):
        raise FogsimInputError(f"scene: expected a fogsim.scene.StreetScene, got {type(scene).__name__}")
    if poses is None:
        poses = [scene.camera]
    elif isinstance(poses, CameraPose):
        poses = [poses]
    poses = list(poses)
    if not poses or not all(isinstance(p, CameraPose) for p in poses):
        raise FogsimInputError("poses: expected one or more fogsim.scene.CameraPose")
    stride = int_scalar(stride, "stride", lo=1, expected="an integer >= 1")
    for name, val, lo, hi in (("footprint_sigma", footprint_sigma, 0.05, 5.0),
                              ("thickness", thickness, 1e-6, 1.0), ("opacity", opacity, 1e-3, 1.0),
                              ("max_elongation", max_elongation, 1.0, 1e4)):
        real_scalar(val, name, lo=lo, hi=hi, expected=f"a number in [{lo:g}, {hi:g}]")
    if intrinsics is None:
        intrinsics = default_intrinsics(width, height)
    if intrinsics.width is None or intrinsics.height is None:
        intrinsics = Intrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
                                intrinsics.pixel_origin, intrinsics.baseline_m, width, height)
    ws = len(range(stride // 2, intrinsics.width, stride))
    hs = len(range(stride // 2, intrinsics.height, stride))
    if ws == 0 or hs == 0:  # every stride-th pixel from stride // 2 on: none in a side
        raise FogsimInputError(f"stride={stride}: samples no pixel of the {intrinsics.width}x"
                               f"{intrinsics.height} build camera; expected a stride of at most "
                               f"{2 * min(intrinsics.width, intrinsics.height) - 1}")
    if isinstance(exposure, str):
        ks, ws, hs, _ = _sub_intrinsics(intrinsics, stride, intrinsics.width, intrinsics.height)
        exposure = render_camera(scene, ks, poses[0], width=ws, height=hs, exposure=exposure,
                                 lighting=lighting, shadows=shadows).exposure
    exposure = float(exposure)
    if not (math.isfinite(exposure) and exposure > 0):
        raise FogsimInputError(f"exposure={exposure!r}: expected a factor > 0 or 'auto'")
    parts: list[Splats] = []
    for pose in poses:
        s, idx, t, ks = _view_splats(scene, intrinsics, pose, int(stride), exposure, lighting,
                                     float(footprint_sigma), float(thickness), float(opacity),
                                     float(max_elongation), shadows)
        if parts:  # only what the splats so far leave open or put at the wrong depth
            from fogsim.splat.render import render_splats

            prev = render_splats(Splats.concatenate(parts), ks, pose)
            a = prev.alpha.reshape(-1)[idx]
            med = prev.median_distance_m.reshape(-1)[idx]
            need = (a < 0.5) | ~(np.abs(med - t) <= 0.05 * t + 0.1)
            s = s.subset(need)
        parts.append(s)
    splats = Splats.concatenate(parts)
    return BuiltSplats(splats=splats, scene=scene, intrinsics=intrinsics, poses=poses,
                       exposure=exposure, lighting=lighting)
