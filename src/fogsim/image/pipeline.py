"""The one image fog plan: :func:`fog_image` (clear image + geometry + medium + config), and
:func:`compose` for given transmittance maps.

Pipeline (``docs/physics.md#atmospheric-scattering-model-koschmieder``; the steps of
``docs/reference_algorithms.md#foggy-cityscapes``)::

    depth --(intrinsics)--> ray distance D --> t0 = exp(-tau(D)) --(refine)--> t
    clear image --> airlight L;   foggy = t R + (1 - t) L   (on sRGB values or in linear light)

Every entry point (the CLI, the dataset generators, albumentations, the demo; the torch twin is
tested against it) calls :func:`fog_image` with one of the named configs:

* :data:`PHYSICAL` -- the physical mode: distance from both focal lengths and the calibration's
  pixel origin, composition in linear light, no refinement (exact depth needs none),
  per-channel extinction when the fog is not grey;
* :data:`FOGGY_CITYSCAPES` / :data:`FOGGY_CITYSCAPES_DBF` -- Foggy Cityscapes(-DBF) exactly
  (1-based pixel grid and fx for both axes in the distance, guided-filter / dual-reference
  cross-bilateral refinement, composition on sRGB values);
* :data:`FOGGY_SYNSCAPES` -- Foggy Synscapes exactly (exact depth: no completion, no refinement).

The homogeneous case without refinement runs as one fused pass over the pixels
(:mod:`fogsim.image._fused`): distance, transmittance, decode, compose and encode.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from fogsim.camera.geometry import ray_directions, z_depth_to_distance
from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image.airlight import AirlightEstimate, estimate_airlight
from fogsim.image.compose import (
    check_image,
    check_transmittance,
    compose_fog,
    normalize_mode,
    to_uint8,
)
from fogsim.image.dbf import dbf_labels_from_instance_ids, dual_bilateral_filter
from fogsim.image.depth_fill import fill_invalid_nearest
from fogsim.image._fused import check_buffer
from fogsim.image.guided_filter import check_guided_eps, check_guided_radius, guided_filter
from fogsim.physics.checks import int_scalar, real_scalar
from fogsim.physics.fog import RGB_WAVELENGTHS_NM, Fog
from fogsim.physics.heterogeneous import ExponentialHeightFog
from fogsim.physics.medium import FogMedium, angstrom_ratio, medium_from_dict
from fogsim.physics.transmittance import transmittance as beer_lambert
from fogsim.recipes import NamedRecipe, lookup

REFINEMENTS = ("guided", "dbf", "none")
CONVENTIONS = ("physical", "reference")


@dataclass(frozen=True)
class FogConfig(NamedRecipe):
    """How an image is fogged (everything but the fog itself and the geometry).

    Parameters
    ----------
    name : str
        The recipe's name (recorded in manifests).
    mode : {"physical", "reference"}
        Composition in linear light (physical) or on sRGB code values as Foggy Cityscapes.
    distance_convention : {"physical", "reference"}
        z-depth to ray distance: both focal lengths and the calibration's pixel origin, or the
        reference's 1-based grid with fx for both axes (``docs/physics.md#reference-distance-convention``).
    refine : {"none", "guided", "dbf"}
        Transmittance refinement.
    guided_radius, guided_eps :
        Guided filter window radius (20: 41x41) and regularisation (1e-3).
    airlight : "reference" | "dcp" | (3,) values | AirlightEstimate
        Airlight estimator or value (sRGB-encoded, [0, 1]).
    invalid : {"nearest", "error"}
        NaN depth: fill from the nearest valid pixel, or refuse.
    night : NightConfig or None
        The night and dense-fog terms (light airlight, glow, multiple-scattering blur, layer
        dimming; :mod:`fogsim.image.night`, ``docs/night_fog.md``); physical mode only.
    """

    name: str = "physical"
    mode: str = "physical"
    distance_convention: str = "physical"
    refine: str = "none"
    guided_radius: int = 20
    guided_eps: float = 1e-3
    airlight: Any = "reference"
    invalid: str = "nearest"
    night: Any = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", normalize_mode(self.mode))
        if self.distance_convention not in CONVENTIONS:
            raise FogsimInputError(f"distance_convention={self.distance_convention!r}: expected one of "
                                   f"{', '.join(CONVENTIONS)}")
        if self.refine not in REFINEMENTS:
            raise FogsimInputError(f"refine={self.refine!r}: expected one of {', '.join(REFINEMENTS)}")
        if self.invalid not in ("nearest", "error"):
            raise FogsimInputError(f"invalid={self.invalid!r}: expected 'nearest' or 'error'")
        object.__setattr__(self, "guided_radius", int_scalar(self.guided_radius, "guided_radius", lo=1))
        object.__setattr__(self, "guided_eps", check_guided_eps(self.guided_eps, "guided_eps"))
        if self.night is not None:
            from fogsim.image.night import NightConfig

            if not isinstance(self.night, NightConfig):
                raise FogsimInputError(f"night={self.night!r}: expected a NightConfig or None")
            if self.mode != "physical":
                raise FogsimInputError("night: the night terms are linear light; use mode='physical'")

    def to_dict(self) -> dict:
        """JSON-friendly fields (an airlight value as a list)."""
        d = asdict(self)
        a = self.airlight
        if isinstance(a, AirlightEstimate):
            d["airlight"] = [float(v) for v in a.value]
        elif isinstance(a, np.ndarray):
            d["airlight"] = [float(v) for v in a.reshape(-1)]
        return d


#: The physical mode: exact geometry, linear light, no refinement.
PHYSICAL = FogConfig("physical")
#: Foggy Cityscapes (Sakaridis et al. 2018): reference distance, guided filter, sRGB values.
FOGGY_CITYSCAPES = FogConfig("foggy_cityscapes", mode="reference", distance_convention="reference",
                             refine="guided")
#: Foggy Cityscapes-DBF (Sakaridis et al. 2018, ECCV): the dual-reference cross-bilateral filter.
FOGGY_CITYSCAPES_DBF = FogConfig("foggy_cityscapes_dbf", mode="reference",
                                 distance_convention="reference", refine="dbf")
#: Foggy Synscapes (Hahner et al. 2019): exact depth, no refinement, sRGB values.
FOGGY_SYNSCAPES = FogConfig("foggy_synscapes", mode="reference", distance_convention="reference",
                            refine="none")
#: The named configs by name.
def _night_preset() -> FogConfig:
    from fogsim.image.night import NightConfig

    # glow and blur off: against the unbiased path tracer they lowered the scores
    # (docs/koschmieder_study.md); the lights' airlight with the fog's HG phase is what helps
    return FogConfig("night", night=NightConfig(phase="hg", glow=False, blur=False))


#: Night fog: the physical mode plus the lights' in-scattered airlight (Sun et al. 2005 with the
#: fog's Henyey-Greenstein phase and the spot cones); lights detected in the image unless given.
#: The APSF glow and the multiple-scattering blur are options (``NightConfig(glow=True,
#: blur=True)``), off by default (``docs/night_fog.md``, ``docs/koschmieder_study.md``).
NIGHT = _night_preset()
#: The named configs by name.
CONFIGS: dict[str, FogConfig] = {c.name: c for c in (PHYSICAL, FOGGY_CITYSCAPES, FOGGY_CITYSCAPES_DBF,
                                                     FOGGY_SYNSCAPES, NIGHT)}


def get_config(config: FogConfig | str | None) -> FogConfig:
    """A :class:`FogConfig`, or one of :data:`CONFIGS` by name (None: :data:`PHYSICAL`)."""
    return lookup(config, FogConfig, CONFIGS, PHYSICAL)


#: ImageGeometry's camera height without a pose (m above the ground).
_DEFAULT_CAMERA_HEIGHT_M = 1.5


@dataclass(frozen=True, eq=False)
class ImageGeometry:
    """Where each pixel's ray goes and how far it travels: the camera side of :func:`fog_image`.

    Give ``depth_m`` (planar z-depth, needs ``intrinsics``) or ``distance_m`` (camera-to-point ray
    distance), in metres, ``inf`` = sky, NaN = unknown. For a heterogeneous medium the rays are
    placed in its world frame (``z`` up): by default the camera sits ``camera_height_m`` above
    the medium's ground, at ``(0, 0, z_g + camera_height_m)`` (:func:`ground_height_m`: an
    :class:`ExponentialHeightFog`'s ``ground_height_m``, a ``ground:`` field spec's, else world
    ``z = 0``), so moving the ground and the camera together gives the same image; it looks along
    ``+x``, pitched up by ``camera_pitch_rad`` and rolled by ``camera_roll_rad`` (about its optical
    axis, the rotation of :class:`fogsim.scene.CameraPose` with yaw 0:
    ``R = R_y(pitch) R_0 R_z(roll)``). ``camera_to_world`` (4, 4) gives any pose instead
    (rotation from OpenCV camera axes to world axes, and the camera position in world
    coordinates, not above the ground), e.g. a scene's :meth:`fogsim.scene.CameraPose.to_world`
    so a 3-D fog field is seen where it is. A pose and a
    ``camera_height_m`` / ``camera_pitch_rad`` / ``camera_roll_rad`` other than the defaults are
    refused together; with a pose the records state its pitch (:attr:`pitch_rad`) and height.
    """

    depth_m: np.ndarray | None = None
    distance_m: np.ndarray | None = None
    intrinsics: Intrinsics | None = None
    camera_height_m: float = _DEFAULT_CAMERA_HEIGHT_M
    camera_pitch_rad: float = 0.0
    camera_to_world: np.ndarray | None = None
    camera_roll_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.camera_to_world is not None:
            t = np.asarray(self.camera_to_world, dtype=np.float64)
            if t.shape != (4, 4) or not np.all(np.isfinite(t)) or \
                    not np.allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-6):
                raise FogsimInputError("camera_to_world: expected a finite 4x4 rigid transform "
                                       "(orthonormal rotation, camera position)")
            object.__setattr__(self, "camera_to_world", t)
        if (self.depth_m is None) == (self.distance_m is None):
            raise FogsimInputError("geometry: give exactly one of depth_m= (z-depth, with intrinsics) "
                                   "or distance_m=")
        if self.intrinsics is not None and not isinstance(self.intrinsics, Intrinsics):
            raise FogsimInputError(f"intrinsics={self.intrinsics!r}: expected a fogsim Intrinsics")
        object.__setattr__(self, "camera_height_m", real_scalar(self.camera_height_m, "camera_height_m",
                                                                expected="a finite height in metres"))
        object.__setattr__(self, "camera_pitch_rad", real_scalar(self.camera_pitch_rad, "camera_pitch_rad",
                                                                 expected="a finite angle in radians"))
        object.__setattr__(self, "camera_roll_rad", real_scalar(self.camera_roll_rad, "camera_roll_rad",
                                                                expected="a finite angle in radians"))
        if self.camera_to_world is not None and (self.camera_height_m != _DEFAULT_CAMERA_HEIGHT_M
                                                 or self.camera_pitch_rad != 0.0
                                                 or self.camera_roll_rad != 0.0):
            raise FogsimInputError(f"camera_height_m={self.camera_height_m:g}/camera_pitch_rad="
                                   f"{self.camera_pitch_rad:g}/camera_roll_rad={self.camera_roll_rad:g}: "
                                   "not used with camera_to_world= (the pose gives the camera's "
                                   "position, pitch and roll); give one or the other")

    @classmethod
    def from_depth(cls, depth_m: np.ndarray, intrinsics: Intrinsics, **kw: float) -> ImageGeometry:
        """Planar z-depth (metres) with its camera."""
        return cls(depth_m=depth_m, intrinsics=intrinsics, **kw)

    @classmethod
    def from_distance(cls, distance_m: np.ndarray, intrinsics: Intrinsics | None = None,
                      **kw: float) -> ImageGeometry:
        """Ray distance (metres); intrinsics only needed for heterogeneous media."""
        return cls(distance_m=distance_m, intrinsics=intrinsics, **kw)

    @property
    def name(self) -> str:
        return "depth" if self.depth_m is not None else "distance"

    @property
    def raw(self) -> np.ndarray:
        return np.asarray(self.depth_m if self.depth_m is not None else self.distance_m)

    def world_directions(self, shape: tuple[int, int]) -> np.ndarray:
        """Unit ray directions (H, W, 3) in the medium's world frame (x forward, y left, z up)."""
        if self.intrinsics is None:
            raise FogsimInputError("a heterogeneous medium (--fog-field, --height-fog) needs the "
                                   "camera intrinsics to know where each pixel's ray goes: give "
                                   "--camera J or --intrinsics fx,fy,cx,cy (API: intrinsics=)")
        cam = ray_directions(shape, self.intrinsics)  # x right, y down, z forward
        if self.camera_to_world is not None:
            return cam @ self.camera_to_world[:3, :3].T
        cp, sp = math.cos(self.camera_pitch_rad), math.sin(self.camera_pitch_rad)
        # camera axes in the world: right = -y, down = (sp, 0, -cp), forward = (cp, 0, sp)
        rot = np.array([[0.0, sp, cp], [-1.0, 0.0, 0.0], [0.0, -cp, sp]])
        if self.camera_roll_rad != 0.0:  # about the optical axis, before the pitch (CameraPose)
            cr, sr = math.cos(self.camera_roll_rad), math.sin(self.camera_roll_rad)
            rot = rot @ np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
        return cam @ rot.T

    @property
    def pitch_rad(self) -> float:
        """The camera's pitch in the world, radians, positive looking up: ``camera_pitch_rad``, or
        with ``camera_to_world`` the elevation of the pose's optical axis (``asin`` of its world
        ``z``)."""
        if self.camera_to_world is None:
            return self.camera_pitch_rad
        return math.asin(min(1.0, max(-1.0, float(self.camera_to_world[2, 2]))))

    def position_m(self, ground_height_m: float = 0.0) -> np.ndarray:
        """The camera's world position (3,), metres, over a ground at world ``z =
        ground_height_m``: ``(0, 0, ground_height_m + camera_height_m)``, or the pose's position
        (world coordinates, whatever the ground)."""
        if self.camera_to_world is not None:
            return self.camera_to_world[:3, 3].copy()
        return np.array([0.0, 0.0, float(ground_height_m) + float(self.camera_height_m)])

    @property
    def origin_m(self) -> np.ndarray:
        """The camera's world position over a ground at world ``z = 0`` (:meth:`position_m`)."""
        return self.position_m(0.0)


