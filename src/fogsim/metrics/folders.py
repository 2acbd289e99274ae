"""Evaluate a folder of predictions against a folder of ground truth (docs/metrics.md#folders).

Pairing rule (:func:`pair_by_stem`):

1. Both folders are searched recursively for files with a known suffix (case-insensitive):
   images ``.png .jpg .jpeg .tif .tiff .bmp .webp .ppm .pgm`` and arrays ``.npy .npz`` for the
   image task (an ``.npz`` must hold exactly one array); the same without JPEG/WebP (lossy, so
   never label maps) for segmentation. Names starting with ``.`` (hidden files, fogsim's
   temporary files) are skipped. When one folder lies inside the other (``gt/`` and
   ``gt/dehazed/``), the files under the inner folder are candidates of the inner folder only
   (a prediction is never its own ground truth); a pair whose two paths are one file (a link)
   is refused.
2. A file's **key** is its name without the file suffix and without ``pred_suffix`` /
   ``gt_suffix`` at its end; a file whose stem does not end with that suffix is not a candidate
   (so ``gt_suffix="_gtFine_labelIds"`` picks the label-id maps of a Cityscapes ``gtFine``
   folder and skips its ``_color``/``_instanceIds`` files). With ``match="name"`` (default) the
   sub-folders are not part of the key; with ``match="path"`` the relative folder is.
3. Two candidates with the same key in one folder are refused (one-line error naming both).
4. Keys present in both folders are paired; the others are reported as unpaired, never
   silently dropped.

Example: ``pred/frankfurt_000000_000294_leftImg8bit.png`` and
``gt/frankfurt/frankfurt_000000_000294_gtFine_labelIds.png`` pair with
``pred_suffix="_leftImg8bit", gt_suffix="_gtFine_labelIds"`` (key
``frankfurt_000000_000294``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fogsim.datasets.manifest import json_safe
from fogsim.errors import FogsimInputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".ppm", ".pgm")
ARRAY_SUFFIXES = (".npy", ".npz")
LABEL_SUFFIXES = (".png", ".tif", ".tiff", ".bmp", ".pgm")
TASKS = ("image", "segmentation")
IMAGE_METRICS = ("psnr", "ssim", "ciede2000", "fog_density")
DEFAULT_IMAGE_METRICS = ("psnr", "ssim", "ciede2000")


@dataclass
class FolderEvaluation:
    """The result of :func:`evaluate_folders`.

    Attributes
    ----------
    task : str
        ``"image"`` or ``"segmentation"``.
    rows : list of dict
        One row per pair: ``name`` (the key), ``pred``, ``gt`` (paths) and the metrics.
    summary : dict
        Dataset values: image task, the mean of each metric over the pairs; segmentation, mIoU,
        pixel accuracy and the IoU per class from the confusion matrix summed over all pairs.
    unpaired_pred, unpaired_gt : list of str
        Candidate files without a partner.
    confusion : ndarray or None
        Segmentation: the summed (K, K + 1) confusion matrix.
    gt_without_labels : list of str
        Segmentation: ground-truth files in which every pixel is ``ignore_index`` (they add
        nothing to the scores; their rows have ``pixels`` 0 and NaN mIoU).
    """

    task: str
    rows: list[dict]
    summary: dict
    unpaired_pred: list[str] = field(default_factory=list)
    unpaired_gt: list[str] = field(default_factory=list)
    confusion: np.ndarray | None = None
    gt_without_labels: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """A JSON-ready dict (NaN and infinite values become ``None``)."""
        d = {"task": self.task, "summary": self.summary, "rows": self.rows,
             "unpaired_pred": self.unpaired_pred, "unpaired_gt": self.unpaired_gt}
        if self.task == "segmentation":
            d["gt_without_labels"] = self.gt_without_labels
        if self.confusion is not None:
            d["confusion"] = self.confusion.tolist()
        return json_safe(d)


def _under(d: Path, root: Path, other: os.stat_result, seen: dict[Path, bool]) -> bool:
    """Whether folder ``d`` (``root`` or a folder below it) is, or lies below, the folder whose
    ``os.stat`` is ``other``; ``root`` itself never is (``seen`` caches the answers)."""
    if d == root:
        return False
    if d not in seen:
        try:
            same = os.path.samestat(os.stat(d), other)
        except OSError:
            same = False
        seen[d] = same or _under(d.parent, root, other, seen)
    return seen[d]


def _candidates(root: Path, suffixes: tuple[str, ...], tag: str, match: str,
                what: str, skip: os.stat_result | None = None) -> dict[str, Path]:
    """The candidate files of ``root`` by key (module docstring); files in the folder whose
    ``os.stat`` is ``skip`` (the other folder, when it lies inside ``root``) are left out."""
    out: dict[str, Path] = {}
    seen: dict[Path, bool] = {}
    for f in sorted(root.rglob("*")):
        rel = f.relative_to(root)
        if any(part.startswith(".") for part in rel.parts):
            continue
        if f.suffix.lower() not in suffixes or not f.is_file():
            continue
        if skip is not None and _under(f.parent, root, skip, seen):
            continue
        stem = f.name[: -len(f.suffix)]
        if tag:
            if not stem.endswith(tag) or stem == tag:
                continue
            stem = stem[: -len(tag)]
        key = (rel.parent / stem).as_posix() if match == "path" else stem
        if key in out:
            raise FogsimInputError(f"{out[key]} and {f}: two {what} files with the key {key!r}; "
                                   "rename one" + ("" if match == "path" else
                                                  " or pair by relative path (match='path')"))
        out[key] = f
    return out


def pair_by_stem(pred_dir, gt_dir, *, task: str = "image", pred_suffix: str = "",
                 gt_suffix: str = "", match: str = "name"):
    """Pair the files of two folders by key (see the module docstring for the rule).

    Returns
    -------
    pairs : list of (key, pred path, gt path)
        Sorted by key.
    unpaired_pred, unpaired_gt : list of Path
    """
    if task not in TASKS:
        raise FogsimInputError(f"task={task!r}: expected one of {', '.join(TASKS)}")
    if match not in ("name", "path"):
        raise FogsimInputError(f"match={match!r}: expected 'name' or 'path'")
    roots = []
    for d, what in ((pred_dir, "prediction"), (gt_dir, "ground-truth")):
        p = Path(d)
        if not p.exists():
            raise FogsimInputError(f"{p}: {what} folder not found")
        if not p.is_dir():
            raise FogsimInputError(f"{p}: {what} folder: expected a folder, found a file")
        roots.append(p)
    if pred_suffix == gt_suffix and os.path.samefile(roots[0], roots[1]):
        raise FogsimInputError(f"{roots[0]}: the prediction and ground-truth folders are the same "
                               "(every file would pair with itself); give two folders, or tell "
                               "the files apart with pred_suffix/gt_suffix")
    suffixes = (IMAGE_SUFFIXES if task == "image" else LABEL_SUFFIXES) + ARRAY_SUFFIXES
    stats = [os.stat(r) for r in roots]
    # one folder inside the other (gt/ and gt/dehazed/): the outer one skips the inner one's files
    apart = not os.path.samestat(*stats)
    preds = _candidates(roots[0], suffixes, pred_suffix, match, "prediction",
                        stats[1] if apart else None)
    gts = _candidates(roots[1], suffixes, gt_suffix, match, "ground-truth",
                      stats[0] if apart else None)
    pairs = [(k, preds[k], gts[k]) for k in sorted(preds.keys() & gts.keys())]
    for k, pf, gf in pairs:
        if os.path.samefile(pf, gf):
            raise FogsimInputError(f"{pf} and {gf}: the prediction and its ground truth are the "
                                   "same file (a link?); a prediction cannot be scored against "
                                   "itself")
    return (pairs, [preds[k] for k in sorted(preds.keys() - gts.keys())],
            [gts[k] for k in sorted(gts.keys() - preds.keys())])


def _npz_members(path: Path) -> list[str] | None:
    """The array names of an ``.npz`` (None when it cannot be opened: the reader reports that)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            return [n[:-4] for n in zf.namelist() if n.endswith(".npy")]
    except (zipfile.BadZipFile, OSError, ValueError):
        return None


