"""Folders of foggy images: one report row per image (MOR, beta, interval, airlight, FADE density),
the ground truth from a CSV/JSON table or a fogsim run manifest, and a plot of estimated vs true
MOR (``docs/estimate.md#folders-and-reports``)."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError

#: Columns of a report, in order.
REPORT_COLUMNS = ("file", "mor_m", "beta_per_m", "beta_ci_low", "beta_ci_high", "mor_ci_low",
                  "mor_ci_high", "airlight_r", "airlight_g", "airlight_b", "space", "method",
                  "n_pixels", "residual", "flags", "fade_density", "true_mor_m", "mor_error", "error")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")
#: Linear-light image files that ``method="directional"`` also reads (:func:`read_directional_image`).
LINEAR_SUFFIXES = (".exr",)
#: The flag of a report row whose optional FADE density failed (e.g. an image smaller than two
#: 8 x 8 patches) next to a fit that succeeded: the row keeps its estimate, ``fade_density`` is empty.
FADE_FAILED = "fade_failed"
#: Relative tolerance within which a truth record's MOR and beta columns state the same density
#: (1 %: printed values such as MOR 150 m with beta 0.01997 /m, or 300 m with 0.01, agree).
TRUTH_RTOL = 0.01
_TRUTH_KEYS = ("mor_m", "mor", "visibility_m", "beta_per_m", "beta", "sigma_t_per_m")
_FILE_KEYS = ("file", "image", "path", "frame", "name")


# ---------------------------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------------------------

def distance_from_depth(depth_m: np.ndarray, intrinsics: Any | None, kind: str = "z") -> np.ndarray:
    """Ray distance from a depth map that may hold NaN (unknown) and inf (sky): ``kind="z"``
    multiplies by :func:`fogsim.camera.geometry.distance_factor` (needs intrinsics),
    ``"distance"`` passes it through."""
    d = np.asarray(depth_m, np.float64)
    if kind == "distance":
        return d
    if kind != "z":
        raise FogsimInputError(f"depth_kind={kind!r}: expected 'z' or 'distance'")
    if intrinsics is None:
        raise FogsimInputError("depth: z-depth needs the camera intrinsics (--camera or "
                               "--intrinsics) to become ray distance; or say the values are "
                               "distances (--depth-kind distance)")
    from fogsim.camera.geometry import distance_factor

    intrinsics.check_shape(d.shape, "depth")
    with np.errstate(invalid="ignore"):
        return d * distance_factor(d.shape, intrinsics)


# ---------------------------------------------------------------------------------------------
# ground truth
# ---------------------------------------------------------------------------------------------

def _number(rec: dict, key: str, where: str) -> float | None:
    """``rec[key]`` as a float; None when absent (missing, JSON null, an empty CSV cell)."""
    v = rec.get(key)
    if v is None or (isinstance(v, str) and not v.strip()):
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise FogsimInputError(f"{where}: {key}={v!r} is not a number")
    try:
        return float(v)
    except ValueError:
        raise FogsimInputError(f"{where}: {key}={v!r} is not a number") from None


def _mor_of(rec: dict, where: str) -> float | None:
    """The MOR a truth record states (None when it states none: every truth column missing,
    empty or null). A record with several truth columns must state one density: values that
    differ by more than :data:`TRUTH_RTOL` (relative) are refused, naming the record."""
    from fogsim.physics.visibility import extinction_to_mor, mor_to_extinction

    found: list[tuple[str, float]] = []
    for k in _TRUTH_KEYS:
        v = _number(rec, k, where)
        if v is None:
            continue
        if not (math.isfinite(v) and v > 0):
            raise FogsimInputError(f"{where}: {k}={v!r}: expected a value > 0")
        if k in ("mor_m", "mor"):
            found.append((f"{k}={v:g}", v))
        elif k == "visibility_m":
            c = _number(rec, "contrast", where)
            c = 0.05 if c is None else c
            if not (math.isfinite(c) and 0 < c < 1):
                raise FogsimInputError(f"{where}: contrast={c!r}: expected a contrast threshold in "
                                       "(0, 1), e.g. 0.05")
            found.append((f"{k}={v:g}", float(extinction_to_mor(mor_to_extinction(v, c)))))
        else:
            found.append((f"{k}={v:g}", float(extinction_to_mor(v))))
    if not found:
        return None
    mors = [m for _, m in found]
    if max(mors) > min(mors) * (1.0 + TRUTH_RTOL):
        said = ", ".join(f"{t} (MOR {m:.6g} m)" for t, m in found)
        raise FogsimInputError(f"{where}: conflicting truth: {said}; give one density (or "
                               "agreeing values)")
    return found[0][1]


def _manifest_truth(path: Path) -> dict[str, float]:
    """Output path (resolved) -> MOR of a fogsim ``manifest.jsonl`` (folders, cityscapes and
    render runs; homogeneous fog only)."""
    from fogsim.datasets.manifest import Manifest
    from fogsim.physics.fog import Fog
    from fogsim.physics.medium import medium_from_dict, medium_label

    root = path.parent.resolve()
    out: dict[str, float] = {}
    for rec in Manifest(path).load().values():
        if rec.get("status") != "ok":
            continue
        p = rec.get("params") or {}
        labels: dict[str, float] = {}
        for stated in p.get("media") or []:
            try:
                m = medium_from_dict(stated)
            except FogsimInputError:
                continue
            if isinstance(m, Fog):
                labels[medium_label(m)] = m.mor_m
        for b in p.get("betas") or []:
            from fogsim.datasets.cityscapes import fog_name

            labels[fog_name(float(b))] = math.log(20.0) / float(b)
        for o in rec.get("outputs") or []:
            if not isinstance(o, str) or "transmittance" in o or "stderr" in o:
                continue
            hits = [lab for lab in labels
                    if re.search(rf"(^|[/_]){re.escape(lab)}([/_.]|$)", o)]
            if hits:
                out[str((root / o).resolve())] = labels[max(hits, key=len)]
    return out


def read_truth(source: str | Path) -> dict[str, float]:
    """Ground-truth MOR by file: a fogsim ``manifest.jsonl`` (keys: resolved output paths), a CSV
    with a file column (``file``/``image``/``path``/``frame``/``name``) and one of ``mor_m``,
    ``mor``, ``visibility_m`` (+ ``contrast``, default 0.05), ``beta_per_m``, ``beta``, or a JSON
    object ``{file: mor_m}`` or list of such records. An empty CSV cell or a JSON ``null`` is an
    absent value; anything else that is not a number (text, booleans) is refused with a one-line
    :class:`~fogsim.errors.FogsimInputError` naming the record."""
    p = Path(source)
    if not p.is_file():
        raise FogsimInputError(f"--truth {p}: file not found")
    if p.suffix == ".jsonl":
        truth = _manifest_truth(p)
        if not truth:
            raise FogsimInputError(f"--truth {p}: no homogeneous-fog output in this run manifest")
        return truth
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FogsimInputError(f"--truth {p}: not UTF-8 text (byte {exc.start}); expected a UTF-8 "
                               "CSV or JSON table") from None
    recs: list[dict]
    if p.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FogsimInputError(f"--truth {p}: not JSON ({exc.msg}, line {exc.lineno})") from None
        if isinstance(data, dict) and all(not isinstance(r, (dict, list)) for r in data.values()):
            recs = [{"file": k, "mor_m": v} for k, v in data.items()]
        elif isinstance(data, list) and all(isinstance(r, dict) for r in data):
            recs = data
        else:
            raise FogsimInputError(f"--truth {p}: expected {{file: mor_m}} or a list of records")
    else:
        recs = list(csv.DictReader(io.StringIO(text)))
    out: dict[str, float] = {}
    seen: dict[str, int] = {}  # file -> index of the record that gave its truth
    for i, r in enumerate(recs):
        key = next((r[k] for k in _FILE_KEYS if r.get(k) not in (None, "")), None)
        if key is None:
            raise FogsimInputError(f"--truth {p}: record {i + 1} has no file column "
                                   f"({'/'.join(_FILE_KEYS)})")
        mor = _mor_of(r, f"--truth {p}: record {i + 1}")
        if mor is None:  # an empty cell / null: this image has no truth
            continue
        if str(key) in seen:
            raise FogsimInputError(f"--truth {p}: record {i + 1} repeats {key} (record "
                                   f"{seen[str(key)] + 1} gives it already); one record per image")
        seen[str(key)] = i
        out[str(key)] = mor
    if not out:
        if recs:
            raise FogsimInputError(f"--truth {p}: no record states a truth (every "
                                   f"{'/'.join(_TRUTH_KEYS)} is missing, empty or null)")
        raise FogsimInputError(f"--truth {p}: no records; expected a CSV with a header row (file, "
                               f"mor_m or beta_per_m) and a row per image, or JSON")
    return out


#: A number in a file name: ``150``, ``0.01``, ``.5``, ``1e3``, ``2.5e-2``.
_NAME_NUMBER = r"(\d+(?:\.\d*)?(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?)"


def truth_from_names(name: str) -> float | None:
    """MOR stated in a file name: ``mor_150`` / ``mor150`` / ``mor_1e3`` or ``beta_0.01`` /
    ``beta_1e-2`` (fogsim's and Foggy Cityscapes' names), each a token of its own: at the start
    or after a non-letter (``tumor_3``, ``armor2`` state nothing); None if neither.

    >>> truth_from_names("frame_mor_1e3.png"), truth_from_names("armor2_000123.png")
    (1000.0, None)
    >>> round(truth_from_names("tumor_3_beta_0.02.png"), 2)
    149.79
    """
    m = re.search(r"(?<![A-Za-z])mor_?" + _NAME_NUMBER, name)
    if m and 0 < float(m.group(1)) < math.inf:
        return float(m.group(1))
    m = re.search(r"(?<![A-Za-z])beta_?" + _NAME_NUMBER, name)
    if m and 0 < float(m.group(1)) < math.inf:
        return math.log(20.0) / float(m.group(1))
    return None


def _lookup(truth: dict[str, float], img: Path, rel: str) -> float | None:
    for k in (str(img.resolve()), rel, img.name, Path(rel).with_suffix("").as_posix(), img.stem):
        if k in truth:
            return truth[k]
    return None


# ---------------------------------------------------------------------------------------------
# the folder run
# ---------------------------------------------------------------------------------------------

def rgb3(a: np.ndarray) -> np.ndarray:
    """An image as (H, W, 3): grey repeated, alpha dropped (any dtype)."""
    return np.repeat(a[..., None], 3, axis=2) if a.ndim == 2 else a[..., :3]


def read_srgb_image(path: str | Path, what: str = "image") -> np.ndarray:
    """An sRGB-encoded 8- or 16-bit image file as (H, W, 3) uint8 / uint16, unscaled.

    :func:`~fogsim.estimate.estimate_fog`, :func:`~fogsim.estimate.cnn.estimate_mor_cnn` and
    :func:`~fogsim.estimate.fade.fade_density` put both on the same sRGB [0, 1] scale
    (value / 255, value / 65535).

    Raises
    ------
    FogsimInputError
        Unreadable file, or values that are not 8/16-bit integers (one line naming the file).
    """
    from fogsim.io.images import read_image_raw

    img = read_image_raw(path, what, scale_maxval=True)
    if img.dtype not in (np.uint8, np.uint16):
        raise FogsimInputError(f"{path}: expected an 8- or 16-bit sRGB {what}, got {img.dtype} values")
    return rgb3(img)


def read_directional_image(path: str | Path, what: str = "image") -> np.ndarray:
    """An image for :func:`~fogsim.estimate.directional.estimate_fog_directional` at its own
    range, as (H, W, 3): linear OpenEXR (:data:`LINEAR_SUFFIXES`, read by
    :func:`fogsim.io.images.read_linear_rgb`: float32 radiance, ``fogsim[exr]``) or any other image
    file unchanged (:func:`fogsim.io.images.read_image_raw`: 8/16-bit sRGB codes, which the fit
    decodes to linear light)."""
    from fogsim.io.images import read_image_raw, read_linear_rgb

    if Path(path).suffix.lower() in LINEAR_SUFFIXES:
        return read_linear_rgb(path, what)
    return rgb3(read_image_raw(path, what, scale_maxval=True))


def rename_inputs(exc: FogsimInputError, names: dict[str, Any]) -> FogsimInputError:
    """The library's errors start with its parameter names (``distance_m: ...``); name the files.

    Parameters
    ----------
    exc : FogsimInputError
        The error of :func:`~fogsim.estimate.estimate_fog`, the CNN or FADE.
    names : dict
        Parameter name -> the file it came from (None: left as it is).

    Returns
    -------
    FogsimInputError
        The same message with the parameter replaced by the file, or ``exc`` itself.
    """
    msg = str(exc)
    for param, path in names.items():
        if path and msg.startswith(param + ":"):
            return FogsimInputError(f"{path}:{msg[len(param) + 1:]}")
    return exc


#: Parameter names of the image in the errors of the estimators (fit, CNN, FADE).
IMAGE_PARAMS = ("foggy", "image_srgb", "image")


def _directional_row(image: np.ndarray, clear: np.ndarray, dist: np.ndarray, k: Any,
                     phase_g: float | None, rng: np.random.Generator, *, wide_angle: bool = True,
                     lights: list | None = None, white_nits: float = 10.0,
                     light_gain: str = "known", ci: str = "bootstrap", n_boot: int = 200) -> dict:
    """One report row of :func:`~fogsim.estimate.directional.estimate_fog_directional` (images at
    their own bit depth, decoded to linear light by the fit; ``lights``: at night)."""
    from fogsim.camera.geometry import ray_directions
    from fogsim.estimate.directional import estimate_fog_directional

    foggy = rgb3(image)
    k.check_shape(foggy.shape)  # ray directions of another image size are wrong
    e = estimate_fog_directional(foggy, dist, rgb3(clear), ray_directions(foggy.shape[:2], k),
                                 pixel_angle_rad=1.0 / k.fx, phase_g=phase_g, rng=rng,
                                 wide_angle=wide_angle, lights=lights, intrinsics=k,
                                 white_nits=white_nits, light_gain=light_gain, ci=ci, n_boot=n_boot)
    a = e.airlight_rgb
    return {"mor_m": e.mor_m, "beta_per_m": e.beta_per_m, "beta_ci_low": e.beta_ci95[0],
            "beta_ci_high": e.beta_ci95[1], "mor_ci_low": e.mor_ci95[0], "mor_ci_high": e.mor_ci95[1],
            "airlight_r": a[0], "airlight_g": a[1],
            "airlight_b": a[2], "space": "linear", "method": "directional", "n_pixels": e.n_pixels,
            "residual": e.residual, "flags": ";".join(e.flags)}


def _refuse_outputs_over_inputs(outputs: list[tuple[Any, str]], inputs: list[tuple[Path, str]],
                                images: Path, plot: Any) -> None:
    """Refuse an output that is one of the run's input files, or a plot image inside the image
    folder (the next run would read it as a frame); one line naming the output and the input."""
    import os

    def key(p: Any) -> str:
        return os.path.realpath(p)

    def _same(a: Any, b: Any) -> bool:
        try:
            return os.path.samefile(a, b)
        except OSError:
            return False

    by_path: dict[str, tuple[Path, str]] = {}
    for p, what in inputs:
        by_path.setdefault(key(p), (p, what))
    for out, name in outputs:
        if out is None:
            continue
        hit = by_path.get(key(out))
        if hit is None and Path(out).is_file():  # a hard link to an input
            hit = next(((p, w) for p, w in inputs if _same(p, out)), None)
        if hit is not None:
            raise FogsimInputError(f"{name} {out}: this output is the {hit[1]} {hit[0]} of the "
                                   "same run; refusing to overwrite an input (write it elsewhere)")
    if plot is not None and Path(plot).suffix.lower() in IMAGE_SUFFIXES:
        root = Path(key(images))
        if root in Path(key(plot)).parents:
            raise FogsimInputError(f"--plot {plot}: inside the image folder {images}; the next run "
                                   "would read the plot as a foggy frame (write it elsewhere)")


def _find(folder: Path, rel: Path, suffixes: tuple[str, ...], suffix: str = "") -> Path | None:
    """``folder/<rel><suffix>.<ext>``; else with the leading folders of ``rel`` dropped one by one
    (``OUT/mor_150/a/b.png`` of a fogsim run finds the depth ``a/b.npy`` of its clear frame).
    The suffix's case is ignored, the name's is not, as in ``fogsim folders``
    (:func:`fogsim.datasets.folders.files_named`); two files that differ only in the suffix's
    case are refused."""
    from fogsim.datasets.folders import files_named

    parts = rel.parts
    for k in range(len(parts)):
        sub = Path(*parts[k:])
        cands = files_named(folder / sub.parent, f"{sub.name}{suffix}", tuple(suffixes))
        if cands:
            twins = [c for c in cands if c.suffix.lower() == cands[0].suffix.lower()]
            if len(twins) > 1:
                raise FogsimInputError(f"{twins[0]} and {twins[1].name}: two files whose names differ "
                                       "only in the case of the suffix; keep one")
            return cands[0]
    return None


def estimate_folder(images_dir: str | Path, depth_dir: str | Path | None = None, *,
                    clear_dir: str | Path | None = None, camera: str | Path | None = None,
                    depth_kind: str | None = None, depth_scale: float | None = None, depth_suffix: str = "",
                    depth_key: str | None = None, space: str = "linear", airlight: Any = None,
                    truth: str | Path | dict | None = None,
                    report: str | Path | None = None, plot: str | Path | None = None,
                    fade: bool = True, ci: str = "bootstrap", n_boot: int = 200, seed: int = 0,
                    progress: bool = True, on_row: Callable[[dict], None] | None = None,
                    method: str = "fit", cnn_weights: str | Path | None = None,
                    phase_g: float | None = 0.87, lights_dir: str | Path | None = None,
                    white_nits: float = 10.0, light_gain: str = "known", wide_angle: bool = True,
                    **fit_kw: Any) -> list[dict]:
    """Estimate the fog of every image in a folder; optionally write a report and a plot.

    Parameters
    ----------
    images_dir : path
        Foggy images (searched recursively: png, jpg, tif, ...).
    depth_dir : path, optional
        Depth maps with the same relative stem (``+ depth_suffix``; npy, npz, png with
        ``depth_scale``, exr). Without depth only the FADE density is computed.
    depth_key : str, optional
        The array inside ``.npz`` depth files that hold several.
    depth_kind : {"z", "distance"}, optional
        What the depth files hold; default: each file's own kind (an ``.npz`` member or EXR
        channel named ``distance``: ray distance), else z-depth -- as ``fogsim image`` reads them.
    clear_dir : path, optional
        Clear images with the same relative stem: the ``clear_regression`` estimator.
    camera : path, optional
        Camera JSON (needed for z-depth).
    space : {"linear", "srgb"}
        The estimator's colour space (:func:`~fogsim.estimate.estimate_fog`).
    airlight : float or (3,), optional
        ``method="fit"``: a known airlight in ``space`` for every image (default: estimated).
    truth : path, dict or "filenames", optional
        Ground-truth MOR: a fogsim ``manifest.jsonl``, a CSV / JSON table (:func:`read_truth`),
        a ``{file: mor_m}`` dict, or ``"filenames"`` (``mor_150``, ``beta_0.01`` in the names).
        A table or dict none of whose names matches an image is refused.
    report : path, optional
        ``.csv`` or ``.json`` report (written atomically); never one of the run's inputs.
    plot : path, optional
        PNG of estimated vs true MOR (needs ``truth``); never one of the run's inputs, and not an
        image inside ``images_dir`` (the next run would read it as a frame).
    fade : bool
        Also compute the FADE density of each image.
    ci, n_boot, seed, **fit_kw :
        Passed to :func:`~fogsim.estimate.estimate_fog`; image ``i`` (sorted order) draws from
        ``default_rng([seed, i])``.
    method : {"fit", "cnn", "directional"}
        ``"fit"``: the physical fit with depth (as above); ``"cnn"``: MOR and its 95 % interval from
        the image alone by :func:`~fogsim.estimate.cnn.estimate_mor_cnn` (no depth folder; the
        ``method`` column reads ``cnn``); ``"directional"``:
        :func:`~fogsim.estimate.directional.estimate_fog_directional` (sunlit forward-scattering
        fog; needs the depth and clear-image folders and ``camera``; its block-bootstrap interval
        with ``ci="bootstrap"``, none with ``"none"``; ``"jacobian"`` is refused).
    cnn_weights : path, optional
        Other weights for ``method="cnn"`` (default: the shipped ones).
    phase_g : float or None
        ``method="directional"``: the HG asymmetry of its wide-angle factor (None: none).
    lights_dir : path, optional
        ``method="directional"`` at night: each image's lights JSON with the same relative stem
        (``<stem>.json``, :func:`fogsim.image.lights.read_lights_json`; ``[]`` for a frame
        without lights); a frame without its file is a failed row. ``docs/estimate.md#night``.
    white_nits, light_gain :
        With ``lights_dir``: the luminance of the images' linear 1.0 (10: ``fogsim image
        --night``'s 8-bit output) and ``"known"`` / ``"fit"`` intensities.
    wide_angle : bool
        ``method="directional"``: its wide-angle factor (False for fogsim's own 2-D and NIGHT fog).

    Returns
    -------
    list of dict
        One row per image, keys :data:`REPORT_COLUMNS`; a failed image has its one-line error in
        ``error`` (naming the file) and empty estimates (no ``mor_error``: it enters no median or
        plot). The FADE density next to a fit or the CNN is optional: where it fails (an image
        smaller than two 8 x 8 patches) the row keeps its estimate, ``fade_density`` stays empty
        and ``flags`` holds :data:`FADE_FAILED`; without depth (FADE alone) it is the row's error.
        8- and 16-bit images are read (:func:`read_srgb_image`); with ``method="directional"``
        also linear OpenEXR (``.exr``, :func:`fogsim.io.images.read_linear_rgb`).

    Raises
    ------
    FogsimInputError
        Missing folders, bad options, an output over an input, a truth table that matches no image.
    """
    from fogsim.estimate.density import _given_airlight, estimate_fog
    from fogsim.estimate.fade import fade_density
    from fogsim.io.images import read_image_raw

    images = Path(images_dir)
    if not images.is_dir():
        raise FogsimInputError(f"{images}: image folder not found")
    depth = Path(depth_dir) if depth_dir is not None else None
    if depth is not None and not depth.is_dir():
        raise FogsimInputError(f"{depth}: depth folder not found")
    clear = Path(clear_dir) if clear_dir is not None else None
    if clear is not None and not clear.is_dir():
        raise FogsimInputError(f"{clear}: clear-image folder not found")
    k = None
    if camera is not None:
        from fogsim.io.depth import read_camera_json

        k = read_camera_json(camera)
    if depth_kind is not None and depth_kind not in ("z", "distance"):
        raise FogsimInputError(f"depth_kind={depth_kind!r}: expected 'z', 'distance' or None")
    # files that cannot state their kind (all but .npz members / EXR channels) hold z-depth
    z_files = depth_kind == "z" or (depth is not None and depth_kind is None and any(
        f.suffix.lower() in (".npy", ".png", ".tif", ".tiff") and f.is_file()
        for f in Path(depth).rglob("*")))
    if depth is not None and k is None and z_files:
        raise FogsimInputError("--camera is needed to turn z-depth into ray distance (or pass "
                               "--depth-kind distance)")
    if method not in ("fit", "cnn", "directional"):
        raise FogsimInputError(f"method={method!r}: expected 'fit', 'cnn' or 'directional'")
    if method == "directional" and ci == "jacobian":
        raise FogsimInputError("ci='jacobian': method='directional' gives a block-bootstrap interval "
                               "(ci='bootstrap') or none (ci='none')")
    if method == "directional" and (depth is None or clear is None or k is None):
        raise FogsimInputError("method='directional' needs the depth and clear-image folders and the "
                               "camera (--depth-dir, --clear-dir, --camera)")
    lights = Path(lights_dir) if lights_dir is not None else None
    if lights is not None:
        if method != "directional":
            raise FogsimInputError("--lights-dir belongs to --method directional")
        if not lights.is_dir():
            raise FogsimInputError(f"{lights}: lights folder not found")
    if method == "cnn" and (depth is not None or clear is not None):
        raise FogsimInputError("method='cnn' estimates from the image alone: drop the depth / "
                               "clear-image folders")
    if airlight is not None:
        if method != "fit" or depth is None:
            raise FogsimInputError("airlight: a known airlight is for the fit with depth (method='fit' "
                                   "and a depth folder)")
        airlight = _given_airlight(airlight, space)
    if depth_key is not None and depth is None:
        raise FogsimInputError(f"depth_key={depth_key!r}: needs a depth folder (--depth-dir)")
    if depth is None and not fade and method != "cnn":
        raise FogsimInputError("nothing to estimate: give a depth folder or keep the FADE density")
    if plot is not None and truth is None:
        raise FogsimInputError("--plot needs the true MOR (--truth)")
    if report is not None and Path(report).suffix.lower() not in (".csv", ".json"):
        raise FogsimInputError(f"--report {report}: expected a .csv or .json name")
    if plot is not None and Path(plot).suffix.lower() not in (".png", ".pdf", ".svg"):
        raise FogsimInputError(f"--plot {plot}: expected a .png, .pdf or .svg name")
    truth_map: dict[str, float] | None = None
    if isinstance(truth, dict):
        truth_map = {str(a): float(b) for a, b in truth.items()}
    elif truth is not None and str(truth) != "filenames":
        truth_map = read_truth(truth)
    skip = {p.resolve() for p in (depth, clear) if p is not None}
    suffixes = IMAGE_SUFFIXES + (LINEAR_SUFFIXES if method == "directional" else ())
    files = sorted(p for p in images.rglob("*") if p.is_file() and p.suffix.lower() in suffixes
                   and not any(s == p.resolve() or s in p.resolve().parents for s in skip))
    from fogsim.io.atomic import check_output_folder

    for out, name in ((report, "--report"), (plot, "--plot")):
        if out is not None:  # before any work: an unwritable place costs nothing
            if Path(out).is_dir():
                raise FogsimInputError(f"{name} {out}: is an existing folder; expected a file name")
            check_output_folder(Path(out).parent, f"{name} {out}")
    if not files:
        kinds = "png, jpg, tif" + (", exr" if method == "directional" else "")
        raise FogsimInputError(f"{images}: no image ({kinds}) in this folder")
    from fogsim.datasets.folders import DEPTH_SUFFIXES

    frames = []  # (image, relative name, stem, depth, clear, lights) of each image
    for img in files:
        rel = img.relative_to(images).as_posix()
        stem = Path(rel).with_suffix("")
        frames.append((img, rel, stem,
                       _find(depth, stem, DEPTH_SUFFIXES, depth_suffix) if depth is not None else None,
                       _find(clear, stem, suffixes) if clear is not None else None,
                       _find(lights, stem, (".json",)) if lights is not None else None))
    named = [(f[0], "input image") for f in frames] + [(f[3], "depth map") for f in frames] + \
        [(f[4], "clear image") for f in frames] + [(f[5], "lights file") for f in frames] + \
        [(camera, "camera JSON"), (None if isinstance(truth, dict) or str(truth) == "filenames"
                                   else truth, "truth file")]
    _refuse_outputs_over_inputs([(report, "--report"), (plot, "--plot")],
                                [(Path(p), what) for p, what in named if p is not None], images, plot)
    if truth_map is not None and not any(_lookup(truth_map, f[0], f[1]) is not None for f in frames):
        where = "truth" if isinstance(truth, dict) else f"--truth {truth}"
        raise FogsimInputError(f"{where}: none of its {len(truth_map)} names matches an image in "
                               f"{images} (e.g. {next(iter(truth_map))!r} vs the image "
                               f"{frames[0][1]!r}); expected names relative to the folder, file "
                               "names or stems")
    rows: list[dict] = []
    it = frames
    if progress:
        from tqdm import tqdm

        it = tqdm(frames, desc="estimate", unit="image", dynamic_ncols=True)

    for i, (img, rel, stem, dpath, cpath, lpath) in enumerate(it):
        row: dict[str, Any] = {c: "" for c in REPORT_COLUMNS}
        row["file"] = rel
        try:
            if method == "directional":  # any bit depth, or linear EXR (the linear range)
                raw = read_directional_image(img, "image")
                shape = raw.shape[:2]
                rgb = raw if raw.dtype in (np.uint8, np.uint16) else None  # for FADE (sRGB codes)
            else:
                rgb = read_srgb_image(img)
                shape = rgb.shape[:2]
            if depth is not None:
                if dpath is None:
                    raise FogsimInputError(f"{img}: no depth file {stem}{depth_suffix}.* in {depth}")
                from fogsim.io.depth import read_depth

                dm = read_depth(dpath, scale_m=depth_scale, key=depth_key)
                if dm.depth_m.shape != shape:
                    raise FogsimInputError(f"{dpath}: depth shape {dm.depth_m.shape} does not match "
                                           f"the image {img} {shape}")
                # as `fogsim image` reads it: the kind given, else the file's own (an .npz member
                # or EXR channel named `distance`), else z-depth
                dist = distance_from_depth(dm.depth_m, k, dm.resolved_kind(depth_kind or "z",
                                                                           depth_kind is not None))
                cl = None
                if clear is not None:
                    if cpath is None:
                        raise FogsimInputError(f"{img}: no clear image {stem}.* in {clear}")
                    cl = (read_directional_image(cpath, "clear image") if method == "directional"
                          else read_image_raw(cpath, "clear image", scale_maxval=True))
                if method == "directional":
                    frame_lights = None
                    if lights is not None:
                        from fogsim.image.lights import read_lights_json

                        if lpath is None:
                            raise FogsimInputError(f"{img}: no lights file {stem}.json in {lights}")
                        frame_lights = read_lights_json(lpath)
                    row.update(_directional_row(raw, cl, dist, k, phase_g, np.random.default_rng([seed, i]),
                                                wide_angle=wide_angle, lights=frame_lights,
                                                white_nits=white_nits, light_gain=light_gain, ci=ci,
                                                n_boot=n_boot))
                    est = None
                else:
                    est = estimate_fog(rgb, dist, clear=cl, space=space, airlight=airlight, ci=ci,
                                       n_boot=n_boot, rng=np.random.default_rng([seed, i]), **fit_kw)
            if depth is not None and est is not None:
                row.update(mor_m=est.mor_m, beta_per_m=est.beta_per_m,
                           beta_ci_low=est.beta_ci95[0], beta_ci_high=est.beta_ci95[1],
                           mor_ci_low=est.mor_ci95[0], mor_ci_high=est.mor_ci95[1],
                           airlight_r=est.airlight_rgb[0], airlight_g=est.airlight_rgb[1],
                           airlight_b=est.airlight_rgb[2], space=est.space, method=est.method,
                           n_pixels=est.n_pixels, residual=est.residual, flags=";".join(est.flags))
            if method == "cnn":
                from fogsim.estimate.cnn import estimate_mor_cnn

                ce = estimate_mor_cnn(rgb, weights=cnn_weights)
                row.update(mor_m=ce.mor_m, beta_per_m=ce.beta_per_m, mor_ci_low=ce.mor_ci95[0],
                           mor_ci_high=ce.mor_ci95[1], beta_ci_low=math.log(20.0) / ce.mor_ci95[1],
                           beta_ci_high=math.log(20.0) / ce.mor_ci95[0], space="srgb", method="cnn",
                           flags=";".join(ce.flags))
            if fade and rgb is not None:
                if depth is None and method != "cnn":  # the FADE density is the only estimate
                    row["fade_density"] = fade_density(rgb)
                else:  # optional next to a fit: its failure is a flag, not a failed row
                    try:
                        row["fade_density"] = fade_density(rgb)
                    except FogsimInputError:
                        row["flags"] = ";".join([f for f in (row["flags"], FADE_FAILED) if f])
        except FogsimInputError as exc:
            names = {"distance_m": dpath, "clear": cpath, **{k: img for k in IMAGE_PARAMS}}
            row.update({c: "" for c in REPORT_COLUMNS if c != "file"})  # a failed row: no estimate
            row["error"] = str(rename_inputs(exc, names))
        if truth is not None:
            tm = truth_from_names(rel) if str(truth) == "filenames" else _lookup(truth_map, img, rel)
            if tm is not None:
                row["true_mor_m"] = tm
                if row["mor_m"] != "":
                    row["mor_error"] = row["mor_m"] / tm - 1.0
        rows.append(row)
        if on_row is not None:
            on_row(row)
    if report is not None:
        write_report(rows, report)
    if plot is not None:
        plot_mor(rows, plot)
    return rows


def median_abs_mor_error(rows: list[dict]) -> float | None:
    """The median of ``|mor_error|`` over the rows that have one (``numpy.median``: the mean of
    the two middle values for an even count), None when none has: the CLI's summary and the
    plot's title.

    >>> median_abs_mor_error([{"mor_error": 0.1}, {"mor_error": -0.3}, {"mor_error": ""}])
    0.2
    """
    e = [abs(float(r["mor_error"])) for r in rows if r.get("mor_error") not in ("", None)]
    return float(np.median(e)) if e else None


def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(v) else f"{float(v):.6g}"
    return str(v)


def report_record(row: dict) -> dict:
    """A report row as a JSON record (columns :data:`REPORT_COLUMNS`): missing values (``""``,
    NaN, inf) become None, numpy scalars Python numbers."""
    def clean(v):
        if isinstance(v, (float, np.floating)):
            return float(v) if math.isfinite(v) else None
        if isinstance(v, (np.integer,)):
            return int(v)
        return None if v == "" else v
    return {k: clean(row.get(k, "")) for k in REPORT_COLUMNS}


def write_report(rows: list[dict], path: str | Path) -> Path:
    """Write report rows as CSV (columns :data:`REPORT_COLUMNS`) or JSON (a list of records,
    :func:`report_record`), atomically.

    A file name that is not valid UTF-8 (legal on Linux; Python holds its bytes as lone
    surrogates, PEP 383) is written as ``fogsim evaluate --csv`` writes it: the CSV cell holds the
    name's own bytes, the JSON string a ``\\udcXX`` escape (``os.fsencode`` of the value read
    back gives the bytes)."""
    from fogsim.io.csv_text import csv_bytes
    from fogsim.io.atomic import atomic_write_bytes, atomic_write_text

    p = Path(path)
    if p.suffix.lower() == ".json":
        return atomic_write_text(p, json.dumps([report_record(r) for r in rows], indent=1) + "\n")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(REPORT_COLUMNS)
    for r in rows:
        w.writerow([_fmt(r.get(c, "")) for c in REPORT_COLUMNS])
    return atomic_write_bytes(p, csv_bytes(buf.getvalue()))


def _log_ticks(ax: Any, span: np.ndarray) -> None:
    """Plain-number labels on both log axes at 1, 2, 5 x 10^k (1 x 10^k only over more than two
    decades), no minor labels: matplotlib's default labels the minor ticks of a short span as
    ``3x10^2``, ``4x10^2``, which overlap."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    subs = (1.0,) if span[1] / span[0] > 100.0 else (1.0, 2.0, 5.0)
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(LogLocator(base=10.0, subs=subs))
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(NullFormatter())


