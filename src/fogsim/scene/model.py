"""The scene model: plain-data description of a street scene (geometry, materials, lights, camera).

World frame: x forward along the street, y left, z up, metres (the KITTI vehicle / LiDAR frame).
The road is centred on ``y = 0`` and runs along +x; the ground is the plane ``z = 0`` split into
strips along the street (road, sidewalks, terrain), sidewalks raised by a kerb.

Every object is a frozen dataclass of plain floats, ints, strings and tuples, so a scene can be
compared with ``==`` and serialised with :meth:`StreetScene.to_dict` / :meth:`StreetScene.from_dict`
(JSON-compatible). :func:`fogsim.scene.street.generate_street_scene` builds a varied, seeded
street; :mod:`fogsim.scene.raycast` and :mod:`fogsim.render` turn one into pictures.

Colours (``albedo``, ``emission``, light intensities, sky) are **linear** RGB
(docs/physics.md#srgb-and-linear-light).

>>> from fogsim.scene.model import Box, Ground, GroundStrip, StreetScene
>>> from fogsim.scene import labels as L
>>> scene = StreetScene(boxes=(Box((10, -1, 0), (12, 1, 3), L.BUILDING),),
...                     ground=Ground(strips=(GroundStrip(-3.5, 3.5, L.ROAD),)))
>>> StreetScene.from_dict(scene.to_dict()) == scene
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.scene import labels as L

RGB = tuple[float, float, float]
Vec3 = tuple[float, float, float]

#: Surface materials understood by the ray caster (index = material code in :class:`RayHits`).
MATERIALS: Final[tuple[str, ...]] = ("diffuse", "metal", "glass", "emissive")
#: Procedural texture kinds (index = texture code); ``None`` is "plain" (only subtle noise).
TEXTURES: Final[tuple[str, ...]] = ("plain", "lanes", "windows", "paving", "grass", "foliage",
                                    "asphalt", "bark")


def _vec3(v: Any, name: str) -> Vec3:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise FogsimInputError(f"{name}={v!r}: expected 3 finite numbers")
    return (float(a[0]), float(a[1]), float(a[2]))


def _check_common(obj: Any) -> None:
    object.__setattr__(obj, "albedo", _vec3(obj.albedo, "albedo"))
    object.__setattr__(obj, "emission", _vec3(obj.emission, "emission"))
    if obj.label_id not in L.LABELS:
        raise FogsimInputError(f"label_id={obj.label_id!r}: expected a Cityscapes id in "
                               f"{sorted(L.LABELS)}")
    if obj.material not in MATERIALS:
        raise FogsimInputError(f"material={obj.material!r}: expected one of {MATERIALS}")
    if obj.texture is not None and obj.texture not in TEXTURES:
        raise FogsimInputError(f"texture={obj.texture!r}: expected None or one of {TEXTURES}")
    if not (isinstance(obj.instance_id, int) and obj.instance_id >= 0):
        raise FogsimInputError(f"instance_id={obj.instance_id!r}: expected an int >= 0")


@dataclass(frozen=True)
class Box:
    """Axis-aligned box between corners ``min_m`` and ``max_m`` (world metres).

    Parameters
    ----------
    min_m, max_m : tuple of 3 float
        Lower and upper corners, ``min_m < max_m`` on every axis.
    label_id : int
        Cityscapes label id (see :mod:`fogsim.scene.labels`).
    instance_id : int
        0 for "stuff" (building, road, ...), a unique id > 0 per object instance.
    albedo : tuple of 3 float
        Linear-RGB diffuse reflectance in [0, 1].
    material : str
        One of :data:`MATERIALS`.
    texture : str or None
        Procedural texture kind, one of :data:`TEXTURES`.
    emission : tuple of 3 float
        Emitted linear-RGB radiance (for ``material="emissive"``), in the renderer's units.
    """

    min_m: Vec3
    max_m: Vec3
    label_id: int
    instance_id: int = 0
    albedo: RGB = (0.5, 0.5, 0.5)
    material: str = "diffuse"
    texture: str | None = None
    emission: RGB = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        lo, hi = _vec3(self.min_m, "min_m"), _vec3(self.max_m, "max_m")
        if not all(a < b for a, b in zip(lo, hi)):
            raise FogsimInputError(f"box min_m={lo}, max_m={hi}: expected min < max on every axis")
        object.__setattr__(self, "min_m", lo)
        object.__setattr__(self, "max_m", hi)
        _check_common(self)


@dataclass(frozen=True)
class Sphere:
    """Sphere of ``radius_m`` around ``center_m``; other fields as in :class:`Box`."""

    center_m: Vec3
    radius_m: float
    label_id: int
    instance_id: int = 0
    albedo: RGB = (0.5, 0.5, 0.5)
    material: str = "diffuse"
    texture: str | None = None
    emission: RGB = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", _vec3(self.center_m, "center_m"))
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise FogsimInputError(f"radius_m={self.radius_m!r}: expected a radius > 0 m")
        object.__setattr__(self, "radius_m", float(self.radius_m))
        _check_common(self)


@dataclass(frozen=True)
class Cylinder:
    """Vertical capped cylinder: axis through ``center_xy_m``, from ``z_min_m`` to ``z_max_m``."""

    center_xy_m: tuple[float, float]
    z_min_m: float
    z_max_m: float
    radius_m: float
    label_id: int
    instance_id: int = 0
    albedo: RGB = (0.5, 0.5, 0.5)
    material: str = "diffuse"
    texture: str | None = None
    emission: RGB = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        c = np.asarray(self.center_xy_m, dtype=np.float64).reshape(-1)
        if c.shape != (2,) or not np.isfinite(c).all():
            raise FogsimInputError(f"center_xy_m={self.center_xy_m!r}: expected 2 finite numbers")
        object.__setattr__(self, "center_xy_m", (float(c[0]), float(c[1])))
        if not (self.z_min_m < self.z_max_m):
            raise FogsimInputError(f"cylinder z_min_m={self.z_min_m!r}, z_max_m={self.z_max_m!r}: "
                                   "expected z_min_m < z_max_m")
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise FogsimInputError(f"radius_m={self.radius_m!r}: expected a radius > 0 m")
        for n in ("z_min_m", "z_max_m", "radius_m"):
            object.__setattr__(self, n, float(getattr(self, n)))
        _check_common(self)


@dataclass(frozen=True)
class GroundStrip:
    """A strip of ground ``y_min_m <= y < y_max_m``, infinite along x.

    ``height_m > 0`` raises the strip (a sidewalk with a kerb) between ``Ground.x_min_m`` and
    ``Ground.x_max_m``; outside that range, and for ``height_m == 0``, it lies on ``z = 0``.
    """

    y_min_m: float
    y_max_m: float
    label_id: int
    albedo: RGB = (0.1, 0.1, 0.1)
    texture: str | None = None
    height_m: float = 0.0
    material: str = "diffuse"
    instance_id: int = 0
    emission: RGB = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (self.y_min_m < self.y_max_m):
            raise FogsimInputError(f"ground strip y_min_m={self.y_min_m!r}, y_max_m={self.y_max_m!r}: "
                                   "expected y_min_m < y_max_m")
        if not (self.height_m >= 0):
            raise FogsimInputError(f"height_m={self.height_m!r}: expected >= 0 m")
        for n in ("y_min_m", "y_max_m", "height_m"):
            object.__setattr__(self, n, float(getattr(self, n)))
        _check_common(self)


@dataclass(frozen=True)
class LaneMarking:
    """A painted line along x at ``y_m`` on the ground (texture ``"lanes"`` strips only).

    ``dash_length_m == 0`` draws a solid line; otherwise dashes of ``dash_length_m`` separated
    by ``gap_length_m``, starting at x = 0.
    """

    y_m: float
    width_m: float = 0.15
    dash_length_m: float = 0.0
    gap_length_m: float = 0.0
    albedo: RGB = (0.62, 0.62, 0.60)

    def __post_init__(self) -> None:
        if not (self.width_m > 0 and self.dash_length_m >= 0 and self.gap_length_m >= 0):
            raise FogsimInputError(f"lane marking width_m={self.width_m!r}, dash_length_m="
                                   f"{self.dash_length_m!r}, gap_length_m={self.gap_length_m!r}: "
                                   "expected width > 0 and lengths >= 0")
        for n in ("y_m", "width_m", "dash_length_m", "gap_length_m"):
            object.__setattr__(self, n, float(getattr(self, n)))
        object.__setattr__(self, "albedo", _vec3(self.albedo, "albedo"))


@dataclass(frozen=True)
class Ground:
    """The ground plane ``z = 0``: strips along the street, ``default_*`` elsewhere."""

    strips: tuple[GroundStrip, ...]
    markings: tuple[LaneMarking, ...] = ()
    x_min_m: float = -50.0
    x_max_m: float = 250.0
    default_label_id: int = L.TERRAIN
    default_albedo: RGB = (0.07, 0.09, 0.04)
    default_texture: str | None = "grass"

    def __post_init__(self) -> None:
        object.__setattr__(self, "strips", tuple(self.strips))
        object.__setattr__(self, "markings", tuple(self.markings))
        object.__setattr__(self, "default_albedo", _vec3(self.default_albedo, "default_albedo"))


def _unit3(v, name: str) -> Vec3:
    """A 3-vector normalised to unit length; a zero vector is refused."""
    d = np.asarray(_vec3(v, name))
    n = float(np.linalg.norm(d))
    if n == 0:
        raise FogsimInputError(f"{name}: expected a non-zero vector")
    return _vec3(d / n, name)


@dataclass(frozen=True)
class PointLight:
    """Isotropic point light; ``intensity_w_sr`` is linear-RGB radiant intensity in W/sr."""

    position_m: Vec3
    intensity_w_sr: RGB

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", _vec3(self.position_m, "position_m"))
        object.__setattr__(self, "intensity_w_sr", _vec3(self.intensity_w_sr, "intensity_w_sr"))


@dataclass(frozen=True)
class SpotLight:
    """Spot light (street-lamp head, headlight) emitting into a cone around ``direction``.

    ``cone_half_angle_rad`` is the half opening angle; ``intensity_w_sr`` is the on-axis
    linear-RGB radiant intensity; ``kind`` says what it belongs to (``"street_lamp"``,
    ``"headlight"``, ``"taillight"``).
    """

    position_m: Vec3
    direction: Vec3
    cone_half_angle_rad: float
    intensity_w_sr: RGB
    kind: str = "street_lamp"
    instance_id: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", _vec3(self.position_m, "position_m"))
        object.__setattr__(self, "direction", _unit3(self.direction, "direction"))
        if not (0 < self.cone_half_angle_rad < math.pi):
            raise FogsimInputError(f"cone_half_angle_rad={self.cone_half_angle_rad!r}: "
                                   "expected an angle in (0, pi)")
        object.__setattr__(self, "intensity_w_sr", _vec3(self.intensity_w_sr, "intensity_w_sr"))


@dataclass(frozen=True)
class Sun:
    """Directional light: unit ``direction`` *towards* the sun, linear-RGB ``irradiance_w_m2``."""

    direction: Vec3
    irradiance_w_m2: RGB

    def __post_init__(self) -> None:
        object.__setattr__(self, "direction", _unit3(self.direction, "sun direction"))
        object.__setattr__(self, "irradiance_w_m2", _vec3(self.irradiance_w_m2, "irradiance_w_m2"))


@dataclass(frozen=True)
class CameraPose:
    """Camera position and orientation in the world frame.

    Parameters
    ----------
    position_m : tuple of 3 float
        Optical centre (x forward, y left, z up).
    yaw_rad : float
        Heading about +z; 0 looks along +x, positive turns left (towards +y).
    pitch_rad : float
        Elevation of the optical axis; positive looks up.
    roll_rad : float
        Rotation about the optical axis; positive turns the image clockwise as seen by the camera.

    Notes
    -----
    Camera axes follow OpenCV: x right, y down, z forward (optical axis).
    """

    position_m: Vec3 = (0.0, -1.75, 1.5)
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    roll_rad: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", _vec3(self.position_m, "position_m"))
        for n in ("yaw_rad", "pitch_rad", "roll_rad"):
            v = getattr(self, n)
            if not math.isfinite(v):
                raise FogsimInputError(f"{n}={v!r}: expected a finite angle")
            object.__setattr__(self, n, float(v))

    def rotation(self) -> np.ndarray:
        """Rotation (3, 3) float64 from camera (OpenCV) axes to world axes: ``d_w = R @ d_c``.

        Examples
        --------
        >>> import math
        >>> from fogsim.scene import CameraPose
        >>> CameraPose().rotation() @ (0, 0, 1)  # the optical axis looks along +x
        array([1., 0., 0.])
        >>> (CameraPose(yaw_rad=math.pi / 2).rotation() @ (0, 0, 1)).round(12)  # turned left: +y
        array([0., 1., 0.])
        """
        # camera x right -> world -y, camera y down -> world -z, camera z forward -> world +x
        r0 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        cr, sr = math.cos(self.roll_rad), math.sin(self.roll_rad)
        roll = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])  # about camera z
        cp, sp = math.cos(self.pitch_rad), math.sin(self.pitch_rad)
        pitch = np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])  # x -> (cp, 0, sp)
        cy, sy = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        return yaw @ pitch @ r0 @ roll

    def to_world(self) -> np.ndarray:
        """Camera-to-world transform (4, 4): :meth:`rotation` and the position, as
        :class:`fogsim.image.ImageGeometry` ``camera_to_world`` takes it.

        Examples
        --------
        >>> from fogsim.scene import CameraPose
        >>> CameraPose(position_m=(1.0, 2.0, 1.5)).to_world()[:3, 3]
        array([1. , 2. , 1.5])
        """
        t = np.eye(4)
        t[:3, :3] = self.rotation()
        t[:3, 3] = self.position_m
        return t

    def pixel_rays(self, intrinsics: Intrinsics, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """World-space rays through every pixel centre.

        Pixel centre (c, r) (0-based column, row) has image coordinates
        ``(c + pixel_origin, r + pixel_origin)``.

        Returns
        -------
        directions : numpy.ndarray
            (height, width, 3) float64 unit world directions.
        inv_cos : numpy.ndarray
            (height, width) float64 ray-distance / z-depth factor (see
            :func:`fogsim.camera.geometry.distance_factor`, ``convention="physical"``;
            docs/physics.md#z-depth-and-ray-distance).

        Examples
        --------
        >>> from fogsim.scene import CameraPose, default_intrinsics
        >>> d, inv_cos = CameraPose().pixel_rays(default_intrinsics(4, 2), 4, 2)
        >>> d.shape, bool((inv_cos >= 1).all())
        ((2, 4, 3), True)
        """
        if not (isinstance(width, (int, np.integer)) and isinstance(height, (int, np.integer))
                and width > 0 and height > 0):
            raise FogsimInputError(f"width={width!r}, height={height!r}: expected ints > 0")
        k = intrinsics
        u = (np.arange(width, dtype=np.float64) + k.pixel_origin - k.cx) / k.fx
        v = (np.arange(height, dtype=np.float64) + k.pixel_origin - k.cy) / k.fy
        dc = np.empty((height, width, 3))
        dc[..., 0] = u[None, :]
        dc[..., 1] = v[:, None]
        dc[..., 2] = 1.0
        f = np.sqrt(1.0 + u[None, :] ** 2 + v[:, None] ** 2)
        dw = (dc / f[..., None]) @ self.rotation().T
        return dw, f


@dataclass(frozen=True)
class StreetScene:
    """Everything a renderer needs: geometry, materials, lights, sky and a default camera.

    ``sky_horizon_rgb`` / ``sky_zenith_rgb`` are linear-RGB sky radiances at the horizon and the
    zenith (the sky is brighter at the horizon, overcast-like). ``seed`` records how the scene was
    generated (``None`` when built by hand or from a Generator).
    """

    boxes: tuple[Box, ...] = ()
    spheres: tuple[Sphere, ...] = ()
    cylinders: tuple[Cylinder, ...] = ()
    ground: Ground = field(default_factory=lambda: Ground(strips=()))
    point_lights: tuple[PointLight, ...] = ()
    spot_lights: tuple[SpotLight, ...] = ()
    sun: Sun = field(default_factory=lambda: Sun((0.4, -0.3, 0.7), (2.2, 2.1, 1.9)))
    sky_horizon_rgb: RGB = (0.80, 0.83, 0.86)
    sky_zenith_rgb: RGB = (0.45, 0.52, 0.64)
    camera: CameraPose = field(default_factory=CameraPose)
    length_m: float = 0.0
    seed: int | None = None

    def __post_init__(self) -> None:
        for n in ("boxes", "spheres", "cylinders", "point_lights", "spot_lights"):
            object.__setattr__(self, n, tuple(getattr(self, n)))
        object.__setattr__(self, "sky_horizon_rgb", _vec3(self.sky_horizon_rgb, "sky_horizon_rgb"))
        object.__setattr__(self, "sky_zenith_rgb", _vec3(self.sky_zenith_rgb, "sky_zenith_rgb"))

    def primitives(self) -> tuple[Box | Sphere | Cylinder, ...]:
        """All solid primitives in ray-caster order: boxes, spheres, cylinders.

        Raised ground strips are not included; the ray caster adds them as boxes after these.
        """
        return self.boxes + self.spheres + self.cylinders

    def instance_labels(self) -> dict[int, int]:
        """Instance id -> label id of every object instance (> 0)."""
        out: dict[int, int] = {}
        for p in self.primitives():
            if p.instance_id > 0:
                out.setdefault(p.instance_id, p.label_id)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible dict (nested dicts, lists, floats, ints, strings, None)."""
        return _to_jsonable(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "StreetScene":
        """Inverse of :meth:`to_dict`."""
        if not isinstance(data, dict):
            raise FogsimInputError(f"scene: expected a dict, got {type(data).__name__}")
        try:
            g = data["ground"]
            ground = Ground(strips=tuple(GroundStrip(**_tup(s)) for s in g["strips"]),
                            markings=tuple(LaneMarking(**_tup(m)) for m in g["markings"]),
                            **_tup({k: v for k, v in g.items() if k not in ("strips", "markings")}))
            return cls(
                boxes=tuple(Box(**_tup(b)) for b in data["boxes"]),
                spheres=tuple(Sphere(**_tup(s)) for s in data["spheres"]),
                cylinders=tuple(Cylinder(**_tup(c)) for c in data["cylinders"]),
                ground=ground,
                point_lights=tuple(PointLight(**_tup(p)) for p in data["point_lights"]),
                spot_lights=tuple(SpotLight(**_tup(s)) for s in data["spot_lights"]),
                sun=Sun(**_tup(data["sun"])),
                sky_horizon_rgb=tuple(data["sky_horizon_rgb"]),
                sky_zenith_rgb=tuple(data["sky_zenith_rgb"]),
                camera=CameraPose(**_tup(data["camera"])),
                length_m=float(data["length_m"]),
                seed=data["seed"],
            )
        except (KeyError, TypeError) as exc:
            raise FogsimInputError(f"scene: not a fogsim StreetScene dict ({exc})") from None


def _to_jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_jsonable(v) for v in obj]
    return obj


def _tup(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}


__all__ = [
    "MATERIALS", "RGB", "TEXTURES", "Box", "CameraPose", "Cylinder", "Ground", "GroundStrip",
    "LaneMarking", "PointLight", "Sphere", "SpotLight", "StreetScene", "Sun", "Vec3",
]