def ground_height_m(medium: FogMedium) -> float:
    """World ``z`` (m) of a medium's ground, which :class:`ImageGeometry`'s ``camera_height_m`` is
    measured from: its ``ground_height_m`` (an :class:`ExponentialHeightFog`'s, or a
    :class:`~fogsim.physics.field.FogField` made by ``ground_fog``), else 0 (a homogeneous
    :class:`Fog` has no ground; a general fog field's ground is world ``z = 0``)."""
    zg = getattr(medium, "ground_height_m", None)
    return 0.0 if zg is None else float(zg)


class FogImageResult:
    """What :func:`fog_image` produced.

    Attributes
    ----------
    foggy : ndarray (H, W, 3) uint8
        Foggy image, sRGB-encoded.
    transmittance : ndarray (H, W) or (H, W, 3) float64
        The (refined) transmittance that was composed (computed on first access on the fused
        path: do not modify the inputs before reading it).
    transmittance_raw : ndarray
        t0 = exp(-tau) before refinement.
    distance_m : ndarray (H, W) float64
        Camera-to-point distance used (``inf`` for sky); the result's own array on every path
        (writing to it leaves the caller's depth alone).
    airlight : AirlightEstimate
        Airlight (sRGB-encoded [0, 1]) and the pixel it came from.
    medium : FogMedium
        The fog as given; ``fog`` is its homogeneous (ground-level) :class:`Fog`.
    config : FogConfig
    mode, refine : str
    """

    def __init__(self, foggy: np.ndarray, *, airlight: AirlightEstimate, medium: FogMedium,
                 config: FogConfig, info: dict, distance: Callable[[], np.ndarray] | np.ndarray,
                 t_raw: Callable[[], np.ndarray] | np.ndarray,
                 t: Callable[[], np.ndarray] | np.ndarray | None = None) -> None:
        self.foggy = foggy
        self.airlight = airlight
        self.medium = medium
        self.config = config
        self.info = info
        self._lazy: dict[str, Any] = {"distance_m": distance, "transmittance_raw": t_raw,
                                      "transmittance": t if t is not None else t_raw}

    def _get(self, key: str) -> np.ndarray:
        v = self._lazy[key]
        if callable(v):
            v = v()
            self._lazy[key] = v
        return v

    def __getstate__(self) -> dict:
        # the lazy maps are closures of the fused path (not picklable: a result returned from a
        # process pool failed): a pickled or copied result carries them computed
        state = dict(self.__dict__)
        state["_lazy"] = {k: self._get(k) for k in self._lazy}
        return state

    distance_m = property(lambda self: self._get("distance_m"))
    transmittance_raw = property(lambda self: self._get("transmittance_raw"))
    transmittance = property(lambda self: self._get("transmittance"))
    mode = property(lambda self: self.config.mode)
    refine = property(lambda self: self.config.refine)

    @property
    def fog(self) -> Fog:
        m = self.medium
        return m if isinstance(m, Fog) else m.ground_fog()  # type: ignore[union-attr]

    def transmittance_uint8(self) -> np.ndarray:
        """round(255 t) as the reference writes its transmittance PNGs."""
        return to_uint8(self.transmittance)

    def parameters(self) -> dict:
        """Machine-readable description of what was applied (for manifests and logs): the fog,
        the config's name, mode, refinement and airlight, ``night`` (the
        :class:`~fogsim.image.night.NightConfig`'s fields, e.g. ``white_nits``, ``glow``,
        ``blur``, ``phase``; None without the night terms: every field that changes the image
        is in the record, whatever the config's name) and what the plan found (``night_lights``,
        ``lights_detected``, ...)."""
        f = self.fog
        night = self.config.night
        return {
            "sigma_t_per_m": f.sigma_t_per_m, "mor_m": f.mor_m,
            "contrast": f.contrast, "visibility_m": f.stated_visibility_m,
            "angstrom_exponent": f.angstrom_exponent, "medium": self.medium.stated(),
            "config": self.config.name, "mode": self.mode,
            "refine": self.refine, "airlight": [float(v) for v in self.airlight.value],
            "airlight_method": self.airlight.method,
            "airlight_pixel_rc": [self.airlight.row, self.airlight.col],
            "night": None if night is None else asdict(night), **self.info,
        }


