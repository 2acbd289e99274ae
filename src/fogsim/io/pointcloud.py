"""Point-cloud readers and writers: KITTI ``.bin``, nuScenes ``.pcd.bin``, PCD, PLY, LAS/LAZ, ``.npy``.

Every reader returns a :class:`PointCloud` with explicit column names and the intensity convention
of the format (see :mod:`fogsim.lidar.intensity`); every writer writes atomically
(:func:`fogsim.io.atomic.atomic_path`). PCD (ascii/binary) and PLY (ascii/binary little-endian)
are read and written by small built-in parsers; LAS/LAZ use ``laspy`` (``pip install fogsim[las]``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError
from fogsim.io.atomic import atomic_path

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


def _order(names: list[str], data: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """Put x, y, z, intensity first (intensity aliases: reflectance, reflectivity, i, scalar_*)."""
    lower = [n.lower() for n in names]
    idx = []
    for want in ("x", "y", "z"):
        if want not in lower:
            raise FogsimInputError(f"point cloud has no '{want}' field (fields: {names})")
        idx.append(lower.index(want))
    for cand in ("intensity", "reflectance", "reflectivity", "i", "scalar_intensity", "signal"):
        if cand in lower:
            idx.append(lower.index(cand))
            break
    else:
        raise FogsimInputError(f"point cloud has no intensity field (fields: {names})")
    rest = [k for k in range(len(names)) if k not in idx]
    order = idx + rest
    return data[:, order], tuple(names[k] for k in order)


# -- raw binary -----------------------------------------------------------------------------

def _read_raw(path: Path, ncol: int, columns: tuple[str, ...]) -> np.ndarray:
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % ncol:
        raise FogsimInputError(f"{path}: {raw.size} float32 values are not a multiple of "
                               f"{ncol} columns ({', '.join(columns)})")
    return raw.reshape(-1, ncol)


# -- PCD -------------------------------------------------------------------------------------

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def _read_pcd(path: Path) -> tuple[np.ndarray, list[str]]:
    blob = path.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = blob.find(b"\n", pos)
        if end < 0:
            raise FogsimInputError(f"{path}: PCD header has no DATA line")
        line = blob[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        npts = int(header["POINTS"][0])
        kind = header["DATA"][0].lower()
    except (KeyError, ValueError, IndexError) as exc:
        raise FogsimInputError(f"{path}: malformed PCD header ({exc})") from None
    names, dts = [], []
    for f, s, t, c in zip(fields, sizes, types, counts):
        if (t.upper(), s) not in _PCD_TYPES:
            raise FogsimInputError(f"{path}: unsupported PCD field type {t}{s}")
        for k in range(c):
            nm = f if c == 1 else f"{f}_{k}"
            names.append(nm)
            dts.append((nm if nm != "_" else f"_pad{len(names)}", "<" + _PCD_TYPES[(t.upper(), s)]))
    if kind == "ascii":
        text = blob[pos:].decode("ascii")
        vals = np.array(text.split(), dtype=np.float64) if text.strip() else np.zeros(0)
        if vals.size != npts * len(names):
            raise FogsimInputError(f"{path}: PCD ascii has {vals.size} values, expected "
                                   f"{npts} x {len(names)}")
        data = vals.reshape(npts, len(names))
    elif kind == "binary":
        dt = np.dtype(dts)
        if len(blob) - pos < npts * dt.itemsize:
            raise FogsimInputError(f"{path}: PCD binary data truncated")
        rec = np.frombuffer(blob, dtype=dt, count=npts, offset=pos)
        data = np.stack([rec[n].astype(np.float64) for n in dt.names], axis=1) if npts else \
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


def _read_ply(path: Path) -> tuple[np.ndarray, list[str]]:
    blob = path.read_bytes()
    end = blob.find(b"end_header")
    if not blob.startswith(b"ply") or end < 0:
        raise FogsimInputError(f"{path}: not a PLY file (no 'ply' magic / end_header)")
    head = blob[:end].decode("ascii", "replace").splitlines()
    body = end + len(b"end_header")
    body = blob.index(b"\n", body) + 1
    fmt, n, props, in_vertex, seen_other = None, 0, [], False, False
    for line in head:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "format":
            fmt = parts[1]
        elif parts[0] == "element":
            in_vertex = parts[1] == "vertex"
            if in_vertex:
                if seen_other:
                    raise FogsimInputError(f"{path}: PLY elements before 'vertex' not supported")
                n = int(parts[2])
            else:
                seen_other = True
        elif parts[0] == "property" and in_vertex:
            if parts[1] == "list":
                raise FogsimInputError(f"{path}: list properties in PLY vertices not supported")
            if parts[1] not in _PLY_TYPES:
                raise FogsimInputError(f"{path}: unknown PLY type {parts[1]!r}")
            props.append((parts[2], _PLY_TYPES[parts[1]]))
    names = [p[0] for p in props]
    if fmt == "ascii":
        lines = blob[body:].decode("ascii").splitlines()[:n]
        data = np.array([ln.split()[:len(props)] for ln in lines], dtype=np.float64)
        data = data.reshape(n, len(props))
    elif fmt in ("binary_little_endian", "binary_big_endian"):
        e = "<" if fmt == "binary_little_endian" else ">"
        dt = np.dtype([(nm, e + t) for nm, t in props])
        rec = np.frombuffer(blob, dtype=dt, count=n, offset=body)
        data = np.stack([rec[nm].astype(np.float64) for nm in names], axis=1) if n else \
            np.zeros((0, len(names)))
    else:
        raise FogsimInputError(f"{path}: PLY format {fmt!r} not supported")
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
        float32 points for the binary formats, float64 otherwise (LAS: scaled coordinates).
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
        try:
            arr = np.load(p, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise FogsimInputError(f"{p}: not a readable .npy array ({exc})") from None
        if arr.ndim != 2 or arr.shape[1] < 4:
            raise FogsimInputError(f"{p}: expected an (N, F>=4) array, got shape {arr.shape}")
        cols = columns or (KITTI_COLUMNS + tuple(f"c{k}" for k in range(4, arr.shape[1])))
        return PointCloud(arr, tuple(cols), "auto")
    if fmt == "pcd":
        data, names = _read_pcd(p)
        pts, cols = _order(names, data)
        return PointCloud(pts, cols, "auto")
    if fmt == "ply":
        data, names = _read_ply(p)
        pts, cols = _order(names, data)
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
