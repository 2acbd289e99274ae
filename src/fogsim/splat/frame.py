r"""A trained scene's frame -> fogsim's (metres, z up), and INRIA 3DGS ``cameras.json`` poses.

A 3DGS scene trained from COLMAP is in the units and axes of its reconstruction: an arbitrary
scale (not metres) and, usually, not z up (COLMAP's world often has -y up, from the cameras'
y-down axis). fogsim's fog is physical: a MOR is metres along the ray and a height fog
(:class:`~fogsim.physics.heterogeneous.ExponentialHeightFog`, ``--height-fog``, ``--fog-top``)
decays along world z. :class:`SceneFrame` maps the scene into fogsim's frame,

.. math:: \mathbf{x}_{fogsim} = s\, U \mathbf{x}_{scene},

with :math:`s` the metres per scene unit and :math:`U` the rotation that takes the scene's up
axis to +z (:data:`UP_ROTATIONS`); the splats move with it (:meth:`Splats.transformed
<fogsim.splat.model.Splats.transformed>`: positions, sizes, orientations and the view-dependent
SH colour), and so do the cameras of a ``cameras.json``.

INRIA's ``cameras.json`` (``utils/camera_utils.py`` ``camera_to_JSON`` of the 3DGS reference
code, Kerbl et al. 2023) lists per training image ``position`` (the camera centre, scene frame),
``rotation`` (3 x 3, rows: the camera-to-world rotation, OpenCV camera axes: x right, y down,
z forward; the inverse of COLMAP's world-to-camera ``[R | t]``), ``fx``, ``fy`` (pixels) and
``width``, ``height``; 3DGS puts the principal point at the image centre
(``cx = (width - 1) / 2`` with pixel centres at integers, fogsim's ``pixel_origin=0``).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.scene.model import CameraPose
from fogsim.splat.model import Splats

__all__ = ["UP_AXES", "UP_ROTATIONS", "InriaCamera", "SceneFrame", "pose_from_rotation",
           "read_inria_cameras"]

#: The rotation taking each up axis of a scene to fogsim's +z (proper rotations: 90 deg about x
#: or y, 180 deg about x for -z); the image of (x, y, z) is noted after each.
UP_ROTATIONS: dict[str, tuple] = {
    "z": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),      # (x, y, z)
    "-z": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),   # (x, -y, -z)
    "y": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),     # (x, -z, y)
    "-y": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),    # (x, z, -y)
    "x": ((0, 0, -1), (0, 1, 0), (1, 0, 0)),     # (-z, y, x)
    "-x": ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),    # (z, y, -x)
}
UP_AXES = tuple(UP_ROTATIONS)
#: accepted metres per scene unit (a micrometre .. 1000 km): beyond it a scene is no street
#: scene, and squared distances of float32 .ply positions could overflow float64
METRES_PER_UNIT_RANGE = (1e-6, 1e6)
#: largest deviation from orthonormality accepted in a cameras.json rotation (stored doubles
#: of an inverted matrix are orthonormal to ~1e-15; a float32 round trip to ~1e-7)
_ORTHO_TOL = 1e-4


@dataclass(frozen=True)
class SceneFrame:
    """A scene's frame: its ``up`` axis (one of :data:`UP_AXES`) and ``metres_per_unit``
    (within :data:`METRES_PER_UNIT_RANGE`).

    Examples
    --------
    >>> f = SceneFrame(up="-y", metres_per_unit=2.0)
    >>> f.point([1.0, -3.0, 5.0]).tolist()  # scene -y (up) -> +z, units -> metres
    [2.0, 10.0, 6.0]
    """

    up: str = "z"
    metres_per_unit: float = 1.0

    def __post_init__(self) -> None:
        if self.up not in UP_ROTATIONS:
            raise FogsimInputError(f"up={self.up!r}: expected one of {', '.join(UP_AXES)} (the scene's "
                                   "up axis)")
        s = self.metres_per_unit
        lo, hi = METRES_PER_UNIT_RANGE
        if isinstance(s, bool) or not isinstance(s, (int, float, np.integer, np.floating)) \
                or not (math.isfinite(s) and lo <= s <= hi):
            raise FogsimInputError(f"metres_per_unit={s!r}: expected metres per scene unit in "
                                   f"[{lo:g}, {hi:g}]")
        object.__setattr__(self, "metres_per_unit", float(s))

    @property
    def is_identity(self) -> bool:
        """Whether the scene already is in fogsim's frame (metres, z up)."""
        return self.up == "z" and self.metres_per_unit == 1.0

    def rotation(self) -> np.ndarray:
        """(3, 3) the rotation :math:`U` (scene axes -> fogsim's)."""
        return np.array(UP_ROTATIONS[self.up], dtype=np.float64)

    def point(self, p: Any) -> np.ndarray:
        """A scene point (3,) or points (N, 3) in fogsim's frame, metres."""
        return np.asarray(p, dtype=np.float64) @ self.rotation().T * self.metres_per_unit

    def splats(self, splats: Splats) -> Splats:
        """The splats in fogsim's frame (the splats themselves when the frame is fogsim's)."""
        if self.is_identity:
            return splats
        return splats.transformed(self.rotation(), self.metres_per_unit)

    def pose(self, position: Any, camera_to_world: Any) -> CameraPose:
        """The fogsim pose of a camera at scene ``position`` with scene ``camera_to_world``
        rotation (OpenCV camera axes)."""
        return pose_from_rotation(self.point(position), self.rotation() @ np.asarray(camera_to_world, float))


