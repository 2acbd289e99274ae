"""Light sources for night fog (``docs/night_fog.md#light-sources``): the :class:`LightSource`
record, read from a ``lights.json`` file or taken from a procedural :class:`~fogsim.scene.StreetScene`.

Positions and directions are in the **camera frame** (OpenCV axes: x right, y down, z forward,
metres from the optical centre). Intensities are in candela, as linear RGB whose Rec. 709
luminance is the intensity in cd.

``lights.json`` is either a list of light objects (camera frame) or an object
``{"frame": "world", "camera": {CameraPose fields}, "lights": [...]}`` with world-frame lights
(x forward, y left, z up; :class:`fogsim.scene.CameraPose`). A light object::

    {"position_m": [x, y, z], "intensity_cd": 5000 | [r, g, b],
     "kind": "point" | "spot", "direction": [x, y, z], "cone_half_angle_deg": 60,
     "falloff_deg": 10, "name": "lamp 1"}
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.color import REC709_LUMINANCE_WEIGHTS

KINDS = ("point", "spot")


#: The brightest light accepted (cd): a searchlight is ~1e9 cd; beyond this the night model's
#: terms overflow float64 in dense fog.
MAX_INTENSITY_CD = 1e12


def _numbers(v: Any) -> bool:
    """Whether ``v`` is a number or a (nested) sequence of numbers: no strings, no booleans."""
    if isinstance(v, (str, bytes, bool, np.bool_)):
        return False
    if isinstance(v, (list, tuple, np.ndarray)):
        return all(_numbers(x) for x in (v.ravel() if isinstance(v, np.ndarray) else v))
    return isinstance(v, (int, float, np.integer, np.floating))


def _vec(v: Any, name: str) -> tuple[float, float, float]:
    if not _numbers(v):
        raise FogsimInputError(f"{name}={v!r}: expected 3 finite numbers")
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise FogsimInputError(f"{name}={v!r}: expected 3 finite numbers") from None
    if a.shape != (3,) or not np.isfinite(a).all():
        raise FogsimInputError(f"{name}={v!r}: expected 3 finite numbers")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class LightSource:
    """A point or spot light in the camera frame (x right, y down, z forward; metres).

    Parameters
    ----------
    position_m : tuple of 3 float
        Light position relative to the camera's optical centre.
    intensity_cd : tuple of 3 float
        Linear-RGB intensity whose Rec. 709 luminance is the (on-axis) intensity in candela.
    kind : {"point", "spot"}
        Isotropic point light, or a spot emitting into a cone around ``direction``.
    direction : tuple of 3 float
        Spot axis (unit vector, normalised here); ignored for points.
    cone_half_angle_rad : float
        Half opening angle of the cone (pi for points).
    falloff_rad : float
        Width of the cone's soft edge: full intensity up to ``cone - falloff``, smoothstep to 0
        at ``cone``.
    name : str
    pixel : tuple of 2 float or None
        Image position (column, row) where the light was detected, if it was.
    """

    position_m: tuple[float, float, float]
    intensity_cd: tuple[float, float, float]
    kind: str = "point"
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    cone_half_angle_rad: float = math.pi
    falloff_rad: float = 0.0
    name: str = ""
    pixel: tuple[float, float] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", _vec(self.position_m, "position_m"))
        i = self.intensity_cd
        if np.ndim(i) == 0:
            if not _numbers(i):
                raise FogsimInputError(f"intensity_cd={i!r}: expected a number or 3 numbers")
            i = (float(i),) * 3
        i = _vec(i, "intensity_cd")
        if min(i) < 0 or max(i) > MAX_INTENSITY_CD:
            raise FogsimInputError(f"intensity_cd={i!r}: expected values in [0, {MAX_INTENSITY_CD:g}] cd "
                                   "(a searchlight is ~1e9 cd)")
        object.__setattr__(self, "intensity_cd", i)
        if self.kind not in KINDS:
            raise FogsimInputError(f"kind={self.kind!r}: expected one of {', '.join(KINDS)}")
        d = np.asarray(_vec(self.direction, "direction"))
        n = float(np.linalg.norm(d))
        if n == 0:
            raise FogsimInputError("direction: expected a non-zero vector")
        object.__setattr__(self, "direction", _vec(d / n, "direction"))
        c, f = float(self.cone_half_angle_rad), float(self.falloff_rad)
        if self.kind == "point":
            c, f = math.pi, 0.0
        if not (0 < c <= math.pi) or not (0 <= f <= c):
            raise FogsimInputError(f"cone_half_angle_rad={c!r}, falloff_rad={f!r}: expected a cone "
                                   "in (0, pi] and 0 <= falloff <= cone")
        object.__setattr__(self, "cone_half_angle_rad", c)
        object.__setattr__(self, "falloff_rad", f)
        if np.linalg.norm(self.position_m) == 0:
            raise FogsimInputError("position_m: a light at the camera's optical centre has no airlight "
                                   "model; move it by at least a few centimetres")

    @property
    def luminous_intensity_cd(self) -> float:
        """Rec. 709 luminance of :attr:`intensity_cd`: the intensity in cd."""
        w = REC709_LUMINANCE_WEIGHTS
        return float(sum(a * b for a, b in zip(w, self.intensity_cd)))

    def to_dict(self) -> dict:
        """JSON-compatible dict (camera frame) that :func:`lights_from_dicts` reads back."""
        d = {"position_m": list(self.position_m), "intensity_cd": list(self.intensity_cd),
             "kind": self.kind, "name": self.name}
        if self.kind == "spot":
            d.update(direction=list(self.direction),
                     cone_half_angle_deg=math.degrees(self.cone_half_angle_rad),
                     falloff_deg=math.degrees(self.falloff_rad))
        return d


_FIELDS = {"position_m", "intensity_cd", "kind", "direction", "cone_half_angle_deg",
           "cone_half_angle_rad", "falloff_deg", "falloff_rad", "name"}


def lights_from_dicts(items: Any, source: str = "lights", rotation: np.ndarray | None = None,
                      origin_m: np.ndarray | None = None) -> list[LightSource]:
    """Light objects (see the module docstring) -> :class:`LightSource` list.

    ``rotation`` (camera -> world, 3x3) and ``origin_m`` (camera position) convert world-frame
    lights to the camera frame. Errors name ``source`` and the offending field.
    """
    if not isinstance(items, list):
        raise FogsimInputError(f"{source}: expected a list of light objects, got {type(items).__name__}")
    out = []
    for k, it in enumerate(items):
        where = f"{source}: light {k}"
        if not isinstance(it, dict):
            raise FogsimInputError(f"{where}: expected an object, got {type(it).__name__}")
        unknown = sorted(set(it) - _FIELDS)
        if unknown:
            raise FogsimInputError(f"{where}: unknown field {unknown[0]!r} (expected "
                                   f"{', '.join(sorted(_FIELDS))})")
        for req in ("position_m", "intensity_cd"):
            if req not in it:
                raise FogsimInputError(f"{where}: missing field {req!r}")
        try:
            for f in ("cone_half_angle_deg", "cone_half_angle_rad", "falloff_deg", "falloff_rad"):
                if f in it and not (_numbers(it[f]) and np.ndim(it[f]) == 0):
                    raise FogsimInputError(f"field {f!r}: expected a number, got {it[f]!r}")
            kind = it.get("kind", "point")
            cone = it.get("cone_half_angle_rad")
            if "cone_half_angle_deg" in it:
                cone = math.radians(float(it["cone_half_angle_deg"]))
            fall = it.get("falloff_rad", 0.0)
            if "falloff_deg" in it:
                fall = math.radians(float(it["falloff_deg"]))
            if kind == "spot" and cone is None:
                raise FogsimInputError("field 'cone_half_angle_deg': required for a spot light")
            pos = np.asarray(_vec(it["position_m"], "position_m"))
            direction = np.asarray(_vec(it.get("direction", (0.0, 0.0, 1.0)), "direction"))
            if rotation is not None:
                pos = rotation.T @ (pos - origin_m)
                direction = rotation.T @ direction
            out.append(LightSource(tuple(pos), it["intensity_cd"], kind=kind,
                                   direction=tuple(direction),
                                   cone_half_angle_rad=math.pi if cone is None else float(cone),
                                   falloff_rad=float(fall), name=str(it.get("name", ""))))
        except FogsimInputError as exc:
            raise FogsimInputError(f"{where}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise FogsimInputError(f"{where}: {exc}") from None
    return out


def read_lights_json(path: str | Path) -> list[LightSource]:
    """Read ``lights.json`` (module docstring); one-line :class:`FogsimInputError` naming the file
    and the field on bad input.

    Examples
    --------
    >>> import json, tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "lights.json")
    >>> _ = open(p, "w").write(json.dumps([{"position_m": [0, -3, 20], "intensity_cd": 5000}]))
    >>> read_lights_json(p)[0].luminous_intensity_cd
    5000.0
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise FogsimInputError(f"{p}: cannot read the lights file ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FogsimInputError(f"{p}: not valid JSON ({exc})") from None
    if isinstance(data, dict):
        frame = data.get("frame", "camera")
        if frame not in ("camera", "world"):
            raise FogsimInputError(f"{p}: field 'frame'={frame!r}: expected 'camera' or 'world'")
        if "lights" not in data:
            raise FogsimInputError(f"{p}: missing field 'lights'")
        rot = org = None
        if frame == "world":
            from fogsim.scene.model import CameraPose

            cam = data.get("camera")
            if not isinstance(cam, dict):
                raise FogsimInputError(f"{p}: field 'camera': world-frame lights need the camera pose "
                                       "(position_m, yaw_rad, pitch_rad, roll_rad)")
            try:
                pose = CameraPose(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in cam.items()})
            except TypeError as exc:
                raise FogsimInputError(f"{p}: field 'camera': {exc}") from None
            except FogsimInputError as exc:
                raise FogsimInputError(f"{p}: field 'camera': {exc}") from None
            rot, org = pose.rotation(), np.asarray(pose.position_m)
        return lights_from_dicts(data["lights"], str(p), rot, org)
    return lights_from_dicts(data, str(p))