def resolve_fog(fog: Any = None, mor_m: float | None = None, beta: float | None = None) -> FogMedium:
    """Exactly one of ``fog`` (a :class:`~fogsim.physics.medium.FogMedium` or its
    :meth:`~fogsim.physics.medium.FogMedium.stated` dict), ``mor_m`` (5 % contrast) or ``beta``
    (extinction, 1/m)."""
    given = [x is not None for x in (fog, mor_m, beta)]
    if sum(given) != 1:
        raise FogsimInputError("give exactly one of medium= (a fogsim.Fog or another FogMedium), "
                               "mor_m= (metres) or beta= (1/m)")
    if fog is not None:
        if isinstance(fog, dict):
            return medium_from_dict(fog)
        if not isinstance(fog, FogMedium):
            raise FogsimInputError(f"medium={fog!r}: expected a fogsim.Fog or another FogMedium "
                                   "(e.g. ExponentialHeightFog)")
        return fog
    if mor_m is not None:
        return Fog.from_mor(mor_m)
    return Fog.from_beta(beta)  # type: ignore[arg-type]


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
    t0 = np.asarray(t0)
    if t0.ndim not in (2, 3):
        raise FogsimInputError(f"transmittance: expected an (H, W) or (H, W, C) map, got shape {t0.shape}")
    if t0.dtype.kind not in "fiu" or t0.dtype == np.bool_:
        raise FogsimInputError(f"transmittance: expected float values in [0, 1], got {t0.dtype}")
    if t0.size:
        lo, hi = float(np.min(t0)), float(np.max(t0))
        if not (0.0 <= lo and hi <= 1.0):  # NaN fails both
            raise FogsimInputError(f"transmittance: values must lie in [0, 1] (min {lo:g}, "
                                   f"max {hi:g}): a transmittance is a fraction of light")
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