def pose_from_rotation(position_m: Any, camera_to_world: Any) -> CameraPose:
    """The :class:`~fogsim.scene.CameraPose` of a camera-to-world rotation (OpenCV camera axes,
    fogsim's world: x forward, y left, z up), the inverse of :meth:`CameraPose.rotation`:
    yaw and pitch from the optical axis, roll about it (straight up or down: yaw 0, roll takes
    the heading).

    Examples
    --------
    >>> p = CameraPose((1.0, 2.0, 3.0), yaw_rad=0.4, pitch_rad=-0.2, roll_rad=0.1)
    >>> q = pose_from_rotation(p.position_m, p.rotation())
    >>> [round(v, 12) for v in (q.yaw_rad, q.pitch_rad, q.roll_rad)]
    [0.4, -0.2, 0.1]
    """
    r = np.asarray(camera_to_world, dtype=np.float64)
    if r.shape != (3, 3) or not np.isfinite(r).all() or not np.allclose(r @ r.T, np.eye(3), atol=_ORTHO_TOL) \
            or not np.linalg.det(r) > 0:
        raise FogsimInputError("camera_to_world: expected a proper 3 x 3 rotation matrix (orthonormal, "
                               "determinant +1)")
    f = r[:, 2]  # the optical axis in the world
    pitch = math.asin(max(-1.0, min(1.0, float(f[2]))))
    yaw = math.atan2(float(f[1]), float(f[0])) if math.hypot(float(f[0]), float(f[1])) > 1e-12 else 0.0
    base = CameraPose((0.0, 0.0, 0.0), yaw, pitch, 0.0).rotation()
    m = base.T @ r  # the roll about the camera's z axis
    roll = math.atan2(float(m[1, 0]), float(m[0, 0]))
    return CameraPose(tuple(float(v) for v in np.asarray(position_m, np.float64)), yaw, pitch, roll)


@dataclass(frozen=True)
class InriaCamera:
    """One entry of an INRIA ``cameras.json`` (scene frame): ``position`` (3,), ``rotation``
    (3, 3) camera-to-world, ``fx``, ``fy`` (px) at ``width`` x ``height``; ``name`` its image."""

    position: np.ndarray
    rotation: np.ndarray
    fx: float
    fy: float
    width: int
    height: int
    name: str = ""

    def intrinsics(self, width: int | None = None, height: int | None = None) -> Intrinsics:
        """The camera's pinhole intrinsics for an image of ``width`` x ``height`` (default its
        own size): focal lengths scaled with the image, the principal point at its centre
        (3DGS's projection)."""
        w = self.width if width is None else int(width)
        h = self.height if height is None else int(height)
        return Intrinsics(fx=self.fx * w / self.width, fy=self.fy * h / self.height,
                          cx=(w - 1) / 2.0, cy=(h - 1) / 2.0, pixel_origin=0, width=w, height=h)


def is_inria_cameras(data: Any) -> bool:
    """Whether parsed JSON looks like an INRIA ``cameras.json`` (a list of records with
    ``rotation`` and ``position``)."""
    return (isinstance(data, list) and bool(data) and isinstance(data[0], dict)
            and "rotation" in data[0] and "position" in data[0])