def _png_layout(path: Path) -> tuple[int, int, bool] | None:
    """A PNG's IHDR colour type and bit depth and whether it has an ``eXIf`` chunk (the chunk
    headers are walked, the data skipped); None for a file that is not a PNG."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(26)
            if len(head) < 26 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
                return None
            kind, bits, exif = int(head[25]), int(head[24]), False
            fh.seek(8)
            while not exif:
                chunk = fh.read(8)
                if len(chunk) < 8 or chunk[4:] == b"IEND":
                    break
                exif = chunk[4:] == b"eXIf"
                fh.seek(int.from_bytes(chunk[:4], "big") + 4, os.SEEK_CUR)
    except OSError:
        return None
    return kind, bits, exif


#: The EXIF orientation that undoes each one (6 and 8 are each other's inverse).
_UNDO_ORIENTATION = {6: 8, 8: 6}


def _stored_labels(path: Path, a: np.ndarray) -> tuple[np.ndarray, bool]:
    """The pixels of a label-map image file as stored, from ``a``, the image as
    :func:`fogsim.io.images.read_image_raw` returns it (decoded by OpenCV, turned by its EXIF
    orientation), and whether the file is a palette image.

    A label map is taken as stored, without its EXIF orientation, as the Cityscapes scripts read
    it (``np.array(Image.open(path))``), so a prediction and its ground truth are read alike
    whatever their format. A PNG is read again by Pillow (which never turns a PNG) where its
    stored pixels differ from ``a``: palette images (VOC-style label maps: OpenCV expands the
    palette to RGB, Pillow keeps the indices, which are the labels), 1-, 2- and 4-bit grey
    images (OpenCV, and Pillow for 2 and 4 bits, scale the values to 0..255: class 1 of a 1-bit
    mask would read as 255, the ignore label) and images with an ``eXIf`` chunk. Other files
    (TIFF, BMP, PGM) keep OpenCV's decode with their orientation undone (Pillow's TIFF decoder
    applies the orientation itself, not reliably); a palette one takes Pillow's indices, and is
    refused when it carries an orientation."""
    from PIL import Image, UnidentifiedImageError

    from fogsim.io.images import apply_exif_orientation, exif_orientation

    layout = _png_layout(path)
    if layout is not None:
        kind, bits, exif = layout
        if not (kind == 3 or (kind == 0 and bits < 8) or exif):
            return a, False
    else:
        orientation = exif_orientation(path)
    s = None
    try:
        with Image.open(path) as img:
            palette = img.mode in ("P", "PA")
            if layout is not None or (palette and orientation == 1):
                s = np.asarray(img)
    except (OSError, UnidentifiedImageError, ValueError, Image.DecompressionBombError) as exc:
        raise FogsimInputError(f"{path}: cannot read the label map as stored ({exc})") from None
    if s is None:  # not a PNG
        if palette:
            raise FogsimInputError(f"{path}: a palette image with an EXIF orientation "
                                   f"({orientation}): its indices cannot be read reliably as "
                                   "stored; save the label map as a PNG, or without the tag")
        if orientation == 1:
            return a, False
        return apply_exif_orientation(a, _UNDO_ORIENTATION.get(orientation, orientation)), False
    low = layout is not None and layout[0] == 0 and layout[1] < 8
    if s.dtype == bool:  # 1-bit (mode "1"): 0 and 1
        s = s.astype(np.uint8)
    elif low:  # Pillow scales 2- and 4-bit grey to 0..255: back to the stored values
        s = (s // (255 // (2 ** layout[1] - 1))).astype(np.uint8)
    if s.ndim == 3 and s.shape[2] in (2, 4):  # grey or colour + alpha: the alpha is no label
        s = s[..., :-1]
    if s.ndim == 3 and s.shape[2] == 1:
        s = s[..., 0]
    if s.shape[:2] not in (a.shape[:2], a.shape[:2][::-1]):  # pragma: no cover - decoders disagree
        raise FogsimInputError(f"{path}: label map of shape {s.shape} as stored, decoded as "
                               f"{a.shape}")
    return np.ascontiguousarray(s, dtype=s.dtype.newbyteorder("=")), palette


def _read(path: Path, what: str, task: str, max_pixels: int | None) -> np.ndarray:
    from fogsim.io.depth import read_array
    from fogsim.io.images import read_image_raw

    if path.suffix.lower() in ARRAY_SUFFIXES:
        if path.suffix.lower() == ".npz":
            names = _npz_members(path)
            if names is not None and len(names) > 1:
                raise FogsimInputError(f"{path}: expected an .npz with one array, found {names} "
                                       "(save the one to score alone, or as .npy)")
        a, _ = read_array(path, what, channels=(1, 3) if task == "image" else (1,),
                          max_pixels=max_pixels)
        if a.ndim == 3 and a.shape[2] == 1:
            a = a[..., 0]
    elif task == "segmentation":
        import warnings

        from fogsim.io.images import AlphaChannelWarning

        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            a = read_image_raw(path, what, max_pixels=max_pixels)  # validates size and structure
        a, palette = _stored_labels(path, a)
        for w in said:
            if issubclass(w.category, AlphaChannelWarning):
                if palette:  # a palette's transparency: its indices are the labels
                    continue
                warnings.warn(f"{path}: its alpha channel is ignored (a label map's labels are "
                              "its grey values or palette indices)", AlphaChannelWarning,
                              stacklevel=3)
            else:
                warnings.warn(w.message, stacklevel=3)
    else:  # a picture: a Netpbm file's white is its maxval
        a = read_image_raw(path, what, max_pixels=max_pixels, scale_maxval=task == "image")
    if task == "segmentation":
        if a.ndim != 2:
            raise FogsimInputError(f"{path}: expected a single-channel label map (train ids or label "
                                   f"ids, grey or palette), got shape {a.shape} (a colour-coded "
                                   "*_color.png?)")
        if a.dtype.kind not in "ui":
            raise FogsimInputError(f"{path}: expected integer labels, got dtype {a.dtype}")
    return a


def _unit_image(pf: np.ndarray, dr: float | None, raw: np.ndarray) -> np.ndarray:
    """The scored prediction as float in [0, 1] (its data range ``dr``); the image as read when
    it is already 8- or 16-bit at its dtype's full range."""
    from fogsim.metrics.image import default_data_range

    peak = default_data_range(pf.dtype)
    if dr is None or (peak is not None and float(dr) == peak):
        return raw if peak is not None else pf
    return np.clip(np.asarray(pf, dtype=np.float64) / float(dr), 0.0, 1.0)


