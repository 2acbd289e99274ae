"""Point-cloud readers and writers: KITTI ``.bin``, nuScenes ``.pcd.bin``, PCD, PLY, LAS/LAZ, ``.npy``,
and the dataset formats of :mod:`fogsim.io.lidar_datasets` (Waymo Open Dataset v2 ``.parquet``,
Argoverse 2 ``.feather``, ONCE ``.bin``, PandaSet ``.pkl.gz``).

Every reader returns a :class:`PointCloud` with explicit column names, the stored dtype of every
column and the intensity convention of the format (see :mod:`fogsim.lidar.intensity`); every
writer writes atomically (:func:`fogsim.io.atomic.atomic_path`). PCD (ascii/binary) and PLY
(ascii/binary little- and big-endian; written little-endian) are read and written by small built-in
parsers that validate every header count against the file size before allocating; they write each
column with its own dtype (``dtypes=``, by default the array's). KITTI and nuScenes ``.bin`` (and
ONCE) are float32 rows by definition of the format. LAS/LAZ use ``laspy`` (``pip install
fogsim[las]``); the dataset formats need ``pyarrow``/``pandas`` (``pip install fogsim[datasets]``).
The formats, their layouts and conventions: docs/lidar_formats.md.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError
from fogsim.io.atomic import atomic_path
from fogsim.io.npy import check_real_dtype, quiet_nans, read_npy_header

#: Default columns of the raw binary formats.
KITTI_COLUMNS = ("x", "y", "z", "intensity")
NUSCENES_COLUMNS = ("x", "y", "z", "intensity", "ring")
#: Formats :func:`read_points` reads.
FORMATS = ("kitti", "nuscenes", "pcd", "ply", "las", "npy", "waymo", "argoverse2", "once", "pandaset")
#: Formats :func:`write_points` writes (Waymo range images and PandaSet pickles are read-only).
WRITE_FORMATS = ("kitti", "nuscenes", "pcd", "ply", "las", "npy", "argoverse2", "once")
_DATASET_FORMATS = ("waymo", "argoverse2", "once", "pandaset")
#: The intensity convention of each output format that has one (PCD, PLY and ``.npy`` have
#: none: their values are written as they are). :func:`write_points` converts column 3 to it.
FORMAT_INTENSITY_SCALES = {"kitti": "unit", "nuscenes": "uint8", "once": "uint8",
                           "argoverse2": "uint8", "las": "uint16"}
_FORMAT_NAMES = {"kitti": "KITTI .bin", "nuscenes": "nuScenes .pcd.bin", "once": "ONCE .bin",
                 "argoverse2": "Argoverse 2 .feather", "las": "LAS/LAZ", "pcd": "PCD",
                 "ply": "PLY", "npy": ".npy"}
#: Input column names carried into a ring / laser-number column (nuScenes ring, Argoverse 2
#: laser_number).
_RING_NAMES = ("ring", "laser_number", "laser_id", "laser", "ring_index", "channel", "beam")


@dataclass(frozen=True)
class PointCloud:
    """Points with named columns.

    Attributes
    ----------
    points : ndarray (N, F)
        x, y, z, intensity first, then the other columns.
    columns : tuple of str
        Names of the F columns.
    intensity_scale : str
        Convention of column 3 ('unit', 'uint8', 'uint16', 'waymo_tanh' or 'auto' when the format
        does not say).
    dtypes : tuple of numpy.dtype, optional
        The dtype of each column in the file (``points`` holds them all in one dtype wide enough
        for every column, e.g. float64 for a PCD with float32 and uint16 fields). Pass it to
        :func:`write_points` (``dtypes=``) to write every column back with its own dtype. None:
        every column has ``points.dtype``.
    sensor_origin_m : tuple of 3 floats, optional
        Position of the sensor in the frame of ``points`` when the format says where it is and
        it is not the origin (Waymo vehicle frame with one laser, Argoverse 2 ego frame with its
        calibration, a PCD whose ``VIEWPOINT`` is not at the origin: its translation; the
        orientation is not needed, ranges do not depend on it): give it to
        :func:`fogsim.lidar.fog_points` (``sensor_origin_m=``). None: the points are in the
        sensor frame, or the sensor position is unknown.
    las_point_format : int, optional
        LAS/LAZ: the file's point data format (0-10; 6-10 are LAS 1.4's). Pass it to
        :func:`write_points` (``las_point_format=``) to write a LAS 1.4 file back as LAS 1.4
        (keyword-only). None: not a LAS file.
    sensor_orientation_wxyz : tuple of 4 floats, optional
        PCD: the rotation ``qw qx qy qz`` of the ``VIEWPOINT`` line (the sensor's orientation in
        the cloud's frame) as written in the file, when it is not the identity ``1 0 0 0``. Pass
        it to :func:`write_points` (``sensor_orientation_wxyz=``) to write it back (keyword-only).
        None: identity, no VIEWPOINT, or not a PCD file.
    las_header : LasHeaderState, optional
        LAS/LAZ: the parts of the file's header that describe the data rather than its layout
        (the VLRs and EVLRs, e.g. the coordinate reference system; the global encoding, e.g. the
        GPS time type; file source id, project id, system identifier). Pass it to
        :func:`write_points` (``las_header=``) to write them back (keyword-only). None: not a LAS
        file.
    """

    points: np.ndarray
    columns: tuple[str, ...]
    intensity_scale: str = "auto"
    dtypes: tuple[np.dtype, ...] | None = None
    sensor_origin_m: tuple[float, float, float] | None = None
    las_point_format: int | None = field(default=None, kw_only=True)
    sensor_orientation_wxyz: tuple[float, float, float, float] | None = field(default=None,
                                                                              kw_only=True)
    las_header: LasHeaderState | None = field(default=None, kw_only=True, compare=False)


@dataclass(frozen=True)
class LasHeaderState:
    """What a LAS/LAZ header says about its data, carried from a file read to the file written
    (:attr:`PointCloud.las_header`, :func:`write_points` ``las_header=``), so that a fogged
    survey keeps its georeferencing and its time base.

    Attributes
    ----------
    vlrs, evlrs : tuple of laspy VLRs
        The file's (extended) variable-length records, less those the writer makes itself or
        that would describe data it does not write: the extra-bytes and LASzip records (laspy
        writes its own), waveform packet descriptors and data (no waveform packets are written)
        and COPC records (the points are not written in COPC's octree order).
    global_encoding : int
        The header's global encoding bits that describe the points: bit 0 (GPS time is adjusted
        standard GPS time, not GPS week time), bit 3 (synthetic return numbers) and bit 4 (the
        coordinate reference system is WKT, LAS 1.4); the waveform bits 1 and 2 are cleared.
    file_source_id : int
        The file source id (e.g. the flight line).
    uuid : uuid.UUID, optional
        The project id (GUID).
    system_identifier : str
        The system identifier (the sensor or the process that made the points).
    """

    vlrs: tuple = ()
    evlrs: tuple = ()
    global_encoding: int = 0
    file_source_id: int = 0
    uuid: object = None
    system_identifier: str = ""


def check_input_file(path: str | os.PathLike[str]) -> None:
    """Refuse an input that is not a regular file, saying what it is (missing, a folder, a
    FIFO or device, an empty name)."""
    if str(path) == "":
        raise FogsimInputError("'': empty point-cloud file name; expected the path of a file")
    p = Path(path)
    if p.is_file():
        return
    if not p.exists():
        raise FogsimInputError(f"{p}: no such point-cloud file")
    what = "a directory" if p.is_dir() else "a FIFO" if p.is_fifo() else (
        "a device" if p.is_char_device() or p.is_block_device() else
        "a socket" if p.is_socket() else "not a file")
    raise FogsimInputError(f"{p}: not a regular file ({what}); expected a point-cloud file")


def detect_format(path: str | os.PathLike[str]) -> str:
    """Format from the file name: ``.pcd.bin`` nuScenes, ``.bin`` KITTI, ``.pcd``, ``.ply``,
    ``.las``/``.laz``, ``.npy``, ``.parquet`` Waymo v2, ``.feather`` Argoverse 2, ``.pkl.gz``
    PandaSet. ONCE ``.bin`` files look like KITTI's: pass ``format='once'``."""
    name = Path(path).name.lower()
    if name.endswith(".pcd.bin"):
        return "nuscenes"
    if name.endswith(".pkl.gz"):
        return "pandaset"
    suffix = Path(name).suffix
    table = {".bin": "kitti", ".pcd": "pcd", ".ply": "ply", ".las": "las", ".laz": "las",
             ".npy": "npy", ".parquet": "waymo", ".feather": "argoverse2"}
    if suffix not in table:
        raise FogsimInputError(f"{path}: unknown point-cloud format {suffix!r}; expected .bin, "
                               ".pcd.bin, .pcd, .ply, .las, .laz, .npy, .parquet (Waymo v2), "
                               ".feather (Argoverse 2) or .pkl.gz (PandaSet) (or pass format=)")
    return table[suffix]


def _order(path: Path, names: list[str], data: np.ndarray
           ) -> tuple[np.ndarray, tuple[str, ...], list[int]]:
    """Put x, y, z, intensity first (intensity aliases: reflectance, reflectivity, i, scalar_*);
    also returns the column order (index into ``names`` of each output column)."""
    lower = [n.lower() for n in names]
    idx = []
    for want in ("x", "y", "z"):
        if want not in lower:
            raise FogsimInputError(f"{path}: point cloud has no '{want}' field (fields: "
                                   f"{', '.join(names) or 'none'}); expected x, y, z, intensity")
        idx.append(lower.index(want))
    for cand in ("intensity", "reflectance", "reflectivity", "i", "scalar_intensity", "signal"):
        if cand in lower:
            idx.append(lower.index(cand))
            break
    else:
        raise FogsimInputError(f"{path}: point cloud has no intensity field (fields: "
                               f"{', '.join(names)}); expected intensity, reflectance, "
                               "reflectivity, i, scalar_intensity or signal")
    if len(set(lower)) != len(lower):
        dup = sorted({n for n in lower if lower.count(n) > 1})
        raise FogsimInputError(f"{path}: field names {', '.join(dup)} appear twice (ignoring case); "
                               "expected unique field names")
    rest = [k for k in range(len(names)) if k not in idx]
    order = idx + rest
    return np.ascontiguousarray(data[:, order]), tuple(names[k] for k in order), order


# -- raw binary -----------------------------------------------------------------------------

def _read_raw(path: Path, ncol: int, columns: tuple[str, ...]) -> np.ndarray:
    size = path.stat().st_size
    record = 4 * ncol
    if size % record:  # checked on the byte count: trailing bytes are a truncated record
        raise FogsimInputError(f"{path}: {size} bytes are not a multiple of {ncol} columns of "
                               f"float32 ({record} bytes per point: {', '.join(columns)}); the file "
                               "is truncated or has another layout (read_points columns=, "
                               "CLI --columns N)")
    # a 0-byte file is a cloud of 0 points (what the writers make of an empty cloud), as an
    # empty PCD, PLY or .npy
    raw = np.fromfile(path, dtype="<f4")
    return raw.reshape(-1, ncol).astype(np.float32, copy=False)


# -- .npy ------------------------------------------------------------------------------------

def _native_float(arr: np.ndarray) -> np.ndarray:
    """Native-endian, C-contiguous float32 (float16/float32) or float64 (wider floats, integers)."""
    target = np.float32 if arr.dtype.kind == "f" and arr.dtype.itemsize <= 4 else np.float64
    return np.ascontiguousarray(arr, dtype=target)


def _read_npy(path: Path) -> tuple[np.ndarray, np.dtype]:
    """A plain (N, F >= 4) numeric ``.npy`` (as :func:`_native_float`) and its stored dtype
    (native byte order); header checked against the file size before loading."""
    with open(path, "rb") as fh:
        shape, dtype, data_offset = read_npy_header(fh, str(path))
    check_real_dtype(str(path), "point-cloud", dtype)
    if len(shape) != 2 or shape[1] < 4 or shape[0] < 0:
        raise FogsimInputError(f"{path}: expected an (N, F>=4) array, got shape {tuple(shape)}")
    need = math.prod(shape) * dtype.itemsize
    have = path.stat().st_size - data_offset
    if have < need:
        raise FogsimInputError(f"{path}: .npy data truncated: shape {tuple(shape)} of {dtype} needs "
                               f"{need} bytes, the file has {max(have, 0)}")
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, EOFError) as exc:
        raise FogsimInputError(f"{path}: not a readable .npy array ({' '.join(str(exc).split())})"
                               ) from None
    stored = arr.dtype.newbyteorder("=") if arr.dtype.itemsize <= 8 else np.dtype(np.float64)
    return _native_float(arr), stored


