"""Object detection: COCO AP through pycocotools' ``COCOeval`` (docs/metrics.md#detection).

The numbers are those of the official COCO evaluation (Lin et al., "Microsoft COCO: Common
Objects in Context", ECCV 2014; https://cocodataset.org/#detection-eval), computed by
``pycocotools.cocoeval.COCOeval`` itself (``evaluate``, ``accumulate``, ``summarize``), not by a
reimplementation. Install it with ``pip install 'fogsim[metrics]'``.

Conventions of COCOeval, which this module keeps:

* boxes are ``[x, y, width, height]`` in pixels, continuous coordinates (no "+1" on widths);
  IoU is the box IoU;
* AP is the mean over the 10 IoU thresholds 0.50:0.05:0.95 and over categories of the
  101-point interpolated precision (recall 0:0.01:1, precision made monotone); AP50 and AP75
  at one threshold; at most 100 detections per image (the highest scores);
* APs/APm/APl: objects whose area ``a`` (pixels) lies in COCOeval's closed ranges
  ``0 <= a <= 32^2``, ``32^2 <= a <= 96^2`` and ``96^2 <= a <= 1e10`` (``areaRng``), so an
  object of area exactly ``32^2`` or ``96^2`` counts in both neighbouring sizes, and one above
  ``1e10`` in none (not even in AP). The area of a ground truth is its annotation's ``area``
  field (in COCO the *segment* area, not the box's); for arrays given here it is the ``area``
  entry where that is > 0 and the box area ``w * h`` otherwise (torchmetrics' rule: its
  default ``area`` is zeros). The area of a detection is its box area;
* ``iscrowd`` ground truths can be matched by several detections and are never missed;
* a value COCOeval cannot compute (no ground truth of that size: it prints -1) is NaN here.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError

#: Names of ``COCOeval.stats`` (bbox), in order.
COCO_STATS: tuple[str, ...] = ("AP", "AP50", "AP75", "APs", "APm", "APl",
                               "AR1", "AR10", "AR100", "ARs", "ARm", "ARl")

BOX_FORMATS = ("xyxy", "xywh", "cxcywh")


def _pycocotools():
    try:
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    except ImportError as exc:
        raise FogsimDependencyError("COCO detection AP needs pycocotools: pip install "
                                    f"'fogsim[metrics]' ({exc})") from None
    return COCO, COCOeval


def _load_json(src, what: str):
    p = Path(src)
    try:
        with open(p, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise FogsimInputError(f"{p}: {what} file not found") from None
    except IsADirectoryError:
        raise FogsimInputError(f"{p}: {what}: expected a JSON file, found a directory") from None
    except UnicodeDecodeError:
        raise FogsimInputError(f"{p}: {what}: not UTF-8 JSON") from None
    except json.JSONDecodeError as exc:
        raise FogsimInputError(f"{p}: {what}: invalid JSON ({exc.msg} at line {exc.lineno})") from None


def _to_xywh(boxes, box_format: str, where: str) -> np.ndarray:
    b = np.asarray(boxes, dtype=np.float64) if len(np.shape(boxes)) else np.zeros((0, 4))
    if b.size == 0:
        return np.zeros((0, 4))
    if b.ndim != 2 or b.shape[1] != 4:
        raise FogsimInputError(f"{where}: expected boxes of shape (N, 4), got {b.shape}")
    if not np.isfinite(b).all():
        raise FogsimInputError(f"{where}: boxes hold NaN or infinite values")
    if box_format == "xyxy":
        b = np.column_stack([b[:, 0], b[:, 1], b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]])
    elif box_format == "cxcywh":
        b = np.column_stack([b[:, 0] - b[:, 2] / 2, b[:, 1] - b[:, 3] / 2, b[:, 2], b[:, 3]])
    if (b[:, 2] < 0).any() or (b[:, 3] < 0).any():
        raise FogsimInputError(f"{where}: boxes with negative width or height (box_format="
                               f"{box_format!r}: is that the format of the boxes?)")
    return b


def _field(d: Mapping, key: str, where: str, n: int | None = None, dtype=None):
    if key not in d:
        if n == 0:
            return np.zeros(0)
        raise FogsimInputError(f"{where}: missing {key!r}")
    a = np.asarray(d[key])
    if a.ndim > 1:
        raise FogsimInputError(f"{where}: expected {key!r} of shape (N,), got {a.shape}")
    a = a.reshape(-1)
    if a.size and dtype == "int" and a.dtype.kind not in "ui":
        whole = a.dtype.kind == "f" and bool(np.isfinite(a).all()) and bool((a == np.round(a)).all())
        if not whole:  # float labels are accepted when they are whole numbers (torch.float ids)
            raise FogsimInputError(f"{where}: {key!r} must be integers")
    if a.size and dtype == "float" and (a.dtype.kind not in "uif"
                                         or not np.isfinite(a.astype(float)).all()):
        raise FogsimInputError(f"{where}: {key!r} must be finite numbers")
    if n is not None and len(a) != n:
        raise FogsimInputError(f"{where}: {len(a)} {key!r} for {n} boxes")
    return a


def _from_arrays(preds: Sequence, targets: Sequence, box_format: str, class_names) -> tuple[dict, list]:
    """COCO ground-truth dict and result list from per-image arrays (torchmetrics' layout)."""
    if isinstance(preds, Mapping) or isinstance(targets, Mapping):
        raise FogsimInputError("predictions/targets: expected a list with one dict per image "
                               "({'boxes', 'labels'[, 'scores']})")
    if len(preds) != len(targets):
        raise FogsimInputError(f"predictions: {len(preds)} images but targets: {len(targets)}")
    images, anns, dets, cats = [], [], [], set()
    for i, (p, t) in enumerate(zip(preds, targets)):
        img_id = i + 1
        images.append({"id": img_id})
        for what, d in (("targets", t), ("predictions", p)):
            if not isinstance(d, Mapping):
                raise FogsimInputError(f"{what}[{i}]: expected a dict with 'boxes' and 'labels', "
                                       f"got {type(d).__name__}")
        tb = _to_xywh(t.get("boxes", []), box_format, f"targets[{i}]")
        tl = _field(t, "labels", f"targets[{i}]", len(tb), "int")
        crowd = (_field(t, "iscrowd", f"targets[{i}]", len(tb), "int") if "iscrowd" in t
                 else np.zeros(len(tb), int))
        area = tb[:, 2] * tb[:, 3]  # the box area, w * h
        if "area" in t:  # torchmetrics' rule: an area <= 0 (its default, zeros) is the box's
            given = _field(t, "area", f"targets[{i}]", len(tb), "float").astype(np.float64)
            area = np.where(given > 0, given, area)
        for b, lab, c, a in zip(tb, tl, crowd, area):
            anns.append({"id": len(anns) + 1, "image_id": img_id, "category_id": int(lab),
                         "bbox": [float(v) for v in b], "area": float(a), "iscrowd": int(c)})
            cats.add(int(lab))
        pb = _to_xywh(p.get("boxes", []), box_format, f"predictions[{i}]")
        pl = _field(p, "labels", f"predictions[{i}]", len(pb), "int")
        ps = _field(p, "scores", f"predictions[{i}]", len(pb), "float")
        for b, lab, s in zip(pb, pl, ps):
            dets.append({"image_id": img_id, "category_id": int(lab), "bbox": [float(v) for v in b],
                         "score": float(s)})
            cats.add(int(lab))
    names = dict(class_names) if isinstance(class_names, Mapping) else (
        dict(enumerate(class_names)) if class_names is not None else {})
    categories = [{"id": c, "name": str(names.get(c, c))} for c in sorted(cats)]
    return {"images": images, "annotations": anns, "categories": categories}, dets


def _is_number(v) -> bool:
    """A JSON number: int or float, not a bool (``True`` is no coordinate)."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _finite(v) -> float | None:
    """``v`` as a finite float, or None when it is not a finite number (huge ints included)."""
    if not _is_number(v):
        return None
    try:
        f = float(v)
    except OverflowError:
        return None
    return f if math.isfinite(f) else None


def _short(v) -> str:
    text = json.dumps(v, default=repr) if not isinstance(v, np.generic) else repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _json_bbox(v, where: str) -> list[float]:
    """A COCO ``[x, y, w, h]`` box: 4 finite numbers, ``w, h >= 0``."""
    vals = [_finite(x) for x in v] if isinstance(v, (list, tuple)) and len(v) == 4 else None
    if vals is None or any(x is None for x in vals):
        raise FogsimInputError(f"{where}: bbox={_short(v)}: expected 4 finite numbers [x, y, w, h]")
    if vals[2] < 0 or vals[3] < 0:
        raise FogsimInputError(f"{where}: bbox={_short(v)}: width and height must be >= 0 "
                               "(COCO boxes are [x, y, w, h], not [x1, y1, x2, y2])")
    return vals


def _json_id(v, where: str, key: str):
    """An image or category id: an integer (COCO's type) or a string, never a list, dict,
    float or bool (pycocotools indexes them in dicts and sorts them)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, str, np.integer)):
        raise FogsimInputError(f"{where}: {key}={_short(v)}: expected an integer (or string) id")
    return int(v) if isinstance(v, np.integer) else v


