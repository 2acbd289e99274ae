"""The one-call image fog API: :func:`fog_image`, and :func:`compose` for given transmittance maps.

Pipeline (image-fog-reference spec section 1, steps 3-7)::

    depth --(intrinsics)--> ray distance d --> t0 = exp(-beta d) --(refine)--> t
    clear image --> airlight L;   foggy = t R + (1 - t) L   (sRGB or linear light)

``mode="reference"`` reproduces Foggy Cityscapes / Foggy Synscapes exactly (1-based pixel grid and
fx for both axes in the distance formula, guided-filter refinement by default, composition on sRGB
values). ``mode="linear"`` is the physical mode: distance from both focal lengths and the
calibration's pixel origin, composition in linear light, no refinement by default (exact depth
needs none), and per-channel extinction when the fog is not grey.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fogsim.camera.geometry import ray_directions, up_component, z_depth_to_distance
from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image.airlight import AirlightEstimate, estimate_airlight
from fogsim.image.compose import MODES, check_transmittance, compose_fog, to_uint8
from fogsim.image.dbf import dbf_labels_from_instance_ids, dual_bilateral_filter
from fogsim.image.depth_fill import fill_invalid_nearest
from fogsim.image.guided_filter import guided_filter
from fogsim.physics.fog import Fog
from fogsim.physics.heterogeneous import ExponentialHeightFog
from fogsim.physics.transmittance import transmittance as beer_lambert

REFINEMENTS = ("guided", "dbf", "none")


@dataclass
class FogImageResult:
    """What :func:`fog_image` produced.

    Attributes
    ----------
    foggy : ndarray (H, W, 3) uint8
        Foggy image, sRGB-encoded.
    transmittance : ndarray (H, W) or (H, W, 3) float64
        The (refined) transmittance that was composed.
    transmittance_raw : ndarray
        t0 = exp(-beta d) before refinement.
    distance_m : ndarray (H, W) float64
        Camera-to-point distance used (``inf`` for sky).
    airlight : AirlightEstimate
        Airlight (sRGB-encoded [0, 1]) and the pixel it came from.
    fog : Fog
    mode, refine : str
    """

    foggy: np.ndarray
    transmittance: np.ndarray
    transmittance_raw: np.ndarray
    distance_m: np.ndarray
    airlight: AirlightEstimate
    fog: Fog
    mode: str
    refine: str
    info: dict = field(default_factory=dict)

    def transmittance_uint8(self) -> np.ndarray:
        """round(255 t) as the reference writes its transmittance PNGs."""
        return to_uint8(self.transmittance)

    def parameters(self) -> dict:
        """Machine-readable description of what was applied (for manifests and logs)."""
        return {
            "sigma_t_per_m": self.fog.sigma_t_per_m, "mor_m": self.fog.mor_m,
            "contrast": self.fog.contrast, "visibility_m": self.fog.stated_visibility_m,
            "angstrom_exponent": self.fog.angstrom_exponent, "mode": self.mode,
            "refine": self.refine, "airlight": [float(v) for v in self.airlight.value],
            "airlight_method": self.airlight.method,
            "airlight_pixel_rc": [self.airlight.row, self.airlight.col], **self.info,
        }


def resolve_fog(fog: Fog | None = None, mor_m: float | None = None,
                beta: float | None = None) -> Fog:
    """Exactly one of ``fog``, ``mor_m`` (5 % contrast) or ``beta`` (extinction, 1/m)."""
    given = [x is not None for x in (fog, mor_m, beta)]
    if sum(given) != 1:
        raise FogsimInputError("give exactly one of fog=, mor_m= (metres) or beta= (1/m)")
    if fog is not None:
        if not isinstance(fog, Fog):
            raise FogsimInputError(f"fog={fog!r}: expected a fogsim.Fog")
        return fog
    if mor_m is not None:
        return Fog.from_mor(mor_m)
    return Fog.from_beta(beta)  # type: ignore[arg-type]


def _extinction_for_mode(fog: Fog) -> np.ndarray | float:
    return fog.sigma_t_per_m if fog.is_grey else fog.sigma_t_rgb()


def refine_transmittance(t0: np.ndarray, guide: np.ndarray, method: str = "guided", *,
                         radius: int = 20, eps: float = 1e-3, labels: np.ndarray | None = None,
                         instance_ids: np.ndarray | None = None) -> np.ndarray:
    """Refine a transmittance map: ``guided`` (reference: 41x41, eps 1e-3, clip), ``dbf``
    (Foggy Cityscapes-DBF dual-reference cross-bilateral filter; needs ``labels=`` or Cityscapes
    ``instance_ids=``, see :mod:`fogsim.image.dbf`) or ``none``."""
    if method not in REFINEMENTS:
        raise FogsimInputError(f"refine={method!r}: expected one of {', '.join(REFINEMENTS)}")
    if method != "dbf" and (labels is not None or instance_ids is not None):
        raise FogsimInputError(f"labels=/instance_ids= are only used by refine='dbf', not {method!r}")
    if method == "none":
        return t0
    if method == "dbf":
        if (labels is None) == (instance_ids is None):
            raise FogsimInputError("refine='dbf': give exactly one of labels= (DBF label map) or "
                                   "instance_ids= (Cityscapes gtFine instanceIds)")
        lab = labels if labels is not None else dbf_labels_from_instance_ids(instance_ids)
        if t0.ndim == 3:
            return np.stack([dual_bilateral_filter(t0[..., c], guide, lab)
                             for c in range(t0.shape[2])], axis=-1)
        return dual_bilateral_filter(t0, guide, lab)
    if t0.ndim == 3:
        return np.stack([guided_filter(t0[..., c], guide, radius=radius, eps=eps)
                         for c in range(t0.shape[2])], axis=-1)
    return guided_filter(t0, guide, radius=radius, eps=eps)


def fog_image(clear: np.ndarray, depth_m: np.ndarray | None = None, *,
              distance_m: np.ndarray | None = None, fog: Fog | None = None,
              mor_m: float | None = None, beta: float | None = None,
              intrinsics: Intrinsics | None = None, mode: str = "linear",
              refine: str | None = None, airlight: object = "reference",
              invalid: str = "nearest", guided_radius: int = 20,
              guided_eps: float = 1e-3, height_fog: ExponentialHeightFog | None = None,
              camera_height_m: float = 1.5, camera_pitch_rad: float = 0.0,
              labels: np.ndarray | None = None,
              instance_ids: np.ndarray | None = None) -> FogImageResult:
    """Fog a clear image from its metric depth: one call.

    Parameters
    ----------
    clear : ndarray (H, W, 3) uint8
        Clear image, sRGB-encoded.
    depth_m : ndarray (H, W), optional
        Planar z-depth in metres (``inf`` = sky, NaN = unknown); needs ``intrinsics``.
    distance_m : ndarray (H, W), optional
        Camera-to-point ray distance in metres, instead of ``depth_m``.
    fog, mor_m, beta :
        The fog: a :class:`~fogsim.physics.Fog`, or its MOR (5 % contrast, metres), or its
        extinction coefficient beta (1/m). Exactly one.
    intrinsics : Intrinsics, optional
        Camera intrinsics, to turn z-depth into ray distance.
    mode : {"linear", "reference"}
        Physical linear-light mode (default) or the Foggy Cityscapes reference (see module doc).
    refine : {"guided", "dbf", "none"}, optional
        Transmittance refinement; default ``guided`` in reference mode, ``none`` in linear mode.
        ``dbf`` is the Foggy Cityscapes-DBF filter and needs ``labels`` or ``instance_ids``.
    airlight : "reference" | "dcp" | (3,) array | "R,G,B"
        Airlight estimator or value (sRGB-encoded, [0, 1]).
    invalid : {"nearest", "error"}
        What to do with NaN depth: fill from the nearest valid pixel, or refuse.
    height_fog : ExponentialHeightFog, optional
        Inhomogeneous ground fog instead of ``fog``/``mor_m``/``beta``: t = exp(-tau) with the
        closed-form optical depth of an exponential height profile; needs ``intrinsics``,
        ``camera_height_m`` (above the ground) and ``camera_pitch_rad`` (positive looks up).
    labels : ndarray (H, W) int, optional
        Semantic labels for ``refine="dbf"`` (see :func:`~fogsim.image.dbf.dual_bilateral_filter`).
    instance_ids : ndarray (H, W) uint16, optional
        Cityscapes ``gtFine_instanceIds`` for ``refine="dbf"``, converted with
        :func:`~fogsim.image.dbf.dbf_labels_from_instance_ids`.

    Returns
    -------
    FogImageResult

    Examples
    --------
    >>> import numpy as np
    >>> img = np.full((4, 6, 3), 100, np.uint8)
    >>> res = fog_image(img, distance_m=np.full((4, 6), 150.0), mor_m=150.0, airlight=1.0)
    >>> round(float(res.transmittance[0, 0]), 3)
    0.05
    """
    if mode not in MODES:
        raise FogsimInputError(f"mode={mode!r}: expected one of {', '.join(MODES)}")
    if height_fog is not None:
        if any(x is not None for x in (fog, mor_m, beta)):
            raise FogsimInputError("give either height_fog= or one of fog=/mor_m=/beta=, not both")
        if intrinsics is None:
            raise FogsimInputError("height_fog needs intrinsics= to know each pixel's ray elevation")
        f = height_fog.ground_fog()  # how the user stated it; the camera-height density is in info
    else:
        f = resolve_fog(fog, mor_m, beta)
    img = np.asarray(clear)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise FogsimInputError(f"image: expected an (H, W, 3) uint8 RGB image, got {img.dtype} {img.shape}")
    if (depth_m is None) == (distance_m is None):
        raise FogsimInputError("give exactly one of depth_m= (z-depth, with intrinsics) or distance_m=")
    raw = np.asarray(depth_m if depth_m is not None else distance_m)
    name = "depth" if depth_m is not None else "distance"
    if raw.shape != img.shape[:2]:
        raise FogsimInputError(f"{name}: shape {raw.shape} does not match the image {img.shape[:2]}")
    if not (np.issubdtype(raw.dtype, np.floating) or np.issubdtype(raw.dtype, np.integer)):
        raise FogsimInputError(f"{name}: expected a numeric array in metres, got {raw.dtype}")
    d = raw.astype(np.float64)
    if (d < 0).any():
        raise FogsimInputError(f"{name}: contains negative values (min {np.nanmin(d):g}); expected metres >= 0")
    info: dict = {}
    nan = np.isnan(d)
    if nan.any():
        if invalid == "error":
            raise FogsimInputError(f"{name}: contains {int(nan.sum())} NaN pixels (invalid='error')")
        if invalid != "nearest":
            raise FogsimInputError(f"invalid={invalid!r}: expected 'nearest' or 'error'")
        d = fill_invalid_nearest(d)
        info["filled_invalid_px"] = int(nan.sum())
    if depth_m is not None:
        if intrinsics is None:
            raise FogsimInputError("depth: z-depth needs camera intrinsics to become ray distance; "
                                   "pass intrinsics= (CLI: --camera or --intrinsics), or pass "
                                   "distance_m= if the values are camera-to-point distances")
        conv = "reference" if mode == "reference" else "physical"
        dist = z_depth_to_distance(d, intrinsics, conv, name=name)
    else:
        dist = d
    if height_fog is not None:
        up = up_component(ray_directions(dist.shape, intrinsics), camera_pitch_rad)
        t0 = height_fog.transmittance_rgb(camera_height_m, up, dist)  # per channel when q != 0
        info.update({"height_fog_sigma_t_ground_per_m": height_fog.sigma_t_ground_per_m,
                     "height_fog_scale_height_m": height_fog.scale_height_m,
                     "height_fog_sigma_t_camera_per_m": float(height_fog.sigma_t_at(camera_height_m)),
                     "camera_height_m": camera_height_m, "camera_pitch_rad": camera_pitch_rad})
    else:
        t0 = beer_lambert(dist, _extinction_for_mode(f), name=name)
    method = refine if refine is not None else ("guided" if mode == "reference" else "none")
    t = refine_transmittance(t0, img, method, radius=guided_radius, eps=guided_eps,
                             labels=labels, instance_ids=instance_ids)
    L = estimate_airlight(img, airlight)
    foggy = compose_fog(img, t, L.value, mode=mode)
    return FogImageResult(foggy=foggy, transmittance=t, transmittance_raw=t0, distance_m=dist,
                          airlight=L, fog=f, mode=mode, refine=method, info=info)


def compose(clear: np.ndarray, transmittance: np.ndarray, airlight: object = "auto", *,
            mode: str = "reference") -> np.ndarray:
    """Foggy image from a clear image and a transmittance map (e.g. the official Foggy Cityscapes
    ``leftImg8bit_transmittance`` PNGs).

    Parameters
    ----------
    clear : ndarray (H, W, 3) uint8
    transmittance : ndarray (H, W) uint8 (t = v/255) or float in [0, 1]
    airlight : "auto" | "reference" | "dcp" | (3,) array in [0, 1]
        ``auto`` is the Foggy Cityscapes estimator on the clear image.
    mode : {"reference", "linear"}

    Returns
    -------
    foggy : ndarray (H, W, 3) uint8
    """
    img = np.asarray(clear)
    if img.ndim != 3 or img.shape[2] != 3:
        raise FogsimInputError(f"image: expected an (H, W, 3) RGB image, got shape {img.shape}")
    t = check_transmittance(transmittance, img.shape[:2])
    L = estimate_airlight(img, airlight)
    return compose_fog(img, t, L.value, mode=mode)