def fog_image(clear: np.ndarray, geometry: ImageGeometry | np.ndarray | None = None,
              medium: Any = None, config: FogConfig | str | None = None, *,
              labels: np.ndarray | None = None, instance_ids: np.ndarray | None = None,
              out: np.ndarray | None = None,
              depth_m: np.ndarray | None = None, distance_m: np.ndarray | None = None,
              intrinsics: Intrinsics | None = None, fog: Any = None, mor_m: float | None = None,
              beta: float | None = None, height_fog: ExponentialHeightFog | None = None,
              camera_height_m: float | None = None, camera_pitch_rad: float | None = None,
              camera_roll_rad: float | None = None, mode: str | None = None,
              refine: str | None = None, airlight: Any = None, invalid: str | None = None,
              guided_radius: int | None = None, guided_eps: float | None = None, lights: Any = None,
              light_labels: np.ndarray | None = None) -> FogImageResult:
    """Fog a clear image from its geometry: the one plan every entry point runs.

    Parameters
    ----------
    clear : ndarray (H, W, 3) uint8
        Clear image, sRGB-encoded.
    geometry : ImageGeometry
        Depth or distance (metres) and the camera. An (H, W) array here is taken as z-depth.
    medium : FogMedium
        The fog: a :class:`~fogsim.physics.Fog`, an
        :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog`, any
        :class:`~fogsim.physics.medium.FogMedium`, or a :meth:`~FogMedium.stated` dict.
    config : FogConfig or str
        :data:`PHYSICAL` (default), :data:`FOGGY_CITYSCAPES`, :data:`FOGGY_CITYSCAPES_DBF`,
        :data:`FOGGY_SYNSCAPES`, or a name of :data:`CONFIGS`.
    labels, instance_ids : ndarray (H, W), optional
        The semantic reference of ``refine="dbf"``: DBF labels, or Cityscapes
        ``gtFine_instanceIds`` (converted by :func:`~fogsim.image.dbf.dbf_labels_from_instance_ids`).
    out : ndarray (H, W, 3) uint8, optional
        Buffer for the foggy image (reused between calls on the fused path): writeable,
        C-contiguous, of the image's shape. It may be the clear image itself (fogged in place:
        the same result as without ``out``; a call that fails leaves that image as it was). A
        separate buffer's content is unspecified after a call that raises (the fused pass finds
        a negative depth while it writes).

    Other Parameters
    ----------------
    depth_m, distance_m, intrinsics, camera_height_m, camera_pitch_rad, camera_roll_rad :
        Shorthands that build the :class:`ImageGeometry`.
    fog, mor_m, beta, height_fog :
        Shorthands for ``medium`` (exactly one): a medium, a MOR (m, 5 % contrast), an
        extinction (1/m), an :class:`ExponentialHeightFog`.
    lights : LightSource, list of LightSource, or "detect", optional
        Light sources (camera frame, :mod:`fogsim.image.lights`; a single one may be given as
        itself) for the night terms; with a
        config without ``night`` they switch on :data:`NIGHT`'s terms. ``"detect"`` (or a
        ``night`` config with ``detect_lights`` and no lights) finds them in the clear image
        (:func:`~fogsim.image.light_detection.detect_lights`), restricted to Cityscapes traffic
        lights and vehicles when ``light_labels`` (label ids, (H, W)) is given.
    mode, refine, airlight, invalid, guided_radius, guided_eps :
        Override fields of ``config``. ``mode="reference"`` without a config means
        :data:`FOGGY_CITYSCAPES`; ``mode="linear"`` is the old spelling of ``"physical"``.

    Returns
    -------
    FogImageResult

    Notes
    -----
    :math:`I = t R + (1 - t) L` with :math:`t = e^{-\\tau}`, :math:`\\tau` the optical depth of
    the medium along each pixel's ray up to its surface (:math:`\\sigma_t D` for homogeneous fog);
    see ``docs/physics.md#beer-lambert-transmittance``.

    Examples
    --------
    >>> import numpy as np
    >>> from fogsim import Fog
    >>> img = np.full((4, 6, 3), 100, np.uint8)
    >>> geo = ImageGeometry.from_distance(np.full((4, 6), 150.0))
    >>> res = fog_image(img, geo, Fog.from_mor(150.0), PHYSICAL.with_(airlight=1.0))
    >>> round(float(res.transmittance[0, 0]), 3)
    0.05
    >>> res.parameters()["config"]
    'physical+airlight=1.0'
    """
    img = np.asarray(clear)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise FogsimInputError(f"image: expected an (H, W, 3) uint8 RGB image, got {img.dtype} {img.shape}")
    if img.shape[0] < 1 or img.shape[1] < 1:
        raise FogsimInputError(f"image: empty (shape {img.shape}); expected at least 1x1 pixels")
    # -- the geometry ---------------------------------------------------------------------------
    if isinstance(geometry, np.ndarray):  # fog_image(img, depth, ...): the old positional form
        if depth_m is not None:
            raise FogsimInputError("depth given twice (positionally and as depth_m=)")
        geometry, depth_m = None, geometry
    if geometry is None:
        kw = {k: v for k, v in (("camera_height_m", camera_height_m),
                                ("camera_pitch_rad", camera_pitch_rad),
                                ("camera_roll_rad", camera_roll_rad)) if v is not None}
        geometry = ImageGeometry(depth_m=depth_m, distance_m=distance_m, intrinsics=intrinsics, **kw)
    elif not isinstance(geometry, ImageGeometry):
        raise FogsimInputError(f"geometry={geometry!r}: expected an ImageGeometry (or a depth array)")
    elif any(v is not None for v in (depth_m, distance_m, intrinsics, camera_height_m, camera_pitch_rad,
                                     camera_roll_rad)):
        raise FogsimInputError("give the geometry either as geometry= or as depth_m=/distance_m=/"
                               "intrinsics=/camera_*=, not both")
    # -- the medium ----------------------------------------------------------------------------
    if height_fog is not None:
        if any(x is not None for x in (medium, fog, mor_m, beta)):
            raise FogsimInputError("give either height_fog= or one of medium=/fog=/mor_m=/beta=, not both")
        if not isinstance(height_fog, ExponentialHeightFog):
            raise FogsimInputError(f"height_fog={height_fog!r}: expected an ExponentialHeightFog")
        med = height_fog
    elif medium is not None:
        if any(x is not None for x in (fog, mor_m, beta)):
            raise FogsimInputError("give the fog once: medium= or one of fog=/mor_m=/beta=")
        med = resolve_fog(medium)
    else:
        med = resolve_fog(fog, mor_m, beta)
    # -- the config ----------------------------------------------------------------------------
    if mode is not None:
        mode = normalize_mode(mode)  # once: the deprecation warning of "linear" once per call
    if config is None and mode == "reference":
        cfg = FOGGY_CITYSCAPES
    else:
        cfg = get_config(config)
    changes = {k: v for k, v in (("mode", mode), ("refine", refine), ("airlight", airlight),
                                 ("invalid", invalid), ("guided_radius", guided_radius),
                                 ("guided_eps", guided_eps)) if v is not None}
    if "mode" in changes:
        if changes["mode"] == cfg.mode:
            del changes["mode"]
        else:  # a mode brings its distance convention
            changes["distance_convention"] = changes["mode"]
    for k in [k for k, v in changes.items() if k != "airlight" and getattr(cfg, k) == v]:
        del changes[k]
    cfg = cfg.with_(**changes)
    if lights is not None and cfg.night is None:
        cfg = cfg.with_(night=NIGHT.night, name=cfg.name + "+night")
    return _run(img, geometry, med, cfg, labels, instance_ids, out, lights, light_labels)