def _shape_text(a: np.ndarray) -> str:
    return "x".join(str(s) for s in (a.shape[1], a.shape[0], *a.shape[2:]))


#: A 16-bit file whose values all lie at or below this may hold 10- or 12-bit data.
TWELVE_BIT_PEAK = 4095

#: How far (as a share of its peak) the 8/16-bit partner of a float image in [0, 1] must reach
#: for a stated ``data_range`` of 2 or more to be refused as the reverse range mistake.
_REVERSE_RANGE_SHARE = 0.05


def _white_level(fixed: np.ndarray, peak: float, int_peak: float | None, path: Path) -> float:
    """The white level of an 8/16-bit image: ``int_peak`` (checked against its dtype and its
    values) or the dtype's peak ``peak``."""
    if int_peak is None:
        return peak
    if int_peak > peak:
        raise FogsimInputError(f"{path}: a {fixed.dtype} file cannot reach int_peak={int_peak:g} "
                               f"(its dtype's peak is {peak:g}); int_peak is the white level of "
                               "the 8- and 16-bit files (e.g. 4095 for 12-bit data in 16-bit "
                               "files)")
    top = float(fixed.max())
    if top > int_peak:
        raise FogsimInputError(f"{path}: values reach {top:g}, above int_peak={int_peak:g} (the "
                               "white level of the 8- and 16-bit files); give their true white "
                               "level (--int-peak, e.g. 4095 for 12-bit, 65535 for full 16-bit "
                               "data)")
    return float(int_peak)


