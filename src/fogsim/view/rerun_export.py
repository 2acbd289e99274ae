"""Export a fogged LiDAR scan to a Rerun recording (``.rrd``): ``fogsim lidar ... --rerun out.rrd``.

Logged through Rerun's own API (:class:`rerun.RecordingStream` saved to a file; optional extra
``fogsim[rerun]``, ``pip install rerun-sdk``):

* ``world`` -- an annotation context naming the point labels of :func:`fogsim.lidar.fog_points`
  (0 unchanged, 1 attenuated, 2 fog return, 3 lost), with the viewer's colours;
* ``world/lidar/clear`` -- the clear scan, each point labelled with what fog does to it;
* ``world/lidar/foggy`` -- the fogged scan, labelled per output row (``labels_out``);
* ``lidar/range_clear``, ``lidar/range_foggy`` -- range images (depth, metres) of both scans,
  :func:`range_image`;
* ``camera/image`` -- the camera frame, when one is given;
* ``info`` -- a text document with the fog, the sensor and the label counts.

Open the file with ``rerun out.rrd``; read it back in Python with ``rerun.chunk.RrdReader``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError

#: Label colours (RGB), the same as the viewer's LiDAR canvas.
LABEL_COLORS = {0: (154, 165, 177), 1: (59, 130, 246), 2: (245, 158, 11), 3: (239, 68, 68)}
RANGE_IMAGE_WIDTH = 1024


def rerun_module():
    """``rerun`` (the rerun-sdk package), or a one-line dependency error."""
    try:
        import rerun
    except ModuleNotFoundError:
        raise FogsimDependencyError("--rerun needs the Rerun SDK: pip install 'fogsim[rerun]'") from None
    return rerun


def range_image(points_xyz: np.ndarray, vertical_fov_deg: tuple[float, float], channels: int,
                width: int = RANGE_IMAGE_WIDTH) -> np.ndarray:
    """The spherical range image of a scan: (channels, width) float32, metres, 0 where empty.

    Each point (sensor frame: x forward, y left, z up) goes to row
    ``round((el_max - el) / (el_max - el_min) * (channels - 1))`` of its elevation
    ``el = atan2(z, hypot(x, y))`` and column ``floor((az + pi) / (2 pi) * width)`` of its azimuth
    ``az = atan2(y, x)``; a cell keeps the nearest range ``sqrt(x^2 + y^2 + z^2)``. Points outside
    the vertical field of view are dropped.
    """
    xyz = np.asarray(points_xyz, dtype=np.float64)[:, :3]
    out = np.full((channels, width), np.inf)
    if xyz.shape[0]:
        r = np.linalg.norm(xyz, axis=1)
        el = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
        az = np.arctan2(xyz[:, 1], xyz[:, 0])
        lo, hi = float(vertical_fov_deg[0]), float(vertical_fov_deg[1])
        row = np.rint((hi - el) / max(hi - lo, 1e-9) * (channels - 1)).astype(np.int64)
        col = np.clip(np.floor((az + np.pi) / (2 * np.pi) * width).astype(np.int64), 0, width - 1)
        ok = (row >= 0) & (row < channels) & (r > 0) & np.isfinite(r)
        np.minimum.at(out, (row[ok], col[ok]), r[ok])
    out[~np.isfinite(out)] = 0.0
    return out.astype(np.float32)


def export_rerun(path: str | os.PathLike[str], points_before: np.ndarray, result, *, sensor=None,
                 camera_rgb: np.ndarray | None = None, info: dict | None = None,
                 application_id: str = "fogsim") -> Path:
    """Write the clear and fogged scan (and a camera frame) to a Rerun ``.rrd`` file, atomically.

    Parameters
    ----------
    path : path
        The ``.rrd`` file.
    points_before : ndarray (N, F)
        The clear scan, sensor frame (x, y, z in metres first).
    result : LidarFogResult
        :func:`fogsim.lidar.fog_points` of that scan.
    sensor : SensorPreset, optional
        For the range images (vertical field of view, channels); without it they are skipped.
    camera_rgb : ndarray (H, W, 3) uint8, optional
        A camera frame of the same sample.
    info : dict, optional
        Shown in the recording's ``info`` document (JSON).
    """
    rr = rerun_module()
    from fogsim.io.atomic import atomic_path
    from fogsim.lidar import LABEL_NAMES

    before = np.asarray(points_before)
    xyz_b = np.ascontiguousarray(before[:, :3], dtype=np.float32)
    xyz_a = np.ascontiguousarray(np.asarray(result.points)[:, :3], dtype=np.float32)
    lab_b = np.asarray(result.labels, dtype=np.uint16)
    lab_a = np.asarray(result.labels_out, dtype=np.uint16)
    if lab_b.shape[0] != xyz_b.shape[0]:
        raise FogsimInputError(f"rerun export: {xyz_b.shape[0]} clear points but {lab_b.shape[0]} labels")
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(application_id=application_id)
        rec.save(str(tmp))
        rec.log("world", rr.AnnotationContext([(k, LABEL_NAMES[k], LABEL_COLORS[k]) for k in sorted(LABEL_NAMES)]),
                static=True)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/lidar/clear", rr.Points3D(xyz_b, class_ids=lab_b), static=True)
        rec.log("world/lidar/foggy", rr.Points3D(xyz_a, class_ids=lab_a), static=True)
        if sensor is not None:
            fov, ch = tuple(sensor.vertical_fov_deg), int(sensor.channels)
            rec.log("lidar/range_clear", rr.DepthImage(range_image(xyz_b, fov, ch), meter=1.0), static=True)
            rec.log("lidar/range_foggy", rr.DepthImage(range_image(xyz_a, fov, ch), meter=1.0), static=True)
        if camera_rgb is not None:
            rec.log("camera/image", rr.Image(np.ascontiguousarray(camera_rgb)), static=True)
        doc = {"counts": result.counts(), **(info or {})}
        rec.log("info", rr.TextDocument(json.dumps(doc, indent=1, default=str)), static=True)
        rec.flush()
        rec.disconnect()
    return Path(path)


def check_rerun_output(args) -> None:
    """``fogsim lidar --rerun``: the output name and the SDK, before any work."""
    if not getattr(args, "rerun", None):
        if getattr(args, "rerun_camera", None):
            raise FogsimInputError("--rerun-camera: only with --rerun OUT.rrd")
        return
    from fogsim.io.atomic import check_output_path

    if not str(args.rerun).lower().endswith(".rrd"):
        raise FogsimInputError(f"--rerun {args.rerun}: expected a .rrd file name")
    check_output_path(args.rerun, "--rerun")
    rerun_module()
    if getattr(args, "rerun_camera", None):
        from fogsim.io.atomic import protect_inputs

        protect_inputs((args.rerun_camera, "--rerun-camera image"))


def export_lidar_cli(args, cloud, result, sensor, origin_m) -> None:
    """``fogsim lidar --rerun OUT.rrd [--rerun-camera IMG]``: the call's scan before and after fog,
    in the sensor frame (``origin_m`` subtracted), with the camera frame if given."""
    if not getattr(args, "rerun", None):
        return
    from fogsim.cli.common import ground_fog

    before = np.asarray(cloud.points, dtype=np.float64)
    res = result
    if origin_m is not None:
        import dataclasses

        o = np.asarray(origin_m, dtype=np.float64)
        before = before.copy()
        before[:, :3] -= o
        after = np.asarray(result.points, dtype=np.float64).copy()
        after[:, :3] -= o
        res = dataclasses.replace(result, points=after)
    camera = None
    if getattr(args, "rerun_camera", None):
        from fogsim.io.images import read_rgb

        camera = read_rgb(args.rerun_camera, "--rerun-camera image")
    export_rerun(args.rerun, before, res, sensor=sensor, camera_rgb=camera,
                 info={"input": str(args.input), "mor_m": ground_fog(_medium(args)).mor_m,
                       "sensor": sensor.model, "mode": args.mode})


def _medium(args):
    from fogsim.cli.common import fogs_from_args

    return fogs_from_args(args)[0]