# -- typed columns (writers) -----------------------------------------------------------------

def _column_dtypes(path: Path, arr: np.ndarray, dtypes, ncol: int) -> list[np.dtype]:
    """The dtype of each output column: ``dtypes`` (checked) or the array's dtype for all."""
    if dtypes is None:
        return [arr.dtype.newbyteorder("=")] * ncol
    dts = list(dtypes)
    if len(dts) != ncol:
        raise FogsimInputError(f"{path}: dtypes has {len(dts)} entries for the {ncol} columns; "
                               "expected one dtype per column")
    out = []
    for k, d in enumerate(dts):
        try:
            dt = np.dtype(d)
        except TypeError:
            raise FogsimInputError(f"{path}: dtypes[{k}] {d!r} is not a numpy dtype") from None
        if dt.kind not in "biuf" or dt.itemsize > 8:
            raise FogsimInputError(f"{path}: dtypes[{k}] {dt}: expected a bool, integer or float "
                                   "dtype of at most 8 bytes")
        out.append(dt.newbyteorder("="))
    return out


def _for_format(dt: np.dtype) -> np.dtype:
    """The nearest dtype a PCD/PLY field can hold: bool -> uint8, float16 -> float32 (neither
    format has a half type); 64-bit integers stay (PLY: checked by :func:`_ply_narrow`)."""
    if dt.kind == "b":
        return np.dtype(np.uint8)
    if dt.kind == "f" and dt.itemsize < 4:
        return np.dtype(np.float32)
    if dt.kind == "f" and dt.itemsize > 8:  # long double arrays (dtypes= refuses them)
        return np.dtype(np.float64)
    return dt


def _cast_column(path: Path, name: str, values: np.ndarray, dt: np.dtype) -> np.ndarray:
    """One column converted to ``dt``: integers rounded to the nearest and range-checked, floats
    checked for overflow; a value the dtype cannot hold raises (nothing wraps or saturates)."""
    if dt.kind in "iu":
        if values.dtype.kind in "iub":
            if values.size:
                lo, hi = int(values.min()), int(values.max())
                info = np.iinfo(dt)
                if lo < info.min or hi > info.max:
                    raise FogsimInputError(f"{path}: column {name!r} has values in [{lo}, {hi}], "
                                           f"outside {dt} [{info.min}, {info.max}]")
            return values.astype(dt)
        vals = np.asarray(values, dtype=np.float64)
        if vals.size and not np.all(np.isfinite(vals)):
            raise FogsimInputError(f"{path}: column {name!r} has non-finite values; expected "
                                   f"finite values for its integer dtype {dt}")
        vals = np.rint(vals)
        info = np.iinfo(dt)
        # float64 holds 2^63 - 1 and 2^64 - 1 only as 2^63 and 2^64: those are the type's ends
        # (the float a 64-bit column's largest value was read as), not beyond them
        top = float(info.max)
        if vals.size:
            lo, hi = float(vals.min()), float(vals.max())
            if lo < info.min or hi > top:
                raise FogsimInputError(f"{path}: column {name!r} has values in [{lo:g}, {hi:g}], "
                                       f"outside {dt} [{info.min}, {info.max}]")
        at_top = vals >= top
        out = np.where(at_top, 0.0, vals).astype(dt)
        out[at_top] = info.max
        return out
    with np.errstate(over="ignore"):  # an overflow is refused below, with the column's name
        out = values.astype(dt)
    if dt.kind == "f" and out.size:
        over = np.isinf(out) & ~np.isinf(np.asarray(values, dtype=np.float64))
        if np.any(over):
            raise FogsimInputError(f"{path}: column {name!r} has {int(over.sum())} values too "
                                   f"large for {dt}")
    return out


def _records(path: Path, arr: np.ndarray, columns: tuple[str, ...], dts: list[np.dtype],
             stored: list[np.dtype]) -> np.ndarray:
    """A little-endian structured array (fields f0..fF-1): each column converted to its dtype
    ``dts[k]`` (float16 values stay float16 values), held in the file's type ``stored[k]``."""
    rec = np.empty(arr.shape[0], dtype=[(f"f{k}", dt.newbyteorder("<"))
                                        for k, dt in enumerate(stored)])
    for k, (name, dt) in enumerate(zip(columns, dts)):
        rec[f"f{k}"] = _cast_column(path, name, arr[:, k], dt)
    return rec


def _text_formats(dts: list[np.dtype]) -> list[str]:
    """printf formats that write every value exactly: integers whole, floats with enough digits."""
    return ["%d" if dt.kind in "iu" else ("%.9g" if dt.itemsize <= 4 else "%.17g") for dt in dts]


# -- PCD -------------------------------------------------------------------------------------

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
_PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
             "POINTS", "DATA")
_PCD_MAX_HEADER_LINES = 10000
#: Most columns (sum of COUNT) a PCD/PLY header may declare (PCL's largest descriptor has 308).
MAX_COLUMNS = 4096


def _header_int(path: Path, what: str, text: str, lo: int = 0) -> int:
    """A header count: decimal digits only, at least ``lo`` (negative or absurd text refused)."""
    if not re.fullmatch(r"[+-]?[0-9]{1,30}", text) or int(text) < lo:
        raise FogsimInputError(f"{path}: {what} {text[:40]!r}: expected an integer >= {lo}")
    return int(text)


def _ascii_text(path: Path, body: bytes, what: str) -> str:
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError as exc:
        raise FogsimInputError(f"{path}: {what} is not ASCII text (byte {exc.start} of the data "
                               "section); expected numbers separated by spaces") from None
    return text


def _to_float(path: Path, tokens: list[str], what: str) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError:
        pass
    for k, t in enumerate(tokens):
        try:
            float(t)
        except ValueError:
            raise FogsimInputError(f"{path}: {what} value {k} {t[:40]!r} is not a number") from None
    raise FogsimInputError(f"{path}: {what} has values that are not numbers")  # pragma: no cover


_F32_MAX = float(np.finfo(np.float32).max)


def _float_fields(vals: np.ndarray, types: list[str], path: Path | None = None,
                  names: list[str] | None = None, what: str = "ascii data") -> np.ndarray:
    """ASCII values (float64) rounded to their declared float32 fields, so that an ascii file
    reads as the same numbers as its binary twin. A finite value beyond float32's range in a
    float32 field is refused (it would become inf), and so is a value an integer field cannot
    hold: not a whole number (-7.5, nan) or outside the field's type (300 in a U 1 field)."""
    out = np.ascontiguousarray(vals)
    for k, t in enumerate(types):
        code = np.dtype(t.lstrip("<>=|"))
        if code.kind in "iu" and out.shape[0]:
            col = out[:, k]
            info = np.iinfo(code)
            with np.errstate(invalid="ignore"):
                bad = ~np.isfinite(col) | (col != np.rint(col)) | (col < info.min) | (col > info.max)
            if np.any(bad):
                name = names[k] if names else f"column {k}"
                v = float(col[np.flatnonzero(bad)[0]])
                raise FogsimInputError(f"{path}: {what} field {name!r} ({code}) has {int(bad.sum())} "
                                       f"values that are not whole numbers in [{info.min}, "
                                       f"{info.max}] (e.g. {v:g}); expected values its integer "
                                       "type can hold")
        if t.endswith("f4"):
            col = out[:, k]
            big = np.isfinite(col) & (np.abs(col) > _F32_MAX)
            if np.any(big):
                name = names[k] if names else f"column {k}"
                v = float(col[np.flatnonzero(big)[0]])
                raise FogsimInputError(f"{path}: {what} field {name!r} (float32) has "
                                       f"{int(big.sum())} values beyond the float32 range "
                                       f"(e.g. {v:g} > {_F32_MAX:.4g}); expected values a "
                                       "float32 field can hold")
            out[:, k] = col.astype(np.float32)
    return out