def _match_kinds(p: np.ndarray, g: np.ndarray, data_range: float | None, pp: Path, gp: Path,
                 int_peak: float | None = None):
    """Bring a pair to one scale (the convention of :func:`evaluate_folders`).

    Returns the two arrays, the data range to score them with and whether the pair is two
    16-bit files that both peak at or below 4095 scored with the 16-bit range (10- or 12-bit
    data scored as 16-bit: the caller warns). 8- and 16-bit images have the scale of their
    white level, ``int_peak`` or their dtype's (255, 65535); other images (floats, other
    integer types) are as given in ``[0, data_range]``. A mixed pair is returned on [0, 1]
    (data range 1): PSNR, SSIM (whose constants scale with the data range) and CIEDE2000 do not
    depend on the scale.
    """
    from fogsim.metrics.image import default_data_range

    peak_p, peak_g = default_data_range(p.dtype), default_data_range(g.dtype)
    if peak_p is not None and peak_g is not None:
        if p.dtype != g.dtype:
            raise FogsimInputError(f"{pp} is {p.dtype} but {gp} is {g.dtype}: give both images at "
                                   "the same bit depth (a 16-bit file may hold 10- or 12-bit data, "
                                   "so one is not rescaled to the other)")
        if int_peak is None:  # same bit depth: data_range (if given) overrides the dtype's
            low = (data_range is None and p.dtype.itemsize == 2
                   and max(float(p.max()), float(g.max())) <= TWELVE_BIT_PEAK)
            return p, g, data_range, low
        if data_range is not None and float(data_range) != float(int_peak):
            raise FogsimInputError(f"data_range={float(data_range):g} and int_peak={int_peak:g}: "
                                   f"both name the peak of two {p.dtype} files; give one of them "
                                   "(or the same value)")
        dr = _white_level(p, peak_p, int_peak, pp)
        _white_level(g, peak_g, int_peak, gp)
        return p, g, dr, False
    if peak_p is None and peak_g is None:  # floats (or int32 ...) on both sides
        if data_range is None:
            raise FogsimInputError(f"{pp} ({p.dtype}) and {gp} ({g.dtype}): images that are not "
                                   "8- or 16-bit need an explicit data_range (--data-range: 1 for "
                                   "images in [0, 1], 255 for [0, 255])")
        return p.astype(np.float64), g.astype(np.float64), data_range, False
    # one 8/16-bit image against a float (or other integer) one
    free_is_pred = peak_g is not None
    free, free_path, fixed, peak = (p, pp, g, peak_g) if free_is_pred else (g, gp, p, peak_p)
    fixed_path = gp if free_is_pred else pp
    if data_range is None:
        if free.dtype.kind != "f":
            raise FogsimInputError(f"{free_path} ({free.dtype}) against {fixed.dtype} "
                                   f"({fixed_path}): give the peak of the "
                                   f"{free.dtype} image with data_range (--data-range, e.g. 255)")
        dr = 1.0
    else:
        dr = float(data_range)
    if free.dtype.kind == "f" and not np.isfinite(free).all():
        raise FogsimInputError(f"{free_path}: holds NaN or infinite values")
    lo, hi = float(free.min()), float(free.max())
    if lo < -1e-6 * dr or hi > dr * (1 + 1e-6):
        hint = ("a float image against an 8/16-bit one is taken in [0, 1] unless data_range "
                "says otherwise" if data_range is None else "give the float image's own peak")
        raise FogsimInputError(f"{free_path}: values span [{lo:.6g}, {hi:.6g}], outside [0, {dr:g}]: "
                               f"{hint} (--data-range, e.g. {255 if hi > 1 else 1})")
    top = float(fixed.max())
    if int_peak is None and fixed.dtype.itemsize == 2 and top <= TWELVE_BIT_PEAK:
        # 12-bit data in 16-bit files read as 16-bit: the float side would be 16 times brighter
        raise FogsimInputError(f"{fixed_path}: a 16-bit file whose values peak at {top:g}, at "
                               f"most {TWELVE_BIT_PEAK} (10- or 12-bit data?), against a float "
                               "image: give the white level "
                               "of the 16-bit files with int_peak (--int-peak: 4095 for 12-bit "
                               "data, 1023 for 10-bit, 65535 for a dark 16-bit image; data_range "
                               "is the float image's peak)")
    white = _white_level(fixed, peak, int_peak, fixed_path)
    if (data_range is not None and dr >= 2.0 and free.dtype.kind == "f" and 0.0 < hi <= 1.0
            and top > _REVERSE_RANGE_SHARE * white):
        # the reverse mistake: a float image in [0, 1] under --data-range 255 (PSNR 4.6 dB)
        raise FogsimInputError(f"data_range={dr:g}: every value of {free_path} lies in [0, 1] "
                               f"(max {hi:.6g}) while {fixed_path} reaches {top:g} of {white:g}; "
                               "images in [0, 1] take data_range=1.0 (or no --data-range)")
    # both on [0, 1] (the metrics do not depend on the scale; equal values stay equal)
    scaled = fixed.astype(np.float64) / white
    free = free.astype(np.float64) / dr
    return ((free, scaled, 1.0, False) if free_is_pred else (scaled, free, 1.0, False))


