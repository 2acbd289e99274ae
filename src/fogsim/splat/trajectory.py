"""Camera trajectories for splat renders: straight lines and poses from JSON.

Poses are :class:`fogsim.scene.CameraPose` (x forward, y left, z up; yaw about +z, pitch up,
roll about the optical axis), the pose every fogsim renderer takes.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.scene.model import CameraPose

__all__ = ["cameras_from_json", "pose_to_dict", "poses_from_json", "straight_trajectory"]

_FIELDS = ("position_m", "yaw_rad", "pitch_rad", "roll_rad")


def straight_trajectory(start: CameraPose, frames: int, *, step_m: float = 1.0,
                        yaw_step_rad: float = 0.0) -> list[CameraPose]:
    """``frames`` poses from ``start``, each ``step_m`` further along the current heading (in
    the horizontal plane) and turned by ``yaw_step_rad``.

    Examples
    --------
    >>> from fogsim.scene import CameraPose
    >>> [p.position_m[0] for p in straight_trajectory(CameraPose(), 3, step_m=2.0)]
    [0.0, 2.0, 4.0]
    """
    if not isinstance(start, CameraPose):
        raise FogsimInputError(f"start: expected a CameraPose, got {type(start).__name__}")
    if not (isinstance(frames, (int, np.integer)) and frames >= 1):
        raise FogsimInputError(f"frames={frames!r}: expected an integer >= 1")
    for name, v in (("step_m", step_m), ("yaw_step_rad", yaw_step_rad)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not math.isfinite(v):
            raise FogsimInputError(f"{name}={v!r}: expected a finite number")
    turn = abs(float(yaw_step_rad)) * (int(frames) - 1)
    if not math.isfinite(abs(start.yaw_rad) + turn):
        raise FogsimInputError(f"yaw_step_rad={yaw_step_rad!r}: {frames} frames would turn the camera "
                               "to an infinite yaw; expected a turn a float holds")
    travel = abs(float(step_m)) * (int(frames) - 1)
    if not math.isfinite(max(abs(v) for v in start.position_m) + travel):
        raise FogsimInputError(f"step_m={step_m!r}: {frames} frames would travel an infinite "
                               "distance; expected a finite trajectory")
    out = []
    x, y, z = start.position_m
    yaw = start.yaw_rad
    for _ in range(int(frames)):
        out.append(CameraPose((x, y, z), yaw, start.pitch_rad, start.roll_rad))
        x += step_m * math.cos(yaw)
        y += step_m * math.sin(yaw)
        yaw += yaw_step_rad
    return out


def pose_to_dict(pose: CameraPose) -> dict:
    """The JSON record of a pose (``poses_from_json`` reads it back)."""
    return {"position_m": [float(v) for v in pose.position_m], "yaw_rad": pose.yaw_rad,
            "pitch_rad": pose.pitch_rad, "roll_rad": pose.roll_rad}


def pose_from_dict(rec: Any, where: str) -> CameraPose:
    """A pose from its JSON record (:func:`pose_to_dict`): ``position_m`` three numbers, the
    angles numbers (default 0). An unknown key (a typo such as ``yaw_deg`` would silently mean
    0), a boolean or a string is a one-line :class:`FogsimInputError` starting with ``where``."""
    if not isinstance(rec, dict) or "position_m" not in rec:
        raise FogsimInputError(f"{where}: expected a pose {{position_m: [x, y, z], yaw_rad, pitch_rad, "
                               "roll_rad}")
    unknown = sorted(str(k) for k in rec if k not in _FIELDS)
    if unknown:
        raise FogsimInputError(f"{where}: unknown keys {unknown}; expected some of {list(_FIELDS)}")

    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    pos = rec["position_m"]
    if not isinstance(pos, (list, tuple)) or len(pos) != 3 or not all(number(v) for v in pos):
        raise FogsimInputError(f"{where}: position_m={pos!r}: expected [x, y, z] in metres")
    for k in _FIELDS[1:]:
        if k in rec and not number(rec[k]):
            raise FogsimInputError(f"{where}: {k}={rec[k]!r}: expected an angle in radians (a number)")
    try:
        return CameraPose(tuple(float(v) for v in pos), **{k: float(rec[k]) for k in _FIELDS[1:] if k in rec})
    except FogsimInputError as exc:  # a non-finite value
        raise FogsimInputError(f"{where}: {exc}") from None


def _load(p: Path) -> Any:
    from fogsim.splat.frame import _read_json

    return _read_json(p, "poses")


def poses_from_json(path: str | os.PathLike[str]) -> list[CameraPose]:
    """Poses from a JSON file: a list of CameraPose records, or ``{"poses": [...]}``; a record is
    ``{"position_m": [x, y, z], "yaw_rad": 0, "pitch_rad": 0, "roll_rad": 0}`` (angles default 0).
    An INRIA 3DGS ``cameras.json`` is :func:`cameras_from_json`'s.
    """
    p = Path(path)
    return _poses(p, _load(p))


def cameras_from_json(path: str | os.PathLike[str], frame: Any = None
                      ) -> tuple[list[CameraPose], list[Any] | None]:
    """The poses of a ``--poses`` file, and its cameras when it has them: fogsim pose records
    (:func:`poses_from_json`: metres, fogsim's frame, no cameras) or an INRIA 3DGS
    ``cameras.json`` (:mod:`fogsim.splat.frame`: each camera's pose brought into fogsim's frame
    by ``frame``, a :class:`~fogsim.splat.frame.SceneFrame`, default metres and z up; the
    :class:`~fogsim.splat.frame.InriaCamera` entries for their intrinsics)."""
    from fogsim.splat.frame import SceneFrame, inria_cameras, is_inria_cameras

    p = Path(path)
    data = _load(p)
    if not is_inria_cameras(data):
        return _poses(p, data), None
    frame = SceneFrame() if frame is None else frame
    cams = inria_cameras(data, str(p))
    poses = []
    for i, c in enumerate(cams):
        try:
            poses.append(frame.pose(c.position, c.rotation))
        except FogsimInputError as exc:  # a position beyond fogsim's range
            raise FogsimInputError(f"{p}: camera {i}: {exc}") from None
    return poses, cams


def _poses(p: Path, data: Any) -> list[CameraPose]:
    if isinstance(data, dict):
        data = data.get("poses")
    if not isinstance(data, list) or not data:
        raise FogsimInputError(f"{p}: expected a non-empty list of poses (or {{\"poses\": [...]}})")
    return [pose_from_dict(rec, f"{p}: pose {i}") for i, rec in enumerate(data)]