def _pcd_viewpoint(path: Path, vals: list[str] | None
                   ) -> tuple[tuple[float, float, float] | None,
                              tuple[float, float, float, float] | None]:
    """The sensor pose of a PCD's ``VIEWPOINT tx ty tz qw qx qy qz`` (the acquisition pose in
    the cloud's frame, PCL's ``sensor_origin_``/``sensor_orientation_``): its translation (None
    at the origin) and its rotation ``(qw, qx, qy, qz)`` as written (None when it is the
    identity ``1 0 0 0``); both None when the line is absent. The rotation is checked (a finite,
    non-zero quaternion) and kept for the writer; the fog does not need it (it depends on each
    point's range from the sensor, which no rotation changes)."""
    if vals is None:
        return None, None
    nums = None
    if len(vals) == 7:
        try:
            nums = [float(v) for v in vals]
        except ValueError:
            nums = None
    if nums is None or not all(math.isfinite(v) for v in nums):
        raise FogsimInputError(f"{path}: PCD VIEWPOINT {' '.join(vals)[:80]!r}: expected 7 finite "
                               "numbers tx ty tz qw qx qy qz")
    if math.hypot(*nums[3:]) < 1e-9:
        raise FogsimInputError(f"{path}: PCD VIEWPOINT quaternion {' '.join(vals[3:])!r} is zero; "
                               "expected a rotation qw qx qy qz (1 0 0 0: none)")
    origin, rotation = tuple(nums[:3]), tuple(nums[3:])
    return (None if origin == (0.0, 0.0, 0.0) else origin,
            None if rotation == (1.0, 0.0, 0.0, 0.0) else rotation)


def _check_orientation(path: Path, q) -> tuple[float, float, float, float] | None:
    """``sensor_orientation_wxyz`` of :func:`write_points`: None, or four finite numbers (qw, qx,
    qy, qz) not all zero; the identity ``(1, 0, 0, 0)`` is None."""
    if q is None:
        return None
    try:
        vals = tuple(float(v) for v in q)
    except (TypeError, ValueError):
        vals = ()
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals) or math.hypot(*vals) < 1e-9:
        raise FogsimInputError(f"sensor_orientation_wxyz={q!r}: expected four finite numbers qw, "
                               f"qx, qy, qz, not all zero (a rotation quaternion) ({path})")
    return None if vals == (1.0, 0.0, 0.0, 0.0) else vals


def _no_surplus(path: Path, rest: bytes, sizes: str, layout: str) -> None:
    """Refuse data after the last declared record (a line end is tolerated): a record layout
    wider than the header says, or a wrong count, otherwise reads as shifted garbage or drops
    points without a word."""
    if rest.strip(b" \t\r\n"):
        raise FogsimInputError(f"{path}: {sizes}: {len(rest)} bytes more than the header declares; "
                               f"expected exactly that size (is the header's {layout} wrong?)")


#: PCL's packed colour fields: ``rgb`` (``pcl::PointXYZRGB``, 0xAARRGGBB in a float) and ``rgba``.
#: Declared ``TYPE F SIZE 4``, their four bytes are a uint32 colour, not a float: a colour with
#: alpha 255 and red >= 128 is a NaN bit pattern. Read as the uint32 value of the bits (as PCL
#: does), written back as ``F 4`` with the same bits (binary) or as ``U 4`` integers (ascii, as
#: PCL's ascii writer does).
PCL_PACKED_COLOUR = ("rgb", "rgba")


def _is_packed_colour(name: str, dt: np.dtype) -> bool:
    """A column that holds PCL's packed colour: named ``rgb``/``rgba``, declared float32."""
    return name in PCL_PACKED_COLOUR and np.dtype(dt) == np.float32


def _read_pcd(path: Path) -> tuple[np.ndarray, list[str], list[np.dtype], tuple | None,
                                   tuple | None]:
    """Data (float64), field names, the dtype of each field (padding ``_`` fields dropped), and
    the sensor position and rotation of the VIEWPOINT line (:func:`_pcd_viewpoint`). A packed
    colour field (:data:`PCL_PACKED_COLOUR`, ``F 4``) holds the uint32 value of its bits."""
    blob = path.read_bytes()
    header: dict[str, list[str]] = {}
    pos, lineno = 0, 0
    while True:
        if pos >= len(blob) or lineno >= _PCD_MAX_HEADER_LINES:
            raise FogsimInputError(f"{path}: PCD header has no DATA line (is it a PCD file?)")
        end = blob.find(b"\n", pos)
        end = len(blob) if end < 0 else end
        raw, pos, lineno = blob[pos:end], end + 1, lineno + 1
        if raw.lstrip().startswith(b"#"):  # comments may hold any text
            continue
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise FogsimInputError(f"{path}: PCD header line {lineno} is not ASCII text; expected "
                                   "a PCD header (VERSION, FIELDS, SIZE, TYPE, ..., DATA)") from None
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        key = key.upper()
        if key in _PCD_KEYS:
            if key in header:
                raise FogsimInputError(f"{path}: PCD header repeats {key} (line {lineno}); "
                                       "expected each header line once")
            header[key] = vals
        if key == "DATA":
            break
    pos = min(pos, len(blob))

    def one(key: str) -> str:
        vals = header.get(key)
        if vals is None:
            raise FogsimInputError(f"{path}: PCD header has no {key} line")
        if len(vals) != 1:
            raise FogsimInputError(f"{path}: PCD {key} {' '.join(vals)!r}: expected one value")
        return vals[0]

    fields = header.get("FIELDS")
    if not fields:
        raise FogsimInputError(f"{path}: PCD header has no FIELDS line (or it is empty)")
    if "SIZE" not in header or "TYPE" not in header:
        raise FogsimInputError(f"{path}: PCD header needs SIZE and TYPE lines")
    sizes = [_header_int(path, "PCD SIZE", s, 1) for s in header["SIZE"]]
    types = [t.upper() for t in header["TYPE"]]
    counts = [_header_int(path, "PCD COUNT", c, 1) for c in header.get("COUNT", ["1"] * len(fields))]
    if not len(fields) == len(sizes) == len(types) == len(counts):
        raise FogsimInputError(f"{path}: PCD header has {len(fields)} FIELDS but {len(sizes)} SIZE, "
                               f"{len(types)} TYPE and {len(counts)} COUNT entries; expected one "
                               "of each per field")
    if sum(counts) > MAX_COLUMNS:
        raise FogsimInputError(f"{path}: PCD COUNT declares {sum(counts)} columns; expected at most "
                               f"{MAX_COLUMNS}")
    width = _header_int(path, "PCD WIDTH", one("WIDTH")) if "WIDTH" in header else None
    height = _header_int(path, "PCD HEIGHT", one("HEIGHT")) if "HEIGHT" in header else None
    if "POINTS" in header:
        npts = _header_int(path, "PCD POINTS", one("POINTS"))
    elif width is not None and height is not None:
        npts = width * height
    else:
        raise FogsimInputError(f"{path}: PCD header has no POINTS line (nor WIDTH and HEIGHT)")
    if width is not None and height is not None and width * height != npts:
        raise FogsimInputError(f"{path}: PCD WIDTH {width} x HEIGHT {height} != POINTS {npts}; "
                               "expected WIDTH x HEIGHT = POINTS")
    kind = one("DATA").lower()
    names: list[str] = []  # data columns (padding '_' fields dropped)
    dts: list[tuple[str, str]] = []
    for f, s, t, c in zip(fields, sizes, types, counts):
        if (t, s) not in _PCD_TYPES:
            raise FogsimInputError(f"{path}: PCD field {f!r} has unsupported TYPE {t} SIZE {s}; "
                                   "expected F 4/8, I 1/2/4/8 or U 1/2/4/8")
        for k in range(c):
            if f == "_":
                dts.append((f"_pad{len(dts)}", "<" + _PCD_TYPES[(t, s)]))
                continue
            nm = f if c == 1 else f"{f}_{k}"
            if nm in names:
                raise FogsimInputError(f"{path}: PCD FIELDS name {nm!r} twice; expected unique "
                                       "field names")
            names.append(nm)
            dts.append((nm, "<" + _PCD_TYPES[(t, s)]))
    avail = len(blob) - pos
    if kind == "ascii":
        nval = npts * len(dts)
        if nval and 2 * nval - 1 > avail:  # every value needs a digit and a separator
            raise FogsimInputError(f"{path}: PCD ascii data truncated: POINTS {npts} x {len(dts)} "
                                   f"values cannot fit in the {avail} bytes after the header")
        # one point per line, as PCL writes and reads them (blank lines are skipped): a row
        # with a value too many or too few is refused even when the total would match
        lines = [ln for ln in _ascii_text(path, blob[pos:], "PCD ascii data").splitlines()
                 if ln.strip()]
        if len(lines) != npts:
            raise FogsimInputError(f"{path}: PCD ascii data has {len(lines)} lines of values, "
                                   f"expected POINTS {npts} (one point per line)")
        tokens: list[str] = []
        for k, ln in enumerate(lines):
            row = ln.split()
            if len(row) != len(dts):
                raise FogsimInputError(f"{path}: PCD ascii point {k} has {len(row)} values, "
                                       f"expected {len(dts)} ({' '.join(nm for nm, _t in dts)})")
            tokens.extend(row)
        vals = _to_float(path, tokens, "PCD ascii data").reshape(npts, len(dts))
        cols = [k for k, (nm, _t) in enumerate(dts) if not nm.startswith("_pad")]
        data = _float_fields(vals[:, cols], [dts[k][1] for k in cols], path,
                             [dts[k][0] for k in cols], "PCD ascii data")
        for j, k in enumerate(cols):  # a packed colour's text is the float of its bits (PCL)
            if _is_packed_colour(dts[k][0], np.dtype(dts[k][1])):
                data[:, j] = data[:, j].astype(np.float32).view(np.uint32)
    elif kind == "binary":
        dt = np.dtype(dts)
        need = npts * dt.itemsize
        if avail < need:
            raise FogsimInputError(f"{path}: PCD binary data truncated: POINTS {npts} x "
                                   f"{dt.itemsize} bytes = {need} bytes expected, {avail} found")
        _no_surplus(path, blob[pos + need:], f"PCD binary: POINTS {npts} x {dt.itemsize} bytes "
                    f"= {need} bytes expected, {avail} found", "FIELDS/SIZE/COUNT or POINTS")
        # a packed colour's bytes are a uint32 (its bits as a float can be a NaN pattern)
        rec = np.frombuffer(blob, dtype=np.dtype(
            [(nm, "<u4" if _is_packed_colour(nm, np.dtype(t)) else t) for nm, t in dts]),
            count=npts, offset=pos)
        data = np.stack([rec[n].astype(np.float64) for n in names], axis=1) if npts else \
            np.zeros((0, len(names)))
    else:
        raise FogsimInputError(f"{path}: PCD DATA {kind!r} not supported; expected ascii or binary")
    return (data, names, [np.dtype(t[1:]) for nm, t in dts if not nm.startswith("_pad")],
            *_pcd_viewpoint(path, header.get("VIEWPOINT")))


_PCD_CODES = {np.dtype(v).str[1:]: k for k, v in _PCD_TYPES.items()}