def plot_mor(rows: list[dict], path: str | Path) -> Path:
    """Estimated vs true MOR (log-log) with the 95 % intervals, the identity and +-10 % / +-25 %
    bands; written atomically."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from fogsim.io.atomic import atomic_path

    pts = [r for r in rows if r.get("true_mor_m") not in ("", None) and r.get("mor_m") not in ("", None)]
    if not pts:
        raise FogsimInputError(f"--plot {path}: no image has both an estimate and a true MOR")
    tm = np.array([float(r["true_mor_m"]) for r in pts])
    em = np.array([float(r["mor_m"]) for r in pts])
    lo = np.array([float(r["mor_ci_low"]) if r["mor_ci_low"] != "" else np.nan for r in pts])
    hi = np.array([float(r["mor_ci_high"]) if r["mor_ci_high"] != "" else np.nan for r in pts])
    fig, ax = plt.subplots(figsize=(5.0, 4.6), dpi=110)
    span = np.array([min(tm.min(), np.nanmin(em)) * 0.7, max(tm.max(), np.nanmax(em)) * 1.4])
    ax.plot(span, span, "k-", lw=1, label="estimate = truth")
    for f, a in ((0.10, 0.25), (0.25, 0.12)):
        ax.fill_between(span, span * (1 - f), span * (1 + f), color="tab:blue", alpha=a, lw=0,
                        label=f"+-{int(f * 100)} %")
    yerr = np.vstack([np.clip(em - lo, 0, None), np.clip(hi - em, 0, None)])
    ok = np.isfinite(yerr).all(axis=0)
    ax.errorbar(tm[ok], em[ok], yerr=yerr[:, ok], fmt="o", ms=4, color="tab:red", capsize=2,
                label="estimate (95 %)")
    ax.plot(tm[~ok], em[~ok], "o", ms=4, color="tab:red")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(*span)
    ax.set_ylim(*span)
    _log_ticks(ax, span)
    ax.set_xlabel("true MOR (m)")
    ax.set_ylabel("estimated MOR (m)")
    med = median_abs_mor_error([{"mor_error": e / t - 1.0} for e, t in zip(em, tm)])
    ax.set_title(f"{len(pts)} images, median |error| {100 * med:.1f} %")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, format=p.suffix.lstrip(".").lower())
    plt.close(fig)
    return p
