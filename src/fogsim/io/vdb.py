"""Fog fields from and to NanoVDB (``.nvdb``) files, through NVIDIA Warp (``pip install 'fogsim[vdb]'``).

NanoVDB is the OpenVDB project's compact, pointer-free form of a VDB grid (``nanovdb_convert``
makes one from a ``.vdb``; ``docs/heterogeneous.md#fields-from-openvdb--nanovdb-files``). Warp
(``warp.Volume``) loads, validates and writes such files on the CPU; fogsim asks it for the grids,
their names, types and transforms, and reads the voxel values with one Warp kernel
(``wp.volume_lookup_f``; Warp compiles it on first use and caches it in ``~/.cache/warp``).

Reading (:func:`read_nanovdb_field`)
------------------------------------
The float grid named ``grid`` (``"density"`` by default) is resampled densely over its *active*
bounding box (the tree root's index box): voxel ``(i, j, k)`` of the box becomes cell
``density[k - k0, j - j0, i - i0]`` of an ``(nz, ny, nx)`` float32
:class:`~fogsim.physics.field.FogField`. VDB values sit at integer index coordinates (voxel
centres), like fogsim's cell centres, so the field's box is the active voxels' box grown by half
a voxel on every face: ``bounds = map(i0 - 1/2) .. map(i1 + 1/2)``. Inactive voxels of the leaves
read the grid's background value; the relative density is the grid's value as is (the
:class:`~fogsim.physics.fog.Fog` gives the extinction where it is 1).

Axes. VDB index ``(i, j, k)`` is ``(x, y, z)`` of the file's world space. The index-to-world map
must be axis-aligned (a per-axis scale, negative scales mirror the axis, and a translation);
rotated, sheared or frustum maps are refused. ``up_axis="z"`` (default): the file's world is
fogsim's world (x forward, y left, z up) times ``scale_m`` metres per file unit (Blender is Z-up).
``up_axis="y"`` (Houdini, Maya, EmberGen and other Y-up right-handed tools): the +90 degree
rotation about x that takes +y up to +z, ``(x, y, z)_file -> (x, -z, y)_fogsim``: the file's
x stays fogsim's x (forward), its up y becomes z, its z (towards a default Y-up camera) becomes
-y (right).

Writing (:func:`write_nanovdb_field`)
-------------------------------------
The inverse: a float grid of the field's voxels (background 0, active exactly over the field's
cells), its map the field's box, the same ``up_axis`` / ``scale_m`` conventions, written by
Warp's ``Volume.save_to_nvdb`` (zip codec by default). Reading it back gives the same field
(densities, box, optical depths) to float32 rounding of the map.
"""

from __future__ import annotations

import functools
import math
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError

#: Largest dense grid :func:`read_nanovdb_field` makes (voxels), against hostile or huge files.
MAX_VDB_VOXELS = 512 ** 3
#: Grid name :func:`read_nanovdb_field` looks for (OpenVDB's convention for fog volumes).
DEFAULT_GRID = "density"
UP_AXES = ("z", "y")

_INSTALL = "pip install 'fogsim[vdb]'"

# NanoVDB layout (PNanoVDB.h, shipped with Warp): offsets into one grid's buffer
_GRID_SIZE = 672            # GridData; the TreeData follows
_GRID_OFF_NAME, _NAME_SIZE = 40, 256
_GRID_OFF_MAP = 296
_MAP_OFF_MATD, _MAP_OFF_VECD, _MAP_OFF_TAPERD = 88, 232, 256
_GRID_OFF_WORLD_BBOX = 560
_TREE_SIZE = 64
_TREE_OFF_VOXEL_COUNT = 56
# float grids (PNANOVDB_GRID_TYPE_FLOAT): node sizes, root background
_FLOAT_LEAF, _FLOAT_LOWER, _FLOAT_UPPER = 2144, 33856, 270400
_ROOT_OFF_BACKGROUND = 28
_LEAF_OFF_VALUE_MASK = 16
_LEAF_CHUNK = 8192          # leaves per step when applying the value masks


def _warp() -> Any:
    """The warp module, quiet (its INFO lines on stdout would mix with the CLI's output)."""
    try:
        import warp as wp
    except ImportError:
        raise FogsimDependencyError(f"reading and writing NanoVDB (.nvdb) fog fields needs NVIDIA Warp: "
                                    f"{_INSTALL}") from None
    cfg = wp.config
    if hasattr(cfg, "log_level"):  # warp >= 1.14 (quiet is deprecated there)
        if cfg.log_level < wp.LOG_WARNING and not getattr(_warp, "_set", False):
            cfg.log_level = wp.LOG_WARNING
    else:  # pragma: no cover - older warp
        cfg.quiet = True
    _warp._set = True  # type: ignore[attr-defined]
    wp.init()
    return wp


