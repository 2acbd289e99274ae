"""Depth and disparity readers with explicit units.

Supported inputs (``read_depth``):

* ``.npy`` / ``.npz`` metric arrays (float, metres; integers with ``scale_m``). ``npz``: the ``key`` given, else the first of
  ``depth``, ``depth_map``, ``distance``, else the only array.
* 16-bit PNG / TIFF with a stated scale, ``scale_m`` metres per unit (KITTI depth PNGs: 1/256,
  with 0 = no measurement).
* float TIFF (32- or 64-bit samples): metres, read as float arrays are (the same rule, 0 = 0 m).
* OpenEXR (``.exr``, channel ``Z``/``Y``/``R``/``depth``/``distance`` or the only one) through
  the maintained ``OpenEXR`` package (extra ``fogsim[exr]``); a channel named ``distance`` (as
  ``fogsim render`` writes) reads as ray distance (``DepthMap.kind``).
* Cityscapes disparity PNG + camera JSON: see :func:`read_cityscapes_disparity`.

A depth that does not look metric is refused unless the caller states its scale: an 8-bit
image, integer values (a 16-bit image, an integer array or EXR channel), or float values all
within [0, 1] (typical of normalised or inverse "depth"), whatever the file format.

Arrays of any real numeric type are accepted (float16/32/64, integers, either byte order, C or
Fortran order) and returned as native, C-contiguous float64; integer arrays and integer EXR
channels, like 16-bit PNGs, only with their stated scale (metres per unit: depth cameras store
millimetres); boolean, complex, object, structured
or date arrays, and shapes other than (H, W) or (H, W, 1), are refused with a one-line
:class:`~fogsim.errors.FogsimInputError`. Every reader checks the declared size against the image
pixel limit (:data:`fogsim.io.images.MAX_IMAGE_PIXELS`, ``$FOGSIM_MAX_IMAGE_PIXELS`` or the
``max_pixels=`` keyword) before decoding, so a small file declaring a huge array is refused
without allocating it.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.camera.geometry import cityscapes_disparity_to_depth
from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimDependencyError, FogsimInputError
from fogsim.io.images import (
    _existing,
    check_image_pixels,
    max_image_pixels,
    read_exr_channels,
    read_image_raw,
)
from fogsim.io.npy import check_real_dtype, quiet_nans, read_npy_header

_NPZ_KEYS = ("depth", "depth_map", "distance", "z")


@dataclass(frozen=True)
class DepthMap:
    """A metric depth map and what is known about it.

    Attributes
    ----------
    depth_m : ndarray (H, W) float64
        Metres; ``inf`` for sky / infinitely far; NaN where unknown (see ``invalid``).
    invalid : ndarray (H, W) bool
        Pixels without a measurement (to be filled before fogging).
    source : str
        Where it came from (file name and conversion), for manifests.
    kind : str or None
        What the file says the values are, where it says so: ``"distance"`` for an ``.npz``
        member or an EXR channel named ``distance`` (what ``fogsim render`` writes), ``"z"`` for
        an ``.npz`` member named ``z``; None otherwise, an EXR ``Z`` channel included (third-party
        tools store z-depth or ray distance there alike; the caller's ``depth_kind`` decides).
    """

    depth_m: np.ndarray
    invalid: np.ndarray
    source: str
    kind: str | None = None

    def resolved_kind(self, depth_kind: str, depth_kind_given: bool) -> str:
        """The depth kind to use: the one the user gave, else the file's own (an ``.npz``
        member or EXR channel named ``distance`` holds ray distances), else ``depth_kind``
        (the default)."""
        if depth_kind_given or self.kind is None:
            return depth_kind
        return self.kind


def _check_array_header(where: str, what: str, shape: tuple[int, ...], dtype: np.dtype,
                        max_pixels: int | None, channels: tuple[int, ...] = (1,),
                        plane: bool = True) -> None:
    check_real_dtype(where, what, dtype)
    ok_shape = (plane and len(shape) == 2) or (len(shape) == 3 and shape[2] in channels)
    if not ok_shape:
        shapes = (["(H, W)"] if plane else []) + ["(H, W, " + "|".join(str(c) for c in channels) + ")"]
        raise FogsimInputError(f"{where}: expected a {' or '.join(shapes)} {what} array, got shape "
                               f"{shape}")
    if shape[0] < 1 or shape[1] < 1:
        raise FogsimInputError(f"{where}: {what} array is empty (shape {shape})")
    check_image_pixels(where, f"{what} array", (shape[1], shape[0]), max_pixels)


def read_array(path: str | os.PathLike[str], what: str = "depth", *, key: str | None = None,
               keys: tuple[str, ...] = (), key_option: str = "--depth-key",
               channels: tuple[int, ...] = (1,), max_pixels: int | None = None,
               plane: bool = True) -> tuple[np.ndarray, str]:
    """Read an (H, W) (or (H, W, C) for C in ``channels``; only those when ``plane`` is False)
    real numeric array from ``.npy``/``.npz``.

    The header is validated first (dtype, shape, the pixel limit), so a hostile file is refused
    before its data are read or decompressed. Returns the array in native byte order and C order
    (dtype kept: callers convert) and the name of the ``.npz`` member read (``""`` for ``.npy``).
    ``npz``: the member ``key``, else the first of ``keys`` present, else the only array.
    """
    p = _existing(path, what)
    max_image_pixels(max_pixels)
    suffix = p.suffix.lower()
    if suffix == ".npz":
        import zipfile

        try:
            zf = zipfile.ZipFile(p)
        except (zipfile.BadZipFile, OSError, ValueError) as exc:
            raise FogsimInputError(f"{p}: cannot read .npz ({exc})") from None
        with zf:
            members = {n[:-4]: n for n in zf.namelist() if n.endswith(".npy")}
            names = list(members)
            if key is not None:
                if key not in members:
                    raise FogsimInputError(f"{p}: no array {key!r}; it has {names}")
                name = key
            else:
                cands = [k for k in keys if k in members]
                if cands:
                    name = cands[0]
                elif len(names) == 1:
                    name = names[0]
                elif not names:
                    raise FogsimInputError(f"{p}: .npz holds no array")
                else:
                    raise FogsimInputError(f"{p}: several arrays {names}; say which with {key_option}")
            where = f"{p}[{name}]"
            try:
                with zf.open(members[name]) as f:
                    shape, dtype, _ = read_npy_header(f, where)
                _check_array_header(where, what, shape, dtype, max_pixels, channels, plane)
                with zf.open(members[name]) as f, warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    raw = np.lib.format.read_array(f, allow_pickle=False)
            except FogsimInputError:
                raise
            except Exception as exc:  # noqa: BLE001 - truncated or corrupt member
                raise FogsimInputError(f"{where}: cannot read array ({' '.join(str(exc).split())})") from None
    else:
        name = ""
        try:
            with open(p, "rb") as f:
                shape, dtype, _ = read_npy_header(f, str(p))
        except OSError as exc:
            raise FogsimInputError(f"{p}: cannot read ({exc.strerror or exc})") from None
        _check_array_header(str(p), what, shape, dtype, max_pixels, channels, plane)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                raw = np.load(p, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - truncated data
            raise FogsimInputError(f"{p}: cannot read numpy file ({' '.join(str(exc).split())})") from None
    raw = np.asarray(raw)
    if raw.shape != shape or raw.dtype != dtype:  # pragma: no cover - header and data disagree
        raise FogsimInputError(f"{p}: array header and data disagree")
    if not raw.dtype.isnative:
        raw = raw.astype(raw.dtype.newbyteorder("="))
    return quiet_nans(np.ascontiguousarray(raw)), name


def _check_metric(d: np.ndarray, path: str, scale_given: bool) -> None:
    finite = d[np.isfinite(d) & (d > 0)]
    if finite.size == 0:
        if (d == 0).any() and not np.isposinf(d).any():
            raise FogsimInputError(f"{path}: every depth value is 0 (or invalid); expected metres > 0 "
                                   "(a blank or wrongly scaled depth map?)")
        return
    if not scale_given and float(finite.max()) <= 1.0:
        raise FogsimInputError(
            f"{path}: depth values all lie in [0, 1] (max {finite.max():.3g}); this looks like "
            "normalised or relative depth, not metres. State its scale (--depth-scale M, metres "
            "per unit) if it really is metric")


def _grey_or_refuse(p: Path, rgb: list) -> None:
    """A depth EXR with R, G and B channels is a depth only if they are equal (a grey image):
    a colour EXR read as metres from its R channel would be silently wrong."""
    r = np.asarray(rgb[0])
    if r.shape == np.shape(rgb[1]) == np.shape(rgb[2]) and all(
            np.array_equal(r, np.asarray(c), equal_nan=True) for c in rgb[1:]):
        return
    raise FogsimInputError(f"{p}: an RGB colour EXR (R, G and B differ), not a depth map; expected "
                           "a depth channel (Z, Y, depth, or R alone)")


def _integer_needs_scale(p: Path, dtype: np.dtype, scale_m: float | None, what: str) -> None:
    """Integer depth is a count of some unit (millimetres from RGB-D cameras, 1/256 m in KITTI),
    not metres: refused without its stated scale, as 16-bit PNG depth is."""
    if scale_m is None and dtype.kind in "iu":
        raise FogsimInputError(f"{p}: a {dtype} depth {what} needs its scale in metres per unit "
                               "(--depth-scale): 0.001 for millimetres, 1 for whole metres")


def _read_exr(p: Path, max_pixels: int | None = None,
              scale_m: float | None = None) -> tuple[np.ndarray, str | None]:
    """The depth channel of an EXR and its kind (``"distance"`` for a channel named
    ``distance``, else None: a ``Z`` channel holds z-depth or ray distance depending on the tool
    that wrote it)."""
    channels = read_exr_channels(p, "depth EXR", max_pixels=max_pixels)
    chosen = None
    name = None
    for candidate in ("Z", "Y", "R", "depth", "distance"):
        if candidate in channels:
            name, chosen = candidate, channels[candidate]
            break
    if chosen is not None and name == "R" and "G" in channels and "B" in channels:
        _grey_or_refuse(p, [channels["R"], channels["G"], channels["B"]])
    if chosen is None and len(channels) == 1:
        name, chosen = next(iter(channels.items()))
    if chosen is None and ("RGB" in channels or "RGBA" in channels):
        chosen = channels["RGB" if "RGB" in channels else "RGBA"]
    if chosen is None:
        raise FogsimInputError(f"{p}: EXR has channels {sorted(channels)}; expected Z, Y or R")
    raw = chosen
    if raw.ndim == 3:
        if raw.shape[-1] >= 3:
            _grey_or_refuse(p, [raw[..., 0], raw[..., 1], raw[..., 2]])
        raw = raw[..., 0]
    if raw.ndim != 2 or raw.dtype.kind not in "fiu":
        raise FogsimInputError(f"{p}: expected a single-channel numeric EXR depth, got {raw.dtype} "
                               f"{raw.shape}")
    _integer_needs_scale(p, raw.dtype, scale_m, "EXR channel")
    kind = "distance" if name == "distance" else None
    return np.ascontiguousarray(quiet_nans(raw), dtype=np.float64), kind


#: Channel names :func:`write_exr_depth` writes: ``Z`` (kind unstated: the reader's caller
#: decides z-depth vs distance) or ``distance`` (ray distance; :func:`read_depth` reports
#: ``kind="distance"``).
EXR_DEPTH_CHANNELS = ("Z", "distance")


def write_exr_depth(path: str | os.PathLike[str], depth_m: np.ndarray, *, channel: str = "Z") -> Path:
    """Write a float32 single-channel depth EXR (needs ``fogsim[exr]``), atomically.

    ``depth_m`` is an (H, W) (or (H, W, 1)) real array of at least 1 x 1 pixels: metres >= 0,
    ``+inf`` for sky and NaN for "no measurement" (as :func:`read_depth` reads them back);
    negative values, ``-inf`` and finite values beyond float32 (they would be stored as inf) are
    refused with a one-line :class:`~fogsim.errors.FogsimInputError`, and nothing is written.

    ``channel`` names the EXR channel (:data:`EXR_DEPTH_CHANNELS`): ``"Z"`` (default; states no
    kind, as in most tools' depth EXRs) or ``"distance"`` for camera-to-point ray distances
    ``d = z * |K^-1 [u, v, 1]^T|`` (read back with ``DepthMap.kind == "distance"``, so
    ``fogsim image --depth`` needs no ``--depth-kind distance``).
    """
    from fogsim.io.atomic import atomic_path

    if channel not in EXR_DEPTH_CHANNELS:
        raise FogsimInputError(f"{path}: channel={channel!r}: expected one of "
                               f"{', '.join(EXR_DEPTH_CHANNELS)}")

    try:
        import OpenEXR
    except ImportError:  # pragma: no cover
        raise FogsimDependencyError("writing EXR needs the OpenEXR package: pip install 'fogsim[exr]'") from None
    d = np.asarray(depth_m)
    where = f"{path}: depth_m"
    check_real_dtype(where, "depth", d.dtype)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.ndim != 2 or d.shape[0] < 1 or d.shape[1] < 1:
        raise FogsimInputError(f"{where}: expected an (H, W) depth map of at least 1x1 pixels, got "
                               f"shape {d.shape}")
    d = d.astype(np.float64, copy=False)
    with np.errstate(invalid="ignore"):
        neg = d < 0
    if neg.any():
        raise FogsimInputError(f"{where}: {int(neg.sum())} negative values (min {float(np.nanmin(d)):g}); "
                               "expected metres >= 0 (inf for sky, NaN for no measurement)")
    top = float(np.finfo(np.float32).max)
    big = np.isfinite(d) & (d > top)
    if big.any():
        raise FogsimInputError(f"{where}: values up to {float(d[big].max()):.3g} m exceed float32 "
                               f"(at most {top:.3g}); EXR stores float32 depth")
    with atomic_path(path) as tmp:
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        with OpenEXR.File(header, {channel: np.ascontiguousarray(d, dtype=np.float32)}) as f:
            f.write(str(tmp))
    return Path(path)


def check_depth_scale(scale_m: Any, name: str = "depth scale") -> float:
    """A depth scale (metres per stored unit): a finite real number > 0, not a bool; one-line
    error naming ``name`` otherwise."""
    number = isinstance(scale_m, (int, float, np.number)) and not isinstance(scale_m, (bool, np.bool_))
    if not (number and np.isfinite(scale_m) and scale_m > 0):
        sep = " " if name.startswith("-") else "="
        raise FogsimInputError(f"{name}{sep}{scale_m!r}: expected metres per unit, a finite number > 0")
    return float(scale_m)


def read_depth(path: str | os.PathLike[str], *, scale_m: float | None = None,
               key: str | None = None, invalid_value: float | None = None,
               max_pixels: int | None = None) -> DepthMap:
    """Read a metric depth map (see the module docstring for formats).

    Parameters
    ----------
    path : path
        ``.npy``, ``.npz``, ``.png`` / ``.tif`` (16-bit; TIFF also float), ``.exr``.
    scale_m : float, optional
        Metres per stored unit. Required for integer PNG/TIFF images and for integer arrays or EXR
        channels; for float arrays and float TIFFs it multiplies the values (and states that
        values in [0, 1] are meant).
    key : str, optional
        Array name in an ``.npz`` (refused for any other format).
    invalid_value : float, optional
        Stored value meaning "no measurement" (default: 0 for integer PNG/TIFF images, none for
        float arrays and float TIFFs; NaN is always invalid).
    max_pixels : int, optional
        Largest accepted H x W (default :data:`fogsim.io.images.MAX_IMAGE_PIXELS` or
        ``$FOGSIM_MAX_IMAGE_PIXELS``; 0 = no limit), checked on the header before decoding.

    Returns
    -------
    DepthMap
        ``depth_m`` is native, C-contiguous float64 whatever the stored dtype, byte order or
        memory order.
    """
    p = _existing(path, "depth")
    suffix = p.suffix.lower()
    kind = None
    if scale_m is not None:
        check_depth_scale(scale_m)
    if key is not None and suffix != ".npz":  # a key that is silently ignored hides a mistake
        raise FogsimInputError(f"{p}: key={key!r}: only an .npz holds named arrays "
                               "(drop --depth-key for this file)")
    if suffix in (".npy", ".npz"):
        raw, name = read_array(p, "depth", key=key, keys=_NPZ_KEYS, max_pixels=max_pixels)
        if raw.ndim == 3:
            raw = raw[..., 0]
        _integer_needs_scale(p, raw.dtype, scale_m, "array")
        d = np.ascontiguousarray(raw, dtype=np.float64)
        src = f"{p.name}{f'[{name}]' if name else ''} (array)"
        kind = {"distance": "distance", "z": "z"}.get(name)
    elif suffix in (".png", ".tif", ".tiff"):
        raw = read_image_raw(p, "depth", max_pixels=max_pixels)
        if raw.ndim != 2:
            raise FogsimInputError(f"{p}: expected a single-channel depth image, got shape {raw.shape}")
        if raw.dtype.kind == "f":  # a float TIFF: metres, under the rule of float arrays
            d = np.ascontiguousarray(quiet_nans(raw), dtype=np.float64)
            scaled = f" x {scale_m:g} m" if scale_m is not None else ""
            src = f"{p.name} ({raw.dtype} image{scaled})"
        else:
            if raw.dtype == np.uint8 and scale_m is None:
                raise FogsimInputError(f"{p}: 8-bit depth image is not metric depth; give its scale "
                                       "(--depth-scale) if it is, or use a 16-bit / float depth")
            if scale_m is None:
                raise FogsimInputError(f"{p}: a {raw.dtype} depth image needs its scale in metres per "
                                       "unit (--depth-scale), e.g. 0.00390625 (1/256) for KITTI")
            d = np.ascontiguousarray(raw, dtype=np.float64)
            if invalid_value is None:
                invalid_value = 0.0
            src = f"{p.name} ({raw.dtype} x {scale_m:g} m)"
    elif suffix == ".exr":
        d, kind = _read_exr(p, max_pixels, scale_m)
        src = f"{p.name} (EXR)"
    else:
        raise FogsimInputError(f"{p}: unsupported depth format {suffix!r}; expected .npy, .npz, "
                               ".png / .tif (16-bit with --depth-scale, or a float TIFF) or .exr")
    invalid = np.isnan(d)
    if invalid_value is not None:
        invalid |= d == invalid_value
    if scale_m is not None:
        d = d * scale_m
    if (d[~invalid] < 0).any():
        raise FogsimInputError(f"{p}: contains negative depth (min {np.nanmin(d):g}); expected metres >= 0")
    _check_metric(np.where(invalid, np.nan, d), str(p), scale_m is not None)
    d = d.copy()
    d[invalid] = np.nan
    return DepthMap(depth_m=d, invalid=invalid, source=src, kind=kind)


def read_kitti_depth_png(path: str | os.PathLike[str], *, max_pixels: int | None = None) -> DepthMap:
    """KITTI depth benchmark PNG: uint16, depth = value / 256 m, 0 = no measurement."""
    return read_depth(path, scale_m=1.0 / 256.0, invalid_value=0.0, max_pixels=max_pixels)


#: The fields of each camera JSON layout :func:`read_camera_json` checks for unknown keys.
_FOGSIM_CAMERA_KEYS = ("fx", "fy", "cx", "cy", "pixel_origin", "baseline_m", "width", "height")
_CITYSCAPES_INTRINSIC_KEYS = ("fx", "fy", "u0", "v0")
_CITYSCAPES_EXTRINSIC_KEYS = ("baseline", "x", "y", "z", "yaw", "pitch", "roll")


def read_camera_json(path: str | os.PathLike[str]) -> Intrinsics:
    """Intrinsics from a camera JSON: Cityscapes, Synscapes or fogsim's own format.

    * Cityscapes: ``{"extrinsic": {"baseline": B}, "intrinsic": {"fx", "fy", "u0", "v0"}}``;
    * Synscapes: ``{"camera": {"intrinsic": {"fx", "fy", "u0", "v0", "resx", "resy"}}}``;
    * fogsim: ``{"fx", "fy", "cx", "cy", "pixel_origin"?, "baseline_m"?, "width"?, "height"?}``.

    A field the layout does not define is refused (a typo such as ``baseline`` for
    ``baseline_m`` would otherwise be dropped without a word), in fogsim's layout and in the
    Cityscapes ``intrinsic`` (fx, fy, u0, v0) and ``extrinsic`` (baseline, x, y, z, yaw, pitch,
    roll) objects; Synscapes metadata files are not checked (they hold much else). Focal lengths
    must lie in :data:`fogsim.camera.intrinsics.FOCAL_RANGE_PX`.

    Cityscapes and Synscapes principal points are taken as 1-based (``pixel_origin=1``), the
    convention under which their reference code uses them.
    """
    p = _existing(path, "camera JSON")
    try:
        obj = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FogsimInputError(f"{p}: not valid JSON ({exc})") from None
    except RecursionError:
        raise FogsimInputError(f"{p}: not a camera JSON (nested too deeply to read)") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise FogsimInputError(f"{p}: not valid camera JSON ({' '.join(str(exc).split())[:200]})") from None

    def known(d: Any, allowed: tuple[str, ...], where: str) -> None:
        """Refuse keys the layout does not define (a typo would be dropped without a word)."""
        if isinstance(d, dict):
            extra = sorted(str(k) for k in d if k not in allowed)
            if extra:
                raise FogsimInputError(f"{p}: camera JSON has unknown field(s) "
                                       f"{', '.join(where + k for k in extra)}; known here: "
                                       f"{', '.join(where + k for k in allowed)}")

    def num(d: Any, key: str, where: str, default: Any = None) -> Any:
        """A real number field (not a bool, a string or a list); ``default`` when absent."""
        if not isinstance(d, dict):
            raise FogsimInputError(f"{p}: {where.rstrip('.') or 'the top level'}={d!r}: expected a JSON object")
        if key not in d or d[key] is None:
            if default is not None:
                return default
            raise FogsimInputError(f"{p}: camera JSON lacks a field: {where}{key}")
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise FogsimInputError(f"{p}: camera JSON has a bad value: {where}{key}={v!r}, expected a number")
        try:
            return float(v)
        except OverflowError:  # an integer beyond float range
            raise FogsimInputError(f"{p}: camera JSON has a bad value: {where}{key} is a "
                                   f"{len(str(abs(v)))}-digit integer, too large for a number "
                                   "of pixels or metres") from None

    def whole(d: dict, key: str, where: str, allowed: tuple | None = None) -> int | None:
        """An optional whole-number field (a size or the pixel origin)."""
        v = d.get(key)
        if v is None:
            return None
        if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 2 ** 31:
            raise FogsimInputError(f"{p}: camera JSON has a bad value: {where}{key} is too large "
                                   "(expected a whole number of pixels)")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not float(v).is_integer() \
                or (allowed is not None and int(v) not in allowed) or (allowed is None and v < 1):
            want = f"one of {', '.join(map(str, allowed))}" if allowed else "a whole number of pixels >= 1"
            raise FogsimInputError(f"{p}: camera JSON has a bad value: {where}{key}={v!r}, expected {want}")
        return int(v)

    try:
        if isinstance(obj, dict) and isinstance(obj.get("camera"), dict) and "intrinsic" in obj["camera"]:
            k = obj["camera"]["intrinsic"]
            w = "camera.intrinsic."
            # Synscapes metadata carry many other fields (scene, instance, ...): none is refused
            return Intrinsics(fx=num(k, "fx", w), fy=num(k, "fy", w), cx=num(k, "u0", w),
                              cy=num(k, "v0", w), pixel_origin=1,
                              width=whole(k, "resx", w), height=whole(k, "resy", w))
        if isinstance(obj, dict) and "intrinsic" in obj:
            k = obj["intrinsic"]
            ext = obj.get("extrinsic")
            if ext is not None and not isinstance(ext, dict):
                raise FogsimInputError(f"{p}: extrinsic={ext!r}: expected a JSON object "
                                       "(with the stereo baseline)")
            # Cityscapes camera files hold exactly these (other top-level keys, such as the
            # "fogsim" block of rendered frames, are left alone)
            known(k, _CITYSCAPES_INTRINSIC_KEYS, "intrinsic.")
            known(ext, _CITYSCAPES_EXTRINSIC_KEYS, "extrinsic.")
            base = None if ext is None or ext.get("baseline") is None else num(ext, "baseline", "extrinsic.")
            fx = num(k, "fx", "intrinsic.")
            return Intrinsics(fx=fx, fy=num(k, "fy", "intrinsic.", fx), cx=num(k, "u0", "intrinsic."),
                              cy=num(k, "v0", "intrinsic."), pixel_origin=1, baseline_m=base)
        if isinstance(obj, dict) and "fx" in obj:
            known(obj, _FOGSIM_CAMERA_KEYS, "")
            fx = num(obj, "fx", "")
            base = None if obj.get("baseline_m") is None else num(obj, "baseline_m", "")
            return Intrinsics(fx=fx, fy=num(obj, "fy", "", fx), cx=num(obj, "cx", ""), cy=num(obj, "cy", ""),
                              pixel_origin=whole(obj, "pixel_origin", "", (0, 1)) or 0,
                              baseline_m=base, width=whole(obj, "width", ""),
                              height=whole(obj, "height", ""))
    except FogsimInputError as exc:
        msg = str(exc)
        raise FogsimInputError(msg if msg.startswith(str(p)) else f"{p}: {msg}") from None
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise FogsimInputError(f"{p}: camera JSON lacks a field or has a bad value "
                               f"({' '.join(str(exc).split())[:200]})") from None
    raise FogsimInputError(f"{p}: unknown camera JSON layout; expected Cityscapes "
                           "(intrinsic.fx/u0/v0), Synscapes (camera.intrinsic) or {fx, fy, cx, cy}")


def read_cityscapes_disparity(path: str | os.PathLike[str], intrinsics: Intrinsics, *,
                              max_pixels: int | None = None) -> DepthMap:
    """Cityscapes disparity PNG -> z-depth: p = 0 invalid, p = 1 valid infinity, z = B fx 256/(p-1)."""
    raw = read_image_raw(path, "disparity", max_pixels=max_pixels)
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise FogsimInputError(f"{path}: expected a 16-bit single-channel Cityscapes disparity PNG, "
                               f"got {raw.dtype} {raw.shape}")
    depth, invalid = cityscapes_disparity_to_depth(raw, intrinsics)
    depth = depth.copy()
    depth[invalid] = np.nan
    return DepthMap(depth_m=depth, invalid=invalid, source=f"{Path(path).name} (Cityscapes disparity)")