def _write_pcd(tmp: Path, points: np.ndarray, columns: tuple[str, ...], binary: bool,
               dts: list[np.dtype], path: Path, origin: tuple | None = None,
               rotation: tuple | None = None, packed: list[bool] | None = None) -> None:
    """PCD v0.7 with one field per column in its own dtype (TYPE/SIZE from ``dts``); ``origin``
    and ``rotation`` (qw qx qy qz; None: identity) are written as the VIEWPOINT. A packed colour
    column (:data:`PCL_PACKED_COLOUR`, declared float32, values the uint32 colours) is written
    as ``F 4`` holding the colour's bits (binary) or as ``U 4`` integers (ascii, as PCL);
    ``packed`` says which columns are (default none)."""
    vp = " ".join(repr(float(v)) for v in (origin or (0, 0, 0)))
    rot = " ".join(repr(float(v)) for v in rotation) if rotation else "1 0 0 0"
    n, f = points.shape
    packed = packed or [False] * f
    # a packed colour is converted and held as uint32: its bytes are the F 4 field's bits
    dts = [np.dtype(np.uint32) if pk else dt for pk, dt in zip(packed, dts)]
    stored = [_for_format(dt) for dt in dts]
    codes = [("F", 4) if pk and binary else _PCD_CODES[dt.str[1:]]
             for pk, dt in zip(packed, stored)]
    header = ("# .PCD v0.7 - written by fogsim\nVERSION 0.7\n"
              f"FIELDS {' '.join(columns)}\nSIZE {' '.join(str(c[1]) for c in codes)}\n"
              f"TYPE {' '.join(c[0] for c in codes)}\nCOUNT {' '.join(['1'] * f)}\nWIDTH {n}\n"
              f"HEIGHT 1\nVIEWPOINT {vp if origin else '0 0 0'} {rot}\nPOINTS {n}\n"
              f"DATA {'binary' if binary else 'ascii'}\n")
    rec = _records(path, points, columns, dts, stored)
    with open(tmp, "wb") as fh:
        fh.write(header.encode("ascii"))
        if binary:
            fh.write(rec.tobytes())
        elif n:
            np.savetxt(fh, rec, fmt=_text_formats(stored))


# -- PLY -------------------------------------------------------------------------------------

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}
_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")


def _read_ply(path: Path) -> tuple[np.ndarray, list[str], list[np.dtype]]:
    """Vertex data (float64), property names and the dtype of each property."""
    blob = path.read_bytes()
    if not (blob.startswith(b"ply\n") or blob.startswith(b"ply\r\n")):
        raise FogsimInputError(f"{path}: not a PLY file (no 'ply' magic line)")
    idx = blob.find(b"\nend_header")
    if idx < 0:
        raise FogsimInputError(f"{path}: PLY header has no end_header line (truncated or not PLY)")
    nl = blob.find(b"\n", idx + 1)
    body = len(blob) if nl < 0 else nl + 1
    try:
        head = blob[:idx].decode("ascii").splitlines()
        tail = blob[idx + 1:body].decode("ascii").split()
    except UnicodeDecodeError:
        raise FogsimInputError(f"{path}: PLY header is not ASCII text; expected 'format', "
                               "'element' and 'property' lines") from None
    if tail != ["end_header"]:
        raise FogsimInputError(f"{path}: PLY end_header line {' '.join(tail)!r}: expected "
                               "'end_header' alone")
    fmt, n, props = None, None, []
    element = None
    last_is_vertex = False  # data after the vertices belongs to a later element, if any
    for lineno, line in enumerate(head[1:], start=2):
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        where = f"{path}: PLY header line {lineno} {line.strip()[:60]!r}"
        if parts[0] == "format":
            if fmt is not None:
                raise FogsimInputError(f"{where}: second format line")
            if len(parts) != 3 or parts[1] not in _PLY_FORMATS:
                raise FogsimInputError(f"{where}: expected 'format ascii|binary_little_endian|"
                                       "binary_big_endian 1.0'")
            fmt = parts[1]
        elif parts[0] == "element":
            if len(parts) != 3:
                raise FogsimInputError(f"{where}: expected 'element NAME COUNT'")
            element = parts[1]
            last_is_vertex = element == "vertex"
            count = _header_int(path, f"PLY element {element} count", parts[2])
            if element == "vertex":
                if n is not None:
                    raise FogsimInputError(f"{where}: second vertex element")
                n = count
            elif n is None:
                raise FogsimInputError(f"{where}: PLY elements before 'vertex' are not supported")
        elif parts[0] == "property":
            if element is None:
                raise FogsimInputError(f"{where}: property before any element")
            if element != "vertex":
                continue
            if len(parts) >= 2 and parts[1] == "list":
                raise FogsimInputError(f"{where}: list properties in PLY vertices not supported")
            if len(parts) != 3:
                raise FogsimInputError(f"{where}: expected 'property TYPE NAME'")
            if parts[1] not in _PLY_TYPES:
                raise FogsimInputError(f"{where}: unknown PLY type {parts[1]!r}; expected one "
                                       f"of {', '.join(_PLY_TYPES)}")
            if any(parts[2] == p[0] for p in props):
                raise FogsimInputError(f"{where}: vertex property {parts[2]!r} twice; expected "
                                       "unique names")
            props.append((parts[2], _PLY_TYPES[parts[1]]))
        else:
            raise FogsimInputError(f"{where}: unknown PLY keyword {parts[0]!r}; expected "
                                   "format, element, property, comment or obj_info")
    if fmt is None:
        raise FogsimInputError(f"{path}: PLY header has no format line")
    if n is None:
        raise FogsimInputError(f"{path}: PLY header has no 'element vertex COUNT' line")
    if n and not props:
        raise FogsimInputError(f"{path}: PLY vertex element has no properties")
    if len(props) > MAX_COLUMNS:
        raise FogsimInputError(f"{path}: PLY vertex element has {len(props)} properties; "
                               f"expected at most {MAX_COLUMNS}")
    names = [p[0] for p in props]
    avail = len(blob) - body
    p = len(props)
    if fmt == "ascii":
        if n and 2 * n * p - 1 > avail:  # every value needs a digit and a separator
            raise FogsimInputError(f"{path}: PLY ascii data truncated: element vertex {n} x {p} "
                                   f"values cannot fit in the {avail} bytes after the header")
        lines = _ascii_text(path, blob[body:], "PLY ascii data").splitlines()
        if len(lines) < n:
            raise FogsimInputError(f"{path}: PLY ascii data truncated: {len(lines)} lines, "
                                   f"expected element vertex {n}")
        if last_is_vertex and any(ln.strip() for ln in lines[n:]):
            extra = sum(1 for ln in lines[n:] if ln.strip())
            raise FogsimInputError(f"{path}: PLY ascii data has {extra} lines after element vertex "
                                   f"{n}, and no other element is declared; expected exactly {n} "
                                   "vertex lines (a wrong vertex count?)")
        tokens: list[str] = []
        for k in range(n):
            row = lines[k].split()
            if len(row) != p:
                raise FogsimInputError(f"{path}: PLY ascii vertex {k} has {len(row)} values, "
                                       f"expected {p} ({' '.join(names)})")
            tokens.extend(row)
        data = _float_fields(_to_float(path, tokens, "PLY ascii data").reshape(n, p),
                             [t for _nm, t in props], path, names, "PLY ascii data")
    else:
        e = "<" if fmt == "binary_little_endian" else ">"
        dt = np.dtype([(nm, e + t) for nm, t in props])
        need = n * dt.itemsize
        if avail < need:
            raise FogsimInputError(f"{path}: PLY binary data truncated: element vertex {n} x "
                                   f"{dt.itemsize} bytes = {need} bytes expected, {avail} found")
        if last_is_vertex:
            _no_surplus(path, blob[body + need:], f"PLY binary: element vertex {n} x "
                        f"{dt.itemsize} bytes = {need} bytes expected, {avail} found",
                        "its vertex properties or count")
        rec = np.frombuffer(blob, dtype=dt, count=n, offset=body)
        data = np.stack([rec[nm].astype(np.float64) for nm in names], axis=1) if n else \
            np.zeros((0, p))
    return data, names, [np.dtype(t) for _nm, t in props]


_PLY_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
              "u4": "uint", "f4": "float", "f8": "double"}


def _ply_narrow(path: Path, name: str, values: np.ndarray, dt: np.dtype) -> np.dtype:
    """PLY has no 64-bit integers: an int64/uint64 column is written as int/uint (32-bit) when
    every value fits, else refused (write .pcd or .npy, which keep 64-bit integers)."""
    if dt.kind not in "iu" or dt.itemsize < 8:
        return dt
    narrow = np.dtype(np.int32 if dt.kind == "i" else np.uint32)
    if values.size:
        vals = np.asarray(values, dtype=np.float64)
        info = np.iinfo(narrow)
        finite = vals[np.isfinite(vals)]
        if finite.size and (finite.min() < info.min or finite.max() > info.max):
            raise FogsimInputError(f"{path}: column {name!r} ({dt}) has values beyond {narrow}, "
                                   "and PLY has no 64-bit integer type; write .pcd or .npy")
    return narrow


def _write_ply(tmp: Path, points: np.ndarray, columns: tuple[str, ...], binary: bool,
               dts: list[np.dtype], path: Path) -> None:
    """PLY 1.0 (ascii or binary little-endian) with one vertex property per column in its dtype."""
    n = points.shape[0]
    stored = [_ply_narrow(path, c, points[:, k], _for_format(dt))
              for k, (c, dt) in enumerate(zip(columns, dts))]
    header = "ply\nformat {} 1.0\ncomment written by fogsim\nelement vertex {}\n".format(
        "binary_little_endian" if binary else "ascii", n)
    header += "".join(f"property {_PLY_NAMES[dt.str[1:]]} {c}\n"
                      for c, dt in zip(columns, stored))
    header += "end_header\n"
    rec = _records(path, points, columns, dts, stored)
    with open(tmp, "wb") as fh:
        fh.write(header.encode("ascii"))
        if binary:
            fh.write(rec.tobytes())
        elif n:
            np.savetxt(fh, rec, fmt=_text_formats(stored))


# -- LAS/LAZ ---------------------------------------------------------------------------------

def _laspy():
    try:
        import laspy  # noqa: PLC0415
    except ImportError:
        raise FogsimDependencyError("LAS/LAZ support needs laspy (and lazrs for .laz): "
                                    "pip install fogsim[las]") from None
    return laspy


#: LAS coordinates are stored as 32-bit integers of this step (millimetres) from an offset.
LAS_SCALE_M = 0.001
#: Largest coordinate span (max - min of one axis) a LAS file of :data:`LAS_SCALE_M` holds, m.
LAS_MAX_SPAN_M = (2 ** 31 - 1) * LAS_SCALE_M