@functools.cache
def _kernels(wp: Any) -> tuple[Any, Any]:
    @wp.kernel
    def lookup(vol: wp.uint64, i0: wp.int32, j0: wp.int32, k0: wp.int32, out: wp.array3d(dtype=wp.float32)):
        z, y, x = wp.tid()
        out[z, y, x] = wp.volume_lookup_f(vol, i0 + x, j0 + y, k0 + z)

    @wp.kernel
    def store(vol: wp.uint64, dens: wp.array3d(dtype=wp.float32)):
        z, y, x = wp.tid()
        wp.volume_store_f(vol, x, y, z, dens[z, y, x])

    return lookup, store


def _up(up_axis: Any) -> str:
    up = str(up_axis).lower() if isinstance(up_axis, str) else up_axis
    if up not in UP_AXES:
        raise FogsimInputError(f"up_axis={up_axis!r}: expected 'z' (the file's world is fogsim's) or 'y' "
                               "(a Y-up file: (x, y, z) -> (x, -z, y))")
    return up


def _scale(scale_m: Any) -> float:
    if not (isinstance(scale_m, (int, float, np.integer, np.floating)) and not isinstance(scale_m, bool)
            and math.isfinite(scale_m) and scale_m > 0):
        raise FogsimInputError(f"scale_m={scale_m!r}: expected the metres per file unit, a finite value > 0")
    return float(scale_m)


def _check_container(where: str, data: bytes) -> None:
    """The file header and, for uncompressed files, that every grid's bytes are there (Warp hands
    the buffer to native code)."""
    if len(data) < 16:
        raise FogsimInputError(f"{where}: not a NanoVDB file ({len(data)} bytes)")
    magic, version, count, codec = struct.unpack_from("<QIHH", data, 0)
    if magic not in (0x304244566F6E614E, 0x324244566F6E614E):
        raise FogsimInputError(f"{where}: not a NanoVDB file (no NanoVDB signature)")
    if version >> 21 != 32:
        raise FogsimInputError(f"{where}: NanoVDB major version {version >> 21}; expected 32")
    if count == 0:
        raise FogsimInputError(f"{where}: the NanoVDB file holds no grid")
    off, sizes = 16, []
    for _ in range(count):
        if off + 176 > len(data):
            raise FogsimInputError(f"{where}: truncated NanoVDB file (grid headers cut off)")
        grid_size, file_size = struct.unpack_from("<QQ", data, off)
        name_size = struct.unpack_from("<I", data, off + 136)[0]
        sizes.append(grid_size if codec == 0 else file_size)
        off += 176 + name_size
    if off > len(data):
        raise FogsimInputError(f"{where}: truncated NanoVDB file (grid names cut off)")
    need = off + sum(sizes) + (8 * count if codec else 0)
    if codec == 0 and need > len(data):
        raise FogsimInputError(f"{where}: truncated NanoVDB file ({len(data)} bytes; its grids need {need})")


def _load_grids(where: str, wp: Any) -> list[tuple[Any, Any]]:
    try:
        data = Path(where).read_bytes()
    except FileNotFoundError:
        raise FogsimInputError(f"{where}: no such file") from None
    except OSError as exc:
        raise FogsimInputError(f"{where}: unreadable ({exc.strerror or exc})") from None
    _check_container(where, data)
    try:
        vol = wp.Volume.load_from_nvdb(data, device="cpu")
        grids = []
        while vol is not None:
            grids.append((vol, vol.get_grid_info()))
            vol = vol.load_next_grid()
    except FogsimInputError:
        raise
    except Exception as exc:  # noqa: BLE001 - struct, zlib, Warp's RuntimeError of a damaged file
        raise FogsimInputError(f"{where}: not a readable NanoVDB file ({type(exc).__name__}: "
                               f"{' '.join(str(exc).split())})") from None
    return grids


def _u(buf: np.ndarray, fmt: str, off: int) -> tuple:
    return struct.unpack_from(fmt, buf, off)


