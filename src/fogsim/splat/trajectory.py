"""Camera trajectories for splat renders: straight lines and poses from JSON.

Poses are :class:`fogsim.scene.CameraPose` (x forward, y left, z up; yaw about +z, pitch up,
roll about the optical axis), the pose every fogsim renderer takes.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.scene.model import CameraPose

__all__ = ["pose_to_dict", "poses_from_json", "straight_trajectory"]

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
    if not (math.isfinite(step_m) and math.isfinite(yaw_step_rad)):
        raise FogsimInputError("step_m, yaw_step_rad: expected finite numbers")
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


def poses_from_json(path: str | os.PathLike[str]) -> list[CameraPose]:
    """Poses from a JSON file: a list of CameraPose records, or ``{"poses": [...]}``; a record is
    ``{"position_m": [x, y, z], "yaw_rad": 0, "pitch_rad": 0, "roll_rad": 0}`` (angles default 0).
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FogsimInputError(f"{p}: no such poses file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FogsimInputError(f"{p}: not a JSON poses file ({exc})") from None
    if isinstance(data, dict):
        data = data.get("poses")
    if not isinstance(data, list) or not data:
        raise FogsimInputError(f"{p}: expected a non-empty list of poses (or {{\"poses\": [...]}})")
    out = []
    for i, rec in enumerate(data):
        if not isinstance(rec, dict) or "position_m" not in rec:
            raise FogsimInputError(f"{p}: pose {i}: expected an object with position_m")
        unknown = set(rec) - set(_FIELDS)
        if unknown:
            raise FogsimInputError(f"{p}: pose {i}: unknown keys {sorted(unknown)}")
        try:
            pos = tuple(float(v) for v in rec["position_m"])
            kw = {k: float(rec[k]) for k in _FIELDS[1:] if k in rec}
            out.append(CameraPose(pos, **kw))
        except (TypeError, ValueError) as exc:
            raise FogsimInputError(f"{p}: pose {i}: {exc}") from None
    return out