def _id_set(items: list, where: str, key: str) -> set:
    ids: set = set()
    for n, item in enumerate(items):
        w = f"{where}: {key}[{n}]"
        if not isinstance(item, Mapping):
            raise FogsimInputError(f"{w}: expected an object with an 'id', got {type(item).__name__}")
        if "id" not in item:
            raise FogsimInputError(f"{w}: every {key[:-1] if key != 'categories' else 'category'} "
                                   "needs an 'id'")
        i = _json_id(item["id"], w, "id")
        if i in ids:
            raise FogsimInputError(f"{w}: id {i!r} appears twice in {key!r}")
        ids.add(i)
    if len({type(i) for i in ids}) > 1:
        raise FogsimInputError(f"{where}: {key!r} mixes integer and string ids; use one kind")
    return ids


def _check_gt(gt: dict, where: str) -> dict:
    """Validate a COCO annotation dict (every field COCOeval reads, with its type) and return a
    copy ready for pycocotools: boxes as floats, ``area`` and ``iscrowd`` filled in, annotation
    ids renumbered from 1."""
    if not isinstance(gt, Mapping):
        raise FogsimInputError(f"{where}: expected a COCO annotation object with 'images', "
                               "'annotations' and 'categories'")
    for key in ("images", "annotations", "categories"):
        if not isinstance(gt.get(key), list):
            raise FogsimInputError(f"{where}: expected a list {key!r}")
    gt = copy.deepcopy(dict(gt))
    img_ids = _id_set(gt["images"], where, "images")
    cat_ids = _id_set(gt["categories"], where, "categories")
    for n, a in enumerate(gt["annotations"]):
        w = f"{where}: annotation {n}"
        if not isinstance(a, Mapping):
            raise FogsimInputError(f"{w} is not an object")
        for key in ("image_id", "category_id", "bbox"):
            if key not in a:
                raise FogsimInputError(f"{where}: annotation {n} has no {key!r}")
        if _json_id(a["image_id"], w, "image_id") not in img_ids:
            raise FogsimInputError(f"{w}: image_id {a['image_id']!r} is not in 'images'")
        if _json_id(a["category_id"], w, "category_id") not in cat_ids:
            raise FogsimInputError(f"{w}: category_id {a['category_id']!r} is not in 'categories'")
        b = _json_bbox(a["bbox"], w)
        a["bbox"] = b
        if "area" in a:
            area = _finite(a["area"])
            if area is None or area < 0:
                raise FogsimInputError(f"{w}: area={_short(a['area'])}: expected a finite number >= 0")
            a["area"] = area
        else:
            a["area"] = float(b[2] * b[3])
        crowd = a.get("iscrowd", 0)
        if isinstance(crowd, (bool, np.bool_)) or crowd not in (0, 1):
            raise FogsimInputError(f"{w}: iscrowd={_short(crowd)}: expected 0 or 1")
        a["iscrowd"] = int(crowd)
        # COCOeval marks unmatched detections with gt id 0, so an annotation with id 0 would
        # turn its true positive into a false positive: renumber from 1 (ids are not reported)
        a["id"] = n + 1
    return gt


