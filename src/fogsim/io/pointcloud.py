"""Point-cloud readers and writers: KITTI ``.bin``, nuScenes ``.pcd.bin``, PCD, PLY, LAS/LAZ, ``.npy``.

Every reader returns a :class:`PointCloud` with explicit column names and the intensity convention
of the format (see :mod:`fogsim.lidar.intensity`); every writer writes atomically
(:func:`fogsim.io.atomic.atomic_path`). PCD (ascii/binary) and PLY (ascii/binary little- and
big-endian; written little-endian) are read and written by small built-in parsers that validate
every header count against the file size before allocating; LAS/LAZ use ``laspy``
(``pip install fogsim[las]``).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError
from fogsim.io.atomic import atomic_path
from fogsim.io.npy import check_real_dtype, read_npy_header

#: Default columns of the raw binary formats.
KITTI_COLUMNS = ("x", "y", "z", "intensity")
NUSCENES_COLUMNS = ("x", "y", "z", "intensity", "ring")
FORMATS = ("kitti", "nuscenes", "pcd", "ply", "las", "npy")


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
        Convention of column 3 ('unit', 'uint8', 'uint16' or 'auto' when the format does not say).
    """

    points: np.ndarray
    columns: tuple[str, ...]
    intensity_scale: str = "auto"


def detect_format(path: str | os.PathLike[str]) -> str:
    """Format from the file name: ``.pcd.bin`` nuScenes, ``.bin`` KITTI, ``.pcd``, ``.ply``, ``.las``/``.laz``, ``.npy``."""
    name = Path(path).name.lower()
    if name.endswith(".pcd.bin"):
        return "nuscenes"
    suffix = Path(name).suffix
    table = {".bin": "kitti", ".pcd": "pcd", ".ply": "ply", ".las": "las", ".laz": "las",
             ".npy": "npy"}
    if suffix not in table:
        raise FogsimInputError(f"{path}: unknown point-cloud format {suffix!r}; expected .bin, "
                               ".pcd.bin, .pcd, .ply, .las, .laz or .npy (or pass format=)")
    return table[suffix]