def _checked_geometry(img: np.ndarray, geo: ImageGeometry) -> np.ndarray:
    raw = geo.raw
    if raw.shape != img.shape[:2]:
        raise FogsimInputError(f"{geo.name}: shape {raw.shape} does not match the image {img.shape[:2]}")
    if not (np.issubdtype(raw.dtype, np.floating) or np.issubdtype(raw.dtype, np.integer)) or \
            raw.dtype == np.bool_:
        raise FogsimInputError(f"{geo.name}: expected a numeric array in metres, got {raw.dtype}")
    if geo.depth_m is not None:
        if geo.intrinsics is None:
            raise FogsimInputError("depth: z-depth needs camera intrinsics to become ray distance; "
                                   "pass intrinsics= (CLI: --camera or --intrinsics), or pass "
                                   "distance_m= if the values are camera-to-point distances")
        geo.intrinsics.check_shape(raw.shape, geo.name)
    return raw


def _extinction_rgb(fog: Fog) -> np.ndarray | float:
    return fog.sigma_t_per_m if fog.is_grey else fog.sigma_t_rgb()


def _optical_transmittance(med: FogMedium, geo: ImageGeometry, dist: np.ndarray, name: str) -> np.ndarray:
    """t0 = exp(-tau) per pixel ((H, W), or (H, W, 3) when the fog is not grey)."""
    if isinstance(med, Fog):
        return beer_lambert(dist, _extinction_rgb(med), name=name)
    dirs = geo.world_directions(dist.shape)
    origin = geo.position_m(ground_height_m(med))
    from fogsim.physics.field import FogField

    if isinstance(med, FogField) and med.steps is None:
        # a camera's rays share the origin: tabulate tau on every stride-th ray and interpolate
        # (docs/heterogeneous.md#fast-camera-path); stride x pixel pitch ~ 2 mrad keeps it as
        # accurate as a 64-step march (max |dt| ~ 5e-4 on the bench field) at ~0.1 s for 2 MP
        from fogsim.physics._field_image import optical_depth_image

        stride = max(1, min(8, int(0.002 * float(geo.intrinsics.fx))))
        tau = optical_depth_image(med, origin, dirs, dist, stride=stride, samples=64)
    else:
        tau = med.optical_depth_along(origin, dirs, dist)
    if med.angstrom_exponent == 0.0:
        return np.exp(-tau)
    ratios = np.array([angstrom_ratio(med, lam) for lam in RGB_WAVELENGTHS_NM])
    return np.exp(-tau[..., None] * ratios)