def read_nanovdb_field(path: str | os.PathLike[str], fog: Any, *, grid: str | None = None,
                       up_axis: str = "z", scale_m: float = 1.0, max_voxels: int = MAX_VDB_VOXELS,
                       kind: str = "vdb"):
    """A :class:`~fogsim.physics.field.FogField` from the float grid ``grid`` (default
    ``"density"``) of a NanoVDB file (module docstring: the box, the axes, inactive voxels).

    ``fog`` is the reference :class:`~fogsim.physics.fog.Fog` (the extinction where the grid's
    value is 1). ``up_axis`` ``"z"`` (default) or ``"y"`` and ``scale_m`` (metres per file unit)
    map the file's world to fogsim's. Anything wrong (a missing or non-float grid, a rotated or
    frustum transform, an empty grid, a dense box over ``max_voxels``, a damaged file) is a
    one-line :class:`~fogsim.errors.FogsimInputError` naming the file; without Warp, a
    :class:`~fogsim.errors.FogsimDependencyError`.
    """
    from fogsim.physics.field import FogField, _check_fog

    where = str(path)
    _check_fog(fog)
    up, scale = _up(up_axis), _scale(scale_m)
    name = DEFAULT_GRID if grid is None else str(grid)
    wp = _warp()
    grids = _load_grids(where, wp)
    found = [(v, g) for v, g in grids if g.name == name]
    if not found:
        listed = ", ".join(f"{g.name!r} ({g.type_str})" for _, g in grids)
        raise FogsimInputError(f"{where}: no grid named {name!r}; the file has {listed} (grid=)")
    vol, info = found[0]
    if info.type_str != "float":
        raise FogsimInputError(f"{where}: grid {name!r} holds {info.type_str} values; expected a float "
                               "(fog density) grid")
    try:
        buf = vol.array().numpy()[: info.size_in_bytes]
        tree = _GRID_SIZE
        offs = _u(buf, "<4Q", tree)
        n_leaf = _u(buf, "<I", tree + 32)[0]
        root = tree + offs[3]
        lo_i = np.array(_u(buf, "<3i", root), np.int64)
        hi_i = np.array(_u(buf, "<3i", root + 12), np.int64)
        background = float(_u(buf, "<f", root + _ROOT_OFF_BACKGROUND)[0])
        mat = np.array(_u(buf, "<9d", _GRID_OFF_MAP + _MAP_OFF_MATD), np.float64).reshape(3, 3)
        vec = np.array(_u(buf, "<3d", _GRID_OFF_MAP + _MAP_OFF_VECD), np.float64)
        taper = _u(buf, "<d", _GRID_OFF_MAP + _MAP_OFF_TAPERD)[0]
    except struct.error as exc:
        raise FogsimInputError(f"{where}: grid {name!r} is damaged ({exc})") from None
    if (hi_i < lo_i).any():
        raise FogsimInputError(f"{where}: grid {name!r} has no active voxels")
    # the map: axis-aligned (a diagonal linear part), no frustum taper
    diag = np.diag(mat).copy()
    off_diag = mat - np.diag(diag)
    if not (np.isfinite(mat).all() and np.isfinite(vec).all() and math.isfinite(taper)):
        raise FogsimInputError(f"{where}: grid {name!r} has a non-finite index-to-world transform")
    if abs(taper - 1.0) > 1e-9:
        raise FogsimInputError(f"{where}: grid {name!r} has a frustum (tapered) transform; fogsim reads "
                               "axis-aligned grids only (resample it to a linear transform)")
    if (np.abs(diag) == 0).any() or np.abs(off_diag).max() > 1e-6 * np.abs(diag).max():
        raise FogsimInputError(f"{where}: grid {name!r} has a rotated or sheared index-to-world transform "
                               f"{mat.round(9).tolist()}; fogsim reads axis-aligned grids only "
                               "(resample it, e.g. with OpenVDB's resampleToMatch, to an axis-aligned one)")
    shape_i = hi_i - lo_i + 1  # (x, y, z) voxels
    if math.prod(int(s) for s in shape_i) > max_voxels:
        raise FogsimInputError(f"{where}: grid {name!r} spans {tuple(int(s) for s in shape_i)} voxels (x, y, z), "
                               f"more than {max_voxels} as a dense grid (max_voxels=)")
    if (shape_i < 2).any():
        raise FogsimInputError(f"{where}: grid {name!r} is {tuple(int(s) for s in shape_i)} voxels (x, y, z); "
                               "a fog field needs at least 2 on every axis")
    nx, ny, nz = (int(s) for s in shape_i)
    lookup, _ = _kernels(wp)
    out = wp.empty((nz, ny, nx), dtype=wp.float32, device="cpu")
    wp.launch(lookup, dim=(nz, ny, nx), inputs=[vol.id, int(lo_i[0]), int(lo_i[1]), int(lo_i[2]), out],
              device="cpu")
    dens = out.numpy()
    _mask_inactive(where, buf, tree + offs[0], n_leaf, lo_i, hi_i, dens, background)
    # the box of the voxel centres, grown by half a voxel (file world units)
    a = vec + diag * (lo_i - 0.5)
    b = vec + diag * (hi_i + 0.5)
    for ax in range(3):
        if diag[ax] < 0:  # a mirrored axis: store it ascending
            dens = np.flip(dens, axis=2 - ax)
    lo_w, hi_w = np.minimum(a, b), np.maximum(a, b)
    if up == "y":  # (x, y, z)_file -> (x, -z, y)_fogsim
        dens = dens.transpose(1, 0, 2)[:, ::-1, :]
        lo_w, hi_w = (np.array([lo_w[0], -hi_w[2], lo_w[1]]), np.array([hi_w[0], -lo_w[2], hi_w[1]]))
    dens = np.ascontiguousarray(dens, np.float32)
    if not np.isfinite(dens).all():
        raise FogsimInputError(f"{where}: grid {name!r} contains NaN or inf")
    if (dens < 0).any():
        raise FogsimInputError(f"{where}: grid {name!r} contains negative densities (min {float(dens.min()):g})")
    try:
        return FogField(fog, dens, tuple((lo_w * scale).tolist()), tuple((hi_w * scale).tolist()), kind=kind)
    except FogsimInputError as exc:
        raise FogsimInputError(f"{where}: {exc}") from None