def _order(path: Path, names: list[str], data: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """Put x, y, z, intensity first (intensity aliases: reflectance, reflectivity, i, scalar_*)."""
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
    return np.ascontiguousarray(data[:, order]), tuple(names[k] for k in order)


# -- raw binary -----------------------------------------------------------------------------

def _read_raw(path: Path, ncol: int, columns: tuple[str, ...]) -> np.ndarray:
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % ncol:
        raise FogsimInputError(f"{path}: {raw.size} float32 values are not a multiple of "
                               f"{ncol} columns ({', '.join(columns)})")
    return raw.reshape(-1, ncol).astype(np.float32, copy=False)


# -- .npy ------------------------------------------------------------------------------------

def _native_float(arr: np.ndarray) -> np.ndarray:
    """Native-endian, C-contiguous float32 (float16/float32) or float64 (wider floats, integers)."""
    target = np.float32 if arr.dtype.kind == "f" and arr.dtype.itemsize <= 4 else np.float64
    return np.ascontiguousarray(arr, dtype=target)


def _read_npy(path: Path) -> np.ndarray:
    """A plain (N, F >= 4) numeric ``.npy``; header checked against the file size before loading."""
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
    return _native_float(arr)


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


def _read_pcd(path: Path) -> tuple[np.ndarray, list[str]]:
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
        tokens = _ascii_text(path, blob[pos:], "PCD ascii data").split()
        if len(tokens) != nval:
            raise FogsimInputError(f"{path}: PCD ascii data has {len(tokens)} values, expected "
                                   f"POINTS {npts} x {len(dts)} = {nval}")
        vals = _to_float(path, tokens, "PCD ascii data").reshape(npts, len(dts))
        cols = [k for k, (nm, _t) in enumerate(dts) if not nm.startswith("_pad")]
        data = np.ascontiguousarray(vals[:, cols])
    elif kind == "binary":
        dt = np.dtype(dts)
        need = npts * dt.itemsize
        if avail < need:
            raise FogsimInputError(f"{path}: PCD binary data truncated: POINTS {npts} x "
                                   f"{dt.itemsize} bytes = {need} bytes expected, {avail} found")
        rec = np.frombuffer(blob, dtype=dt, count=npts, offset=pos)
        data = np.stack([rec[n].astype(np.float64) for n in names], axis=1) if npts else \
            np.zeros((0, len(names)))
    else:
        raise FogsimInputError(f"{path}: PCD DATA {kind!r} not supported; expected ascii or binary")
    return data, names


def _write_pcd(tmp: Path, points: np.ndarray, columns: tuple[str, ...], binary: bool) -> None:
    n, f = points.shape
    pts = points.astype(np.float32)
    header = ("# .PCD v0.7 - written by fogsim\nVERSION 0.7\n"
              f"FIELDS {' '.join(columns)}\nSIZE {' '.join(['4'] * f)}\n"
              f"TYPE {' '.join(['F'] * f)}\nCOUNT {' '.join(['1'] * f)}\nWIDTH {n}\nHEIGHT 1\n"
              f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {'binary' if binary else 'ascii'}\n")
    with open(tmp, "wb") as fh:
        fh.write(header.encode("ascii"))
        if binary:
            fh.write(pts.astype("<f4").tobytes())
        else:
            np.savetxt(fh, pts, fmt="%.9g")


# -- PLY -------------------------------------------------------------------------------------

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}
_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")


def _read_ply(path: Path) -> tuple[np.ndarray, list[str]]:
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
        tokens: list[str] = []
        for k in range(n):
            row = lines[k].split()
            if len(row) != p:
                raise FogsimInputError(f"{path}: PLY ascii vertex {k} has {len(row)} values, "
                                       f"expected {p} ({' '.join(names)})")
            tokens.extend(row)
        data = _to_float(path, tokens, "PLY ascii data").reshape(n, p)
    else:
        e = "<" if fmt == "binary_little_endian" else ">"
        dt = np.dtype([(nm, e + t) for nm, t in props])
        need = n * dt.itemsize
        if avail < need:
            raise FogsimInputError(f"{path}: PLY binary data truncated: element vertex {n} x "
                                   f"{dt.itemsize} bytes = {need} bytes expected, {avail} found")
        rec = np.frombuffer(blob, dtype=dt, count=n, offset=body)
        data = np.stack([rec[nm].astype(np.float64) for nm in names], axis=1) if n else \
            np.zeros((0, p))
    return data, names


def _write_ply(tmp: Path, points: np.ndarray, columns: tuple[str, ...], binary: bool) -> None:
    n, f = points.shape
    header = "ply\nformat {} 1.0\ncomment written by fogsim\nelement vertex {}\n".format(
        "binary_little_endian" if binary else "ascii", n)
    header += "".join(f"property float {c}\n" for c in columns) + "end_header\n"
    pts = points.astype("<f4")
    with open(tmp, "wb") as fh:
        fh.write(header.encode("ascii"))
        if binary:
            fh.write(pts.tobytes())
        else:
            np.savetxt(fh, pts, fmt="%.9g")


# -- LAS/LAZ ---------------------------------------------------------------------------------

def _laspy():
    try:
        import laspy  # noqa: PLC0415
    except ImportError:
        raise FogsimDependencyError("LAS/LAZ support needs laspy (and lazrs for .laz): "
                                    "pip install fogsim[las]") from None
    return laspy


# -- public ----------------------------------------------------------------------------------

def read_points(path: str | os.PathLike[str], *, format: str | None = None,
                columns: tuple[str, ...] | None = None) -> PointCloud:
    """Read a point cloud.

    Parameters
    ----------
    path : path
        Input file.
    format : str, optional
        One of :data:`FORMATS`; detected from the name when omitted.
    columns : tuple of str, optional
        Column names of a raw ``.bin``/``.npy`` (their count sets the column number of ``.bin``).

    Returns
    -------
    PointCloud
        Native-endian, C-contiguous points: float32 for ``.bin``/``.pcd.bin`` and float16/float32
        ``.npy``; float64 otherwise (integer or wider ``.npy``, PCD, PLY, LAS scaled coordinates).

    Raises
    ------
    FogsimInputError
        A missing, truncated or malformed file (one line naming the file and what was expected);
        a header that declares more data than the file holds is refused before anything is
        allocated. ``.npy`` files must hold a plain (N, F >= 4) float or integer array.
    """
    p = Path(path)
    if not p.is_file():
        raise FogsimInputError(f"{p}: no such point-cloud file")
    fmt = format or detect_format(p)
    if fmt == "kitti":
        cols = columns or KITTI_COLUMNS
        return PointCloud(_read_raw(p, len(cols), cols), tuple(cols), "unit" if columns is None
                          else "auto")
    if fmt == "nuscenes":
        cols = columns or NUSCENES_COLUMNS
        return PointCloud(_read_raw(p, len(cols), cols), tuple(cols), "uint8")
    if fmt == "npy":
        arr = _read_npy(p)
        if columns is not None and len(columns) != arr.shape[1]:
            raise FogsimInputError(f"columns: {len(columns)} names for the {arr.shape[1]} columns "
                                   f"of {p}")
        cols = columns or (KITTI_COLUMNS + tuple(f"c{k}" for k in range(4, arr.shape[1])))
        return PointCloud(arr, tuple(cols), "auto")
    if fmt == "pcd":
        data, names = _read_pcd(p)
        pts, cols = _order(p, names, data)
        return PointCloud(pts, cols, "auto")
    if fmt == "ply":
        data, names = _read_ply(p)
        pts, cols = _order(p, names, data)
        return PointCloud(pts, cols, "auto")
    if fmt == "las":
        laspy = _laspy()
        try:
            las = laspy.read(str(p))
        except Exception as exc:  # laspy raises several types
            raise FogsimInputError(f"{p}: cannot read LAS/LAZ ({exc})") from None
        cols = ["x", "y", "z", "intensity"]
        arrs = [np.asarray(las.x), np.asarray(las.y), np.asarray(las.z),
                np.asarray(las.intensity, dtype=np.float64)]
        for extra in ("return_number", "classification", "gps_time"):
            if extra in las.point_format.dimension_names:
                cols.append(extra)
                arrs.append(np.asarray(las[extra], dtype=np.float64))
        return PointCloud(np.stack(arrs, axis=1), tuple(cols), "uint16")
    raise FogsimInputError(f"format={fmt!r}: expected one of {', '.join(FORMATS)}")


def write_points(path: str | os.PathLike[str], points: np.ndarray, *,
                 columns: tuple[str, ...] | None = None, format: str | None = None,
                 binary: bool = True, intensity_scale: str = "auto") -> Path:
    """Write a point cloud atomically.

    ``.bin``/``.pcd.bin`` store float32 rows as they are; PCD/PLY store float32 named fields;
    LAS stores millimetre-scaled coordinates and a uint16 intensity (converted from
    ``intensity_scale``: 'unit' x 65535, 'uint8' x 257, 'uint16' as is).
    """
    arr = np.asarray(points)
    if arr.ndim != 2 or arr.shape[1] < 4:
        raise FogsimInputError(f"points: expected an (N, F>=4) array, got shape {arr.shape}")
    p = Path(path)
    fmt = format or detect_format(p)
    cols = tuple(columns) if columns else (KITTI_COLUMNS + tuple(
        f"c{k}" for k in range(4, arr.shape[1])))
    if len(cols) != arr.shape[1]:
        raise FogsimInputError(f"columns: {len(cols)} names for {arr.shape[1]} columns")
    with atomic_path(p) as tmp:
        if fmt in ("kitti", "nuscenes"):
            arr.astype("<f4").tofile(tmp)
        elif fmt == "npy":
            with open(tmp, "wb") as fh:
                np.save(fh, arr)
        elif fmt == "pcd":
            _write_pcd(tmp, arr, cols, binary)
        elif fmt == "ply":
            _write_ply(tmp, arr, cols, binary)
        elif fmt == "las":
            laspy = _laspy()
            header = laspy.LasHeader(point_format=3, version="1.2")
            header.scales = np.array([0.001, 0.001, 0.001])
            header.offsets = np.floor(arr[:, :3].min(axis=0)) if arr.shape[0] else np.zeros(3)
            las = laspy.LasData(header)
            las.x, las.y, las.z = arr[:, 0], arr[:, 1], arr[:, 2]
            mult = {"unit": 65535.0, "uint8": 257.0, "uint16": 1.0}.get(intensity_scale)
            if mult is None:
                raise FogsimInputError(f"intensity_scale={intensity_scale!r}: LAS output needs "
                                       "'unit', 'uint8' or 'uint16'")
            las.intensity = np.clip(np.rint(arr[:, 3] * mult), 0, 65535).astype(np.uint16)
            las.write(str(tmp))
        else:
            raise FogsimInputError(f"format={fmt!r}: expected one of {', '.join(FORMATS)}")
    return p