def _run_fused(img: np.ndarray, geo: ImageGeometry, raw: np.ndarray, fog: Fog, cfg: FogConfig,
               L: AirlightEstimate, info: dict, out: np.ndarray | None) -> FogImageResult:
    """Homogeneous fog without refinement: distance, transmittance, decode, compose and encode in
    one pass over the pixels (:func:`fogsim.image._fused.fog_u8_fused`); the depth is validated
    from the statistics gathered in that pass, and the t and D maps are computed only when read."""
    from fogsim.image._fused import fog_u8_fused

    beta = _extinction_rgb(fog)
    is_z = geo.depth_m is not None
    # an out that overlaps the clear image (out=clear, in place) is written only once the result
    # is final: a second pass (NaN depth filled) must read the clear image, and an invalid depth
    # must leave it untouched
    staged = out is not None and np.may_share_memory(out, img)
    kw = dict(mode=cfg.mode, intrinsics=geo.intrinsics, convention=cfg.distance_convention,
              depth_is_distance=not is_z, out=None if staged else out)
    foggy, (nan, lo, _) = fog_u8_fused(img, raw, beta, L.value, **kw)
    d = raw
    if lo < 0:
        raise FogsimInputError(f"{geo.name}: contains negative values (min {lo:g}); expected metres >= 0")
    if nan:
        if cfg.invalid == "error":
            raise FogsimInputError(f"{geo.name}: contains {nan} NaN pixels (invalid='error')")
        d = fill_invalid_nearest(np.asarray(raw, dtype=np.float64), name=geo.name)
        info["filled_invalid_px"] = int(nan)
        foggy, _ = fog_u8_fused(img, d, beta, L.value, **{**kw, "out": foggy if staged else out})
    if staged:
        out[...] = foggy
        foggy = out

    def distance() -> np.ndarray:
        if not is_z:  # a copy, as on the other paths: the result never aliases the caller's depth
            return np.array(d, dtype=np.float64) if d is raw else np.asarray(d, dtype=np.float64)
        return z_depth_to_distance(d, geo.intrinsics, cfg.distance_convention, name=geo.name)

    def t_raw() -> np.ndarray:
        return beer_lambert(result.distance_m, beta, name=geo.name)

    result = FogImageResult(foggy, airlight=L, medium=fog, config=cfg, info=info, distance=distance,
                            t_raw=t_raw)
    return result


