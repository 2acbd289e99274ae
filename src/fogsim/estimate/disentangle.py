r"""Fog/scene disentangling with depth: fit the medium and airlight across views, recover the
clear scene in closed form and render it back at any density (``docs/defog.md``).

(The module is ``fogsim.estimate.disentangle``, not ``fogsim.estimate.defog``: that name is the
function :func:`defog` of :mod:`fogsim.estimate`, which a submodule of the same name would hide.)

The 2.5-D counterpart of ScatterNeRF (Ramazzina et al., ICCV 2023), which separates fog and scene
with two MLPs and needs a GPU and days of training: here the scene is given by depth and poses,
the fog by a few parameters, and the fit is a robust least squares on a CPU in seconds. It is
*not* the NeRF method: it cannot fill pixels without depth or see behind occluders.

The model (single scattering with a constant source, which holds for any medium profile along
the ray: the in-scattered radiance :math:`\int S\,\sigma_t e^{-\tau}\,ds = S (1 - e^{-\tau})`
when the source :math:`S = A` is constant) is, for a scene point :math:`x` seen from view
:math:`v` at ray distance :math:`d_v`:

.. math:: I_v = J\,t_v + A\,(1 - t_v), \qquad t_v = e^{-\tau_v(\theta)}

with :math:`\tau_v` the medium's optical depth from the camera to :math:`x`
(:meth:`~fogsim.physics.fog.Fog.optical_depth_along`): homogeneous :math:`\tau = \beta d`, or the
exponential height profile :math:`\beta(z) = \beta_0 e^{-(z - z_g)/H}`
(:class:`~fogsim.physics.heterogeneous.ExponentialHeightFog`).

**Across views** a point seen at two or more distances identifies the fog without any image prior:
for fixed :math:`\theta` the model is linear in the airlight and the clear colours, and the
clear colour of each point is eliminated in closed form (variable projection, Golub & Pereyra
1973): :math:`J_k = \sum_v t_v (I_v - A(1 - t_v)) / \sum_v t_v^2` leaves the residual
:math:`r_v = y_v - A x_v` with :math:`y_v = I_v - t_v \sum_u t_u I_u / \sum_u t_u^2` and
:math:`x_v = (1 - t_v) - t_v \sum_u t_u (1 - t_u) / \sum_u t_u^2`, so :math:`A_c = \sum x y_c /
\sum x^2`. :math:`\theta` (:math:`\ln\beta`, and :math:`\ln H` for height fog) is found on a grid
of this profiled cost and refined by ``scipy.optimize.least_squares`` with the ``soft_l1`` loss,
:math:`A` profiled out at every step (outliers: occlusions, specular surfaces, wrong depth, are
also trimmed: points beyond the median + 4 MAD of the per-point residuals are dropped and the
fit repeated).

Correspondences come from the depth and poses: pixels of a reference view are lifted to the world
(:meth:`fogsim.scene.model.CameraPose.rotation`, OpenCV camera axes), projected into every other
view and kept where that view's own distance agrees (visible, not occluded).

**One image** with depth: no second distance of the same point; the density comes from
:func:`fogsim.estimate.density.estimate_fog` (its dark-channel prior, or the clear image when
given), homogeneous fog only.

The clear scene is :math:`J = (I - A(1 - t)) / t` where :math:`t \ge` ``t_min`` (elsewhere, and
at the sky, it is unknown: NaN in :attr:`DefogResult.clear_linear`, False in the mask).

References
----------
.. [1] A. Ramazzina, M. Bijelic, S. Walz, A. Sanvito, D. Scheuble, F. Heide, "ScatterNeRF: Seeing
   Through Fog with Physically-Based Inverse Neural Rendering", ICCV 2023.
.. [2] G. H. Golub, V. Pereyra, "The differentiation of pseudo-inverses and nonlinear least squares
   problems whose variables separate", SIAM J. Numer. Anal. 10(2), 1973.
.. [3] S. G. Narasimhan, S. K. Nayar, "Vision and the atmosphere", IJCV 48(3), 2002.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fogsim.physics.checks import as_generator, int_scalar
from fogsim.errors import FogsimInputError

MEDIA = ("homogeneous", "height")
#: log-spaced start grid of beta (1/m): MOR 30 km .. 6 m
_BETA_GRID = np.geomspace(1e-4, 0.5, 61)
_H_GRID = np.geomspace(2.0, 200.0, 15)
#: a known airlight may be at most this many times the brightest pixel (I >= A (1 - t): beyond
#: it the fog would be invisible, t >= 0.99, at every pixel; fit_medium refuses it)
_AIRLIGHT_MAX_RATIO = 100.0
#: ... and at least this fraction of it: below, the fog would add nothing the images can hold
#: (the airlight of a night scene is still ~1e-3 of its lamps), i.e. another scale than the images'
_AIRLIGHT_MIN_RATIO = 1e-6


@dataclass(frozen=True)
class View:
    """One foggy frame with metric depth and its camera.

    Parameters
    ----------
    image : ndarray (H, W, 3)
        Foggy image: linear float radiance (any scale), or uint8 / uint16 sRGB (decoded to linear).
    distance_m : ndarray (H, W)
        Ray distance (not z-depth) in metres: inf for the sky (no surface; with ``use_sky`` its
        pixels show the airlight), NaN or 0 where there is no measurement (depth holes). Neither
        is a correspondence.
    intrinsics : fogsim.camera.intrinsics.Intrinsics
    pose : fogsim.scene.model.CameraPose
        Camera in the world frame (x forward, y left, z up; OpenCV camera axes).
    """

    image: Any
    distance_m: Any
    intrinsics: Any
    pose: Any


@dataclass(frozen=True)
class MediumFit:
    """What :func:`fit_medium` found.

    Attributes
    ----------
    medium : Fog or ExponentialHeightFog
        The fitted medium (ground level for height fog).
    beta_per_m : float
        Extinction (homogeneous) or ground-level extinction (height), 1/m.
    mor_m : float
        ``ln(20) / beta_per_m``.
    scale_height_m : float or None
        Height fog's scale height.
    airlight_rgb : tuple of 3 floats
        In the images' linear scale.
    n_points, n_observations : int
        Scene points with >= 2 views used, and their observations.
    residual_rms : float
        RMS residual of the fit (the images' linear scale).
    distance_ratio_median : float
        Median over points of the largest over the smallest distance at which it is seen: the
        information the fit had (close to 1: the views barely differ, the fit is weak).
    method : str
        ``"multi_view"`` or ``"single_view"`` (:func:`fogsim.estimate.density.estimate_fog`).
    info : dict
        The fit's options and diagnostics; ``info["flags"]``: ``weak_signal`` (fewer than 10 % of
        the observations have a transmittance between 0.05 and 0.95 at the fit: the views do not
        constrain the density, e.g. dense fog in noisy frames) and ``beta_at_bound`` (beta at an
        end of the search range); the single-view route's are ``estimate_fog``'s flags.
    """

    medium: Any
    beta_per_m: float
    mor_m: float
    scale_height_m: float | None
    airlight_rgb: tuple[float, float, float]
    n_points: int
    n_observations: int
    residual_rms: float
    distance_ratio_median: float
    method: str
    info: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-ready summary (the medium by :meth:`stated`)."""
        return {"method": self.method, "beta_per_m": self.beta_per_m, "mor_m": self.mor_m,
                "scale_height_m": self.scale_height_m, "airlight_rgb": list(self.airlight_rgb),
                "medium": self.medium.stated(), "n_points": self.n_points,
                "n_observations": self.n_observations, "residual_rms": self.residual_rms,
                "distance_ratio_median": self.distance_ratio_median, **self.info}


