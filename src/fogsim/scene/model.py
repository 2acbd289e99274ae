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

Light levels are **photometric** (docs/rendering.md#light-levels-and-exposure): day and night
share one scale, so a renderer's output is an absolute luminance and a picture needs an exposure
(:func:`fogsim.render.exposure.auto_exposure`).

* radiance (``emission``, sky, the renderers' output): linear RGB whose Rec.709 luminance
  ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` is in cd/m^2 (nits);
* light intensities (:attr:`PointLight.intensity_cd`, :attr:`SpotLight.intensity_cd`): RGB whose
  luminance is the luminous intensity in candela (cd); a lamp of ``I`` cd at ``d`` m gives
  ``I / d^2`` lux on a surface facing it;
* the sun (:attr:`Sun.illuminance_lux`): RGB whose luminance is the illuminance in lux on a
  surface normal to the sun; the sky: a CIE standard general sky (:class:`fogsim.scene.sky.Sky`).

Typical values (the presets): clear-sky sun 70-100 klx, clear-sky zenith 1.4-10 kcd/m^2 (diffuse
horizontal 10-16 klx), urban night sky 0.02 cd/m^2, LED street lantern 12,000 lm (4,900 cd on
axis), low-beam headlight 1,200 lm (16,000 cd peak), taillight 8 cd, lamp diffusers and signals
10^3-10^4 cd/m^2.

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
from fogsim.physics.checks import int_scalar, real_scalar, show
from fogsim.scene import labels as L
from fogsim.scene.sky import NIGHT_SKY, Sky, clear_sky_sun_lux, luminance

RGB = tuple[float, float, float]
Vec3 = tuple[float, float, float]

#: Surface materials understood by the ray caster (index = material code in :class:`RayHits`).
MATERIALS: Final[tuple[str, ...]] = ("diffuse", "metal", "glass", "emissive")
#: Procedural texture kinds (index = texture code); ``None`` is "plain" (only subtle noise).
TEXTURES: Final[tuple[str, ...]] = ("plain", "lanes", "windows", "paving", "grass", "foliage",
                                    "asphalt", "bark")


#: Largest absolute coordinate (m, each axis) of a :class:`CameraPose` position: 10,000 km, far
#: beyond any street (the scene is a flat world around the origin). Farther, the ray caster's and
#: Mitsuba's arithmetic overflows or loses all precision.
MAX_POSITION_M: Final = 1.0e7
#: Instance ids are stored as int32 (:class:`fogsim.scene.raycast.RayHits`).
_MAX_INSTANCE_ID: Final = 2**31 - 1

# --- argument checks shared by the scene model, the generator, the ray caster and the renderers:
# one implementation each; every failure is a one-line FogsimInputError naming the parameter.


def _real(v: Any, name: str, expected: str = "a finite number", ok: Any = None) -> float:
    """``v`` as a float: a finite real number (:func:`fogsim.physics.checks.real_scalar`: Python
    or numpy scalar; bool and str refused) for which ``ok(float(v))`` holds; else
    ``{name}={v!r}: expected {expected}``."""
    f = real_scalar(v, name, expected=expected)
    if ok is not None and not ok(f):
        raise FogsimInputError(f"{name}={show(v)}: expected {expected}")
    return f


def _int(v: Any, name: str, lo: int = 0, hi: int | None = None, expected: str | None = None) -> int:
    """``v`` as an int in ``lo .. hi``: a Python or numpy integer (bool, float and str refused;
    :func:`fogsim.physics.checks.int_scalar`)."""
    what = expected or (f"an int >= {lo}" if hi is None else f"an int from {lo} to {hi}")
    return int_scalar(v, name, lo=lo, hi=hi, expected=what)


def _vec(v: Any, name: str, n: int, unit: str = "") -> tuple[float, ...]:
    """``v`` as a tuple of ``n`` finite floats (any array-like of that size)."""
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        a = np.full(1, np.nan)
    if a.shape != (n,) or not np.isfinite(a).all():
        raise FogsimInputError(f"{name}={v!r}: expected {n} finite numbers{unit}")
    return tuple(float(x) for x in a)


def _vec3(v: Any, name: str) -> Vec3:
    return _vec(v, name, 3)  # type: ignore[return-value]


def _vec2(v: Any, name: str, unit: str = "") -> tuple[float, float]:
    return _vec(v, name, 2, unit)  # type: ignore[return-value]


def _rgb3(v: Any, name: str, hi: float | None = None) -> RGB:
    """3 finite numbers >= 0 (and <= ``hi``): a reflectance (``hi=1``), a radiance, an intensity."""
    a = _vec3(v, name)
    if min(a) < 0 or (hi is not None and max(a) > hi):
        what = f"in [0, {hi:g}]" if hi is not None else ">= 0"
        raise FogsimInputError(f"{name}={v!r}: expected 3 finite numbers {what}")
    return a


def _label_id(v: Any, name: str = "label_id") -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or int(v) not in L.LABELS:
        raise FogsimInputError(f"{name}={v!r}: expected a Cityscapes id in {sorted(L.LABELS)}")
    return int(v)


def _texture(v: Any, name: str = "texture") -> str | None:
    if v is not None and (not isinstance(v, str) or v not in TEXTURES):
        raise FogsimInputError(f"{name}={v!r}: expected None or one of {TEXTURES}")
    return v


def _cone(v: Any, name: str = "cone_half_angle_rad") -> float:
    """A spot's cut-off half angle, in (0, pi) rad."""
    return _real(v, name, "an angle in (0, pi)", lambda c: 0 < c < math.pi)


def _items(v: Any, name: str, kind: type | tuple[type, ...]) -> tuple:
    """``v`` as a tuple whose items are all ``kind``."""
    try:
        t = tuple(v)
    except TypeError:
        raise FogsimInputError(f"{name}: expected a sequence, got {type(v).__name__}") from None
    for x in t:
        if not isinstance(x, kind):
            want = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
            raise FogsimInputError(f"{name}: expected {want} items, got a {type(x).__name__}")
    return t


def _image_size(width: Any, height: Any, lo: int = 1, hi: int | None = None) -> tuple[int, int]:
    """``width``, ``height`` as ints of ``lo`` (.. ``hi``) px (the image-size check of the ray
    caster, ``lo=1``, and of the path tracer, 2 .. 16384)."""
    what = f"an image size >= {lo} px" if hi is None else f"an image size of {lo} to {hi} px"
    return (_int(width, "width", lo, hi, what), _int(height, "height", lo, hi, what))


def _check_common(obj: Any) -> None:
    object.__setattr__(obj, "albedo", _rgb3(obj.albedo, "albedo", 1.0))
    object.__setattr__(obj, "emission", _rgb3(obj.emission, "emission"))
    object.__setattr__(obj, "label_id", _label_id(obj.label_id))
    if not isinstance(obj.material, str) or obj.material not in MATERIALS:
        raise FogsimInputError(f"material={obj.material!r}: expected one of {MATERIALS}")
    _texture(obj.texture)
    object.__setattr__(obj, "instance_id", _int(obj.instance_id, "instance_id", 0, _MAX_INSTANCE_ID))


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
        Emitted linear-RGB radiance >= 0 (for ``material="emissive"``); its luminance is in
        cd/m^2 (:data:`EMISSIVE_LUMINANCE_CD_M2`).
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
        object.__setattr__(self, "radius_m", _real(self.radius_m, "radius_m", "a radius > 0 m",
                                                   lambda r: r > 0))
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
        object.__setattr__(self, "center_xy_m", _vec2(self.center_xy_m, "center_xy_m"))
        z0, z1 = _real(self.z_min_m, "z_min_m"), _real(self.z_max_m, "z_max_m")
        if not z0 < z1:
            raise FogsimInputError(f"cylinder z_min_m={self.z_min_m!r}, z_max_m={self.z_max_m!r}: "
                                   "expected z_min_m < z_max_m")
        r = _real(self.radius_m, "radius_m", "a radius > 0 m", lambda v: v > 0)
        for n, v in (("z_min_m", z0), ("z_max_m", z1), ("radius_m", r)):
            object.__setattr__(self, n, v)
        _check_common(self)


@dataclass(frozen=True)
class GroundStrip:
    """A strip of ground ``y_min_m <= y < y_max_m`` (finite), infinite along x.

    ``height_m > 0`` (finite) raises the strip (a sidewalk with a kerb) between
    ``Ground.x_min_m`` and ``Ground.x_max_m``; outside that range, and for ``height_m == 0``, it
    lies on ``z = 0``.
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
        y0, y1 = _real(self.y_min_m, "y_min_m"), _real(self.y_max_m, "y_max_m")
        if not y0 < y1:
            raise FogsimInputError(f"ground strip y_min_m={self.y_min_m!r}, y_max_m={self.y_max_m!r}: "
                                   "expected y_min_m < y_max_m")
        h = _real(self.height_m, "height_m", "a finite height >= 0 m", lambda v: v >= 0)
        for n, v in (("y_min_m", y0), ("y_max_m", y1), ("height_m", h)):
            object.__setattr__(self, n, v)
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
        vals = (("y_m", _real(self.y_m, "y_m")),
                ("width_m", _real(self.width_m, "width_m", "a finite width > 0 m", lambda v: v > 0)),
                ("dash_length_m", _real(self.dash_length_m, "dash_length_m",
                                        "a finite length >= 0 m", lambda v: v >= 0)),
                ("gap_length_m", _real(self.gap_length_m, "gap_length_m",
                                       "a finite length >= 0 m", lambda v: v >= 0)))
        for n, v in vals:
            object.__setattr__(self, n, v)
        object.__setattr__(self, "albedo", _rgb3(self.albedo, "albedo", 1.0))


@dataclass(frozen=True)
class Ground:
    """The ground plane ``z = 0``: strips along the street, ``default_*`` elsewhere.

    ``x_min_m < x_max_m`` (finite) bound the raised strips; ``default_label_id`` is a Cityscapes
    id, ``default_albedo`` a reflectance in [0, 1], ``default_texture`` None or one of
    :data:`TEXTURES`.
    """

    strips: tuple[GroundStrip, ...]
    markings: tuple[LaneMarking, ...] = ()
    x_min_m: float = -50.0
    x_max_m: float = 250.0
    default_label_id: int = L.TERRAIN
    default_albedo: RGB = (0.07, 0.09, 0.04)
    default_texture: str | None = "grass"

    def __post_init__(self) -> None:
        object.__setattr__(self, "strips", _items(self.strips, "strips", GroundStrip))
        object.__setattr__(self, "markings", _items(self.markings, "markings", LaneMarking))
        x0, x1 = _real(self.x_min_m, "x_min_m"), _real(self.x_max_m, "x_max_m")
        if not x0 < x1:
            raise FogsimInputError(f"ground x_min_m={self.x_min_m!r}, x_max_m={self.x_max_m!r}: "
                                   "expected x_min_m < x_max_m")
        object.__setattr__(self, "x_min_m", x0)
        object.__setattr__(self, "x_max_m", x1)
        object.__setattr__(self, "default_label_id", _label_id(self.default_label_id, "default_label_id"))
        object.__setattr__(self, "default_albedo", _rgb3(self.default_albedo, "default_albedo", 1.0))
        _texture(self.default_texture, "default_texture")



def _unit3(v, name: str) -> Vec3:
    """A 3-vector normalised to unit length; a zero vector is refused."""
    d = np.asarray(_vec3(v, name))
    n = float(np.linalg.norm(d))
    if n == 0:
        raise FogsimInputError(f"{name}: expected a non-zero vector")
    return _vec3(d / n, name)


#: Typical luminances (cd/m^2) of emissive surfaces, for scenes built by hand and for traffic
#: lights; the generator's street lamps, headlamps and tail lamps glow instead with a share of
#: their lamp's catalogue light (:data:`fogsim.scene.street.LAMP_GLOW_SHARE`). LED street-lantern diffuser ~5e3
#: (luminaire luminances 1e3-1e5, CIE 150:2017 glare limits), headlamp lens seen off-axis ~2e4
#: (on-axis a low beam's lens reaches ~1e6), LED signal head (EN 12368 class 2: 200-400 cd over a
#: 200 mm lens, ~1e4 cd/m^2), tail lamp lens (ECE R7: 4-12 cd over ~0.02 m^2, ~400 cd/m^2).
EMISSIVE_LUMINANCE_CD_M2: Final[dict[str, float]] = {
    "street_lamp": 5_000.0, "headlight": 20_000.0, "traffic_light": 10_000.0, "taillight": 400.0}

#: Fraction of the cut-off angle inside which a spot is at full intensity (Mitsuba's
#: ``beam_width`` = this times ``cutoff_angle``; the exporter's and the ray caster's profile).
SPOT_BEAM_FRACTION: Final = 0.75


def spot_falloff(theta: Any, cone_half_angle_rad: float) -> np.ndarray:
    """Relative intensity of a spot at ``theta`` off axis: 1 inside the beam
    (``SPOT_BEAM_FRACTION * cone``), falling linearly in angle to 0 at the cut-off ``cone``: the
    profile of Mitsuba 3's ``spot`` plugin (``(cutoff - theta) / (cutoff - beam_width)``);
    ``cone_half_angle_rad`` in (0, pi)."""
    c = _cone(cone_half_angle_rad)
    b = SPOT_BEAM_FRACTION * c
    t = np.asarray(theta, dtype=np.float64)
    return np.where(t <= b, 1.0, np.clip((c - t) / (c - b), 0.0, 1.0))


def spot_solid_angle(cone_half_angle_rad: float) -> float:
    """Flux per on-axis intensity (sr) of :func:`spot_falloff`: ``2 pi integral f(t) sin t dt``
    ``= 2 pi (1 + (sin b - sin c) / (c - b))`` (b the beam, c the cut-off angle); lumens / this
    = candela. ``2 pi (1 - cos c)`` for a hard-edged cone. ``cone_half_angle_rad`` in (0, pi).

    >>> round(spot_solid_angle(math.radians(60.0)), 4)
    2.4691
    """
    c = _cone(cone_half_angle_rad)
    b = SPOT_BEAM_FRACTION * c
    return 2.0 * math.pi * (1.0 + (math.sin(b) - math.sin(c)) / (c - b))


def _colour_times(colour: Any, value: float, name: str) -> RGB:
    """``colour`` normalised to luminance 1, times ``value``."""
    a = np.asarray(_vec3(colour, name))
    y = float(luminance(a))
    if not (y > 0 and (a >= 0).all()):
        raise FogsimInputError(f"{name}={colour!r}: expected a colour >= 0 with luminance > 0")
    return _vec3(a / y * value, name)


#: Colours (normalised to luminance 1 where used) of the light presets: neutral-white LED
#: (4000 K) street lantern, cool-white LED / xenon headlamp, red tail lamp.
LAMP_COLOURS: Final[dict[str, RGB]] = {"street_lamp": (1.0, 0.90, 0.72),
                                       "headlight": (1.0, 0.98, 0.94),
                                       "taillight": (1.0, 0.02, 0.005)}


@dataclass(frozen=True)
class PointLight:
    """Isotropic point light; ``intensity_cd`` is the linear-RGB luminous intensity (>= 0,
    luminance in candela): ``I / d^2`` lux at ``d`` m."""

    position_m: Vec3
    intensity_cd: RGB

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", _vec3(self.position_m, "position_m"))
        object.__setattr__(self, "intensity_cd", _rgb3(self.intensity_cd, "intensity_cd"))

    @classmethod
    def from_lumens(cls, position_m: Vec3, lumens: float,
                    colour: RGB = (1.0, 1.0, 1.0)) -> "PointLight":
        """Isotropic lamp of luminous flux ``lumens``: ``lumens / (4 pi)`` cd."""
        lm = _real(lumens, "lumens", "a luminous flux >= 0 lm", lambda v: v >= 0)
        return cls(position_m, _colour_times(colour, lm / (4.0 * math.pi), "colour"))


@dataclass(frozen=True)
class SpotLight:
    """Spot light (street-lamp head, headlight) emitting into a cone around ``direction``.

    ``cone_half_angle_rad`` is the cut-off half angle, in (0, pi); ``intensity_cd`` is the
    on-axis linear-RGB luminous intensity (>= 0, luminance in candela), constant inside the beam
    (3/4 of the cut-off) and falling linearly in angle to 0 at the cut-off (:func:`spot_falloff`,
    Mitsuba's ``spot``);
    ``kind`` says what it belongs to (``"street_lamp"``, ``"headlight"``, ``"taillight"``).

    Presets from catalogue values: :meth:`street_lamp` (LED lantern, 12,000 lm), :meth:`low_beam`
    (1,200 lm, 16,000 cd), :meth:`taillight` (8 cd); :meth:`from_lumens` for any flux.

    >>> import math
    >>> s = SpotLight.from_lumens((0, 0, 8), (0, 0, -1), math.radians(60), 12_000)
    >>> round(float(luminance(s.intensity_cd)))  # cd on axis
    4860
    """

    position_m: Vec3
    direction: Vec3
    cone_half_angle_rad: float
    intensity_cd: RGB
    kind: str = "street_lamp"
    instance_id: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", _vec3(self.position_m, "position_m"))
        object.__setattr__(self, "direction", _unit3(self.direction, "direction"))
        object.__setattr__(self, "cone_half_angle_rad", _cone(self.cone_half_angle_rad))
        object.__setattr__(self, "intensity_cd", _rgb3(self.intensity_cd, "intensity_cd"))

    @property
    def solid_angle_sr(self) -> float:
        """Flux / on-axis intensity of this spot's profile (:func:`spot_solid_angle`)."""
        return spot_solid_angle(self.cone_half_angle_rad)

    @property
    def lumens(self) -> float:
        """Luminous flux (lm): the on-axis intensity's luminance times :attr:`solid_angle_sr`."""
        return float(luminance(self.intensity_cd)) * self.solid_angle_sr

    @classmethod
    def from_lumens(cls, position_m: Vec3, direction: Vec3, cone_half_angle_rad: float,
                    lumens: float, colour: RGB = (1.0, 1.0, 1.0), kind: str = "street_lamp",
                    instance_id: int = 0) -> "SpotLight":
        """A spot of luminous flux ``lumens`` into the cone: on-axis ``lumens /``
        :func:`spot_solid_angle` cd (exact for the exported Mitsuba profile), of ``colour``."""
        lm = _real(lumens, "lumens", "a luminous flux >= 0 lm", lambda v: v >= 0)
        cd = lm / spot_solid_angle(cone_half_angle_rad)
        return cls(position_m, direction, cone_half_angle_rad, _colour_times(colour, cd, "colour"),
                   kind, instance_id)

    @classmethod
    def street_lamp(cls, position_m: Vec3, instance_id: int = 0, lumens: float = 12_000.0,
                    cone_half_angle_rad: float = math.radians(60.0)) -> "SpotLight":
        """Downward LED street lantern: 12,000 lm (LED road lanterns for 8-10 m poles: 8,000-
        20,000 lm, e.g. Philips Luma gen2, Schreder Teceo datasheets), 4000 K, 60 deg cut-off:
        4,860 cd on axis, 76 lux below it at 8 m."""
        return cls.from_lumens(position_m, (0.0, 0.0, -1.0), cone_half_angle_rad, lumens,
                               LAMP_COLOURS["street_lamp"], "street_lamp", instance_id)

    @classmethod
    def low_beam(cls, position_m: Vec3, direction: Vec3, instance_id: int = 0,
                 lumens: float = 1_200.0, cone_half_angle_rad: float = math.radians(10.0)
                 ) -> "SpotLight":
        """Low-beam headlamp (one lamp): 1,200 lm (halogen H7 ~1,000-1,500 lm, LED modules
        1,000-2,000 lm), 10 deg cut-off: 16,300 cd on axis (ECE R112 / R48 low beam: peak
        10,000-30,000 cd below the cut-off line; the real beam is wide and flat, this circular
        cone keeps its flux and peak)."""
        return cls.from_lumens(position_m, direction, cone_half_angle_rad, lumens,
                               LAMP_COLOURS["headlight"], "headlight", instance_id)

    @classmethod
    def taillight(cls, position_m: Vec3, direction: Vec3, instance_id: int = 0,
                  intensity_cd: float = 8.0, cone_half_angle_rad: float = math.radians(40.0)
                  ) -> "SpotLight":
        """Rear position (tail) lamp: 8 cd on axis, red (ECE R7: 4-12 cd for a single tail lamp;
        stop lamps 60-185 cd)."""
        return cls(position_m, direction, cone_half_angle_rad,
                   _colour_times(LAMP_COLOURS["taillight"], intensity_cd, "colour"), "taillight",
                   instance_id)


@dataclass(frozen=True)
class Sun:
    """Directional light: unit ``direction`` *towards* the sun; ``illuminance_lux`` is linear RGB
    (>= 0) whose luminance is the illuminance (lux) on a surface normal to the sun.

    :meth:`clear_sky` takes the clear-sky value at the sun's elevation (IES: ~100 klx at 60 deg,
    :func:`fogsim.scene.sky.sun_normal_illuminance_lux`).
    """

    direction: Vec3
    illuminance_lux: RGB

    def __post_init__(self) -> None:
        object.__setattr__(self, "direction", _unit3(self.direction, "sun direction"))
        object.__setattr__(self, "illuminance_lux", _rgb3(self.illuminance_lux, "illuminance_lux"))

    @classmethod
    def clear_sky(cls, direction: Vec3, scale: float = 1.0) -> "Sun":
        """The sun in ``direction`` with the clear-sky direct normal illuminance, times ``scale``
        (>= 0)."""
        d = _unit3(direction, "sun direction")
        k = _real(scale, "scale", "a finite scale >= 0", lambda v: v >= 0)
        return cls(d, tuple(float(v) * k for v in clear_sky_sun_lux(d)))


@dataclass(frozen=True)
class CameraPose:
    """Camera position and orientation in the world frame.

    Parameters
    ----------
    position_m : tuple of 3 float
        Optical centre (x forward, y left, z up); each coordinate at most
        :data:`MAX_POSITION_M` (10,000 km) in magnitude.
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
        pos = _vec3(self.position_m, "position_m")
        if max(abs(c) for c in pos) > MAX_POSITION_M:
            raise FogsimInputError(f"position_m={self.position_m!r}: expected coordinates of at most "
                                   f"{MAX_POSITION_M:g} m in magnitude")
        object.__setattr__(self, "position_m", pos)
        for n in ("yaw_rad", "pitch_rad", "roll_rad"):
            object.__setattr__(self, n, _real(getattr(self, n), n, "a finite angle"))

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

    def pixel_rays(self, intrinsics: Intrinsics, width: int, height: int, *,
                   rows: np.ndarray | None = None, cols: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """World-space rays through every pixel centre (or the grid ``rows`` x ``cols`` of them).

        Pixel centre (c, r) (0-based column, row) has image coordinates
        ``(c + pixel_origin, r + pixel_origin)``. ``rows``, ``cols``: integer pixel indices
        (default all); the result is then (len(rows), len(cols), 3).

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
        width, height = _image_size(width, height)
        k = _check_intrinsics(intrinsics)
        c = np.arange(width) if cols is None else np.asarray(cols)
        r = np.arange(height) if rows is None else np.asarray(rows)
        if (c.ndim != 1 or r.ndim != 1 or not np.issubdtype(c.dtype, np.integer)
                or not np.issubdtype(r.dtype, np.integer) or (c.size and not 0 <= c.min() <= c.max() < width)
                or (r.size and not 0 <= r.min() <= r.max() < height)):
            raise FogsimInputError(f"rows, cols: expected 1-D integer pixel indices inside {width} x {height}")
        u = (c.astype(np.float64) + k.pixel_origin - k.cx) / k.fx
        v = (r.astype(np.float64) + k.pixel_origin - k.cy) / k.fy
        height, width = v.size, u.size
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

    ``sky`` is the day sky (a CIE general sky, :class:`fogsim.scene.sky.Sky`; default the
    standard clear sky at the level of the sun's elevation), ``night_sky`` the sky of
    ``lighting="night"`` renders (urban, 0.02 cd/m^2). ``seed`` records how the scene was
    generated (``None`` when built by hand or from a Generator).
    """

    boxes: tuple[Box, ...] = ()
    spheres: tuple[Sphere, ...] = ()
    cylinders: tuple[Cylinder, ...] = ()
    ground: Ground = field(default_factory=lambda: Ground(strips=()))
    point_lights: tuple[PointLight, ...] = ()
    spot_lights: tuple[SpotLight, ...] = ()
    sun: Sun = field(default_factory=lambda: Sun.clear_sky((0.4, -0.3, 0.7)))
    sky: Sky = field(default_factory=Sky)
    night_sky: Sky = NIGHT_SKY
    camera: CameraPose = field(default_factory=CameraPose)
    length_m: float = 0.0
    seed: int | None = None

    def __post_init__(self) -> None:
        for n, kind in (("boxes", Box), ("spheres", Sphere), ("cylinders", Cylinder),
                        ("point_lights", PointLight), ("spot_lights", SpotLight)):
            object.__setattr__(self, n, _items(getattr(self, n), n, kind))
        for n, kind in (("ground", Ground), ("sun", Sun), ("sky", Sky), ("night_sky", Sky),
                        ("camera", CameraPose)):
            v = getattr(self, n)
            if not isinstance(v, kind):
                raise FogsimInputError(f"{n}: expected a fogsim.scene.{kind.__name__}, "
                                       f"got {type(v).__name__}")
        object.__setattr__(self, "length_m", _real(self.length_m, "length_m", "a finite length >= 0 m",
                                                   lambda v: v >= 0))
        if self.seed is not None:
            object.__setattr__(self, "seed", _int(self.seed, "seed", 0, expected="None or an int >= 0"))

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
        """Inverse of :meth:`to_dict`; a dict of another shape (a missing key, a list or string
        where a dict of fields belongs, an unknown field) is refused with a one-line
        :class:`~fogsim.errors.FogsimInputError` naming the key."""
        if not isinstance(data, dict):
            raise FogsimInputError(f"scene: expected a dict, got {type(data).__name__}")

        def entry(d: dict[str, Any], key: str, where: str) -> Any:
            if key not in d:
                raise FogsimInputError(f"scene: {where}{key}: missing; not a fogsim StreetScene dict "
                                       "(StreetScene.to_dict)")
            return d[key]

        def one(kind: type, obj: Any, where: str) -> Any:
            if not isinstance(obj, dict):
                raise FogsimInputError(f"scene: {where}: expected a dict of {kind.__name__} fields, "
                                       f"got {type(obj).__name__} {show(obj)}")
            try:
                return kind(**_tup(obj))
            except TypeError as exc:  # a missing or unknown field
                raise FogsimInputError(f"scene: {where}: not a {kind.__name__} ({exc})") from None

        def many(kind: type, d: dict[str, Any], key: str, where: str = "") -> tuple:
            items = entry(d, key, where)
            if not isinstance(items, list | tuple):
                raise FogsimInputError(f"scene: {where}{key}: expected a list of {kind.__name__} "
                                       f"dicts, got {type(items).__name__} {show(items)}")
            return tuple(one(kind, v, f"{where}{key}[{i}]") for i, v in enumerate(items))

        g = entry(data, "ground", "")
        if not isinstance(g, dict):
            raise FogsimInputError(f"scene: ground: expected a dict of Ground fields, got "
                                   f"{type(g).__name__} {show(g)}")
        rest = {k: v for k, v in g.items() if k not in ("strips", "markings")}
        ground = one(Ground, {**rest, "strips": many(GroundStrip, g, "strips", "ground."),
                              "markings": many(LaneMarking, g, "markings", "ground.")}, "ground")
        return cls(
            boxes=many(Box, data, "boxes"),
            spheres=many(Sphere, data, "spheres"),
            cylinders=many(Cylinder, data, "cylinders"),
            ground=ground,
            point_lights=many(PointLight, data, "point_lights"),
            spot_lights=many(SpotLight, data, "spot_lights"),
            sun=one(Sun, entry(data, "sun", ""), "sun"),
            sky=one(Sky, entry(data, "sky", ""), "sky"),
            night_sky=one(Sky, entry(data, "night_sky", ""), "night_sky"),
            camera=one(CameraPose, entry(data, "camera", ""), "camera"),
            length_m=entry(data, "length_m", ""),  # checked (and named) by __post_init__
            seed=entry(data, "seed", ""),
        )


def _check_intrinsics(intrinsics: Any) -> Intrinsics:
    if not isinstance(intrinsics, Intrinsics):
        raise FogsimInputError(f"intrinsics: expected a fogsim.camera.Intrinsics, got "
                               f"{type(intrinsics).__name__}")
    return intrinsics


def _check_view(scene: Any, intrinsics: Any, pose: Any) -> CameraPose:
    """The pose of a view of ``scene`` (``scene.camera`` for None) after checking the types of
    the three (``intrinsics`` may be None: the caller's default)."""
    if not isinstance(scene, StreetScene):
        raise FogsimInputError(f"scene: expected a fogsim.scene.StreetScene, got {type(scene).__name__}")
    if intrinsics is not None:
        _check_intrinsics(intrinsics)
    if pose is None:
        return scene.camera
    if not isinstance(pose, CameraPose):
        raise FogsimInputError(f"pose: expected a fogsim.scene.CameraPose (e.g. CameraPose(position_m="
                               f"(x, y, z))), got {type(pose).__name__}")
    return pose


def _to_jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_jsonable(v) for v in obj]
    return obj


def _tup(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}


__all__ = [
    "EMISSIVE_LUMINANCE_CD_M2", "LAMP_COLOURS", "MATERIALS", "MAX_POSITION_M", "RGB", "SPOT_BEAM_FRACTION",
    "TEXTURES", "Box", "CameraPose", "Cylinder", "Ground", "GroundStrip", "LaneMarking",
    "PointLight", "Sky", "Sphere", "SpotLight", "StreetScene", "Sun", "Vec3", "spot_falloff",
    "spot_solid_angle",
]