def _run(img: np.ndarray, geo: ImageGeometry, med: FogMedium, cfg: FogConfig,
         labels: np.ndarray | None, instance_ids: np.ndarray | None,
         out: np.ndarray | None, lights: Any = None,
         light_labels: np.ndarray | None = None) -> FogImageResult:
    raw = _checked_geometry(img, geo)
    if out is not None:  # one check for every path, before any work
        check_buffer(out, (img.shape,), "out", (np.uint8,))
    if cfg.refine != "dbf" and (labels is not None or instance_ids is not None):
        raise FogsimInputError(f"labels=/instance_ids= are only used by refine='dbf', not {cfg.refine!r}")
    if cfg.refine == "dbf" and (labels is None) == (instance_ids is None):
        raise FogsimInputError("refine='dbf': give exactly one of labels= (DBF label map) or "
                               "instance_ids= (Cityscapes gtFine instanceIds)")
    L = estimate_airlight(img, cfg.airlight)
    info: dict = {}
    if isinstance(med, Fog) and cfg.refine == "none" and cfg.night is None:
        return _run_fused(img, geo, raw, med, cfg, L, info, out)
    if not isinstance(med, Fog):  # heterogeneous: the camera's pose in it changes the image too
        zg = ground_height_m(med)
        z_cam = float(geo.position_m(zg)[2])
        if isinstance(med, ExponentialHeightFog):
            info.update({"height_fog_sigma_t_ground_per_m": med.sigma_t_ground_per_m,
                         "height_fog_scale_height_m": med.scale_height_m,
                         "height_fog_sigma_t_camera_per_m": float(med.sigma_t_at(z_cam))})
        # the height above the ground, and the camera's and the ground's world z
        height = geo.camera_height_m if geo.camera_to_world is None else z_cam - zg
        info.update({"camera_height_m": height, "camera_z_m": z_cam, "ground_height_m": zg,
                     "camera_pitch_rad": geo.pitch_rad})
        if geo.camera_roll_rad != 0.0:
            info["camera_roll_rad"] = geo.camera_roll_rad
    d = raw.astype(np.float64)
    if (d < 0).any():
        raise FogsimInputError(f"{geo.name}: contains negative values (min {np.nanmin(d):g}); "
                               "expected metres >= 0")
    nan = np.isnan(d)
    if nan.any():
        if cfg.invalid == "error":
            raise FogsimInputError(f"{geo.name}: contains {int(nan.sum())} NaN pixels (invalid='error')")
        d = fill_invalid_nearest(d, name=geo.name)
        info["filled_invalid_px"] = int(nan.sum())
    if geo.depth_m is not None:
        dist = z_depth_to_distance(d, geo.intrinsics, cfg.distance_convention, name=geo.name)
    else:
        dist = d
    if cfg.refine == "guided":  # before any work: a huge window only exhausts memory
        check_guided_radius(cfg.guided_radius, img.shape, "guided_radius")
    t0 = _optical_transmittance(med, geo, dist, geo.name)
    t = refine_transmittance(t0, img, cfg.refine, radius=cfg.guided_radius, eps=cfg.guided_eps,
                             labels=labels, instance_ids=instance_ids)
    if cfg.night is not None:
        foggy = _night_terms(img, t, L, dist, geo, med, cfg, lights, light_labels, info)
    else:
        foggy = compose_fog(img, t, L.value, mode=cfg.mode)
    if out is not None:
        out[...] = foggy
        foggy = out
    return FogImageResult(foggy, airlight=L, medium=med, config=cfg, info=info, distance=dist,
                          t_raw=t0, t=t)