def _mask_inactive(where: str, buf: np.ndarray, leaf0: int, n_leaf: int, lo_i: np.ndarray, hi_i: np.ndarray,
                   dens: np.ndarray, background: float) -> None:
    """Set the inactive voxels of the leaves (their value masks) inside the box to the background."""
    if n_leaf == 0:
        return
    end = leaf0 + n_leaf * _FLOAT_LEAF
    if leaf0 < _GRID_SIZE + _TREE_SIZE or end > buf.size:
        raise FogsimInputError(f"{where}: the grid's leaf nodes lie outside its buffer (a damaged file)")
    leaves = buf[leaf0:end].reshape(n_leaf, _FLOAT_LEAF)
    masks = leaves[:, _LEAF_OFF_VALUE_MASK:_LEAF_OFF_VALUE_MASK + 64]
    partial = np.flatnonzero((masks != 0xFF).any(axis=1))
    if partial.size == 0:
        return
    local = np.arange(512)
    lxyz = np.stack([local >> 6, (local >> 3) & 7, local & 7], axis=1)  # NanoVDB leaf offset order
    for s in range(0, partial.size, _LEAF_CHUNK):
        sel = partial[s:s + _LEAF_CHUNK]
        origin = leaves[sel, :12].copy().view("<i4").astype(np.int64) & ~7  # bbox min -> origin
        off = np.unpackbits(masks[sel], axis=1, bitorder="little") == 0  # (L, 512) inactive
        li, vi = np.nonzero(off)
        ijk = origin[li] + lxyz[vi]
        inside = ((ijk >= lo_i) & (ijk <= hi_i)).all(axis=1)
        ijk = ijk[inside] - lo_i
        dens[ijk[:, 2], ijk[:, 1], ijk[:, 0]] = background