def _as_number(v) -> float:
    """A density as a float: a number, or an object with a numeric ``density`` attribute."""
    import numbers

    if isinstance(v, (numbers.Real, np.number)) and not isinstance(v, bool):
        return float(v)
    d = getattr(v, "density", None)
    if isinstance(d, (numbers.Real, np.number)) and not isinstance(d, bool):
        return float(d)
    raise FogsimInputError(f"fog_density: fogsim.estimate returned {type(v).__name__}, not a "
                           "number (or an object with a numeric 'density')")


def _label_flags(label_ids) -> tuple[bool, bool]:
    if label_ids in (False, None, "none"):
        return False, False
    if label_ids in (True, "both"):
        return True, True
    if label_ids == "gt":
        return False, True
    if label_ids == "pred":
        return True, False
    raise FogsimInputError(f"label_ids={label_ids!r}: expected False, True, 'both', 'gt' or 'pred'")


def evaluate_folders(pred_dir, gt_dir, metrics=None, task: str = "image", *,
                     data_range: float | None = None, num_classes: int = 19,
                     ignore_index: int | None = 255, label_ids=False, pred_suffix: str = "",
                     gt_suffix: str = "", match: str = "name", progress: bool | None = False,
                     max_pixels: int | None = None,
                     int_peak: float | None = None) -> FolderEvaluation:
    """Score every prediction in ``pred_dir`` against its ground truth in ``gt_dir``.

    Files are paired by :func:`pair_by_stem`; unpaired files are reported in the result. The
    first bad pair (unreadable file, shapes that differ, values outside the data range) stops the
    run with a one-line :class:`~fogsim.errors.FogsimInputError` naming both files.

    ``task="image"``: ``metrics`` from ``psnr``, ``ssim``, ``ciede2000`` (default: all three) and
    ``fog_density`` (no-reference, of the prediction, through ``fogsim.estimate``). The summary
    holds the mean of each metric over the pairs (a PSNR of ``inf``, identical images, makes the
    mean ``inf``). Scales: each 8- or 16-bit image is read in [0, W], W its white level,
    ``int_peak`` when given (4095 for 12-bit data in 16-bit files) or its dtype's (255, 65535),
    and any other (float, or an integer ``.npy`` such as int32) in ``[0, data_range]``; the pair
    is then scored on one common scale:

    * both 8-bit or both 16-bit: data range ``data_range`` or ``int_peak`` when given (the two
      must then agree), else 255 or 65535; two 16-bit files that both peak at or below 4095
      scored with 65535 (10- or 12-bit data?) give one warning for the run;
    * a float (or int32 ...) image against an 8- or 16-bit one: the latter is rescaled from
      ``[0, W]`` to ``[0, data_range]``; ``data_range`` defaults to 1 for a float image, so a
      float prediction in [0, 1] scores against an 8-bit ground truth as it is, and one in
      [0, 255] needs ``data_range=255``; values outside ``[0, data_range]`` are refused, and so
      is a float image in [0, 1] under a ``data_range`` of 2 or more when its partner reaches
      more than 5% of W (the reverse mistake); a 16-bit file that peaks at or below 4095 is
      refused unless ``int_peak`` says its white level (12-bit data read as 16-bit would be
      16 times too dark);
    * float (or int32 ...) on both sides: ``data_range`` is required;
    * an 8-bit against a 16-bit image is refused (a 16-bit file may hold 10- or 12-bit data).

    ``task="segmentation"``: single-channel label maps (PNG or integer ``.npy``), train ids
    0..``num_classes``-1 with ``ignore_index``; ``label_ids`` (True/``"both"``, ``"gt"``,
    ``"pred"``) converts Cityscapes label ids with
    :func:`~fogsim.metrics.segmentation.label_id_to_train_id` first. Rows hold each image's mIoU
    and pixel accuracy; the summary's mIoU, pixel accuracy and per-class IoU come from the
    confusion matrix summed over all images (the Cityscapes convention), with NaN for classes
    absent from both ground truth and predictions, left out of the mean. Label files may be
    grey or palette images (VOC-style PNGs: the palette indices are the labels, and their
    transparency is no alpha to warn about), read as stored: an EXIF orientation tag is not
    applied to a label map (as the Cityscapes scripts read them), on every path. A ground truth
    in which every pixel is ``ignore_index`` is listed in ``gt_without_labels`` (it adds
    nothing); when no ground truth has a labelled pixel the run is refused.

    Parameters
    ----------
    pred_dir, gt_dir : path
        Prediction and ground-truth folders.
    metrics : sequence of str, optional
        Image task only (segmentation always reports IoU and pixel accuracy).
    task : {"image", "segmentation"}
    data_range, num_classes, ignore_index, label_ids
        As above.
    pred_suffix, gt_suffix, match
        Pairing (module docstring).
    progress : bool or None
        A tqdm progress bar on stderr (None: only on a terminal).
    max_pixels : int, optional
        Image size limit (:func:`fogsim.io.images.read_image_raw`).
    int_peak : float, optional
        Image task: the white level of the 8- and 16-bit files, in (0, 65535] (4095 for 12-bit
        data in 16-bit PNGs, 1023 for 10-bit); default their dtype's peak. Refused when no pair
        has an 8- or 16-bit file, and where a file exceeds it.

    Returns
    -------
    FolderEvaluation
    """
    import warnings

    from tqdm import tqdm

    from fogsim.metrics import image as im
    from fogsim.metrics import segmentation as seg
    from fogsim.physics.checks import real_scalar

    if task not in TASKS:
        raise FogsimInputError(f"task={task!r}: expected one of {', '.join(TASKS)}")
    if task == "image":
        names = tuple(DEFAULT_IMAGE_METRICS if metrics is None else
                      ([metrics] if isinstance(metrics, str) else metrics))
        unknown = [m for m in names if m not in IMAGE_METRICS]
        if unknown or not names:
            raise FogsimInputError(f"metrics: unknown {', '.join(map(repr, unknown)) or 'none given'}; "
                                   f"expected some of {', '.join(IMAGE_METRICS)}")
        if len(set(names)) != len(names):
            raise FogsimInputError("metrics: a metric is named twice")
        if int_peak is not None:
            int_peak = real_scalar(int_peak, "int_peak", lo=0.0, hi=65535.0, lo_open=True,
                                   expected="the white level of the 8- and 16-bit files, a "
                                   "number in (0, 65535] (4095 for 12-bit data in 16-bit files)")
    else:
        if int_peak is not None:
            raise FogsimInputError("int_peak: only for the image task (the white level of 8- "
                                   "and 16-bit images); label maps hold classes")
        if metrics not in (None, (), []):
            raise FogsimInputError("metrics: the segmentation task always reports IoU and pixel "
                                   "accuracy; give no metrics")
        map_pred, map_gt = _label_flags(label_ids)
        seg.confusion_matrix(np.zeros(1, np.uint8), np.zeros(1, np.uint8), num_classes,
                             ignore_index)  # validates num_classes and ignore_index up front
        if (map_pred or map_gt) and ignore_index != 255:
            raise FogsimInputError(f"ignore_index={ignore_index!r}: label ids (--label-ids) map "
                                   "the Cityscapes void labels to 255, so they need ignore_index "
                                   "255 (the default)")
    pairs, lone_pred, lone_gt = pair_by_stem(pred_dir, gt_dir, task=task, pred_suffix=pred_suffix,
                                             gt_suffix=gt_suffix, match=match)
    if not pairs:
        raise FogsimInputError(f"{pred_dir} and {gt_dir}: no file pairs "
                               f"({len(lone_pred)} predictions and {len(lone_gt)} ground truths "
                               "without a partner; see the pairing rule in docs/metrics.md)")
    rows: list[dict] = []
    conf = None
    empty_gt: list[str] = []
    low_bit: list[str] = []  # 16-bit pairs that peak <= 4095, scored with 65535
    int_files = False  # a pair with an 8- or 16-bit file (int_peak applies)
    bar = tqdm(pairs, desc=f"evaluate {task}", unit="file", disable=None if progress is None
               else not progress, dynamic_ncols=True, leave=False)
    try:
        for key, pp, gp in bar:
            p = _read(pp, "prediction", task, max_pixels)
            g = _read(gp, "ground truth", task, max_pixels)
            if p.shape != g.shape:
                raise FogsimInputError(f"{pp} ({_shape_text(p)}) and {gp} ({_shape_text(g)}): "
                                       "shapes differ")
            row: dict = {"name": key, "pred": str(pp), "gt": str(gp)}
            try:
                if task == "image":
                    pf, gf, dr, low = _match_kinds(p, g, data_range, pp, gp, int_peak)
                    if low:
                        low_bit.append(os.fspath(gp))
                    int_files = int_files or any(im.default_data_range(a.dtype) is not None
                                                 for a in (p, g))
                    for m in names:
                        if m == "psnr":
                            row["psnr"] = im.psnr(pf, gf, data_range=dr)
                        elif m == "ssim":
                            row["ssim"] = im.ssim(pf, gf, data_range=dr)
                        elif m == "ciede2000":
                            if pf.ndim == 2:  # the default metrics include it: say what to do
                                raise FogsimInputError(
                                    f"{pp} vs {gp}: grey images have no CIEDE2000 (a colour "
                                    "difference); score them with PSNR and SSIM only (--metrics "
                                    "psnr,ssim; in Python metrics=['psnr', 'ssim'])")
                            row["ciede2000"] = im.ciede2000(pf, gf, data_range=dr)
                        else:
                            from fogsim.metrics.density import fog_density

                            # the prediction on the common scale, [0, 1] (12-bit data in
                            # 16-bit PNGs, float in [0, 255]: --data-range says how)
                            row["fog_density"] = _as_number(fog_density(_unit_image(pf, dr, p)))
                else:
                    if map_pred:
                        p = seg.label_id_to_train_id(p, name="prediction")
                    if map_gt:
                        g = seg.label_id_to_train_id(g, name="ground truth")
                    c = seg.confusion_matrix(p, g, num_classes, ignore_index)
                    conf = c if conf is None else conf + c
                    if not c.any():
                        empty_gt.append(os.fspath(gp))
                    row.update(miou=seg.miou(c), pixel_accuracy=seg.pixel_accuracy(c),
                               pixels=int(c.sum()))
            except FogsimInputError as exc:
                msg = str(exc)
                raise FogsimInputError(msg if msg.startswith((str(pp), str(gp))) else
                                       f"{pp} vs {gp}: {msg}") from None
            rows.append(row)
    finally:
        bar.close()
    if int_peak is not None and not int_files:
        raise FogsimInputError(f"int_peak={int_peak:g}: no pair has an 8- or 16-bit file (it is "
                               "their white level); the peak of float images is data_range")
    if low_bit:
        more = f" and {len(low_bit) - 1} more" if len(low_bit) > 1 else ""
        warnings.warn(f"{low_bit[0]}{more}: two 16-bit files that both peak at or below "
                      f"{TWELVE_BIT_PEAK} (10- or 12-bit data?) are scored with the 16-bit range "
                      "65535; give their white level with int_peak (--int-peak 4095 for 12-bit, "
                      "1023 for 10-bit) or data_range", UserWarning, stacklevel=2)
    summary: dict = {"task": task, "files": len(rows), "unpaired_pred": len(lone_pred),
                     "unpaired_gt": len(lone_gt)}
    if task == "image":
        for m in names:
            summary[m] = float(np.mean([r[m] for r in rows]))
    else:
        if not conf.any():
            more = f" and {len(empty_gt) - 3} more" if len(empty_gt) > 3 else ""
            shown = ", ".join(empty_gt[:3]) + more
            raise FogsimInputError(f"{shown}: no labelled pixels in the ground truth (every pixel is "
                                   f"ignore_index {ignore_index}); nothing to score")
        summary.update(gt_without_labels=len(empty_gt))
        summary.update(miou=seg.miou(conf), pixel_accuracy=seg.pixel_accuracy(conf),
                       num_classes=int(num_classes), ignore_index=ignore_index,
                       per_class_iou=seg.class_iou(conf))
    return FolderEvaluation(task, rows, summary, [os.fspath(p) for p in lone_pred],
                            [os.fspath(p) for p in lone_gt], conf, empty_gt)