def _night_terms(img: np.ndarray, t: np.ndarray, L: AirlightEstimate, dist: np.ndarray,
                 geo: ImageGeometry, med: FogMedium, cfg: FogConfig, lights: Any,
                 light_labels: np.ndarray | None, info: dict) -> np.ndarray:
    """The night terms of :mod:`fogsim.image.night` on top of the physical composition."""
    from fogsim.image.night import apply_night

    if not isinstance(med, Fog):
        raise FogsimInputError("night: the lights' airlight needs a homogeneous fogsim Fog")
    if geo.intrinsics is None:
        raise FogsimInputError("night: the lights need intrinsics= (each pixel's ray)")
    night = cfg.night
    if isinstance(lights, str):
        if lights != "detect":
            raise FogsimInputError(f"lights={lights!r}: expected a LightSource, a list of them or 'detect'")
        lights = None
        detect = True
    else:
        detect = lights is None and night.detect_lights
    if detect:
        from fogsim.image.light_detection import detect_lights

        kw = {"depth_m": geo.depth_m} if geo.depth_m is not None else {"distance_m": dist}
        if geo.depth_m is not None and np.isnan(np.asarray(geo.depth_m, np.float64)).any():
            kw = {"distance_m": dist}
        lights = detect_lights(img, geo.intrinsics, labels=light_labels,
                               white_nits=night.white_nits, saturated_nits=night.saturated_nits, **kw)
        info["lights_detected"] = len(lights)
    from fogsim.image.lights import LightSource

    lights = [lights] if isinstance(lights, LightSource) else list(lights or [])
    for i, li in enumerate(lights):
        if not isinstance(li, LightSource):
            raise FogsimInputError(f"lights[{i}]={li!r}: expected a fogsim LightSource")
    foggy, extra = apply_night(img, t, L.value, dist, geo.intrinsics, med, night, lights)
    info.update({f"night_{k}": v for k, v in extra.items()})
    return foggy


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
    mode : {"reference", "physical"}

    Returns
    -------
    foggy : ndarray (H, W, 3) uint8
    """
    img = check_image(clear)
    t = check_transmittance(transmittance, img.shape[:2])
    L = estimate_airlight(img, airlight)
    return compose_fog(img, t, L.value, mode=mode)
