"""Readers of LiDAR dataset formats: Waymo Open Dataset v2, Argoverse 2, ONCE, PandaSet.

One reader per dataset, each returning a :class:`fogsim.io.pointcloud.PointCloud` with explicit
column names, the stored dtype of every column and the dataset's intensity convention
(:mod:`fogsim.lidar.intensity`). :func:`fogsim.io.pointcloud.read_points` calls them for the
formats ``'waymo'`` (``.parquet``), ``'argoverse2'`` (``.feather``), ``'once'`` and ``'pandaset'``
(``.pkl.gz``). Waymo and Argoverse 2 need ``pyarrow``, PandaSet ``pandas`` (``pip install
fogsim[datasets]``); they are imported on first use.

The layouts were read from the datasets' own devkits (each reader's docstring names the files);
the implementations here are fogsim's own. The formats side by side: docs/lidar_formats.md.
Every broken file raises one :class:`~fogsim.errors.FogsimInputError` line that names the file and
says what was expected.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError
from fogsim.io.pointcloud import PointCloud, _cast_column, _read_raw
from fogsim.physics.checks import int_scalar

#: Columns of :func:`read_waymo_v2`.
WAYMO_COLUMNS = ("x", "y", "z", "intensity", "elongation", "is_in_nlz", "laser_name",
                 "return_index")
#: Waymo ``LaserName`` enum (waymo_open_dataset/v2/perception/lidar.py).
WAYMO_LASERS = {"TOP": 1, "FRONT": 2, "SIDE_LEFT": 3, "SIDE_RIGHT": 4, "REAR": 5}
#: Columns of an Argoverse 2 sweep, in the file's order.
ARGOVERSE2_COLUMNS = ("x", "y", "z", "intensity", "laser_number", "offset_ns")
#: Their dtypes in the released sweeps (x, y, z half floats).
ARGOVERSE2_DTYPES = (np.dtype(np.float16),) * 3 + (np.dtype(np.uint8), np.dtype(np.uint8),
                                                    np.dtype(np.int32))
#: Columns of a ONCE ``lidar_roof`` ``.bin``.
ONCE_COLUMNS = ("x", "y", "z", "intensity")
#: Columns of :func:`read_pandaset` (PandaSet's ``i`` is renamed ``intensity``).
PANDASET_COLUMNS = ("x", "y", "z", "intensity", "t", "d")

_W_SEG = "key.segment_context_name"
_W_TS = "key.frame_timestamp_micros"
_W_LASER = "key.laser_name"
_W_EXTR = "[LiDARCalibrationComponent].extrinsic.transform"
_W_INC_MIN = "[LiDARCalibrationComponent].beam_inclination.min"
_W_INC_MAX = "[LiDARCalibrationComponent].beam_inclination.max"
_W_INC_VALUES = "[LiDARCalibrationComponent].beam_inclination.values"
_W_LASER_NAMES = {v: k for k, v in WAYMO_LASERS.items()}
#: Largest ``poses.json`` read (PandaSet's hold 80 poses, a few kB).
MAX_POSES_BYTES = 16 * 2**20


def _range_image_column(ret: int, part: str) -> str:
    return f"[LiDARComponent].range_image_return{ret}.{part}"


# -- optional dependencies -------------------------------------------------------------------

def pyarrow_modules():
    """``(pyarrow, pyarrow.parquet, pyarrow.feather)``, or a :class:`FogsimDependencyError`."""
    try:
        import pyarrow  # noqa: PLC0415
        import pyarrow.feather  # noqa: PLC0415
        import pyarrow.parquet  # noqa: PLC0415
    except ImportError:
        raise FogsimDependencyError("Waymo v2 (.parquet) and Argoverse 2 (.feather) point clouds "
                                    "need pyarrow: pip install fogsim[datasets]") from None
    return pyarrow, pyarrow.parquet, pyarrow.feather


def _pandas():
    try:
        import pandas  # noqa: PLC0415
    except ImportError:
        raise FogsimDependencyError("PandaSet (.pkl.gz) point clouds need pandas: "
                                    "pip install fogsim[datasets]") from None
    return pandas


def _why(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def _require(path: Path, names: Iterable[str], need: Iterable[str], what: str) -> None:
    have = set(names)
    missing = [c for c in need if c not in have]
    if missing:
        raise FogsimInputError(f"{path}: no column {', '.join(repr(c) for c in missing)}; expected "
                               f"{what}")


def _numeric_array(path: Path, name: str, values: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype.kind not in "biuf" or arr.dtype.itemsize > 8:
        raise FogsimInputError(f"{path}: column {name!r} has dtype {arr.dtype}; expected a "
                               f"numeric {what} column")
    return arr


def _assemble(columns: list[np.ndarray]) -> tuple[np.ndarray, tuple[np.dtype, ...]]:
    """One (N, F) array in the smallest dtype that holds every column exactly, and the dtypes."""
    dts = tuple(c.dtype.newbyteorder("=") for c in columns)
    target = np.result_type(*[np.uint8 if d.kind == "b" else d for d in dts])
    out = np.empty((len(columns[0]) if columns else 0, len(columns)), dtype=target)
    for k, c in enumerate(columns):
        out[:, k] = c
    return out, dts


# -- Waymo Open Dataset v2 -------------------------------------------------------------------

def _laser_ids(lasers) -> set[int] | None:
    if lasers is None:
        return None
    if isinstance(lasers, (str, int)):
        lasers = [lasers]
    ids = set()
    for item in lasers:
        if isinstance(item, str) and item.upper() in WAYMO_LASERS:
            ids.add(WAYMO_LASERS[item.upper()])
        elif isinstance(item, (int, np.integer)) and not isinstance(item, (bool, np.bool_)) and \
                int(item) in _W_LASER_NAMES:
            ids.add(int(item))
        else:
            raise FogsimInputError(f"lasers={lasers!r}: expected names or numbers of Waymo lasers "
                                   f"({', '.join(f'{k}={v}' for k, v in WAYMO_LASERS.items())})")
    if not ids:
        raise FogsimInputError("lasers=(): expected at least one laser")
    return ids


def _path_arg(value, name: str, *, none_ok: bool = False, words: tuple[str, ...] = ()) -> None:
    """Refuse a file argument that is not a path (str or os.PathLike), one of ``words``, or None."""
    if value is None and none_ok:
        return
    if isinstance(value, str) and value in words:
        return
    if not isinstance(value, (str, os.PathLike)) or str(value) == "":
        opts = [repr(w) for w in words] + ["a path"] + (["None"] if none_ok else [])
        allowed = ", ".join(opts[:-1]) + " or " + opts[-1] if len(opts) > 1 else opts[0]
        raise FogsimInputError(f"{name}={value!r}: expected {allowed}")


def _read_parquet(pq, path: Path, what: str, columns: list[str], filters=None):
    try:
        return pq.read_table(str(path), columns=columns, filters=filters)
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ...
        raise FogsimInputError(f"{path}: not a readable {what} parquet file ({_why(exc)})") from None


def _parquet_names(pq, path: Path, what: str) -> list[str]:
    try:
        return list(pq.ParquetFile(str(path)).schema_arrow.names)
    except Exception as exc:
        raise FogsimInputError(f"{path}: not a readable {what} parquet file ({_why(exc)}); expected "
                               "a Parquet file of the Waymo Open Dataset v2") from None


def _list_values(path: Path, scalar, what: str) -> np.ndarray | None:
    """The float64 values of one list cell (None when the cell is null)."""
    if scalar is None or not scalar.is_valid:
        return None
    try:
        vals = scalar.values
        return np.asarray(vals.to_numpy(zero_copy_only=False), dtype=np.float64) \
            if vals is not None else np.zeros(0)
    except (AttributeError, TypeError, ValueError) as exc:
        raise FogsimInputError(f"{path}: {what} is not a list of numbers ({_why(exc)})") from None


def _waymo_calibrations(pq, path: Path, segment: str) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """laser -> (4x4 extrinsic, per-row inclinations from the top row down) of one segment."""
    what = "Waymo v2 lidar_calibration"
    names = _parquet_names(pq, path, what)
    _require(path, names, (_W_SEG, _W_LASER, _W_EXTR, _W_INC_MIN, _W_INC_MAX),
             "the Waymo v2 lidar_calibration component (key.laser_name, extrinsic.transform, "
             "beam_inclination.min/max/values)")
    cols = [_W_SEG, _W_LASER, _W_EXTR, _W_INC_MIN, _W_INC_MAX]
    if _W_INC_VALUES in names:
        cols.append(_W_INC_VALUES)
    table = _read_parquet(pq, path, what, cols)
    segs = table.column(_W_SEG).to_pylist()
    lasers = table.column(_W_LASER).to_pylist()
    out: dict[int, tuple] = {}
    for row, (seg, laser) in enumerate(zip(segs, lasers)):
        if seg != segment or laser is None:
            continue
        where = f"{path}: laser {_W_LASER_NAMES.get(laser, laser)}"
        if laser in out:
            raise FogsimInputError(f"{where} has two calibration rows for segment {segment}; "
                                   "expected one per laser")
        extr = _list_values(path, table.column(_W_EXTR)[row], f"{where} extrinsic.transform")
        if extr is None or extr.size != 16 or not np.all(np.isfinite(extr)):
            n = "null" if extr is None else f"{extr.size} values"
            raise FogsimInputError(f"{where}: extrinsic.transform is {n}; expected 16 finite "
                                   "values (a row-major 4x4 sensor-to-vehicle transform)")
        mat = extr.reshape(4, 4)
        rot = mat[:3, :3]
        if not (np.allclose(mat[3], (0, 0, 0, 1), atol=1e-6)
                and np.allclose(rot.T @ rot, np.eye(3), atol=1e-3)):
            raise FogsimInputError(f"{where}: extrinsic.transform is not a rigid transform "
                                   "(rotation, translation, bottom row 0 0 0 1)")
        incl = None
        if _W_INC_VALUES in cols:
            incl = _list_values(path, table.column(_W_INC_VALUES)[row],
                                f"{where} beam_inclination.values")
        lo, hi = table.column(_W_INC_MIN)[row].as_py(), table.column(_W_INC_MAX)[row].as_py()
        out[laser] = (mat, incl if incl is not None and incl.size else None, lo, hi)
    return out


def _waymo_inclinations(where: str, height: int, values, lo, hi) -> np.ndarray:
    """Inclination of each range-image row, row 0 first (Waymo stores them bottom beam first:
    ``values`` ascending, or uniform pixel centres between min and max; the rows run top down)."""
    if values is not None:
        if values.size != height or not np.all(np.isfinite(values)):
            raise FogsimInputError(f"{where}: beam_inclination.values has {values.size} values for "
                                   f"a range image of {height} rows; expected {height} finite "
                                   "values (radians)")
        incl = values
    else:
        if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
            raise FogsimInputError(f"{where}: beam_inclination has no values and min/max "
                                   f"{lo}/{hi}; expected finite min and max (radians)")
        incl = lo + (np.arange(height) + 0.5) / height * (hi - lo)
    return np.asarray(incl, dtype=np.float64)[::-1]


def _range_image_points(where: str, ri: np.ndarray, mat: np.ndarray, incl: np.ndarray):
    """Vehicle-frame points of one (H, W, 4) range image (pixels with range > 0, row-major)."""
    width = ri.shape[1]
    az_correction = math.atan2(mat[1, 0], mat[0, 0])
    ratios = (np.arange(width, 0, -1, dtype=np.float64) - 0.5) / width
    azimuth = (ratios * 2.0 - 1.0) * math.pi - az_correction
    rows, cols = np.nonzero(ri[:, :, 0] > 0)
    pix = ri[rows, cols].astype(np.float64)
    if not np.all(np.isfinite(pix)):
        raise FogsimInputError(f"{where}: {int((~np.isfinite(pix)).any(axis=1).sum())} returns "
                               "with non-finite range, intensity, elongation or no-label-zone "
                               "values; expected finite values")
    rng = pix[:, 0]
    cos_incl = np.cos(incl[rows])
    local = np.stack([np.cos(azimuth[cols]) * cos_incl * rng,
                      np.sin(azimuth[cols]) * cos_incl * rng,
                      np.sin(incl[rows]) * rng], axis=1)
    xyz = local @ mat[:3, :3].T + mat[:3, 3]
    nlz = np.rint(pix[:, 3])
    if nlz.size and (nlz.min() < -128 or nlz.max() > 127):
        raise FogsimInputError(f"{where}: no-label-zone channel values in [{nlz.min():g}, "
                               f"{nlz.max():g}]; expected -1 (outside) or 1 (inside)")
    return xyz, pix[:, 1], pix[:, 2], nlz


@dataclass(frozen=True)
class WaymoPointCloud(PointCloud):
    """A :class:`~fogsim.io.pointcloud.PointCloud` of a Waymo v2 frame, with the position of each
    laser read.

    Attributes
    ----------
    laser_origins_m : dict
        ``{laser number (the laser_name column): (x, y, z)}``, each laser's extrinsic
        translation in the vehicle frame (metres). :func:`fog_per_laser` fogs each laser's points
        from its own position; ``sensor_origin_m`` is set only when one laser is read.
    """

    laser_origins_m: dict = field(default_factory=dict)


def _merged_info(infos: list[dict]) -> dict:
    """One info dict for a cloud fogged in groups: counters (``num_*``) add up; a value every
    group shares is kept; ``*_max`` / ``*_min`` numbers take the max / min; a ``[lo, hi]`` pair
    the union; anything else that differs between the groups is None (``per_laser`` has it)."""
    def num(v):
        return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)

    out: dict = {}
    for key in infos[0]:
        vals = [i.get(key) for i in infos]
        first = vals[0]
        if key.startswith("num_") and all(isinstance(v, (int, np.integer)) for v in vals):
            out[key] = int(sum(vals))
        elif all(_same(v, first) for v in vals):
            out[key] = first
        elif key.endswith("_max") and all(num(v) for v in vals):
            out[key] = max(float(v) for v in vals)
        elif key.endswith("_min") and all(num(v) for v in vals):
            out[key] = min(float(v) for v in vals)
        elif all(isinstance(v, (list, tuple)) and len(v) == 2 and all(num(x) for x in v) for v in vals):
            out[key] = [min(float(v[0]) for v in vals), max(float(v[1]) for v in vals)]
        else:
            out[key] = None
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True  # NaN: the same "not defined" in every group
    try:
        eq = a == b
        return bool(np.all(eq)) if isinstance(eq, np.ndarray) else bool(eq)
    except (TypeError, ValueError):
        return a is b


def fog_per_laser(cloud: PointCloud, fog: Any, *, rng: Any = None, **fog_kwargs: Any):
    """:func:`fogsim.lidar.fog_points` on a cloud of several lasers, each laser's points fogged
    from its own position.

    A :class:`WaymoPointCloud` of several lasers (``read_waymo_v2``'s default, all five) is split
    by its ``laser_name`` column, each group fogged with ``sensor_origin_m`` = that laser's
    extrinsic translation, and the rows put back in the input's order (a dual-return beam's two
    rows stay together); one :class:`~fogsim.lidar.simulate.LidarFogResult` describes the whole
    cloud (``info["laser_origins_m"]`` by laser name, ``info["sensor_origin_m"]`` None, the
    groups' own infos in ``info["per_laser"]``; counters add up, maxima and ranges are taken
    over the groups). In a heterogeneous medium ``sensor_to_world`` places the cloud's own
    (vehicle) frame in the fog's world (default identity: the vehicle frame is the world), and
    each laser sits at its extrinsic position in it. Range
    and receiver noise are keyed by each point's own position and one seed: every group gets the
    same seed (a copy of ``rng``'s state; the reference mode, whose noise is a plain stream,
    draws the groups one after the other), so the split changes no point's noise. Any other cloud
    -- one laser, or ``sensor_origin_m`` given -- is one :func:`fog_points` call with
    ``sensor_origin_m`` (default the cloud's own).
    """
    from fogsim.lidar.simulate import LidarFogResult, fog_points  # noqa: PLC0415

    origins = getattr(cloud, "laser_origins_m", None) or {}
    if "sensor_origin_m" in fog_kwargs or len(origins) < 2 or "laser_name" not in cloud.columns:
        fog_kwargs.setdefault("sensor_origin_m", cloud.sensor_origin_m)
        return fog_points(cloud.points, fog, rng=rng, **fog_kwargs)
    pts = cloud.points
    ids = np.asarray(pts[:, cloud.columns.index("laser_name")]).astype(np.int64)
    unknown = sorted(set(np.unique(ids).tolist()) - set(origins))
    if unknown:
        raise FogsimInputError(f"laser_name: laser(s) {unknown} have no position in "
                               f"laser_origins_m (it has {sorted(origins)})")
    reference = fog_kwargs.get("mode") == "reference"
    if reference and rng is None:  # the reference's own stream, drawn once across the groups
        rng = np.random.default_rng(42)
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        rng = np.random.default_rng(int(rng))
    # a heterogeneous medium: sensor_to_world places the cloud's own (vehicle) frame in the fog's
    # world; each laser sits at its extrinsic position in it
    from fogsim.lidar.simulate import _sensor_to_world  # noqa: PLC0415
    from fogsim.physics.fog import Fog  # noqa: PLC0415

    base = None if isinstance(fog, Fog) else _sensor_to_world(fog_kwargs.pop("sensor_to_world", None))
    state = rng.bit_generator.state if isinstance(rng, np.random.Generator) else None
    n = pts.shape[0]
    labels, kept = np.zeros(n, np.uint8), np.zeros(n, bool)
    rows, srcs, rets, rlabels, infos = [], [], [], [], []
    after = None
    for laser in sorted(origins):
        idx = np.flatnonzero(ids == laser)
        if idx.size == 0:
            continue
        g = rng
        if state is not None and not reference:  # the same seed for every group
            g = np.random.Generator(type(rng.bit_generator)())
            g.bit_generator.state = state
        kw = dict(fog_kwargs)
        if base is not None:
            pose = base.copy()
            pose[:3, 3] = base[:3, 3] + base[:3, :3] @ np.asarray(origins[laser], np.float64)
            kw["sensor_to_world"] = pose
        res = fog_points(pts[idx], fog, rng=g, sensor_origin_m=origins[laser], **kw)
        if g is not rng:
            after = g.bit_generator.state
        labels[idx], kept[idx] = res.labels, res.kept
        rows.append(res.points)
        srcs.append(idx[res.rows_source])
        rets.append(res.return_index)
        rlabels.append(res.labels_out)
        infos.append((laser, res.info))
    if after is not None:  # the caller's generator moves on as after one call
        rng.bit_generator.state = after
    src = np.concatenate(srcs)
    order = np.argsort(src, kind="stable")
    out = np.concatenate(rows)[order]
    ret = None if any(r is None for r in rets) else np.concatenate(rets)[order]
    info = _merged_info([i for _l, i in infos])
    info["per_laser"] = {_W_LASER_NAMES.get(laser, str(laser)): i for laser, i in infos}
    info["sensor_origin_m"] = None
    info["laser_origins_m"] = {_W_LASER_NAMES.get(laser, str(laser)):
                               tuple(float(v) for v in origins[laser]) for laser, _i in infos}
    return LidarFogResult(out, labels, kept, info, src[order], ret,
                          np.concatenate(rlabels)[order])


def read_waymo_v2(path: str | os.PathLike[str], *, calibration: str | os.PathLike[str] | None = None,
                  frame: int | None = None, timestamp: int | None = None, lasers=None,
                  returns: Iterable[int] = (1, 2)) -> PointCloud:
    """One frame of a Waymo Open Dataset v2 ``lidar`` component, as points in the vehicle frame.

    On disk (Waymo Open Dataset v2, one Parquet file per segment and component, many frames and
    the five lasers per file; ``waymo_open_dataset/v2/perception/lidar.py``, ``context.py``,
    ``base.py``, ``column_types.py``):

    * ``lidar/<segment>.parquet``: ``key.segment_context_name`` (string),
      ``key.frame_timestamp_micros`` (int64), ``key.laser_name`` (int8: 1 TOP, 2 FRONT,
      3 SIDE_LEFT, 4 SIDE_RIGHT, 5 REAR), and per return k = 1, 2
      ``[LiDARComponent].range_image_return{k}.values`` (list<float32>, the flattened range
      image) and ``.shape`` (fixed_size_list<int32>[3], ``[H, W, 4]``); the channels are range
      (m; <= 0 where there is no return), raw intensity, elongation and is-in-no-label-zone
      (1 inside, -1 outside).
    * ``lidar_calibration/<segment>.parquet``: ``key.segment_context_name``, ``key.laser_name``,
      ``[LiDARCalibrationComponent].extrinsic.transform`` (16 float64, the row-major 4x4
      sensor-to-vehicle transform) and ``.beam_inclination.min``/``.max``/``.values`` (radians;
      ``values``, when present, one per row, lowest beam first).

    The conversion follows ``waymo_open_dataset/v2/perception/utils/lidar_utils.py``
    (``convert_range_image_to_point_cloud``) and ``utils/range_image_utils.py``: the inclinations
    are reversed (range-image row 0 is the highest beam; without ``values``, uniform pixel centres
    ``min + (i + 0.5) / H * (max - min)``); the azimuth of column j is
    ``(2 (W - j - 0.5) / W - 1) pi - atan2(E[1, 0], E[0, 0])`` (corrected by the extrinsic's
    yaw); sensor-frame points ``(cos az cos incl, sin az cos incl, sin incl) * range`` are moved
    to the vehicle frame by the extrinsic; pixels with range > 0 are kept, row-major. Computed in
    float64 and returned as float32 (Waymo computes in float32).

    The TOP lidar's per-pixel pose (``lidar_pose`` component, rolling-shutter compensation) is
    not applied, as in ``convert_range_image_to_point_cloud`` without ``pixel_pose``: each point
    stays where the sensor saw it relative to the vehicle at firing time, which is what the fog
    model needs (ranges from the sensor).

    Parameters
    ----------
    path : path
        The ``lidar`` component file.
    calibration : path, optional
        The ``lidar_calibration`` component file; default ``../lidar_calibration/<same name>``.
    frame : int, optional
        Which frame: 0-based index into the file's timestamps in increasing order.
    timestamp : int, optional
        Which frame: its ``key.frame_timestamp_micros``. One of ``frame``/``timestamp`` is needed
        when the file holds more than one frame. Both are true integers (Python or NumPy): a
        float (even 1.0), a bool or a string is refused, not rounded.
    lasers : str, int or iterable, optional
        Lasers to read (names like ``'TOP'`` or numbers); default every laser of the frame.
    returns : 1, 2 or an iterable of them
        Which returns (default both).

    Returns
    -------
    PointCloud
        float32 columns x, y, z (m, vehicle frame), intensity (``tanh`` of Waymo's raw intensity,
        the convention ``'waymo_tanh'`` that OpenPCDet trains on; raw = ``arctanh(intensity)``),
        elongation, is_in_nlz (int8: 1 inside a no-label zone, -1 outside), laser_name (int8),
        return_index (uint8: 1 or 2). Rows are grouped by return, then laser (increasing).
        ``sensor_origin_m`` is the laser's position in the vehicle frame when one laser is read
        (give it to ``fog_points``); None for several lasers, whose positions are in
        ``laser_origins_m`` (a :class:`WaymoPointCloud`): fog such a cloud with
        :func:`fog_per_laser`, each laser from its own position (``fogsim lidar`` does).

    Raises
    ------
    FogsimInputError
        Unreadable files, missing columns, a range image whose values do not match its shape,
        a missing or broken calibration, an ambiguous or unknown frame.
    FogsimDependencyError
        Without pyarrow.
    """
    _pa, pq, _feather = pyarrow_modules()
    import pyarrow.compute as pc  # noqa: PLC0415

    path = Path(path)
    one_of = "1, 2 or both (1, 2)"
    if isinstance(returns, (str, bytes, Mapping)) or not isinstance(returns, Iterable):
        rets = (int_scalar(returns, "returns", lo=1, hi=2, expected=one_of),)
    else:
        rets = tuple(int_scalar(r, "returns", lo=1, hi=2, expected=one_of) for r in returns)
    if not rets or len(set(rets)) != len(rets):
        raise FogsimInputError(f"returns={returns!r}: expected {one_of}")
    if frame is not None:
        int_scalar(frame, "frame", lo=0, expected="a frame index, an integer >= 0")
    if timestamp is not None:
        int_scalar(timestamp, "timestamp", expected="a key.frame_timestamp_micros, an integer")
    _path_arg(calibration, "calibration", none_ok=True)
    wanted = _laser_ids(lasers)
    what = "Waymo v2 lidar"
    names = _parquet_names(pq, path, what)
    ri_cols = [_range_image_column(r, part) for r in rets for part in ("values", "shape")]
    _require(path, names, [_W_SEG, _W_TS, _W_LASER] + ri_cols,
             "the Waymo v2 lidar component (key.segment_context_name, key.frame_timestamp_micros, "
             "key.laser_name, [LiDARComponent].range_image_return1/2.values and .shape)")
    keys = _read_parquet(pq, path, what, [_W_TS])
    stamps = np.unique(np.asarray(keys.column(_W_TS).to_numpy(zero_copy_only=False)))
    if stamps.size == 0:
        raise FogsimInputError(f"{path}: the lidar component holds no frames")
    if timestamp is not None and frame is not None:
        raise FogsimInputError(f"{path}: give frame= or timestamp=, not both")
    if timestamp is not None:
        if int(timestamp) not in set(int(v) for v in stamps.tolist()):
            raise FogsimInputError(f"{path}: no frame with key.frame_timestamp_micros {timestamp}; "
                                   f"the file holds {stamps.size} frames ({stamps[0]} .. "
                                   f"{stamps[-1]})")
        stamp = int(timestamp)
    elif frame is not None:
        if not (0 <= int(frame) < stamps.size):
            raise FogsimInputError(f"{path}: frame {frame}: the file holds {stamps.size} frames; "
                                   f"expected 0 .. {stamps.size - 1}")
        stamp = int(stamps[int(frame)])
    elif stamps.size == 1:
        stamp = int(stamps[0])
    else:
        raise FogsimInputError(f"{path}: the file holds {stamps.size} frames; pass frame= (0 .. "
                               f"{stamps.size - 1}) or timestamp= (CLI: --frame, "
                               "--frame-timestamp)")
    table = _read_parquet(pq, path, what, [_W_SEG, _W_LASER] + ri_cols,
                          filters=pc.field(_W_TS) == stamp)
    segments = sorted({s for s in table.column(_W_SEG).to_pylist() if s is not None})
    if len(segments) != 1:
        raise FogsimInputError(f"{path}: frame {stamp} has rows of {len(segments)} segments; "
                               "expected one segment per file")
    segment = segments[0]
    laser_of_row = table.column(_W_LASER).to_pylist()
    if len(set(laser_of_row)) != len(laser_of_row):
        raise FogsimInputError(f"{path}: frame {stamp} has a laser twice; expected one row per "
                               "laser and frame")
    rows = sorted((laser, k) for k, laser in enumerate(laser_of_row)
                  if laser is not None and (wanted is None or laser in wanted))
    if not rows:
        raise FogsimInputError(f"{path}: frame {stamp} has none of the lasers asked for "
                               f"({sorted(wanted or [])}); it has {sorted(laser_of_row)}")
    cal_path = Path(calibration) if calibration is not None else \
        path.parent.parent / "lidar_calibration" / path.name
    if not cal_path.is_file():
        raise FogsimInputError(f"{path}: no calibration: expected the lidar_calibration component "
                               f"at {cal_path} (or pass calibration=)")
    cals = _waymo_calibrations(pq, cal_path, segment)
    parts: list[tuple] = []
    for ret in rets:
        vcol = table.column(_range_image_column(ret, "values"))
        scol = table.column(_range_image_column(ret, "shape"))
        for laser, k in rows:
            lname = _W_LASER_NAMES.get(laser, str(laser))
            where = f"{path}: frame {stamp} laser {lname} range_image_return{ret}"
            if laser not in cals:
                raise FogsimInputError(f"{cal_path}: no calibration of laser {lname} in segment "
                                       f"{segment}; expected one row per laser")
            vals = _list_values(path, vcol[k], f"{where} values")
            shape = scol[k].as_py() if scol[k].is_valid else None
            if vals is None or shape is None:
                raise FogsimInputError(f"{where} is null; expected a range image (or read "
                                       "returns=(1,))")
            if (not isinstance(shape, list) or len(shape) != 3 or any(
                    not isinstance(d, int) or d < 1 for d in shape) or shape[2] != 4):
                raise FogsimInputError(f"{where}: shape {shape}; expected [H, W, 4] with H, W >= 1 "
                                       "(range, intensity, elongation, no-label zone)")
            if vals.size != shape[0] * shape[1] * 4:
                raise FogsimInputError(f"{where}: shape {shape} needs {shape[0] * shape[1] * 4} "
                                       f"values, the list holds {vals.size}")
            mat, incl_values, lo, hi = cals[laser]
            incl = _waymo_inclinations(f"{cal_path}: laser {lname}", shape[0], incl_values, lo, hi)
            xyz, inten, elong, nlz = _range_image_points(where, vals.reshape(shape), mat, incl)
            parts.append((xyz, inten, elong, nlz, laser, ret))
    n = sum(len(p[0]) for p in parts)
    pts = np.empty((n, len(WAYMO_COLUMNS)), dtype=np.float32)
    at = 0
    for xyz, inten, elong, nlz, laser, ret in parts:
        sl = slice(at, at + len(xyz))
        pts[sl, :3] = xyz
        pts[sl, 3] = np.tanh(inten)
        pts[sl, 4] = elong
        pts[sl, 5] = nlz
        pts[sl, 6] = laser
        pts[sl, 7] = ret
        at += len(xyz)
    f4 = np.dtype(np.float32)
    dtypes = (f4,) * 5 + (np.dtype(np.int8), np.dtype(np.int8), np.dtype(np.uint8))
    used = {laser for laser, _k in rows}
    origin = None
    if len(used) == 1:
        origin = tuple(float(v) for v in cals[next(iter(used))][0][:3, 3])
    return WaymoPointCloud(pts, WAYMO_COLUMNS, "waymo_tanh", dtypes, origin,
                           {laser: tuple(float(v) for v in cals[laser][0][:3, 3])
                            for laser in sorted(used)})


# -- Argoverse 2 -----------------------------------------------------------------------------

def _feather_table(path: Path, what: str):
    _pa, _pq, feather = pyarrow_modules()
    try:
        return feather.read_table(str(path), memory_map=False)
    except Exception as exc:  # ArrowInvalid, OSError, ...
        raise FogsimInputError(f"{path}: not a readable Feather (Arrow IPC) file ({_why(exc)}); "
                               f"expected {what}") from None


def _argoverse2_origin(path: Path, calibration) -> tuple[float, float, float] | None:
    """Midpoint of the up and down lidars in the ego frame (calibration/egovehicle_SE3_sensor)."""
    _path_arg(calibration, "calibration", none_ok=True, words=("auto",))
    if calibration is None:
        return None
    if isinstance(calibration, str) and calibration == "auto":
        log_dir = path.parent.parent.parent  # <log>/sensors/lidar/<timestamp_ns>.feather
        cal = log_dir / "calibration" / "egovehicle_SE3_sensor.feather"
        if path.parent.name != "lidar" or path.parent.parent.name != "sensors" or \
                not cal.is_file():
            return None
    else:
        cal = Path(calibration)
        if not cal.is_file():
            raise FogsimInputError(f"{cal}: no such Argoverse 2 calibration file "
                                   "(egovehicle_SE3_sensor.feather)")
    table = _feather_table(cal, "the Argoverse 2 egovehicle_SE3_sensor calibration")
    _require(cal, table.column_names, ("sensor_name", "tx_m", "ty_m", "tz_m"),
             "the Argoverse 2 egovehicle_SE3_sensor calibration (sensor_name, qw..qz, tx_m, "
             "ty_m, tz_m)")
    names = table.column("sensor_name").to_pylist()
    pos = []
    for sensor in ("up_lidar", "down_lidar"):
        if names.count(sensor) != 1:
            raise FogsimInputError(f"{cal}: {names.count(sensor)} rows for {sensor}; expected one")
        k = names.index(sensor)
        xyz = [table.column(c)[k].as_py() for c in ("tx_m", "ty_m", "tz_m")]
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in xyz):
            raise FogsimInputError(f"{cal}: {sensor} translation {xyz}; expected finite metres")
        pos.append(xyz)
    mid = (np.asarray(pos[0], dtype=np.float64) + np.asarray(pos[1], dtype=np.float64)) / 2.0
    return tuple(float(v) for v in mid)


def read_argoverse2(path: str | os.PathLike[str], *, calibration="auto") -> PointCloud:
    """An Argoverse 2 sensor-dataset lidar sweep (``sensors/lidar/<timestamp_ns>.feather``).

    On disk (Argoverse 2 ``av2-api``: ``src/av2/structures/sweep.py`` ``Sweep.from_feather``,
    ``src/av2/utils/io.py`` ``read_feather``/``read_ego_SE3_sensor``, and the sweeps in its
    ``tests/unit/test_data``): an Apache Feather (Arrow IPC) table with columns x, y, z
    (float16, metres, in the *ego-vehicle* frame: the two stacked VLP-32C sweeps merged and
    ego-motion compensated to the sweep timestamp), intensity (uint8, 0..255), laser_number
    (uint8, 0..63) and offset_ns (int32, nanoseconds from the sweep timestamp). The lidars' poses
    in the ego frame are in ``<log>/calibration/egovehicle_SE3_sensor.feather`` (sensor_name,
    qw, qx, qy, qz, tx_m, ty_m, tz_m; rows ``up_lidar`` and ``down_lidar``).

    Parameters
    ----------
    path : path
        The sweep.
    calibration : 'auto', path or None
        Where the lidars are: ``'auto'`` reads ``<log>/calibration/egovehicle_SE3_sensor.feather``
        when the sweep lies in the released layout and the file exists; a path reads that file;
        None leaves ``sensor_origin_m`` unset.

    Returns
    -------
    PointCloud
        float64 points with every column of the file (the six above first, then any other numeric
        column), ``dtypes`` as stored, intensity convention ``'uint8'``, and ``sensor_origin_m``
        the midpoint of the up and down lidars in the ego frame (about (1.35, 0, 1.58) m;
        the two are about 0.1 m apart) when the calibration was read. The points stay in the ego
        frame (as released); ``fog_points(..., sensor_origin_m=cloud.sensor_origin_m)`` measures
        ranges from the lidars.

    Raises
    ------
    FogsimInputError
        An unreadable or truncated file, a missing column, a non-numeric column, null values.
    FogsimDependencyError
        Without pyarrow.
    """
    path = Path(path)
    table = _feather_table(path, "an Argoverse 2 lidar sweep")
    names = list(table.column_names)
    _require(path, names, ARGOVERSE2_COLUMNS,
             "an Argoverse 2 lidar sweep (x, y, z, intensity, laser_number, offset_ns)")
    order = list(ARGOVERSE2_COLUMNS) + [c for c in names if c not in ARGOVERSE2_COLUMNS]
    if len(set(names)) != len(names):
        raise FogsimInputError(f"{path}: a column name appears twice; expected unique names")
    cols = []
    for name in order:
        col = table.column(name)
        if col.null_count:
            raise FogsimInputError(f"{path}: column {name!r} has {col.null_count} null values; "
                                   "expected a value for every point")
        try:
            arr = col.to_numpy()
        except Exception as exc:  # ArrowInvalid / NotImplemented for nested types
            raise FogsimInputError(f"{path}: column {name!r} ({col.type}) is not numeric "
                                   f"({_why(exc)})") from None
        cols.append(_numeric_array(path, name, arr, "Argoverse 2"))
    pts, dtypes = _assemble(cols)
    return PointCloud(pts, tuple(order), "uint8", dtypes, _argoverse2_origin(path, calibration))


def write_argoverse2(tmp: str | os.PathLike[str], points: np.ndarray, columns: tuple[str, ...],
                     dtypes: list[np.dtype], *, where: str | os.PathLike[str] | None = None) -> None:
    """Write an Argoverse 2 style sweep: a Feather table with one column per point column in its
    dtype (as :func:`read_argoverse2` returns them: x, y, z float16, intensity uint8, ...).
    ``where`` names the file in error messages (``tmp`` may be a temporary)."""
    pa, _pq, feather = pyarrow_modules()
    name_of = Path(where if where is not None else tmp)
    arrays = [pa.array(_cast_column(name_of, c, points[:, k], np.dtype(dt)))
              for k, (c, dt) in enumerate(zip(columns, dtypes))]
    feather.write_feather(pa.table(arrays, names=list(columns)), str(tmp))


# -- ONCE ------------------------------------------------------------------------------------

def read_once(path: str | os.PathLike[str]) -> PointCloud:
    """A ONCE point cloud (``data/<seq>/lidar_roof/<frame_id>.bin``).

    On disk (ONCE_Benchmark ``pcdet/datasets/once/once_toolkits.py`` ``load_point_cloud``:
    ``np.fromfile(..., dtype=np.float32).reshape(-1, 4)``; its ``GETTING_STARTED`` guide for the
    layout): float32 rows x, y, z, r in the LiDAR frame (origin at the roof LiDAR; the dataset's
    documentation puts x to the left, y to the back, z up), r the reflection intensity. The devkit
    applies no normalisation and names no range; the values are the 40-beam roof LiDAR's 8-bit
    reflectivity stored as floats, so the convention is declared ``'uint8'`` (0..255): a value
    outside it is refused by ``fog_points``, and all values <= 1 draw a warning there (override
    with ``intensity_scale=``).

    Returns
    -------
    PointCloud
        float32 x, y, z, intensity; intensity convention ``'uint8'``; sensor frame.
    """
    from fogsim.io.pointcloud import check_input_file  # noqa: PLC0415

    check_input_file(path)
    path = Path(path)
    pts = _read_raw(path, len(ONCE_COLUMNS), ONCE_COLUMNS)
    return PointCloud(pts, ONCE_COLUMNS, "uint8", (np.dtype(np.float32),) * 4)


# -- PandaSet --------------------------------------------------------------------------------

def _quaternion_matrix(where: str, w: float, x: float, y: float, z: float) -> np.ndarray:
    q = np.array([w, x, y, z], dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm < 1e-9:
        raise FogsimInputError(f"{where}: heading quaternion {q.tolist()}; expected a finite "
                               "non-zero quaternion (w, x, y, z)")
    w, x, y, z = q / norm
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _pandaset_pose(poses, frame: int | None, data_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, position) of the lidar in the world frame, from poses.json or a pose dict."""
    if isinstance(poses, Mapping):
        entry, where = poses, "poses"
    else:
        ppath = Path(poses)
        where = str(ppath)
        if not ppath.is_file():
            raise FogsimInputError(f"{ppath}: no such PandaSet poses file (lidar/poses.json)")
        if ppath.stat().st_size > MAX_POSES_BYTES:
            raise FogsimInputError(f"{ppath}: {ppath.stat().st_size} bytes; expected a PandaSet "
                                   f"poses.json of at most {MAX_POSES_BYTES} bytes")
        try:
            doc = json.loads(ppath.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise FogsimInputError(f"{ppath}: not JSON ({_why(exc)}); expected a list of poses "
                                   "{position: {x, y, z}, heading: {w, x, y, z}}") from None
        if not isinstance(doc, list):
            raise FogsimInputError(f"{ppath}: a JSON {type(doc).__name__}; expected a list of poses, "
                                   "one per frame")
        if frame is None:
            raise FogsimInputError(f"{data_path}: no frame number in the file name (NN.pkl.gz); "
                                   "pass frame= to pick its pose in poses.json")
        if not (0 <= frame < len(doc)):
            raise FogsimInputError(f"{ppath}: frame {frame}: the file holds {len(doc)} poses; "
                                   f"expected 0 .. {len(doc) - 1}")
        entry, where = doc[frame], f"{ppath}: pose {frame}"
    try:
        pos = [float(entry["position"][k]) for k in ("x", "y", "z")]
        head = [float(entry["heading"][k]) for k in ("w", "x", "y", "z")]
    except (KeyError, TypeError, ValueError):
        raise FogsimInputError(f"{where}: expected {{position: {{x, y, z}}, heading: {{w, x, y, "
                               "z}} with numbers") from None
    if not all(math.isfinite(v) for v in pos):
        raise FogsimInputError(f"{where}: position {pos}; expected finite metres")
    return _quaternion_matrix(where, *head), np.asarray(pos, dtype=np.float64)


def read_pandaset(path: str | os.PathLike[str], *, trust_pickle: bool = False, poses="auto",
                  frame: int | None = None, sensor_id: int | None = None) -> PointCloud:
    """A PandaSet lidar frame (``<sequence>/lidar/NN.pkl.gz``), in the lidar's sensor frame.

    On disk (``pandaset-devkit``: ``python/pandaset/sensors.py`` ``Lidar``,
    ``python/pandaset/geometry.py`` ``lidar_points_to_ego``, README and the
    ``pointcloud_world_to_ego`` tutorial): a gzip-compressed pickle of a pandas DataFrame with
    columns x, y, z (float, metres, *world* frame), i (float, reflection intensity 0..255),
    t (float, per-point timestamp, s), d (int, 0 the mechanical 360-degree Pandar64, 1 the
    forward-facing PandarGT); row order matters (semantic-segmentation labels join on it). The
    lidar's pose per frame is ``lidar/poses.json``: a list, one entry per frame in file order,
    ``{"position": {x, y, z}, "heading": {w, x, y, z}}`` (sensor-to-world; quaternion w first).
    Points go to the sensor frame by the inverse pose, as ``lidar_points_to_ego``.

    A pickle can run arbitrary code when it is loaded: the file is opened only with
    ``trust_pickle=True`` (CLI ``--trust-pickle``), for files from a trusted source.

    Parameters
    ----------
    path : path
        The ``NN.pkl.gz`` file.
    trust_pickle : bool
        Allow unpickling (required).
    poses : 'auto', path, mapping or None
        The lidar pose: ``'auto'`` reads ``poses.json`` next to the file (refused when there is
        none); a path to a ``poses.json``; one pose as a mapping ``{position, heading}``; None
        keeps the world coordinates (then ``fog_points`` needs ``sensor_origin_m``, the pose's
        position).
    frame : int, optional
        Index of the frame in ``poses.json`` (an integer, not a bool or a float); default the
        number of the file name (``05.pkl.gz`` -> 5).
    sensor_id : {0, 1}, optional
        Keep only the Pandar64 (0) or PandarGT (1) points (as the devkit's ``set_sensor``);
        default both, in file order.

    Returns
    -------
    PointCloud
        float64 x, y, z (sensor frame unless ``poses=None``), intensity (PandaSet's ``i``), t, d,
        then any other numeric column; ``dtypes`` as stored; intensity convention ``'uint8'``.
        The sensor frame is the Pandar64's (the pose in ``lidar/poses.json``, the devkit's
        "ego" frame); PandarGT points (``d == 1``) are in that frame too, about 0.7 m from their
        own sensor (``sensor_id=1`` with ``poses=None`` and the PandarGT's own origin for exact
        fog ranges).

    Raises
    ------
    FogsimInputError
        Without ``trust_pickle``; a file that is not a gzip pickle of a DataFrame with x, y, z,
        i, t, d; a missing or broken ``poses.json``.
    FogsimDependencyError
        Without pandas.
    """
    path = Path(path)
    if not trust_pickle:
        raise FogsimInputError(f"{path}: PandaSet .pkl.gz files are Python pickles, which can run "
                               "arbitrary code when loaded; pass trust_pickle=True (CLI: "
                               "--trust-pickle) only for files from a trusted source")
    if sensor_id is not None:
        int_scalar(sensor_id, "sensor_id", lo=0, hi=1,
                   expected="0 (Pandar64), 1 (PandarGT) or None (both)")
    if frame is not None:
        int_scalar(frame, "frame", lo=0, expected="a frame index in poses.json, an integer >= 0")
    if not isinstance(poses, Mapping):
        _path_arg(poses, "poses", none_ok=True, words=("auto",))
    pd = _pandas()
    if not path.is_file():
        raise FogsimInputError(f"{path}: no such point-cloud file")
    with open(path, "rb") as fh:
        magic = fh.read(2)
    if magic != b"\x1f\x8b":
        raise FogsimInputError(f"{path}: not gzip-compressed; expected a PandaSet .pkl.gz "
                               "(gzip-compressed pickle of a pandas DataFrame)")
    try:
        df = pd.read_pickle(path, compression="gzip")
    except Exception as exc:  # EOFError, BadGzipFile, UnpicklingError, ...
        raise FogsimInputError(f"{path}: not a readable gzip-compressed pickle ({_why(exc)}); "
                               "expected a PandaSet lidar frame") from None
    if not isinstance(df, pd.DataFrame):
        raise FogsimInputError(f"{path}: the pickle holds a {type(df).__name__}; expected a "
                               "pandas DataFrame with columns x, y, z, i, t, d")
    names = [str(c) for c in df.columns]
    if len(set(names)) != len(names):
        raise FogsimInputError(f"{path}: a column name appears twice; expected unique names")
    need = ("x", "y", "z", "i", "t", "d")
    _require(path, names, need, "a PandaSet lidar DataFrame (x, y, z, i, t, d)")
    order = list(need) + [c for c in names if c not in need]
    cols = []
    for name in order:
        series = df[df.columns[names.index(name)]]
        try:
            arr = series.to_numpy()
        except Exception as exc:  # pragma: no cover - exotic extension arrays
            raise FogsimInputError(f"{path}: column {name!r} is not numeric ({_why(exc)})") from None
        cols.append(_numeric_array(path, name, arr, "PandaSet"))
    if sensor_id is not None:
        keep = cols[5] == sensor_id
        cols = [c[keep] for c in cols]
    pts, dtypes = _assemble(cols)
    pts = pts.astype(np.float64, copy=False)
    if poses is not None:
        if isinstance(poses, str) and poses == "auto":
            poses = path.parent / "poses.json"
            if not poses.is_file():
                raise FogsimInputError(f"{path}: no poses.json next to it; PandaSet points are in "
                                       "world coordinates and the fog model needs the sensor "
                                       "frame: pass poses= (lidar/poses.json) or poses=None to "
                                       "keep world coordinates")
        if frame is None:
            m = re.fullmatch(r"(\d+)\.pkl\.gz", path.name.lower())
            frame = int(m.group(1)) if m else None
        rot, pos = _pandaset_pose(poses, frame, path)
        pts[:, :3] = (pts[:, :3] - pos) @ rot
    return PointCloud(np.ascontiguousarray(pts), ("x", "y", "z", "intensity") + tuple(order[4:]),
                      "uint8", dtypes)


# -- dispatch --------------------------------------------------------------------------------

def read_dataset(path: str | os.PathLike[str], fmt: str, *, frame: int | None = None,
                 timestamp: int | None = None, trust_pickle: bool = False,
                 lasers=None) -> PointCloud:
    """The reader of ``fmt`` ('waymo', 'argoverse2', 'once', 'pandaset') with its defaults."""
    if fmt == "waymo":
        return read_waymo_v2(path, frame=frame, timestamp=timestamp, lasers=lasers)
    if lasers is not None:
        raise FogsimInputError(f"lasers={lasers!r}: only Waymo v2 (.parquet) files hold several "
                               f"lasers, not {fmt} ({path})")
    if fmt == "argoverse2":
        return read_argoverse2(path)
    if fmt == "once":
        return read_once(path)
    if fmt == "pandaset":
        return read_pandaset(path, trust_pickle=trust_pickle, frame=frame)
    raise FogsimInputError(f"format={fmt!r}: expected waymo, argoverse2, once or pandaset")