def write_lights_json(path: str | Path, lights: list[LightSource]) -> None:
    """Write lights (camera frame) as ``lights.json``."""
    Path(path).write_text(json.dumps([li.to_dict() for li in lights], indent=1))


def _scene_intensity(light: Any) -> tuple[float, float, float]:
    # the scene's photometric field (intensity_cd); older scenes call it intensity_w_sr
    for name in ("intensity_cd", "intensity_w_sr"):
        if hasattr(light, name):
            return tuple(getattr(light, name))
    raise FogsimInputError(f"scene light {light!r}: no intensity field")


def lights_from_scene(scene: Any, pose: Any = None) -> list[LightSource]:
    """The point and spot lights of a :class:`fogsim.scene.StreetScene`, moved into the camera
    frame of ``pose`` (default: the scene's own camera, :class:`fogsim.scene.CameraPose`).

    A world point p becomes :math:`R^T (p - c)` with R = ``pose.rotation()`` (camera -> world)
    and c the camera position; directions become :math:`R^T d`.
    """
    cam = pose if pose is not None else scene.camera
    rot = cam.rotation()
    org = np.asarray(cam.position_m, dtype=np.float64)
    out = []
    for k, p in enumerate(scene.point_lights):
        out.append(LightSource(tuple(rot.T @ (np.asarray(p.position_m) - org)), _scene_intensity(p),
                               name=f"point {k}"))
    for k, s in enumerate(scene.spot_lights):
        out.append(LightSource(tuple(rot.T @ (np.asarray(s.position_m) - org)), _scene_intensity(s),
                               kind="spot", direction=tuple(rot.T @ np.asarray(s.direction)),
                               cone_half_angle_rad=float(s.cone_half_angle_rad),
                               falloff_rad=0.25 * float(s.cone_half_angle_rad),
                               name=f"{getattr(s, 'kind', 'spot')} {k}"))
    return out