@dataclass(frozen=True)
class DefogResult:
    """A frame without its fog.

    Attributes
    ----------
    clear_linear : ndarray (H, W, 3) float32
        :math:`(I - A(1 - t)) / t` in the image's linear scale; NaN where not recoverable.
    valid : ndarray (H, W) bool
        Finite depth and :math:`t \\ge` ``t_min``.
    transmittance : ndarray (H, W) float32
        :math:`t` of the fitted medium.
    """

    clear_linear: np.ndarray
    valid: np.ndarray
    transmittance: np.ndarray


# -- inputs ---------------------------------------------------------------------------------------

def _linear_image(img: Any, name: str) -> np.ndarray:
    from fogsim.physics.color import srgb_to_linear

    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] != 3:
        raise FogsimInputError(f"{name}: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if a.dtype == np.uint8:
        return srgb_to_linear(a.astype(np.float64) / 255.0)
    if a.dtype == np.uint16:
        return srgb_to_linear(a.astype(np.float64) / 65535.0)
    if a.dtype.kind != "f":
        raise FogsimInputError(f"{name}: expected float linear radiance or uint8/uint16 sRGB, got {a.dtype}")
    a = a.astype(np.float64)
    if not np.isfinite(a).all() or a.min() < 0:
        raise FogsimInputError(f"{name}: expected finite linear radiance >= 0")
    return a


def _distance(d: Any, shape: tuple, name: str) -> np.ndarray:
    a = np.asarray(d)
    if a.dtype.kind not in "fiu":
        raise FogsimInputError(f"{name}: expected a real (H, W) distance map in metres, got dtype {a.dtype}")
    z = a.astype(np.float64)
    if z.shape != tuple(shape[:2]):
        raise FogsimInputError(f"{name}: expected an (H, W) = {tuple(shape[:2])} distance map in metres, "
                               f"got shape {z.shape}")
    if np.any(z < 0):
        raise FogsimInputError(f"{name}: negative distances; expected metres >= 0 (inf: sky)")
    fin = np.isfinite(z) & (z > 0)
    if fin.sum() < 16:
        raise FogsimInputError(f"{name}: fewer than 16 pixels with a finite distance > 0")
    if float(np.median(z[fin])) < 0.5:
        raise FogsimInputError(f"{name}: median finite distance {float(np.median(z[fin])):.3g} m: "
                               "expected metric ray distance (not normalised or inverse depth)")
    return z


def _check_views(views: Any) -> list[tuple[np.ndarray, np.ndarray, Any, Any]]:
    from fogsim.camera.intrinsics import Intrinsics
    from fogsim.scene.model import CameraPose

    if isinstance(views, View) or not isinstance(views, (list, tuple)):
        raise FogsimInputError(f"views: expected a list of fogsim.estimate.View, got {type(views).__name__}")
    vs = list(views)
    if not vs:
        raise FogsimInputError("views: expected at least one View")
    out = []
    for i, v in enumerate(vs):
        if not isinstance(v, View):
            raise FogsimInputError(f"views[{i}]: expected a fogsim.estimate.View, got {type(v).__name__}")
        img = _linear_image(v.image, f"views[{i}].image")
        d = _distance(v.distance_m, img.shape, f"views[{i}].distance_m")
        if not isinstance(v.intrinsics, Intrinsics):
            raise FogsimInputError(f"views[{i}].intrinsics: expected a fogsim Intrinsics")
        if not isinstance(v.pose, CameraPose):
            raise FogsimInputError(f"views[{i}].pose: expected a fogsim CameraPose")
        out.append((img, d, v.intrinsics, v.pose))
    return out


# -- geometry -------------------------------------------------------------------------------------

def _rays_world(shape: tuple, intr: Any, pose: Any) -> np.ndarray:
    from fogsim.camera.geometry import ray_directions

    return ray_directions(shape[:2], intr) @ pose.rotation().T


def _project(points_w: np.ndarray, intr: Any, pose: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points -> (column, row) pixel coordinates (float) and distance from the camera."""
    rel = points_w - np.asarray(pose.position_m)
    pc = rel @ pose.rotation()  # world -> camera: R^T p
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.fx * pc[:, 0] / z + intr.cx - intr.pixel_origin
        v = intr.fy * pc[:, 1] / z + intr.cy - intr.pixel_origin
    return u, v, np.where(z > 0, np.linalg.norm(rel, axis=1), np.inf)


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    x0 = np.clip(np.floor(u).astype(np.int64), 0, w - 2)
    y0 = np.clip(np.floor(v).astype(np.int64), 0, h - 2)
    fx = np.clip(u - x0, 0, 1)[:, None]
    fy = np.clip(v - y0, 0, 1)[:, None]
    a = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    b = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return a * (1 - fy) + b * fy


def _smooth_pixels(img: np.ndarray, d: np.ndarray, colour_tolerance: float | None,
                   depth_tolerance: float) -> np.ndarray:
    """Pixels whose 3 x 3 neighbourhood has no depth edge and a colour within ``colour_tolerance``
    (relative to the pixel's brightness, per channel) of the pixel: where another view's bilinear
    sample of the same point shows the same colour, whatever its footprint."""
    h, w = d.shape
    ok = np.isfinite(d) & (d > 0)
    pad_i = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    pad_d = np.pad(np.where(ok, d, np.inf), 1, mode="edge")
    ref = np.maximum(img.mean(-1), 1e-12)[..., None]
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            if dy == 1 and dx == 1:
                continue
            ni = pad_i[dy:dy + h, dx:dx + w]
            nd = pad_d[dy:dy + h, dx:dx + w]
            with np.errstate(invalid="ignore"):
                if colour_tolerance is not None:
                    ok &= np.all(np.abs(ni - img) <= colour_tolerance * ref, axis=-1)
                ok &= np.abs(nd - d) <= 3 * depth_tolerance * d
    return ok


def _check_radius(value: Any, name: str) -> None:
    """A neighbourhood radius of :func:`same_surface_mean`: an int in [0, 8]."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= 8:
        raise FogsimInputError(f"{name}={value!r}: expected an int in [0, 8]")


def same_surface_mean(image: Any, distance_m: Any, radius_px: int = 1,
                      depth_tolerance: float = 0.02) -> np.ndarray:
    r"""Mean of each pixel's :math:`(2r + 1)^2` neighbourhood over the neighbours on its own
    surface: those whose distance is within ``depth_tolerance`` (relative) of the pixel's (sky
    with sky). A denoiser for Monte Carlo renders and noisy sensors that does not mix surfaces at
    depth edges; on a surface of constant transmittance the mean keeps :math:`I = J t + A (1 - t)`
    with :math:`J` the neighbourhood's mean colour, so the fog's parameters are unchanged while
    the noise variance falls by up to :math:`(2r + 1)^2`.

    Parameters
    ----------
    image : array_like (H, W, C)
    distance_m : array_like (H, W)
        Ray distance; ``inf`` for the sky; NaN or <= 0 pixels are averaged with nothing else.
    radius_px : int
        Neighbourhood radius (0: the image unchanged).
    depth_tolerance : float
        Relative distance difference of neighbours on one surface.

    >>> img = np.zeros((3, 4, 1)); img[:, 2:] = 1.0
    >>> d = np.full((3, 4), 10.0); d[:, 2:] = 20.0
    >>> same_surface_mean(img, d)[1, :, 0].tolist()   # the depth edge stays sharp
    [0.0, 0.0, 1.0, 1.0]
    """
    img = np.asarray(image, np.float64)
    d = np.asarray(distance_m, np.float64)
    if img.ndim != 3 or d.shape != img.shape[:2]:
        raise FogsimInputError(f"image {img.shape}, distance_m {d.shape}: expected (H, W, C) and (H, W)")
    _check_radius(radius_px, "radius_px")
    if radius_px == 0:
        return img.copy()
    r = int(radius_px)
    h, w = d.shape
    valid = np.isfinite(d) & (d > 0)
    sky = np.isposinf(d)
    pd = np.pad(np.where(valid | sky, d, np.nan), r, mode="constant", constant_values=np.nan)
    pi = np.pad(img, ((r, r), (r, r), (0, 0)), mode="edge")
    acc = np.zeros_like(img)
    n = np.zeros(d.shape)
    with np.errstate(invalid="ignore"):
        for dy in range(2 * r + 1):
            for dx in range(2 * r + 1):
                nd = pd[dy:dy + h, dx:dx + w]
                same = np.where(sky, np.isposinf(nd), np.abs(nd - d) <= depth_tolerance * d)
                if dy == r and dx == r:
                    same = np.ones(d.shape, bool)
                acc += np.where(same[..., None], pi[dy:dy + h, dx:dx + w], 0.0)
                n += same
    return acc / n[..., None]


def correspondences(views: Any, *, n_points: int = 6000, reference: int | None = None,
                    depth_tolerance: float = 0.02, colour_tolerance: float | None = 0.08,
                    rng: Any = 0) -> dict:
    """Scene points seen by two or more views, from depth and poses.

    Pixels of the reference view (default: the middle one) with a finite distance, in a smooth
    neighbourhood (no depth edge, colours within ``colour_tolerance`` of the pixel's: a texture
    edge seen at another footprint would show another colour) are lifted to the world, projected
    into every view and kept where that view's nearest-pixel distance agrees within
    ``depth_tolerance`` (relative; the point is visible there) and the 2 x 2 neighbourhood has no
    depth edge (bilinear colours do not mix surfaces).

    Returns
    -------
    dict
        ``I`` (P, V, 3) linear colours, ``origin`` (V, 3), ``dir`` (P, V, 3) unit rays from each
        camera to the point, ``dist`` (P, V) distances, ``seen`` (P, V) bool, ``points_m`` (P, 3),
        ``ref_pixel`` (P,) the flat index of each point's pixel in the reference view.
    """
    vs = _check_views(views) if not (views and isinstance(views[0], tuple)) else views
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 1:
        raise FogsimInputError(f"n_points={n_points!r}: expected an int >= 1")
    g = as_generator(rng)
    ref = len(vs) // 2 if reference is None else int(reference)
    if not 0 <= ref < len(vs):
        raise FogsimInputError(f"reference={reference!r}: expected a view index in [0, {len(vs) - 1}]")
    img0, d0, k0, p0 = vs[ref]
    ok = _smooth_pixels(img0, d0, colour_tolerance, depth_tolerance)
    idx = np.flatnonzero(ok.ravel())
    if idx.size > n_points:
        idx = np.sort(g.choice(idx, n_points, replace=False))
    rays = _rays_world(img0.shape, k0, p0).reshape(-1, 3)[idx]
    pts = np.asarray(p0.position_m) + rays * d0.ravel()[idx, None]
    P, V = len(pts), len(vs)
    I = np.zeros((P, V, 3))
    dist = np.full((P, V), np.inf)
    dirs = np.zeros((P, V, 3))
    seen = np.zeros((P, V), bool)
    origins = np.array([np.asarray(p.position_m, float) for _, _, _, p in vs])
    for j, (img, d, k, p) in enumerate(vs):
        h, w = d.shape
        u, v, r = _project(pts, k, p)
        inside = np.isfinite(r) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
        ui = np.clip(np.rint(u).astype(np.int64), 0, w - 1)
        vi = np.clip(np.rint(v).astype(np.int64), 0, h - 1)
        x0 = np.clip(np.floor(u).astype(np.int64), 0, w - 2)
        y0 = np.clip(np.floor(v).astype(np.int64), 0, h - 2)
        quad = np.stack([d[y0, x0], d[y0, x0 + 1], d[y0 + 1, x0], d[y0 + 1, x0 + 1]], 1)
        with np.errstate(invalid="ignore"):
            smooth = np.all(np.abs(quad - r[:, None]) <= 3 * depth_tolerance * r[:, None], axis=1)
            vis = inside & smooth & (np.abs(d[vi, ui] - r) <= depth_tolerance * r)
        seen[:, j] = vis
        dist[vis, j] = r[vis]
        I[vis, j] = _bilinear(img, u[vis], v[vis])
        rel = pts - origins[j]
        with np.errstate(invalid="ignore", divide="ignore"):
            dirs[:, j] = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    keep = seen.sum(1) >= 2
    return {"I": I[keep], "origin": origins, "dir": dirs[keep], "dist": dist[keep], "seen": seen[keep],
            "points_m": pts[keep], "ref_pixel": idx[keep]}


# -- the fit --------------------------------------------------------------------------------------

def _medium(kind: str, theta: np.ndarray, ground_height_m: float) -> Any:
    from fogsim.physics.fog import Fog
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    beta = float(math.exp(theta[0]))
    if kind == "homogeneous":
        return Fog(sigma_t_per_m=beta)
    return ExponentialHeightFog(Fog(sigma_t_per_m=beta), scale_height_m=float(math.exp(theta[1])),
                                ground_height_m=ground_height_m)


def _transmittance(kind: str, theta: np.ndarray, c: dict, ground_height_m: float) -> np.ndarray:
    """t of every observation; with ``c["eta"]`` (the wide-angle factor) exp(-eta tau)."""
    t = np.zeros(c["dist"].shape)
    s = c["seen"]
    eta = c["eta"][s] if "eta" in c else 1.0
    if kind == "homogeneous":
        t[s] = np.exp(-math.exp(theta[0]) * eta * c["dist"][s])
        return t
    med = _medium(kind, theta, ground_height_m)
    o = np.broadcast_to(c["origin"][None], c["dir"].shape)[s]
    t[s] = np.exp(-eta * med.optical_depth_along(o, c["dir"][s], c["dist"][s]))
    return t


def wide_angle_map(view: Any, phase_g: float, albedo: float = 1.0) -> np.ndarray:
    """The wide-angle factor ``eta`` (H, W) of a view's surfaces
    (:func:`fogsim.physics.multiple_scattering.wide_angle_factor` of
    :func:`fogsim.estimate.directional.surface_extent_rad`, pixel angle ``1 / fx``)."""
    from fogsim.estimate.directional import surface_extent_rad
    from fogsim.physics.multiple_scattering import wide_angle_factor

    _, d, k, _ = view if isinstance(view, tuple) else _check_views([view])[0]
    return wide_angle_factor(surface_extent_rad(d, 1.0 / k.fx), float(phase_g), albedo)


def _observation_eta(c: dict, vs: list, phase_g: float, albedo: float) -> np.ndarray:
    """eta of every (point, view) observation: the view's wide-angle map at its nearest pixel."""
    eta = np.ones(c["dist"].shape)
    for j, v in enumerate(vs):
        _, d, k, p = v
        h, w = d.shape
        u, vv, _ = _project(c["points_m"], k, p)
        ui = np.clip(np.rint(np.nan_to_num(u)).astype(np.int64), 0, w - 1)
        vi = np.clip(np.rint(np.nan_to_num(vv)).astype(np.int64), 0, h - 1)
        eta[:, j] = wide_angle_map(v, phase_g, albedo)[vi, ui]
    return eta


AIRLIGHT_MODELS = ("constant", "directional")


def airlight_basis(directions: np.ndarray, model: str) -> np.ndarray:
    r"""Basis functions of the airlight over world ray directions ``(..., 3)`` -> ``(..., K)``.

    ``"constant"``: :math:`A(\omega) = a_0` (K = 1, Koschmieder). ``"directional"``: real
    spherical harmonics up to degree 2 (K = 9, unnormalised: 1, x, y, z, xy, yz, xz, x^2 - y^2,
    3z^2 - 1): the single-scattered airlight of a distant sun in homogeneous fog is
    :math:`\sigma_s E_{sun} p(\omega \cdot \omega_{sun}) / \sigma_t` (1 - t) plus the sky's diffuse
    part, smooth in :math:`\omega`; degree 2 holds its broad shape (a forward peak narrower than
    ~60 degrees is only smoothed).
    """
    d = np.asarray(directions, np.float64)
    if model == "constant":
        return np.ones(d.shape[:-1] + (1,))
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([np.ones_like(x), x, y, z, x * y, y * z, x * z, x * x - y * y, 3 * z * z - 1], -1)


def _profile(t: np.ndarray, c: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Given t, eliminate J: (y (P, V, 3), X (P, V, K)) and the least-squares airlight
    coefficients (K, 3) (``c["Y"]``: the airlight basis of each observation)."""
    s = c["seen"]
    Y = c["Y"]
    tt = np.where(s, t, 0.0)
    st2 = np.maximum((tt * tt).sum(1), 1e-300)
    jbar = (tt[..., None] * c["I"]).sum(1) / st2[:, None]                 # sum t I / sum t^2
    ubar = ((tt * (1 - tt))[..., None] * Y).sum(1) / st2[:, None]         # sum t (1 - t) Y / sum t^2
    y = np.where(s[..., None], c["I"] - tt[..., None] * jbar[:, None], 0.0)
    X = np.where(s[..., None], (1 - tt)[..., None] * Y - tt[..., None] * ubar[:, None], 0.0)
    Xs, ys = X[s], y[s]
    sky = c.get("sky")
    if sky is not None and len(sky):  # sky pixels: t = 0, I = A(omega)
        Xs = np.concatenate([Xs, c["sky_Y"]])
        ys = np.concatenate([ys, sky])
    a = np.linalg.lstsq(Xs, ys, rcond=None)[0]
    return y, X, a


def _residuals(kind: str, theta: np.ndarray, a: np.ndarray | None, c: dict, gh: float) -> np.ndarray:
    t = _transmittance(kind, theta, c, gh)
    y, X, a_ls = _profile(t, c)
    aa = a_ls if a is None else np.asarray(a).reshape(-1, 3)
    r = (y - X @ aa)[c["seen"]].ravel()
    sky = c.get("sky")
    if sky is not None and len(sky):
        r = np.concatenate([r, (sky - c["sky_Y"] @ aa).ravel()])
    return r


def _subset(c: dict, keep: np.ndarray) -> dict:
    return {k: (v[keep] if k not in ("origin", "sky", "sky_Y") else v) for k, v in c.items()}


def _sky_samples(vs: list, n: int, g: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` pixels without a surface (infinite distance) of all views and their world ray
    directions: each shows the airlight in homogeneous fog that reaches to infinity
    (Koschmieder's sky)."""
    cols, dirs = [], []
    for img, d, k, p in vs:
        sky = np.isinf(d)
        cols.append(img[sky])
        dirs.append(_rays_world(img.shape, k, p)[sky])
    allc, alld = np.concatenate(cols), np.concatenate(dirs)
    if len(allc) > n:
        pick = g.choice(len(allc), n, replace=False)
        allc, alld = allc[pick], alld[pick]
    return allc, alld


def _point_rms(kind: str, theta: np.ndarray, a: np.ndarray, c: dict, gh: float) -> np.ndarray:
    """RMS residual of each point (its clear colour eliminated) at ``theta``, ``a``."""
    t = _transmittance(kind, theta, c, gh)
    y, X, _ = _profile(t, c)
    r = np.where(c["seen"][..., None], y - X @ np.asarray(a).reshape(-1, 3), 0.0)
    return np.sqrt((r * r).sum((1, 2)) / np.maximum(3 * c["seen"].sum(1), 1))


def _image_scale(vs: list) -> float:
    r"""The robust brightness scale :math:`s` the multi-view fit divides the images by: the
    power of two nearest the median over views of each view's 99th percentile of its linear
    values (the brightest pixel where that is 0; 1 for black views). A power of two keeps
    :math:`I / s` exact, so images that differ by a factor :math:`2^k` give the same fit bit
    for bit; any other factor changes the fit by no more than its tolerances."""
    q = float(np.median([np.percentile(img, 99) for img, _, _, _ in vs]))
    if not q > 0:
        q = max(float(img.max()) for img, _, _, _ in vs)
    if not (q > 0 and math.isfinite(q)):
        return 1.0
    return math.ldexp(1.0, min(max(round(math.log2(q)), -1000), 1000))


def _fit_once(kind: str, c: dict, a_given: np.ndarray | None, gh: float):
    """Grid start on the profiled soft-L1 cost, then soft-L1 least squares over theta with the
    airlight profiled out (least squares for each theta)."""
    from scipy import optimize

    scale0 = max(float(np.median(np.abs(c["I"][c["seen"]]))) * 0.02, 1e-12)

    def cost(theta: np.ndarray) -> float:
        r = _residuals(kind, theta, a_given, c, gh)
        return float(np.sum(np.sqrt(1 + (r / scale0) ** 2) - 1))  # soft_l1

    if kind == "homogeneous":
        grid = [np.array([math.log(b)]) for b in _BETA_GRID]
    else:
        grid = [np.array([math.log(b), math.log(hh)]) for b in _BETA_GRID[::2] for hh in _H_GRID]
    th0 = grid[int(np.argmin([cost(th) for th in grid]))]
    # variable projection: the airlight (linear) stays profiled out, only theta is iterated
    def fun(theta):
        return _residuals(kind, theta, a_given, c, gh)

    # the scale of the robust loss: the residual spread at the start (MAD), >= 0.2 % of the signal
    r0 = fun(th0)
    f_scale = max(1.4826 * float(np.median(np.abs(r0 - np.median(r0)))), scale0 / 10)
    sol = optimize.least_squares(fun, th0, loss="soft_l1", f_scale=f_scale, x_scale=1.0, max_nfev=100)
    if a_given is None:
        a = _profile(_transmittance(kind, sol.x, c, gh), c)[2]
    else:
        a = np.asarray(a_given, float).reshape(-1, 3)
    n_th = len(th0)
    return sol.x[:n_th], np.asarray(a, float), sol


#: Side of the reference-view tiles the multi-view bootstrap resamples, px: a block holds the
#: points whose noise a ``denoise_px`` mean (up to 8 px) and the bilinear samples share.
BOOT_TILE_PX = 8


def _bootstrap_multi_view(kind: str, c: dict, th: np.ndarray, sol: Any, a_given: np.ndarray | None,
                          gh: float, width: int, n_boot: int, g: np.random.Generator) -> np.ndarray:
    """The fit's parameters (ln beta[, ln H]) refitted on ``n_boot`` resamples of the points by
    tiles of the reference view (a block bootstrap: neighbouring points share noise and texture),
    each from the fit's solution with the same robust loss and scale."""
    from scipy import optimize

    px = np.asarray(c["ref_pixel"])
    tile = (px // width) // BOOT_TILE_PX * (width // BOOT_TILE_PX + 1) + (px % width) // BOOT_TILE_PX
    _, inv = np.unique(tile, return_inverse=True)
    order = np.argsort(inv, kind="stable")
    starts = np.searchsorted(inv[order], np.arange(inv.max() + 1))
    members = np.split(order, starts[1:])
    r0 = sol.fun
    f_scale = max(1.4826 * float(np.median(np.abs(r0 - np.median(r0)))), 1e-12)
    out = []
    for _ in range(int(n_boot)):
        pick = g.integers(0, len(members), len(members))
        cc = _subset(c, np.concatenate([members[i] for i in pick]))
        res = optimize.least_squares(lambda t: _residuals(kind, t, a_given, cc, gh), th, loss="soft_l1",
                                     f_scale=f_scale, x_scale=1.0, max_nfev=30)
        out.append(res.x)
    return np.asarray(out)


def fit_medium(views: Any, *, medium: str = "homogeneous", airlight: Any = None, n_points: int = 6000,
               reference: int | None = None, ground_height_m: float = 0.0, clear: Any = None,
               use_sky: bool | None = None, colour_tolerance: float | None = 0.08,
               airlight_model: str = "constant", phase_g: float | None = None, albedo: float = 1.0,
               denoise_px: int = 0, ci: str = "auto", n_boot: int | None = None, rng: Any = 0,
               **single_view_options: Any) -> MediumFit:
    """Fit the fog medium and the airlight to foggy views with depth (module docstring).

    Parameters
    ----------
    views : sequence of View
        Two or more views of a static scene in the same fog (a sequence), or one view. Linear
        frames of any brightness scale give the same fit: it runs on the frames (and a given
        airlight) divided by a power of two near their 99th percentile, and scales the airlight
        and the residual back (:func:`_image_scale`).
    medium : {"homogeneous", "height"}
        Homogeneous fog (beta) or exponential height fog (ground beta and scale height).
    airlight : 3 floats, optional
        A known airlight (linear, > 0 and at most 100 x the brightest pixel of the views: every
        pixel is :math:`I \\ge A (1 - t)`); fitted otherwise.
    n_points : int
        Reference-view pixels tried as correspondences (>= 1; the fit needs >= 50 of them seen
        in two views).
    reference : int, optional
        Index of the view whose pixels seed the correspondences (default the middle one).
    ground_height_m : float
        Height of the ground for height fog (world z).
    use_sky : bool, optional
        Take pixels without a surface (infinite distance) as direct views of the airlight
        (:math:`t = 0`); default True for homogeneous fog with the constant airlight (Koschmieder's
        sky at infinity), False for height fog and for the directional airlight. Switch it off
        where the sky is not fogged out (thin fog under a clear sky) or where the fog near the
        cameras is lit differently from the fog the sky shows: across views the fit measures the
        source of the path *next to the cameras* (moving a camera adds or removes path there), while
        a sky pixel shows the radiance of the whole path, e.g. the sun-lit fog above a street
        canyon, 1.3-2.6x brighter than the canyon's own in the path-traced streets of
        ``docs/defog.md`` (with the sky the fit reads beta 10-75 % low there).
    airlight_model : {"constant", "directional"}
        The airlight as one colour (Koschmieder) or a smooth function of the world ray direction
        (:func:`airlight_basis`: degree-2 spherical harmonics; sun-lit, forward-scattering fog).
        ``MediumFit.airlight_rgb`` is then the median over the observed directions and
        ``info["airlight_coefficients"]`` the (9, 3) coefficients; :func:`defog` uses them.
    phase_g, albedo : float or None, float
        Multi-view: the fog's HG asymmetry for the wide-angle extinction of extended surfaces
        (:func:`wide_angle_map`: each observation's transmittance is ``exp(-eta tau)``;
        0.87 for fog droplets; :func:`defog` then uses the same factor); None: plain
        Koschmieder (fogsim's own 2-D fog). See ``docs/estimate.md#path-traced-fog``.
    colour_tolerance : float or None
        Correspondences only where the reference view's 3 x 3 neighbourhood is this smooth
        (relative colour change, :func:`correspondences`); None: no colour check (noisy images,
        e.g. a path-traced view at a few hundred spp, where the robust trimming alone has to
        reject texture edges).
    clear : ndarray, optional
        Single view only: its clear image (passed to :func:`~fogsim.estimate.density.estimate_fog`).
    denoise_px : int
        Multi-view: fit on each view's :func:`same_surface_mean` of this radius (0: the images as
        they are; the dehazed output of :func:`defog` never is). For noisy views (a path-traced
        view at ~1000 spp keeps 30-50 % noise per pixel, which biases the fit: the clear colour of
        each point is fitted from the same noisy samples), at the cost of texture mixed within a
        surface. Recorded in ``info``.
    ci : {"auto", "bootstrap", "none"}
        Multi-view: ``"bootstrap"`` adds a 95 % interval of beta (and of the scale height) to
        ``info`` (``beta_ci95``, ``scale_height_ci95``): the fit repeated on ``n_boot`` resamples of
        the points by 8 x 8 px tiles of the reference view (neighbouring points share noise), about
        as long again as the fit for 50 resamples. It is the precision of the fit given its
        points' noise, not the model's error (docs/defog.md: on path-traced views the interval
        held the truth in 4 of 6 renders). ``"auto"``: none for several views (the fit's cost), the
        single-view estimator's default for one. One view: passed to
        :func:`~fogsim.estimate.density.estimate_fog`.
    n_boot : int, optional
        Resamples of ``ci="bootstrap"`` (>= 10; default 50 for several views, the single-view
        estimator's 200 for one).
    rng : int or numpy.random.Generator
        Seeds the choice of correspondence pixels and the bootstrap's resamples.
    **single_view_options
        Passed to :func:`~fogsim.estimate.density.estimate_fog` for a single view.

    Returns
    -------
    MediumFit

    Raises
    ------
    FogsimInputError
        Bad views, an unknown medium, too few correspondences (views that do not overlap or
        depth and poses that disagree), or a single view with ``medium="height"``.
    """
    if medium not in MEDIA:
        raise FogsimInputError(f"medium={medium!r}: expected one of {', '.join(MEDIA)}")
    vs = _check_views(views)
    a_given = None
    if airlight is not None:
        a_given = np.asarray(airlight, dtype=np.float64).reshape(-1)
        if a_given.size == 1:
            a_given = np.repeat(a_given, 3)
        if a_given.size != 3 or not np.all(np.isfinite(a_given)) or np.any(a_given <= 0):
            raise FogsimInputError(f"airlight={airlight!r}: expected 1 or 3 finite values > 0 (linear)")
        # every pixel is I = J t + A (1 - t) >= A (1 - t): an airlight over 100 x the brightest
        # pixel would mean t >= 0.99 everywhere (no visible fog), i.e. another scale than the images'
        brightest = max(float(img.max()) for img, _, _, _ in vs)
        if float(a_given.max()) > _AIRLIGHT_MAX_RATIO * brightest:
            raise FogsimInputError(f"airlight={airlight!r}: {float(a_given.max()):.3g} is over "
                                   f"{_AIRLIGHT_MAX_RATIO:g} x the brightest pixel ({brightest:.3g}) of "
                                   "the views; expected the airlight in the images' linear scale "
                                   "(8/16-bit sRGB images decode to 0..1)")
        if float(a_given.min()) < _AIRLIGHT_MIN_RATIO * brightest:
            raise FogsimInputError(f"airlight={airlight!r}: {float(a_given.min()):.3g} is below "
                                   f"{_AIRLIGHT_MIN_RATIO:g} x the brightest pixel ({brightest:.3g}) of "
                                   "the views; expected the airlight in the images' linear scale "
                                   "(8/16-bit sRGB images decode to 0..1)")
    _check_radius(denoise_px, "denoise_px")
    if ci not in ("auto", "bootstrap", "none", "jacobian"):
        raise FogsimInputError(f"ci={ci!r}: expected 'auto', 'bootstrap' or 'none' ('jacobian': one view only)")
    if n_boot is not None:
        n_boot = int_scalar(n_boot, "n_boot", lo=10, expected="an int >= 10 (resamples of ci='bootstrap')")
    if len(vs) == 1:
        if denoise_px:
            raise FogsimInputError("denoise_px: the multi-view fit's option; one view goes through "
                                   "fogsim.estimate.estimate_fog")
        opts = dict(single_view_options)
        opts.update({**({"ci": ci} if ci != "auto" else {}), **({"n_boot": n_boot} if n_boot else {})})
        return _single_view(vs[0], medium, a_given, clear, opts)
    if ci == "jacobian":
        raise FogsimInputError("ci='jacobian': the single-view estimator's interval; a sequence has "
                               "ci='bootstrap' or 'none'")
    # the fit in units of the images' own brightness: its tolerances (least_squares' gtol, the
    # residual floors) are absolute, so radiance x 1e-6 would otherwise stop the refinement at the
    # start grid; the airlight and the residuals are scaled back below (scale-invariant results)
    scale = _image_scale(vs)
    vs = [(img / scale, d, k, p) for img, d, k, p in vs]
    if a_given is not None:
        a_given = a_given / scale
    if denoise_px:
        vs = [(same_surface_mean(img, d, int(denoise_px)), d, k, p) for img, d, k, p in vs]
    g = as_generator(rng)
    c = correspondences(vs, n_points=n_points, reference=reference, colour_tolerance=colour_tolerance,
                        rng=g)
    if use_sky is None:
        use_sky = medium == "homogeneous" and airlight_model == "constant"
    if use_sky and medium != "homogeneous":
        raise FogsimInputError("use_sky=True: the sky shows the airlight only in homogeneous fog "
                               "(through a height profile it shows the sky behind the fog as well)")
    if airlight_model not in AIRLIGHT_MODELS:
        raise FogsimInputError(f"airlight_model={airlight_model!r}: expected one of "
                               f"{', '.join(AIRLIGHT_MODELS)}")
    if a_given is not None and airlight_model != "constant":
        raise FogsimInputError("airlight: a known airlight is a constant one (airlight_model='constant')")
    c["Y"] = airlight_basis(c["dir"], airlight_model)
    if phase_g is not None:
        if not (-1.0 < float(phase_g) < 1.0):
            raise FogsimInputError(f"phase_g={phase_g!r}: expected an HG asymmetry in (-1, 1) or None")
        c["eta"] = _observation_eta(c, vs, float(phase_g), float(albedo))
    if use_sky:
        c["sky"], sky_dirs = _sky_samples(vs, max(n_points // 10, 100), g)
        c["sky_Y"] = airlight_basis(sky_dirs, airlight_model)
    else:
        c["sky"], c["sky_Y"] = np.zeros((0, 3)), np.zeros((0, c["Y"].shape[-1]))
    P = len(c["dist"])
    if P < 50:
        more = (f"; n_points={n_points} tried: more (e.g. {max(4 * n_points, 2000)}) find more"
                if n_points < 2000 else "")
        raise FogsimInputError(f"views: only {P} scene points are seen by two or more views; expected "
                               f">= 50{more} (do the views overlap? are the depth maps ray distances in "
                               "metres and the poses in the same world frame?)")
    gh = float(ground_height_m)
    c_all = c
    keep = np.ones(P, bool)
    trims = []
    for _ in range(4):  # fit, drop the points the model cannot explain (view-dependent surfaces), refit
        c = _subset(c_all, keep)
        th, a, sol = _fit_once(medium, c, a_given, gh)
        per_point = _point_rms(medium, th, a, c_all, gh)
        med_r = float(np.median(per_point[keep]))
        mad = 1.4826 * float(np.median(np.abs(per_point[keep] - med_r)))
        new_keep = per_point <= med_r + 4.0 * max(mad, 1e-12)
        if new_keep.sum() < 50 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
        trims.append(int((~keep).sum()))
    c = _subset(c_all, keep)
    th, a, sol = _fit_once(medium, c, a_given, gh)
    intervals = {}
    if ci == "bootstrap":
        boots = np.exp(_bootstrap_multi_view(medium, c, th, sol, a_given, gh, vs[len(vs) // 2 if reference is None else int(reference)][1].shape[1],
                                             n_boot or 50, g))
        intervals["beta_ci95"] = [float(v) for v in np.percentile(boots[:, 0], [2.5, 97.5])]
        if medium == "height":
            intervals["scale_height_ci95"] = [float(v) for v in np.percentile(boots[:, 1], [2.5, 97.5])]
        intervals["n_boot"] = int(n_boot or 50)
    P = int(keep.sum())
    med = _medium(medium, th, gh)
    beta = float(math.exp(th[0]))
    seen_d = np.where(c["seen"], c["dist"], np.nan)
    ratio = np.nanmax(seen_d, 1) / np.nanmin(seen_d, 1)
    # the airlight of the observed directions (its median; the constant model: a itself)
    a_obs = np.median(c["Y"][c["seen"]] @ a, axis=0)
    # flags, as estimate_fog's: the points' transmittance barely between 0 and 1 (the views'
    # differences carry no density: e.g. a smooth airlight with t ~ 0 everywhere explaining
    # noisy dense-fog views, docs/defog.md), or beta at an end of the start grid
    t_obs = _transmittance(medium, th, c, gh)[c["seen"]]
    a_obs, a = a_obs * scale, a * scale
    flags = []
    if float(np.mean((t_obs > 0.05) & (t_obs < 0.95))) < 0.1:
        flags.append("weak_signal")
    if not _BETA_GRID[0] * 1.001 < beta < _BETA_GRID[-1] * 0.999:
        flags.append("beta_at_bound")
    return MediumFit(med, beta, math.log(20.0) / beta,
                     float(math.exp(th[1])) if medium == "height" else None,
                     (float(a_obs[0]), float(a_obs[1]), float(a_obs[2])), P, int(c["seen"].sum()),
                     float(np.sqrt(np.mean(sol.fun ** 2)) * scale), float(np.median(ratio)),
                     "multi_view",
                     {"views": len(vs), "optimizer_status": int(sol.status),
                      "points_rejected": int((~keep).sum()), "points_tried": len(keep),
                      "airlight_model": airlight_model, "airlight_coefficients": a.tolist(),
                      "phase_g": phase_g, "albedo": albedo, "use_sky": bool(use_sky),
                      "denoise_px": int(denoise_px), **intervals, "flags": flags})


def _single_view(v: tuple, medium: str, a_given: np.ndarray | None, clear: Any, opts: dict) -> MediumFit:
    from fogsim.estimate.density import estimate_fog
    from fogsim.physics.fog import Fog

    if medium != "homogeneous":
        raise FogsimInputError("medium='height' needs two or more views (one image cannot separate "
                               "the density from its height profile); use medium='homogeneous'")
    img, d, _, _ = v
    dd = np.where(np.isfinite(d) & (d > 0), d, np.inf)
    est = estimate_fog(img, dd, clear=clear, space="linear",
                       airlight=None if a_given is None else a_given, **opts)
    beta = float(est.beta_per_m)
    return MediumFit(Fog(sigma_t_per_m=beta), beta, float(est.mor_m), None,
                     tuple(float(x) for x in est.airlight_rgb), int(np.isfinite(dd).sum()),
                     int(np.isfinite(dd).sum()), float("nan"), 1.0, "single_view",
                     {"views": 1, "estimator": est.method, "beta_ci95": list(est.beta_ci95),
                      "flags": list(est.flags)})


# -- the clear scene and re-rendering -----------------------------------------------------------

def view_transmittance(view: View, medium: Any, phase_g: float | None = None,
                       albedo: float = 1.0) -> np.ndarray:
    """:math:`t = e^{-\\tau}` of ``medium`` from the camera to every pixel's surface (0 at the
    sky); with ``phase_g`` the wide-angle :math:`e^{-\\eta\\tau}` (:func:`wide_angle_map`)."""
    img, d, k, p = _check_views([view])[0]
    if not callable(getattr(medium, "optical_depth_along", None)):
        raise FogsimInputError(f"medium: expected a fogsim medium (Fog, ExponentialHeightFog, ...), "
                               f"got {type(medium).__name__}")
    dd = np.where(np.isfinite(d) & (d > 0), d, np.inf)
    rays = _rays_world(img.shape, k, p)
    o = np.broadcast_to(np.asarray(p.position_m, float), rays.shape)
    tau = np.asarray(medium.optical_depth_along(o, rays, dd), dtype=np.float64)
    if phase_g is not None:
        tau = tau * wide_angle_map((img, d, k, p), phase_g, albedo)
    return np.exp(-tau)


def view_airlight(view: View, fit: MediumFit) -> np.ndarray:
    """The fitted airlight of every pixel of ``view``: (3,) for the constant model, (H, W, 3) for
    the directional one (evaluated along each pixel's world ray)."""
    model = fit.info.get("airlight_model", "constant")
    if model == "constant" or "airlight_coefficients" not in fit.info:
        return np.asarray(fit.airlight_rgb, float)
    img, _, k, p = _check_views([view])[0]
    coef = np.asarray(fit.info["airlight_coefficients"], float)
    return airlight_basis(_rays_world(img.shape, k, p), model) @ coef


def defog(view: View, fit: MediumFit | Any, airlight: Any = None, *, t_min: float = 0.05) -> DefogResult:
    r"""The clear scene of ``view``: :math:`J = (I - A(1 - t)) / t` where :math:`t \ge` ``t_min``.

    ``fit`` is a :class:`MediumFit` or a medium (then ``airlight`` is required).
    """
    if isinstance(t_min, bool) or not isinstance(t_min, (int, float, np.floating)) or not 0 < t_min < 1:
        raise FogsimInputError(f"t_min={t_min!r}: expected a transmittance in (0, 1)")
    if not isinstance(view, View):
        raise FogsimInputError(f"view: expected a fogsim.estimate.View, got {type(view).__name__}")
    img = _linear_image(view.image, "view.image")
    g, alb = None, 1.0
    if isinstance(fit, MediumFit):
        med = fit.medium
        g, alb = fit.info.get("phase_g"), fit.info.get("albedo", 1.0)
        a = view_airlight(view, fit) if airlight is None else _airlight_map(airlight, img.shape)
    else:
        if not callable(getattr(fit, "optical_depth_along", None)):
            raise FogsimInputError(f"fit: expected a MediumFit or a fogsim medium, got {type(fit).__name__}")
        if airlight is None:
            raise FogsimInputError("airlight: required when a medium (not a MediumFit) is given")
        med, a = fit, _airlight_map(airlight, img.shape)
    a = a if a.ndim == 3 else np.broadcast_to(a.reshape(-1), (3,))
    t = view_transmittance(view, med, g, alb)
    valid = t >= t_min
    with np.errstate(divide="ignore", invalid="ignore"):
        j = (img - a * (1 - t[..., None])) / t[..., None]
    j = np.where(valid[..., None], np.maximum(j, 0.0), np.nan).astype(np.float32)
    return DefogResult(j, valid, t.astype(np.float32))


def _airlight_map(airlight: Any, shape: tuple) -> np.ndarray:
    """A given airlight: one linear colour (1 or 3 values) or one per pixel (H, W, 3), finite >= 0."""
    try:
        a = np.asarray(airlight, dtype=np.float64)
    except (TypeError, ValueError):
        a = np.array([np.nan])
    if a.ndim == 3 and a.shape != (shape[0], shape[1], 3) or a.ndim != 3 and a.size not in (1, 3):
        raise FogsimInputError(f"airlight: shape {a.shape}: expected 1 or 3 linear values or an "
                               f"(H, W, 3) = {(shape[0], shape[1], 3)} map")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise FogsimInputError("airlight: expected finite linear values >= 0")
    return a if a.ndim == 3 else np.broadcast_to(a.reshape(-1), (3,)).copy()


def refog(clear_linear: np.ndarray, transmittance: np.ndarray, airlight: Any, *,
          foggy_linear: np.ndarray | None = None, transmittance_in: np.ndarray | None = None) -> np.ndarray:
    r"""Render the clear scene back in fog: :math:`I = J t + A (1 - t)` (linear; pixels with
    :math:`t = 0` become the airlight).

    Where ``J`` is NaN (not recovered: :math:`t_{in}` below ``t_min``) the result is NaN, unless
    the foggy view it came from is given (``foggy_linear`` :math:`I_{in}`, ``transmittance_in``
    :math:`t_{in}`): then :math:`I = A + (I_{in} - A)\,\min(t / t_{in}, 1)`, exact for a denser
    fog (:math:`t \le t_{in}`: the same scene, no division by a small :math:`t_{in}`) and the
    input's own fog level where a thinner one is asked for (the scene there is unknown).
    """
    j = np.asarray(clear_linear, np.float64)
    t = np.asarray(transmittance, np.float64)
    if j.ndim != 3 or j.shape[2] != 3 or t.shape != j.shape[:2]:
        raise FogsimInputError(f"clear_linear {j.shape}, transmittance {t.shape}: expected (H, W, 3) "
                               "and (H, W)")
    if not np.all((t >= 0) & (t <= 1)):  # NaN fails both: refused as well
        raise FogsimInputError("transmittance: expected finite values in [0, 1]")
    t = t[..., None]
    a = _airlight_map(airlight, j.shape)  # per pixel (H, W, 3) or one colour
    out = np.where(t > 0, j * t, 0.0) + a * (1 - t)
    if (foggy_linear is None) != (transmittance_in is None):
        raise FogsimInputError("foggy_linear, transmittance_in: give both or neither")
    if foggy_linear is not None:
        i_in = _linear_image(foggy_linear, "foggy_linear")
        t_in = np.asarray(transmittance_in, np.float64)
        if i_in.shape != j.shape or t_in.shape != j.shape[:2]:
            raise FogsimInputError(f"foggy_linear {i_in.shape}, transmittance_in {t_in.shape}: expected "
                                   f"{j.shape} and {j.shape[:2]}")
        if not np.all((t_in >= 0) & (t_in <= 1)):
            raise FogsimInputError("transmittance_in: expected finite values in [0, 1]")
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(t_in > 0, np.minimum(t[..., 0] / t_in, 1.0), 0.0)[..., None]
        unknown = np.isnan(out).any(axis=-1, keepdims=True)
        out = np.where(unknown, a + (i_in - a) * ratio, out)
    return out.astype(np.float32)


__all__ = ["AIRLIGHT_MODELS", "MEDIA", "DefogResult", "MediumFit", "View", "airlight_basis",
           "correspondences", "defog", "fit_medium", "refog", "same_surface_mean", "view_airlight",
           "view_transmittance", "wide_angle_map"]