def _las_columns(path: Path, arr: np.ndarray, cols: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y, z (float64), the header offsets and the uint16 intensity of a LAS file, or a
    one-line refusal: non-finite coordinates, an axis spanning more than :data:`LAS_MAX_SPAN_M`
    (the millimetre integers would overflow), intensities a uint16 cannot hold (as every writer:
    nothing is clipped)."""
    xyz = np.asarray(arr[:, :3], dtype=np.float64)
    if xyz.size:
        finite = np.isfinite(xyz)
        if not finite.all():
            k = int(np.flatnonzero(~finite.all(axis=0))[0])
            raise FogsimInputError(f"{path}: column {cols[k]!r} has {int((~finite[:, k]).sum())} "
                                   "NaN/inf values; LAS stores finite coordinates (drop those points)")
        lo, hi = xyz.min(axis=0), xyz.max(axis=0)
        offsets = np.floor(lo)
        span = np.rint((hi - offsets) / LAS_SCALE_M)
        for k in range(3):
            if span[k] > 2 ** 31 - 1:
                raise FogsimInputError(f"{path}: column {cols[k]!r} spans {hi[k] - lo[k]:.6g} m; a "
                                       f"LAS file holds at most {LAS_MAX_SPAN_M / 1000:.4g} km per axis "
                                       "(32-bit millimetres); split the cloud or write .pcd/.ply")
    else:
        offsets = np.zeros(3)
    intensity = _cast_column(path, cols[3], np.asarray(arr[:, 3]), np.dtype(np.uint16))
    return xyz, offsets, intensity


#: LAS point format 3's dimensions besides x, y, z and intensity, with their value ranges (bit
#: fields: 3, 1 or 5 bits), in the format's order.
LAS_DIMENSIONS = {"return_number": (0, 7), "number_of_returns": (0, 7), "scan_direction_flag": (0, 1),
                  "edge_of_flight_line": (0, 1), "classification": (0, 31), "synthetic": (0, 1),
                  "key_point": (0, 1), "withheld": (0, 1), "scan_angle_rank": (-128, 127),
                  "user_data": (0, 255), "point_source_id": (0, 65535), "gps_time": None,
                  "red": (0, 65535), "green": (0, 65535), "blue": (0, 65535)}
#: LAS 1.4 point format 6's dimensions (bit fields of 4, 1 and 2 bits, a full classification
#: byte, scan_angle in 0.006 degree steps, ASPRS LAS 1.4 R15 table 23); format 7 adds red, green,
#: blue and format 8 nir (:data:`LAS14_COLOUR`, :data:`LAS14_NIR`).
LAS14_DIMENSIONS = {"return_number": (0, 15), "number_of_returns": (0, 15), "synthetic": (0, 1),
                    "key_point": (0, 1), "withheld": (0, 1), "overlap": (0, 1),
                    "scanner_channel": (0, 3), "scan_direction_flag": (0, 1),
                    "edge_of_flight_line": (0, 1), "classification": (0, 255),
                    "user_data": (0, 255), "scan_angle": (-30000, 30000),
                    "point_source_id": (0, 65535), "gps_time": None}
LAS14_COLOUR = {"red": (0, 65535), "green": (0, 65535), "blue": (0, 65535)}
LAS14_NIR = {"nir": (0, 65535)}
#: Dimensions that only LAS 1.4's point formats 6-10 have.
_LAS14_ONLY = ("overlap", "scanner_channel", "scan_angle", "nir")


def _las_point_format(path: Path, cols: tuple, hint) -> int:
    """The point format a LAS output is written in: 3 (LAS 1.2, as before for every other
    input), or 6 / 7 (with red, green, blue) / 8 (with nir), LAS 1.4, when the points came from
    LAS 1.4 (``hint`` >= 6, :attr:`PointCloud.las_point_format`) or a column names a dimension
    only format 6 has (overlap, scanner_channel, scan_angle, nir). Values beyond format 3's
    fields (a class above 31, a return number above 7) are refused, not a reason to change the
    format unasked (as PDAL's LAS writer keeps its 1.2 default). Formats 9 and 10 are written
    as 6-8: fogsim writes no waveform packets, so their wave-packet fields (read as columns)
    become extra bytes."""
    if hint is not None and (isinstance(hint, bool) or not isinstance(hint, (int, np.integer))
                             or not 0 <= int(hint) <= 10):
        raise FogsimInputError(f"las_point_format={hint!r}: expected None or a LAS point data "
                               f"format 0..10 ({path})")
    lower = [c.lower() for c in cols]
    wide = hint is not None and int(hint) >= 6
    wide = wide or any(k in lower[4:] for k in _LAS14_ONLY)
    if not wide:
        return 3
    if "nir" in lower[4:]:
        return 8
    return 7 if any(k in lower[4:] for k in LAS14_COLOUR) else 6


def _las_dimensions(path: Path, arr: np.ndarray, cols: tuple, dts,
                    point_format: int = 3) -> tuple[dict, list]:
    """The columns after the fourth as LAS data: a column named as a dimension of the point
    format (3: :data:`LAS_DIMENSIONS`, ``classification``, ``gps_time``, ``red``, ...; 6-8:
    :data:`LAS14_DIMENSIONS`, then colour and nir) into that dimension, range-checked (a bit
    field's width too); any other column as an extra-bytes dimension of its own dtype (float64
    without ``dtypes``). Returns ({dimension: values}, [(extra name, dtype)])."""
    table = LAS_DIMENSIONS
    if point_format >= 6:
        table = {**LAS14_DIMENSIONS, **(LAS14_COLOUR if point_format >= 7 else {}),
                 **(LAS14_NIR if point_format >= 8 else {})}
    values: dict[str, np.ndarray] = {}
    extra: list[tuple[str, np.dtype]] = []
    seen: set[str] = set()
    for k in range(4, arr.shape[1]):
        name = cols[k]
        key = name.lower()
        if key in seen or key in ("x", "y", "z", "intensity"):
            raise FogsimInputError(f"{path}: column {name!r} twice (LAS names are not case-"
                                   "sensitive); expected unique column names")
        seen.add(key)
        col = np.asarray(arr[:, k])
        if key in table:
            rng = table[key]
            if rng is None:  # gps_time: float64
                values[key] = _cast_column(path, name, col, np.dtype(np.float64))
                continue
            lo, hi = rng
            dt = (np.dtype(np.int8) if lo >= -128 else np.dtype(np.int16)) if lo < 0 else \
                np.dtype(np.uint8) if hi <= 255 else np.dtype(np.uint16)
            v = _cast_column(path, name, col, dt)
            if v.size and (int(v.min()) < lo or int(v.max()) > hi):
                wider = LAS14_DIMENSIONS.get(key) if point_format < 6 else None
                more = (f"; LAS 1.4 holds {wider[0]}..{wider[1]}: write_points(..., "
                        f"las_point_format=6)" if wider and wider[1] > hi else "")
                raise FogsimInputError(f"{path}: column {name!r} has values in [{int(v.min())}, "
                                       f"{int(v.max())}]; the LAS {key} field holds {lo}..{hi} "
                                       f"(point format {point_format}){more}")
            values[key] = v
            continue
        if not name.isascii() or not name or len(name.encode()) > 32:
            raise FogsimInputError(f"{path}: column {name!r}: a LAS extra-bytes dimension needs an "
                                   "ASCII name of at most 32 bytes; rename the column")
        dt = np.dtype(dts[k]) if dts is not None else np.dtype(np.float64)
        dt = {"b": np.dtype(np.uint8)}.get(dt.kind, dt)
        if dt == np.float16:
            dt = np.dtype(np.float32)
        if dt.kind not in "iuf":
            dt = np.dtype(np.float64)
        values[name] = _cast_column(path, name, col, dt)
        extra.append((name, dt))
    return values, extra


def _las_header(laspy, point_format: int, state: LasHeaderState | None):
    """A new ``laspy.LasHeader`` of ``point_format``: LAS 1.4 for formats 6-10, else 1.2; with
    ``state`` (:class:`LasHeaderState`) its VLRs, EVLRs, global encoding bits, file source id,
    project id and system identifier, and LAS 1.4 also when it has EVLRs or a WKT coordinate
    system (LAS 1.2 has no place for them)."""
    wide = point_format >= 6 or (state is not None and (
        bool(state.evlrs) or bool(state.global_encoding & _LAS_WKT_BIT)))
    header = laspy.LasHeader(point_format=point_format, version="1.4" if wide else "1.2")
    if state is None:
        return header
    from laspy.vlrs.vlrlist import VLRList  # noqa: PLC0415

    # LAS 1.2 defines bit 0 only (GPS time type); 1.4 also bits 3 (synthetic returns) and 4 (WKT)
    header.global_encoding.value = state.global_encoding & (_LAS_ENCODING_BITS if wide else 1)
    header.file_source_id = int(state.file_source_id)
    if state.uuid is not None:
        header.uuid = state.uuid
    header.system_identifier = state.system_identifier
    header.vlrs.extend(state.vlrs)
    if wide:
        header.evlrs = VLRList(state.evlrs)
    return header


#: A LAZ file is decompressed in one piece when its header's point count, uncompressed, is at
#: most this many times the file's size (LASzip compresses real scans 5-15x); a count beyond it
#: is not trusted for one allocation: the points are decompressed in chunks of
#: :data:`_LAZ_CHUNK_POINTS` until the data ends, so a forged count costs one chunk of memory.
_LAZ_MAX_RATIO = 64
_LAZ_CHUNK_POINTS = 1 << 20
#: LAS global encoding bits carried to the file written (:class:`LasHeaderState`): GPS time
#: type (0), synthetic return numbers (3), WKT coordinate system (4, LAS 1.4).
_LAS_ENCODING_BITS = 0b1_1001
_LAS_WKT_BIT = 0b1_0000


def _laspy_error(path: Path, exc: BaseException) -> FogsimInputError:
    """One line for an exception laspy (or lazrs) raised; an empty message names its type."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return FogsimInputError(f"{path}: cannot read LAS/LAZ ({text})")


def _check_las_evlrs(path: Path, size: int) -> None:
    """Refuse a LAS 1.4 header whose extended VLRs (start, count, each record's 64-bit length)
    reach past the end of the file, before laspy allocates a record of the stated length (a
    forged length is a MemoryError or a silently short record)."""
    import struct  # noqa: PLC0415

    with open(path, "rb") as fh:
        head = fh.read(247)
        if len(head) < 247 or head[:4] != b"LASF" or head[25] < 4:
            return  # not LAS 1.4 (laspy says what is wrong with the rest)
        start, count = struct.unpack_from("<QI", head, 235)
        pos = start
        for k in range(count):
            fh.seek(pos)
            rec = fh.read(60)  # reserved, user id, record id, 64-bit length, description
            length = struct.unpack_from("<Q", rec, 20)[0] if len(rec) == 60 else None
            if length is None or pos + 60 + length > size:
                what = "has no header" if length is None else f"claims {length} bytes"
                raise FogsimInputError(f"{path}: LAS header declares {count} extended VLRs from "
                                       f"byte {start}; EVLR {k} at byte {pos} {what}, past the "
                                       f"end of the {size}-byte file (truncated or corrupt)")
            pos += 60 + length


def _las_carried_vlrs(vlrs) -> tuple:
    """The (E)VLRs a written file keeps (:class:`LasHeaderState`): all but extra-bytes (LASF_Spec
    4) and LASzip records (laspy writes its own), waveform packet descriptors (LASF_Spec
    100-354) and data (65535), and COPC records."""
    keep = []
    for v in vlrs or ():
        user, rid = str(getattr(v, "user_id", "")), int(getattr(v, "record_id", -1))
        if user == "LASF_Spec" and (rid == 4 or 100 <= rid <= 354 or rid == 65535):
            continue
        if user == "laszip encoded" or user.lower() == "copc":
            continue
        keep.append(v)
    return tuple(keep)


def _read_las(path: Path):
    """A LAS/LAZ file as a ``laspy.LasData`` and its :class:`LasHeaderState`, or a one-line
    refusal. The header's counts are checked against the file before anything of their size is
    allocated: the extended VLRs (:func:`_check_las_evlrs`), and for uncompressed points the
    point-data offset + count x record length; LAZ points are decompressed in one piece only
    when the count is plausible for the file's size (:data:`_LAZ_MAX_RATIO`), else in chunks
    until the data ends. Every point the header declares must be read."""
    laspy = _laspy()
    size = path.stat().st_size
    _check_las_evlrs(path, size)
    try:
        with laspy.open(str(path)) as reader:
            header = reader.header
            count = int(header.point_count)
            rec_len = int(header.point_format.size)
            if not header.are_points_compressed:
                start = int(header.offset_to_point_data)
                need = start + count * rec_len
                if need > size:
                    raise FogsimInputError(
                        f"{path}: LAS header declares {count} points of {rec_len} bytes from byte "
                        f"{start} ({need} bytes), the file has {size} bytes; truncated or a "
                        "corrupt point count")
                las = reader.read()
            elif count * rec_len <= _LAZ_MAX_RATIO * size:
                las = reader.read()
            else:
                chunks = [c.array for c in reader.chunk_iterator(_LAZ_CHUNK_POINTS)]
                arr = np.concatenate(chunks) if len(chunks) > 1 else (
                    chunks[0] if chunks else np.zeros(0, header.point_format.dtype()))
                las = laspy.LasData(header=header, points=laspy.ScaleAwarePointRecord(
                    arr, header.point_format, header.scales, header.offsets))
    except FogsimInputError:
        raise
    except Exception as exc:  # laspy and lazrs raise several types (MemoryError included)
        raise _laspy_error(path, exc) from None
    got = len(las.points)
    if got != count:
        raise FogsimInputError(f"{path}: LAS header declares {count} points, the file holds {got} "
                               f"(file size {size} bytes); truncated or a corrupt point count")
    state = LasHeaderState(
        vlrs=_las_carried_vlrs(header.vlrs), evlrs=_las_carried_vlrs(header.evlrs),
        global_encoding=int(header.global_encoding.value) & _LAS_ENCODING_BITS,
        file_source_id=int(header.file_source_id), uuid=header.uuid,
        system_identifier=str(header.system_identifier))
    return las, state


# -- format conversion -----------------------------------------------------------------------

@dataclass(frozen=True)
class FormatRows:
    """A cloud laid out for one output format (:func:`conform_to_format`)."""

    points: np.ndarray
    columns: tuple[str, ...]
    dtypes: tuple[np.dtype, ...]
    intensity_scale: str
    dropped: tuple[str, ...] = ()
    filled: tuple[str, ...] = ()


def conform_to_format(fmt: str, points: np.ndarray, columns: tuple[str, ...],
                      dtypes=None, intensity_scale: str = "auto") -> FormatRows:
    """Lay a cloud out as output format ``fmt`` requires, so that :func:`read_points` reads the
    written file back as the same points.

    * Intensities (column 3, convention ``intensity_scale``) are converted to the format's
      convention (:data:`FORMAT_INTENSITY_SCALES`; :func:`fogsim.lidar.intensity.convert_scale`,
      the conversion :func:`write_points` applies). PCD, PLY and ``.npy`` have no convention:
      the values stay as they are.
    * KITTI/ONCE ``.bin`` and LAS hold x, y, z, intensity: other columns are dropped (named in
      ``dropped``). nuScenes ``.pcd.bin`` holds x, y, z, intensity, ring: the ring is carried
      from a ring-like column (ring, laser_number, laser_id, ...) or filled with 0. Argoverse 2
      ``.feather`` needs x, y, z, intensity (uint8), laser_number (uint8, carried like the ring
      or 0) and offset_ns (int32, carried or 0), then keeps every other column. Filled columns
      are named in ``filled``.
    """
    arr = np.asarray(points)
    cols = tuple(columns)
    n, f = arr.shape
    dts = [np.dtype(d) for d in dtypes] if dtypes is not None else [arr.dtype] * f
    scale = intensity_scale
    target = FORMAT_INTENSITY_SCALES.get(fmt)
    if target is not None and scale != "auto":
        from fogsim.lidar.intensity import convert_scale, resolve_scale  # noqa: PLC0415

        if resolve_scale(scale) != target:
            arr = arr.astype(np.float64 if arr.dtype.kind != "f" or arr.dtype.itemsize < 8
                             else arr.dtype, copy=True)
            arr[:, 3] = convert_scale(arr[:, 3], scale, target)
            if dts[3].kind in "iub":  # an integer field of the old scale cannot hold the new one
                dts[3] = np.dtype(np.float32)
        scale = target
    lower = [c.lower() for c in cols]

    def find(names) -> int | None:
        for nm in names:
            if nm in lower[4:]:
                return lower.index(nm, 4)
        return None

    if fmt in ("kitti", "once"):
        take, made = list(range(4)), {}
    elif fmt == "nuscenes":
        ring = find(_RING_NAMES)
        take, made = list(range(4)) + [ring if ring is not None else -1], {}
        made = {} if ring is not None else {4: ("ring", np.dtype(np.float32))}
    elif fmt == "argoverse2":
        laser, off = find(_RING_NAMES), find(("offset_ns",))
        take = list(range(4)) + [laser if laser is not None else -1,
                                 off if off is not None else -2]
        take += [k for k in range(4, f) if k not in (laser, off)]
        made = {}
        if laser is None:
            made[4] = ("laser_number", np.dtype(np.uint8))
        if off is None:
            made[5] = ("offset_ns", np.dtype(np.int32))
    else:  # PCD, PLY, .npy, LAS (standard dimensions by name, the rest as extra bytes)
        return FormatRows(arr, cols, tuple(dts), scale)
    out = np.zeros((n, len(take)), dtype=arr.dtype)
    out_cols, out_dts = [], []
    for j, k in enumerate(take):
        if k < 0:
            name, dt = made[j]
        else:
            out[:, j] = arr[:, k]
            name, dt = cols[k], dts[k]
        out_cols.append(name)
        out_dts.append(dt)
    if fmt == "nuscenes":
        out_cols[4] = "ring"
    if fmt == "argoverse2":  # the format's names and integer types for its own columns
        out_cols[4], out_cols[5] = "laser_number", "offset_ns"
        if out_dts[3].kind not in "iu":
            out_dts[3] = np.dtype(np.uint8)
        if take[4] >= 0 and cols[take[4]].lower() != "laser_number":
            out_dts[4] = np.dtype(np.uint8)
    used = set(take)
    dropped = tuple(cols[k] for k in range(f) if k not in used)
    filled = tuple(made[j][0] for j in sorted(made))
    return FormatRows(out, tuple(out_cols), tuple(out_dts), scale, dropped, filled)


# -- public ----------------------------------------------------------------------------------

def read_points(path: str | os.PathLike[str], *, format: str | None = None,
                columns: tuple[str, ...] | None = None, frame: int | None = None,
                timestamp: int | None = None, trust_pickle: bool = False,
                lasers=None) -> PointCloud:
    """Read a point cloud.

    Parameters
    ----------
    path : path
        Input file.
    format : str, optional
        One of :data:`FORMATS`; detected from the name when omitted (:func:`detect_format`; ONCE
        ``.bin`` files need ``format='once'``).
    columns : tuple of str, optional
        Column names of a raw ``.bin``/``.npy`` (their count sets the column number of ``.bin``).
    frame : int, optional
        Waymo v2: which frame of the ``.parquet`` (0-based, in timestamp order; needed when the
        file holds several). PandaSet: the frame's index in ``poses.json`` (default: the number in
        the file name, ``NN.pkl.gz``).
    timestamp : int, optional
        Waymo v2: the frame by its ``key.frame_timestamp_micros`` (instead of ``frame``).
    trust_pickle : bool
        PandaSet: allow unpickling the ``.pkl.gz`` (a pickle can run code when loaded; only for
        files from a trusted source). Without it a PandaSet file is refused.

    Returns
    -------
    PointCloud
        Native-endian, C-contiguous points: float32 for ``.bin``/``.pcd.bin``/ONCE, Waymo and
        float16/float32 ``.npy``; float64 otherwise (integer or wider ``.npy``, PCD, PLY, LAS
        scaled coordinates, Argoverse 2, PandaSet), with the stored dtype of every column in
        ``dtypes``. The dataset formats are read by :mod:`fogsim.io.lidar_datasets` with their
        defaults (Waymo: every laser and both returns, the calibration in the sibling
        ``lidar_calibration`` folder; PandaSet: the sensor frame from the sibling ``poses.json``).
        A PCD packed colour field (``rgb``/``rgba``, ``F 4``; :data:`PCL_PACKED_COLOUR`) holds
        the uint32 value of its bits (0xAARRGGBB), its dtype float32 as in the file. Format state
        the writers take back: ``sensor_origin_m`` and ``sensor_orientation_wxyz`` (PCD
        VIEWPOINT), ``las_point_format`` and ``las_header`` (LAS VLRs, EVLRs, global encoding).

    Raises
    ------
    FogsimInputError
        A missing, truncated or malformed file (one line naming the file and what was expected);
        a header that declares more data than the file holds is refused before anything is
        allocated (a LAS header's point count x record length, or its EVLR lengths, beyond the
        file size; a LAZ file is decompressed in bounded chunks when its count is implausible
        for its size), and a LAS/LAZ file that holds fewer points than its header declares is
        refused. ``.npy`` files must hold a plain (N, F >= 4) float or integer array.
    FogsimDependencyError
        LAS/LAZ without ``laspy``; a dataset format without ``pyarrow``/``pandas``.
    """
    with np.errstate(invalid="ignore"):  # casts of the file's signalling NaNs (made quiet below)
        pc = _read_points(path, format, columns, frame, timestamp, trust_pickle, lasers)
    points = quiet_nans(pc.points)
    _warn_inexact_64bit(path, pc)
    return pc if points is pc.points else replace(pc, points=points)


class PrecisionWarning(UserWarning):
    """A 64-bit integer column holds values beyond 2^53, which float64 points round."""


def _warn_inexact_64bit(path, pc: PointCloud) -> None:
    """Points are float64: a 64-bit integer column (nanosecond timestamps, ids) above 2^53
    keeps its value only to the nearest float64 (a step of 256 near 1.6e18 ns). Said once per
    file, naming the columns; the writers put back the same rounded integers."""
    if pc.dtypes is None or not pc.points.size:
        return
    cols = [name for k, (name, dt) in enumerate(zip(pc.columns, pc.dtypes))
            if dt.kind in "iu" and dt.itemsize == 8
            and float(np.nanmax(np.abs(pc.points[:, k]))) > 2.0 ** 53]
    if cols:
        import warnings  # noqa: PLC0415

        warnings.warn(f"{path}: 64-bit integer column(s) {', '.join(cols)} hold values beyond "
                      "2^53: fogsim's float64 points keep them only to the nearest float64 "
                      "(nanosecond timestamps to about 256 ns); store them relative to a start "
                      "time if the last digits matter", PrecisionWarning, stacklevel=3)


def _read_points(path, format, columns, frame, timestamp, trust_pickle, lasers) -> PointCloud:
    """:func:`read_points`, before its signalling NaNs are made quiet."""
    p = Path(path)
    check_input_file(path)
    fmt = format or detect_format(p)
    if fmt not in FORMATS:
        raise FogsimInputError(f"format={fmt!r}: expected one of {', '.join(FORMATS)}")
    if fmt not in ("waymo", "pandaset") and frame is not None:
        raise FogsimInputError(f"frame={frame!r}: only Waymo v2 (.parquet) and PandaSet (.pkl.gz) "
                               f"files have frames, not {fmt} ({p})")
    if fmt != "waymo" and timestamp is not None:
        raise FogsimInputError(f"timestamp={timestamp!r}: only Waymo v2 (.parquet) files select "
                               f"frames by timestamp, not {fmt} ({p})")
    if fmt in _DATASET_FORMATS:
        if columns is not None:
            raise FogsimInputError(f"columns: {fmt} files name their own columns ({p}); columns= "
                                   "applies to raw .bin and .npy files")
        from fogsim.io import lidar_datasets  # noqa: PLC0415

        return lidar_datasets.read_dataset(p, fmt, frame=frame, timestamp=timestamp,
                                           trust_pickle=trust_pickle, lasers=lasers)
    if lasers is not None:
        raise FogsimInputError(f"lasers={lasers!r}: only Waymo v2 (.parquet) files hold several "
                               f"lasers, not {fmt} ({p})")
    if fmt == "kitti":
        cols = columns or KITTI_COLUMNS
        return PointCloud(_read_raw(p, len(cols), cols), tuple(cols), "unit" if columns is None
                          else "auto", (np.dtype(np.float32),) * len(cols))
    if fmt == "nuscenes":
        cols = columns or NUSCENES_COLUMNS
        return PointCloud(_read_raw(p, len(cols), cols), tuple(cols), "uint8",
                          (np.dtype(np.float32),) * len(cols))
    if fmt == "npy":
        arr, stored = _read_npy(p)
        if columns is not None and len(columns) != arr.shape[1]:
            raise FogsimInputError(f"columns: {len(columns)} names for the {arr.shape[1]} columns "
                                   f"of {p}")
        cols = columns or (KITTI_COLUMNS + tuple(f"c{k}" for k in range(4, arr.shape[1])))
        return PointCloud(arr, tuple(cols), "auto", (stored,) * arr.shape[1])
    if fmt == "pcd":
        data, names, dts, origin, rotation = _read_pcd(p)
        pts, cols, order = _order(p, names, data)
        return PointCloud(pts, cols, "auto", tuple(dts[k] for k in order), origin,
                          sensor_orientation_wxyz=rotation)
    if fmt == "ply":
        data, names, dts = _read_ply(p)
        pts, cols, order = _order(p, names, data)
        return PointCloud(pts, cols, "auto", tuple(dts[k] for k in order))
    las, las_header = _read_las(p)  # fmt == "las"
    cols = ["x", "y", "z", "intensity"]
    intensity = np.asarray(las.intensity)
    if intensity.size and int(intensity.max()) <= 255 and bool(np.any(intensity > 0)):
        import warnings  # noqa: PLC0415

        from fogsim.lidar.intensity import IntensityScaleWarning  # noqa: PLC0415

        warnings.warn(f"{p}: LAS intensities are uint16 (0..65535) but every value is <= 255 "
                      "(max {}); 8-bit values stored as is? They are taken as uint16 (257x "
                      "darker); declare intensity_scale='uint8' (CLI --intensity-scale uint8) if "
                      "so".format(int(intensity.max())), IntensityScaleWarning, stacklevel=3)
    arrs = [np.asarray(las.x), np.asarray(las.y), np.asarray(las.z),
            np.asarray(intensity, dtype=np.float64)]
    dts = [np.dtype(np.float64)] * 3 + [intensity.dtype]
    extra_names = set(las.point_format.extra_dimension_names)
    for name in las.point_format.dimension_names:
        if name in ("X", "Y", "Z", "intensity"):
            continue
        vals = np.asarray(las[name])
        if vals.ndim != 1:  # an array-valued extra dimension: one column per element
            raise FogsimInputError(f"{p}: LAS extra dimension {name!r} holds {vals.shape[1]} values "
                                   "per point; expected scalar dimensions")
        # a standard dimension that is 0 at every point is not set in this file (LAS has no
        # "absent"): left out, so a cloud written with fogsim's columns reads back as them
        if name not in extra_names and not (vals.size and np.any(vals != 0)):
            continue
        cols.append(name)
        arrs.append(np.asarray(vals, dtype=np.float64))
        dts.append(vals.dtype if vals.dtype.kind in "biuf" else np.dtype(np.float64))
    return PointCloud(np.stack(arrs, axis=1), tuple(cols), "uint16", tuple(dts),
                      las_point_format=int(las.header.point_format.id), las_header=las_header)


def _check_column_names(path: Path, cols: tuple, fmt: str) -> None:
    """Names the format's reader reads back: strings, not empty, unique ignoring case (the
    readers match x, y, z, intensity so); PCD and PLY headers also need one ASCII token each (no
    space or control character), and a PCD field named ``_`` is padding."""
    lower = []
    for k, c in enumerate(cols):
        if not isinstance(c, str) or not c:
            raise FogsimInputError(f"columns[{k}]={c!r}: expected a non-empty column name")
        if fmt in ("pcd", "ply") and (not c.isascii() or not c.isprintable() or any(
                ch.isspace() for ch in c)):
            raise FogsimInputError(f"columns[{k}]={c!r}: a {_FORMAT_NAMES[fmt]} field name must be "
                                   f"one word of printable ASCII (no spaces) ({path})")
        if fmt == "pcd" and c == "_":
            raise FogsimInputError(f"columns[{k}]='_': PCD reads a field named '_' as padding; "
                                   f"expected another name ({path})")
        lower.append(c.lower())
    dup = sorted({c for c in lower if lower.count(c) > 1})
    if dup:
        raise FogsimInputError(f"columns: {', '.join(dup)} named twice (ignoring case); expected "
                               f"unique column names ({path})")


def write_points(path: str | os.PathLike[str], points: np.ndarray, *,
                 columns: tuple[str, ...] | None = None, format: str | None = None,
                 binary: bool = True, intensity_scale: str = "auto",
                 dtypes: tuple | list | None = None,
                 sensor_origin_m: tuple[float, float, float] | None = None,
                 las_point_format: int | None = None,
                 sensor_orientation_wxyz: tuple[float, float, float, float] | None = None,
                 las_header: LasHeaderState | None = None) -> Path:
    """Write a point cloud atomically.

    Parameters
    ----------
    path : path
        Output file; the format from its name (:func:`detect_format`) unless ``format`` is given.
    points : ndarray (N, F >= 4)
        x, y, z, intensity, then the other columns.
    columns : tuple of str, optional
        Column names (default x, y, z, intensity, c4, c5, ...).
    format : str, optional
        One of :data:`WRITE_FORMATS`.
    binary : bool
        PCD/PLY: binary (default) or ascii.
    intensity_scale : str
        The convention of column 3 of ``points``. It is converted to the output format's
        convention (:data:`FORMAT_INTENSITY_SCALES`: KITTI 'unit', nuScenes/ONCE/Argoverse 2
        'uint8', LAS 'uint16'; :func:`fogsim.lidar.intensity.convert_scale`, e.g. 'unit' x 255
        into a nuScenes file, 'uint8' x 257 into LAS). PCD, PLY and ``.npy`` have no convention:
        written as they are. ``'auto'`` (default): written as they are (LAS refuses it).
    dtypes : sequence of dtypes, optional
        The dtype of each column in the file (e.g. :attr:`PointCloud.dtypes` of the cloud read);
        default: every column in ``points.dtype``. Integer columns are rounded to the nearest
        integer; a value the dtype cannot hold (out of range, NaN in an integer column, overflow)
        raises :class:`FogsimInputError`.
    sensor_origin_m : (x, y, z), optional
        PCD only: the sensor's position in the points' frame (:attr:`PointCloud.sensor_origin_m`),
        written as the ``VIEWPOINT`` translation so that :func:`read_points` gives it back; the
        other formats have no place for it (refused).
    las_point_format : int, optional
        LAS only: the point format of the LAS file the points came from
        (:attr:`PointCloud.las_point_format`); 6 or more (LAS 1.4) writes LAS 1.4 (see Notes).
        Refused for the other formats.
    sensor_orientation_wxyz : (qw, qx, qy, qz), optional
        PCD only: the sensor's rotation in the points' frame
        (:attr:`PointCloud.sensor_orientation_wxyz`), written as the ``VIEWPOINT`` rotation
        (default the identity ``1 0 0 0``); refused for the other formats.
    las_header : LasHeaderState, optional
        LAS only: the header state of the LAS file the points came from
        (:attr:`PointCloud.las_header`): its VLRs and EVLRs (the coordinate reference system),
        the global encoding bits (GPS time type, synthetic returns, WKT), file source id, project
        id and system identifier are written into the new file (see Notes). Refused for the
        other formats.

    Notes
    -----
    * PCD and PLY write each column as a field of its own dtype (an int column as an integer
      field of its size, float64 as double). Neither has a half-float type: float16 is written as
      float32, bool as uint8. PLY has no 64-bit integers: an int64/uint64 column is written as
      int/uint when every value fits in 32 bits, else refused (write PCD or ``.npy``).
    * ``.npy`` holds one dtype: ``points`` as it is without ``dtypes``, else the smallest dtype
      that holds every column exactly (``numpy.result_type`` of ``dtypes``).
    * KITTI ``.bin``, nuScenes ``.pcd.bin`` and ONCE ``.bin`` are float32 rows by definition of
      the formats (``dtypes`` is not used), of exactly the format's columns: x, y, z, intensity
      (KITTI, ONCE), then ring (nuScenes). The files do not say how many columns they hold, so
      any other column count is refused (:func:`conform_to_format` drops or fills columns; PCD,
      PLY and ``.npy`` keep them all).
    * Argoverse 2 ``.feather`` writes each column with its dtype (``pyarrow``).
    * LAS stores millimetre-scaled coordinates (32-bit integers from an offset: finite values,
      each axis spanning at most :data:`LAS_MAX_SPAN_M`, about 2147 km) and a uint16 intensity
      (``intensity_scale``; rounded, a value outside 0..65535 is refused like any other), in
      point format 3 (LAS 1.2), or in LAS 1.4's point format 6 (7 with red/green/blue, 8 with
      nir) when ``las_point_format`` is 6-10 (the points came from LAS 1.4) or a column names
      a format-6 dimension (overlap, scanner_channel, scan_angle, nir). LAS 1.4 holds return
      numbers 0..15 and classes 0..255; in format 3 a value beyond its 3-bit returns or 5-bit
      classes is refused (``las_point_format=6`` writes it). Wave-packet fields (formats 9, 10)
      are written as extra bytes. With ``las_header`` the file is LAS 1.4 also when the header
      has EVLRs or a WKT coordinate system (LAS 1.2 has no place for either); the coordinates
      are written at the millimetre scale from fogsim's offsets (the input's scale and offsets
      are not kept; the VLRs, e.g. the CRS, are).
    * A column named ``rgb`` or ``rgba`` declared float32 in ``dtypes`` is PCL's packed colour
      (:data:`PCL_PACKED_COLOUR`): its values are the uint32 colours (as :func:`read_points`
      reads them). PCD writes it as ``F 4`` holding those bits (binary) or as ``U 4`` integers
      (ascii, as PCL's ascii writer); every other format as a uint32 column.
    * Column names are checked: non-empty strings, unique ignoring case; PCD and PLY field names
      one word of printable ASCII (and not ``_``, PCD's padding).
    """
    arr = np.asarray(points)
    if arr.ndim != 2 or arr.shape[1] < 4:
        raise FogsimInputError(f"points: expected an (N, F>=4) array, got shape {arr.shape}")
    if arr.dtype.kind not in "biuf":
        try:
            arr = np.asarray(arr, dtype=np.float64)
        except (TypeError, ValueError):
            raise FogsimInputError(f"points: a {arr.dtype} array; expected numbers") from None
    p = Path(path)
    fmt = format or detect_format(p)
    if fmt not in WRITE_FORMATS:
        why = " (read-only)" if fmt in FORMATS else ""
        raise FogsimInputError(f"{p}: cannot write format {fmt!r}{why}; expected one of "
                               f"{', '.join(WRITE_FORMATS)}")
    cols = tuple(columns) if columns else (KITTI_COLUMNS + tuple(
        f"c{k}" for k in range(4, arr.shape[1])))
    if len(cols) != arr.shape[1]:
        raise FogsimInputError(f"columns: {len(cols)} names for {arr.shape[1]} columns")
    _check_column_names(p, cols, fmt)
    raw_cols = {"kitti": KITTI_COLUMNS, "once": KITTI_COLUMNS, "nuscenes": NUSCENES_COLUMNS}.get(fmt)
    if raw_cols is not None and arr.shape[1] != len(raw_cols):
        # a raw .bin does not say how many columns it has: its readers assume the format's own
        raise FogsimInputError(f"{p}: {_FORMAT_NAMES[fmt]} rows are {', '.join(raw_cols)} "
                               f"({len(raw_cols)} float32 columns); got {arr.shape[1]} columns "
                               f"({', '.join(cols)}). fogsim.io.pointcloud.conform_to_format lays a "
                               "cloud out so; .pcd, .ply or .npy keep every column")
    dts = _column_dtypes(p, arr, dtypes, arr.shape[1])
    # PCL's packed colour (declared by dtypes=): PCD's own; elsewhere the uint32 colour it holds
    packed = [dtypes is not None and _is_packed_colour(c, dt) for c, dt in zip(cols, dts)]
    if fmt != "pcd":
        dts = [np.dtype(np.uint32) if pk else dt for pk, dt in zip(packed, dts)]
    if sensor_orientation_wxyz is not None and fmt != "pcd":
        raise FogsimInputError(f"sensor_orientation_wxyz: {_FORMAT_NAMES[fmt]} has no place for "
                               f"the sensor orientation ({p}); only PCD (its VIEWPOINT) keeps it")
    rotation = _check_orientation(p, sensor_orientation_wxyz)
    if las_header is not None:
        if fmt != "las":
            raise FogsimInputError(f"las_header: {_FORMAT_NAMES[fmt]} is not LAS ({p}); only a "
                                   "LAS/LAZ output has LAS VLRs and a global encoding")
        if not isinstance(las_header, LasHeaderState):
            raise FogsimInputError(f"las_header={type(las_header).__name__}: expected a "
                                   "fogsim.io.pointcloud.LasHeaderState (PointCloud.las_header "
                                   f"of a LAS file read) ({p})")
    origin = None
    if sensor_origin_m is not None:
        if fmt != "pcd":
            raise FogsimInputError(f"sensor_origin_m: {_FORMAT_NAMES[fmt]} has no place for the "
                                   f"sensor position ({p}); only PCD (its VIEWPOINT) keeps it")
        try:
            origin = tuple(float(v) for v in sensor_origin_m)
        except (TypeError, ValueError):
            origin = ()
        if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
            raise FogsimInputError(f"sensor_origin_m={sensor_origin_m!r}: expected three finite "
                                   "numbers (x, y, z) in metres")
        origin = None if origin == (0.0, 0.0, 0.0) else origin
    if las_point_format is not None and fmt != "las":
        raise FogsimInputError(f"las_point_format: {_FORMAT_NAMES[fmt]} is not LAS ({p}); only "
                               "a LAS/LAZ output has a point format")
    target = FORMAT_INTENSITY_SCALES.get(fmt)
    if fmt == "las" and intensity_scale == "auto":
        raise FogsimInputError(f"intensity_scale={intensity_scale!r}: LAS output needs the "
                               "declared convention of the intensities ('unit', 'uint8', "
                               "'uint16' or 'waymo_tanh'), to write them as LAS uint16")
    if target is not None and intensity_scale != "auto":
        from fogsim.lidar.intensity import convert_scale, resolve_scale  # noqa: PLC0415

        if resolve_scale(intensity_scale) != target:  # one conversion for every format
            arr = arr.astype(np.float64, copy=True)
            arr[:, 3] = convert_scale(arr[:, 3], intensity_scale, target)
    if fmt == "argoverse2":
        from fogsim.io import lidar_datasets  # noqa: PLC0415
        from fogsim.io.lidar_datasets import ARGOVERSE2_COLUMNS  # noqa: PLC0415

        lidar_datasets.pyarrow_modules()  # the missing dependency is reported first
        missing = [c for c in ARGOVERSE2_COLUMNS[4:] if c not in cols]
        if missing or tuple(cols[:4]) != ARGOVERSE2_COLUMNS[:4]:
            raise FogsimInputError(f"{p}: an Argoverse 2 .feather needs the columns "
                                   f"{', '.join(ARGOVERSE2_COLUMNS)}; missing "
                                   f"{', '.join(missing) or 'x, y, z, intensity first'} "
                                   "(fogsim.io.pointcloud.conform_to_format fills them)")
    if fmt == "las":
        laspy = _laspy()
        xyz, offsets, intensity = _las_columns(p, arr, cols)
        las_format = _las_point_format(p, cols, las_point_format)
        las_values, las_extra = _las_dimensions(p, arr, cols, dts if dtypes is not None else None,
                                                las_format)
    if fmt == "argoverse2":
        from fogsim.io import lidar_datasets  # noqa: PLC0415

        lidar_datasets.pyarrow_modules()  # the missing dependency is reported before writing
    if raw_cols is not None:  # float32 rows: a value float32 cannot hold is refused (no inf)
        raw = np.empty(arr.shape, dtype="<f4")
        for k, name in enumerate(cols):
            raw[:, k] = _cast_column(p, name, arr[:, k], np.dtype(np.float32))
    with atomic_path(path) as tmp:  # the name as given: 'out.pcd/' is refused, not 'out.pcd'
        if fmt in ("kitti", "nuscenes", "once"):
            with open(tmp, "wb") as fh:  # not tofile: it does not report a short final write
                fh.write(np.ascontiguousarray(raw).tobytes())  # an empty cloud too
        elif fmt == "npy":
            out = arr
            if dtypes is not None:
                target = np.result_type(*[_for_format(dt) if dt.kind == "b" else dt
                                          for dt in dts])
                out = np.empty(arr.shape, dtype=target)
                for k, name in enumerate(cols):  # one dtype: columns are not rounded to theirs
                    out[:, k] = _cast_column(p, name, arr[:, k], target)
            with open(tmp, "wb") as fh:
                np.save(fh, out)
        elif fmt == "pcd":
            _write_pcd(tmp, arr, cols, binary, dts, p, origin, rotation, packed)
        elif fmt == "ply":
            _write_ply(tmp, arr, cols, binary, dts, p)
        elif fmt == "argoverse2":
            lidar_datasets.write_argoverse2(tmp, arr, cols, dts, where=p)
        else:  # las
            header = _las_header(laspy, las_format, las_header)
            header.scales = np.array([LAS_SCALE_M] * 3)
            header.offsets = offsets
            for name, dt in las_extra:
                header.add_extra_dim(laspy.ExtraBytesParams(name=name, type=dt))
            las = laspy.LasData(header)
            las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
            las.intensity = intensity
            for name, values in las_values.items():
                las[name] = values
            las.write(str(tmp))
    return p