def emitter_lights(scene: Any, pose: Any = None, min_gap_m: float = 0.6) -> list[LightSource]:
    """Zero-intensity point lights at a :class:`fogsim.scene.StreetScene`'s emissive primitives
    (lamp heads, head-, tail- and traffic lights) that no scene light sits within ``min_gap_m``
    of, camera frame of ``pose`` (default the scene's camera).

    They carry no light of their own: with them, :func:`fogsim.image.night.light_heads` finds
    those emitters' heads in the clear image and measures what they emit there, as
    :func:`fogsim.image.light_detection.detect_lights` would, at the emitter's true position.
    """
    from fogsim.scene import Box, Cylinder

    cam = pose if pose is not None else scene.camera
    rot, org = cam.rotation(), np.asarray(cam.position_m, np.float64)
    known = [np.asarray(li.position_m) for li in (*scene.point_lights, *scene.spot_lights)]
    out = []
    for p in scene.primitives():
        if p.material != "emissive" or max(p.emission) <= 0:
            continue
        if isinstance(p, Box):
            c = 0.5 * (np.asarray(p.min_m) + np.asarray(p.max_m))
        elif isinstance(p, Cylinder):
            c = np.array([*p.center_xy_m, 0.5 * (p.z_min_m + p.z_max_m)])
        else:
            c = np.asarray(p.center_m)
        if any(np.linalg.norm(c - q) < min_gap_m for q in known):
            continue
        out.append(LightSource(tuple(rot.T @ (c - org)), 0.0, name="emitter"))
    return out


def pack_lights(lights: list[LightSource]) -> dict[str, np.ndarray]:
    """Arrays of the lights for the kernels: position (K, 3), rgb (K, 3), axis (K, 3),
    cos_outer, cos_inner (K,)."""
    from fogsim.physics.point_airlight import cone_cosines

    k = len(lights)
    pos = np.zeros((k, 3))
    rgb = np.zeros((k, 3))
    axis = np.zeros((k, 3))
    co = np.full(k, -1.0)
    ci = np.full(k, -1.0)
    for i, li in enumerate(lights):
        pos[i] = li.position_m
        rgb[i] = li.intensity_cd
        axis[i] = li.direction
        co[i], ci[i] = cone_cosines(li.cone_half_angle_rad, li.falloff_rad)
    return {"pos": pos, "rgb": rgb, "axis": axis, "cos_outer": co, "cos_inner": ci}


__all__ = ["KINDS", "LightSource", "emitter_lights", "lights_from_dicts", "lights_from_scene", "pack_lights",
           "read_lights_json", "write_lights_json"]