def _check_dets(dets, gt: dict, where: str) -> list:
    """Validate a COCO result list against the (validated) ground truth."""
    if isinstance(dets, Mapping) and "annotations" in dets:
        dets = dets["annotations"]
    if not isinstance(dets, list):
        raise FogsimInputError(f"{where}: expected a COCO result list of "
                               "{'image_id', 'category_id', 'bbox', 'score'}")
    img_ids = {im["id"] for im in gt["images"]}
    cat_ids = {c["id"] for c in gt["categories"]}
    out = []
    for n, d in enumerate(dets):
        w = f"{where}: result {n}"
        if not isinstance(d, Mapping):
            raise FogsimInputError(f"{w} is not an object")
        for key in ("image_id", "category_id", "bbox", "score"):
            if key not in d:
                raise FogsimInputError(f"{where}: result {n} has no {key!r}")
        if _json_id(d["image_id"], w, "image_id") not in img_ids:
            raise FogsimInputError(f"{w}: image_id {d['image_id']!r} is not in the "
                                   "ground truth's images")
        if _json_id(d["category_id"], w, "category_id") not in cat_ids:
            raise FogsimInputError(f"{w}: category_id {d['category_id']!r} is not "
                                   "in the ground truth's categories")
        s = _finite(d["score"])
        if s is None:
            raise FogsimInputError(f"{w}: score {_short(d['score'])} is not a finite number")
        b = _json_bbox(d["bbox"], w)
        out.append({"image_id": d["image_id"], "category_id": d["category_id"], "bbox": b,
                    "score": s})
    return out