def inria_cameras(data: Any, where: str) -> list[InriaCamera]:
    """The entries of a parsed ``cameras.json``; every problem is one
    :class:`FogsimInputError` starting with ``where`` and naming the entry and the key."""
    if not isinstance(data, list) or not data:
        raise FogsimInputError(f"{where}: expected a non-empty list of INRIA 3DGS cameras")
    out = []

    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    for i, rec in enumerate(data):
        at = f"{where}: camera {i}"
        if not isinstance(rec, dict):
            raise FogsimInputError(f"{at}: expected a record {{position, rotation, fx, fy, width, height}}")
        missing = [k for k in ("position", "rotation", "fx", "fy", "width", "height") if k not in rec]
        if missing:
            raise FogsimInputError(f"{at}: missing {missing[0]!r} (an INRIA 3DGS camera has position, "
                                   "rotation, fx, fy, width, height)")
        pos, rot = rec["position"], rec["rotation"]
        if not (isinstance(pos, list) and len(pos) == 3 and all(number(v) for v in pos)):
            raise FogsimInputError(f"{at}: position={pos!r}: expected [x, y, z] (the camera centre)")
        if not (isinstance(rot, list) and len(rot) == 3 and all(isinstance(r, list) and len(r) == 3
                                                                 and all(number(v) for v in r) for r in rot)):
            raise FogsimInputError(f"{at}: rotation: expected a 3 x 3 list of numbers (camera to world)")
        r = np.asarray(rot, dtype=np.float64)
        if not np.allclose(r @ r.T, np.eye(3), atol=_ORTHO_TOL) or not np.linalg.det(r) > 0:
            raise FogsimInputError(f"{at}: rotation is not a proper rotation matrix (orthonormal, "
                                   "determinant +1)")
        for k in ("fx", "fy"):
            if not (number(rec[k]) and rec[k] > 0):
                raise FogsimInputError(f"{at}: {k}={rec[k]!r}: expected a focal length > 0 px")
        for k in ("width", "height"):
            v = rec[k]
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise FogsimInputError(f"{at}: {k}={v!r}: expected an image size >= 1 px (an integer)")
        cam = InriaCamera(np.asarray(pos, np.float64), r, float(rec["fx"]), float(rec["fy"]),
                          int(rec["width"]), int(rec["height"]), str(rec.get("img_name", "")))
        try:  # its pinhole camera at its own size (focal lengths within Intrinsics' range)
            cam.intrinsics()
        except FogsimInputError as exc:
            raise FogsimInputError(f"{at}: {exc}") from None
        out.append(cam)
    return out


def _read_json(p: Path, what: str) -> Any:
    """The parsed JSON of ``p`` (a ``what`` file, e.g. "poses"); a missing, unreadable or
    non-JSON file is one :class:`FogsimInputError` naming it."""
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FogsimInputError(f"{p}: no such {what} file") from None
    except IsADirectoryError:
        raise FogsimInputError(f"{p}: expected a JSON {what} file, found a directory") from None
    except OSError as exc:  # permission denied, a device, ...
        raise FogsimInputError(f"{p}: cannot read the {what} file ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FogsimInputError(f"{p}: not a JSON {what} file ({exc})") from None


def read_inria_cameras(path: str | os.PathLike[str]) -> list[InriaCamera]:
    """The cameras of an INRIA 3DGS ``cameras.json`` (module docstring), in the scene's frame;
    :meth:`SceneFrame.pose` and :meth:`InriaCamera.intrinsics` make fogsim cameras of them.

    Examples
    --------
    >>> import json, tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "cameras.json")
    >>> with open(p, "w") as f:
    ...     json.dump([{"id": 0, "img_name": "a", "width": 64, "height": 32, "fx": 50.0, "fy": 50.0,
    ...                 "position": [0, 0, 0], "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}], f)
    >>> c = read_inria_cameras(p)[0]
    >>> pose = SceneFrame(up="-y").pose(c.position, c.rotation)  # looks along scene +z
    >>> (pose.rotation() @ (0, 0, 1)).round(12).tolist(), c.intrinsics(32, 16).fx
    ([0.0, 1.0, 0.0], 25.0)
    """
    p = Path(path)
    return inria_cameras(_read_json(p, "cameras"), str(p))