def write_nanovdb_field(field: Any, path: str | os.PathLike[str], *, grid: str = DEFAULT_GRID,
                        up_axis: str = "z", scale_m: float = 1.0, codec: str = "zip") -> Path:
    """Write a :class:`~fogsim.physics.field.FogField`'s relative density as a NanoVDB float grid
    named ``grid`` (module docstring), atomically; :func:`read_nanovdb_field` with the same
    ``up_axis`` and ``scale_m`` reads it back. ``codec``: ``"zip"`` (default) or ``"none"``."""
    from fogsim.io.atomic import atomic_path
    from fogsim.physics.field import FogField

    if not isinstance(field, FogField):
        raise FogsimInputError(f"field: expected a FogField, got {type(field).__name__}")
    up, scale = _up(up_axis), _scale(scale_m)
    name = str(grid).encode("ascii", "replace")
    if not 0 < len(name) < _NAME_SIZE:
        raise FogsimInputError(f"grid={grid!r}: expected a name of 1 to {_NAME_SIZE - 1} characters")
    if codec not in ("zip", "none"):
        raise FogsimInputError(f"codec={codec!r}: expected 'zip' or 'none'")
    lo = np.asarray(field.bounds_min_m, np.float64) / scale
    hi = np.asarray(field.bounds_max_m, np.float64) / scale
    dens = field.density
    if up == "y":  # fogsim (x, y, z) -> file (x, z, -y); file dens (Z, Y, X) = (-y, z, x)
        dens = dens.transpose(1, 0, 2)[::-1, :, :]
        lo, hi = np.array([lo[0], lo[2], -hi[1]]), np.array([hi[0], hi[2], -lo[1]])
    dens = np.ascontiguousarray(dens, np.float32)
    nz, ny, nx = dens.shape
    n_xyz = np.array([nx, ny, nz])
    vox = (hi - lo) / n_xyz
    origin = lo + 0.5 * vox  # world position of voxel (0, 0, 0)'s centre
    wp = _warp()
    _, store = _kernels(wp)
    vol = wp.Volume.allocate(min=[0, 0, 0], max=[nx - 1, ny - 1, nz - 1], voxel_size=tuple(vox.tolist()),
                             bg_value=0.0, translation=tuple(origin.tolist()), device="cpu")
    wp.launch(store, dim=(nz, ny, nx), inputs=[vol.id, wp.array(dens, dtype=wp.float32, device="cpu")],
              device="cpu")
    buf = np.array(vol.array().numpy(), np.uint8)  # a copy to finish: name, active box, double map
    _finish_grid(buf, name, n_xyz, origin, vox)
    out = wp.Volume(wp.array(buf, dtype=wp.uint8, device="cpu"))
    with atomic_path(path) as tmp:
        out.save_to_nvdb(str(tmp), codec=codec)
    return Path(path)


def _finish_grid(buf: np.ndarray, name: bytes, n_xyz: np.ndarray, origin: np.ndarray, vox: np.ndarray) -> None:
    """Warp allocates whole 8^3 leaves, all active, and leaves the grid unnamed: name it, make only
    the field's voxels [0, n) active (leaf masks, node and root boxes, voxel count, world box) and
    store the map in double precision."""
    raw = buf.data.cast("B")
    struct.pack_into(f"<{_NAME_SIZE}s", raw, _GRID_OFF_NAME, name)
    mat = np.diag(vox).ravel()
    struct.pack_into("<9d", raw, _GRID_OFF_MAP + _MAP_OFF_MATD, *mat)
    struct.pack_into("<9d", raw, _GRID_OFF_MAP + _MAP_OFF_MATD + 72, *np.diag(1.0 / vox).ravel())
    struct.pack_into("<3d", raw, _GRID_OFF_MAP + _MAP_OFF_VECD, *origin)
    hi = n_xyz - 1
    tree = _GRID_SIZE
    offs = struct.unpack_from("<4Q", raw, tree)
    counts = struct.unpack_from("<3I", raw, tree + 32)
    for level, size in ((1, _FLOAT_LOWER), (2, _FLOAT_UPPER)):  # internal nodes: clip their boxes
        for i in range(counts[level]):
            a = tree + offs[level] + i * size
            top = np.minimum(np.array(struct.unpack_from("<3i", raw, a + 12)), hi)
            struct.pack_into("<3i", raw, a + 12, *top.tolist())
    n_leaf = counts[0]
    leaves = buf[tree + offs[0]: tree + offs[0] + n_leaf * _FLOAT_LEAF].reshape(n_leaf, _FLOAT_LEAF)
    origin_l = leaves[:, :12].copy().view("<i4").astype(np.int64)
    local = np.arange(512)
    lxyz = np.stack([local >> 6, (local >> 3) & 7, local & 7], axis=1)
    active = ((origin_l[:, None, :] + lxyz[None, :, :]) <= hi).all(axis=2)  # (L, 512)
    leaves[:, _LEAF_OFF_VALUE_MASK:_LEAF_OFF_VALUE_MASK + 64] = np.packbits(active, axis=1, bitorder="little")
    leaves[:, 12:15] = (np.minimum(origin_l + 7, hi) - origin_l).astype(np.uint8)  # bbox dif
    root = tree + offs[3]
    struct.pack_into("<6i", raw, root, 0, 0, 0, *hi.tolist())
    struct.pack_into("<Q", raw, tree + _TREE_OFF_VOXEL_COUNT, int(np.prod(n_xyz)))
    struct.pack_into("<6d", raw, _GRID_OFF_WORLD_BBOX, *origin, *(origin + vox * n_xyz))


__all__ = ["DEFAULT_GRID", "MAX_VDB_VOXELS", "read_nanovdb_field", "write_nanovdb_field"]