def category_labels(categories: Sequence[Mapping]) -> dict:
    """Display names of COCO categories, ``{id: label}``, unique even where names repeat.

    A category's label is its ``name`` (its id where it has none); a name shared by several
    categories is shown with the id, ``"car (id 3)"``, so that no category hides another.

    Examples
    --------
    >>> category_labels([{"id": 1, "name": "car"}, {"id": 3, "name": "car"}, {"id": 4, "name": "bus"}])
    {1: 'car (id 1)', 3: 'car (id 3)', 4: 'bus'}
    """
    names = {c["id"]: str(c.get("name", c["id"])) for c in categories}
    counts: dict[str, int] = {}
    for v in names.values():
        counts[v] = counts.get(v, 0) + 1
    labels = {i: (v if counts[v] == 1 else f"{v} (id {i})") for i, v in names.items()}
    if len(set(labels.values())) != len(labels):  # a name that looks like "car (id 3)" itself
        labels = {i: f"{v} (id {i})" for i, v in names.items()}
    return labels


def coco_ap(predictions, targets, *, box_format: str = "xyxy", class_names=None,
            per_class: bool = True) -> dict:
    """COCO box AP and AR of detections against ground truth, by pycocotools' ``COCOeval``.

    Two input forms:

    * **arrays** (torchmetrics' ``MeanAveragePrecision`` layout): ``predictions`` and
      ``targets`` are lists with one dict per image, ``{"boxes": (N, 4), "scores": (N,),
      "labels": (N,)}`` and ``{"boxes": (M, 4), "labels": (M,)[, "iscrowd": (M,)][, "area":
      (M,)]}``; boxes in ``box_format`` (``"xyxy"`` pixels by default, as torchvision;
      ``"xywh"`` as COCO; ``"cxcywh"``); images get ids 1, 2, ... in list order; a target's
      area is ``area`` where given and > 0, else its box area ``w * h`` (as torchmetrics);
    * **COCO json**: ``targets`` a COCO annotation file (path) or dict (``images``,
      ``annotations``, ``categories``); ``predictions`` a COCO result file or list
      (``[{"image_id", "category_id", "bbox": [x, y, w, h], "score"}]``).

    Parameters
    ----------
    predictions, targets
        As above.
    box_format : {"xyxy", "xywh", "cxcywh"}
        Box layout of the array form (COCO json is always ``[x, y, w, h]``).
    class_names : sequence or mapping, optional
        Names of the array form's labels (index or ``{label: name}``), for ``per_class``.
    per_class : bool
        Also report the AP@[.5:.95] of each category: ``per_class``, ``{label: AP}``, and
        ``per_class_table``, a list of ``{"category_id", "category", "AP"}`` in id order. The
        label is the category's name, with its id where names repeat (``"car (id 3)"``,
        :func:`category_labels`), so that every category keeps its own entry.

    Returns
    -------
    dict
        ``AP`` (AP@[.5:.95]), ``AP50``, ``AP75``, ``APs``, ``APm``, ``APl``, ``AR1``, ``AR10``,
        ``AR100``, ``ARs``, ``ARm``, ``ARl`` as floats in [0, 1] (NaN where COCOeval gives -1:
        no ground truth of that kind), ``num_images``, ``num_detections``, ``num_ground_truth``
        and, with ``per_class``, ``per_class`` and ``per_class_table``.

    Raises
    ------
    FogsimInputError
        A malformed input, before pycocotools sees it: ids that are not integers (or strings),
        a ``bbox`` that is not 4 finite numbers ``[x, y, w, h]`` with ``w, h >= 0`` (booleans
        are not numbers), an ``area`` that is not a finite number (COCO json: not >= 0 either),
        an ``iscrowd`` other than 0 or 1, a ``score`` that is not a finite number, unknown image
        or category ids, repeated image or category ids.

    Examples
    --------
    >>> gt = [{"boxes": [[0, 0, 100, 100]], "labels": [1]}]
    >>> det = [{"boxes": [[0, 0, 100, 100]], "scores": [0.9], "labels": [1]}]
    >>> coco_ap(det, gt)["AP"]  # doctest: +SKIP
    1.0
    """
    COCO, COCOeval = _pycocotools()
    if box_format not in BOX_FORMATS:
        raise FogsimInputError(f"box_format={box_format!r}: expected one of {', '.join(BOX_FORMATS)}")
    coco_form = isinstance(targets, (str, os.PathLike, Mapping))
    if coco_form:
        gt_where = str(targets) if isinstance(targets, (str, os.PathLike)) else "targets"
        gt = _load_json(targets, "COCO annotation") if gt_where != "targets" else targets
        gt = _check_gt(gt, gt_where)
        det_where = str(predictions) if isinstance(predictions, (str, os.PathLike)) else "predictions"
        raw = _load_json(predictions, "COCO result") if det_where != "predictions" else predictions
        dets = _check_dets(raw, gt, det_where)
    else:
        if isinstance(predictions, (str, os.PathLike, Mapping)):
            raise FogsimInputError("predictions: a COCO result file needs targets as a COCO "
                                   "annotation file or dict")
        gt, dets = _from_arrays(list(predictions), list(targets), box_format, class_names)
        gt = _check_gt(gt, "targets")
    gt.setdefault("info", {})
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        coco_gt = COCO()
        coco_gt.dataset = gt
        coco_gt.createIndex()
        if dets:
            coco_dt = coco_gt.loadRes(copy.deepcopy(dets))
        else:  # loadRes cannot take an empty list (it reads anns[0]): an empty result set
            coco_dt = COCO()
            coco_dt.dataset = {"images": list(gt["images"]), "categories": copy.deepcopy(gt["categories"]),
                               "annotations": []}
            coco_dt.createIndex()
        ev = COCOeval(coco_gt, coco_dt, iouType="bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    out: dict = {name: (float("nan") if v < 0 else float(v)) for name, v in zip(COCO_STATS, ev.stats)}
    out.update(num_images=len(gt["images"]), num_detections=len(dets),
               num_ground_truth=len(gt["annotations"]))
    if per_class:
        prec = ev.eval["precision"]  # (T, R, K, A, M): all areas (0), maxDets 100 (last)
        labels = category_labels(gt["categories"])
        table = []
        for k, cat in enumerate(ev.params.catIds):  # keyed by id: names may repeat
            p = prec[:, :, k, 0, -1]
            p = p[p > -1]
            table.append({"category_id": cat, "category": labels[cat],
                          "AP": float(p.mean()) if p.size else float("nan")})
        out["per_class"] = {r["category"]: r["AP"] for r in table}
        out["per_class_table"] = table
    return out
