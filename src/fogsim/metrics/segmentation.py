"""Semantic segmentation: confusion matrix, per-class IoU and mIoU (docs/metrics.md#segmentation).

The conventions are those of the official Cityscapes pixel-level evaluation
(``cityscapesscripts/evaluation/evalPixelLevelSemanticLabeling.py``, Cordts et al., CVPR 2016):

* one confusion matrix is **accumulated over the whole dataset** (sum the matrices of the images)
  and the IoUs are computed from the sum, not averaged over images;
* ``IoU_c = TP / (TP + FP + FN)``; ground-truth pixels labelled ``ignore_index`` (255: the void
  classes) count nowhere; a prediction of ``ignore_index`` (a void label) on a valid ground-truth
  pixel is a **false negative** of that pixel's class (it is wrong, and no class gets a false
  positive);
* a class that is absent from both ground truth and prediction (``TP + FP + FN = 0``) has IoU
  **NaN** and is **left out of the mean** (Cityscapes' ``getScoreAverage``); a class absent from
  the ground truth but predicted somewhere has IoU 0 and does count.

Label ids and train ids (``cityscapesscripts/helpers/labels.py``): ``*_gtFine_labelIds.png``
store the 34 label ids 0-33; training and this module use the 19 train ids 0-18, 255 = ignored;
:func:`label_id_to_train_id` maps one onto the other.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fogsim.errors import FogsimInputError


class CityscapesLabel(NamedTuple):
    """One row of ``cityscapesscripts/helpers/labels.py``: name, label id, train id,
    ignoreInEval."""

    name: str
    id: int
    train_id: int
    ignore_in_eval: bool


#: The 35 Cityscapes labels (label id, train id), as in the official ``labels.py``; train id 255
#: (and -1 for the license plate) means "not a training class, ignored in evaluation".
CITYSCAPES_LABELS: tuple[CityscapesLabel, ...] = tuple(CityscapesLabel(*row) for row in (
    ("unlabeled", 0, 255, True), ("ego vehicle", 1, 255, True),
    ("rectification border", 2, 255, True), ("out of roi", 3, 255, True),
    ("static", 4, 255, True), ("dynamic", 5, 255, True), ("ground", 6, 255, True),
    ("road", 7, 0, False), ("sidewalk", 8, 1, False), ("parking", 9, 255, True),
    ("rail track", 10, 255, True), ("building", 11, 2, False), ("wall", 12, 3, False),
    ("fence", 13, 4, False), ("guard rail", 14, 255, True), ("bridge", 15, 255, True),
    ("tunnel", 16, 255, True), ("pole", 17, 5, False), ("polegroup", 18, 255, True),
    ("traffic light", 19, 6, False), ("traffic sign", 20, 7, False),
    ("vegetation", 21, 8, False), ("terrain", 22, 9, False), ("sky", 23, 10, False),
    ("person", 24, 11, False), ("rider", 25, 12, False), ("car", 26, 13, False),
    ("truck", 27, 14, False), ("bus", 28, 15, False), ("caravan", 29, 255, True),
    ("trailer", 30, 255, True), ("train", 31, 16, False), ("motorcycle", 32, 17, False),
    ("bicycle", 33, 18, False), ("license plate", -1, -1, True),
))

#: The 19 Cityscapes training classes, indexed by train id 0-18.
CITYSCAPES_TRAIN_CLASSES: tuple[str, ...] = tuple(
    lab.name for lab in sorted((lab for lab in CITYSCAPES_LABELS if 0 <= lab.train_id < 255),
                               key=lambda lab: lab.train_id))

#: Largest ``num_classes`` accepted: the (K, K + 1) int64 confusion matrix is dense (4096
#: classes: 134 MB), and no label-map benchmark has more classes (ADE20K-full: 3688).
MAX_CLASSES = 4096

_IGNORE = 255
# lookup table indexed by label id + 1 (so that -1 is index 0); -2 marks "not a label id"
_LUT = np.full(257, -2, dtype=np.int16)
for _lab in CITYSCAPES_LABELS:
    _LUT[_lab.id + 1] = _IGNORE if _lab.train_id < 0 else _lab.train_id
_LUT[_IGNORE + 1] = _IGNORE  # 255 stays "ignored"


def label_id_to_train_id(label_ids, *, name: str = "label ids") -> np.ndarray:
    """Map Cityscapes label ids (``*_gtFine_labelIds.png``) to train ids (uint8).

    Label ids 0-33 map as the official ``labels.py`` says (road 7 -> 0, ..., bicycle 33 -> 18;
    the 15 void and non-evaluated labels -> 255). The license plate (label id -1, train id -1 in
    ``labels.py``) maps to 255, and 255 stays 255 (an already ignored pixel). Any other value is
    refused: it is not a Cityscapes label id (train ids given by mistake show as values 0-18 and
    cannot be told apart, so keep the two kinds of file apart).

    Parameters
    ----------
    label_ids : array of int
        Label ids, any shape.
    name : str
        What the array is, for error messages (a file name).

    Returns
    -------
    ndarray of uint8
        Train ids 0-18, 255 = ignored.

    Examples
    --------
    >>> label_id_to_train_id(np.array([7, 8, 26, 33, 0, 9, -1, 255])).tolist()
    [0, 1, 13, 18, 255, 255, 255, 255]
    """
    a = np.asarray(label_ids)
    if a.dtype.kind not in "ui" or a.dtype == np.bool_:
        raise FogsimInputError(f"{name}: expected integer Cityscapes label ids, got dtype {a.dtype}")
    idx = a.astype(np.int64) + 1
    bad = (idx < 0) | (idx > 256)
    out = _LUT[np.clip(idx, 0, 256)]
    bad |= out == -2
    if bad.any():
        v = int(a[bad].flat[0])
        raise FogsimInputError(f"{name}: value {v} is not a Cityscapes label id (0-33, -1 for the "
                               "license plate, 255 ignored)")
    return out.astype(np.uint8)


def _check_labels(a, name: str) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype.kind not in "ui" or a.dtype == np.bool_:
        raise FogsimInputError(f"{name}: expected an integer label map, got dtype {a.dtype}")
    return a


def confusion_matrix(pred, gt, num_classes: int, ignore_index: int | None = 255) -> np.ndarray:
    """Pixel confusion matrix of a label map against its ground truth, with :func:`numpy.bincount`.

    ``conf[i, j]`` counts the pixels of ground-truth class ``i`` predicted as class ``j``; the
    matrix has ``num_classes + 1`` columns, the last one counting ground-truth pixels of class
    ``i`` predicted as ``ignore_index`` (false negatives of class ``i``, as the Cityscapes
    evaluation counts predictions of void labels). Ground-truth pixels equal to ``ignore_index``
    are left out. The result is an int64 count: sum the matrices of every image of a dataset and
    compute :func:`miou` once from the sum (the Cityscapes convention).

    Parameters
    ----------
    pred, gt : array of int
        Predicted and ground-truth class ids (train ids), the same shape.
    num_classes : int
        Number of classes K (19 for Cityscapes); valid ids are 0 .. K-1; at most
        :data:`MAX_CLASSES` (4096: the matrix is dense).
    ignore_index : int or None
        Ground-truth (and prediction) value to ignore (255 by default); None: every value must be
        a class. It must not be one of the classes 0 .. K-1.

    Returns
    -------
    ndarray of int64, shape (K, K + 1)

    Raises
    ------
    FogsimInputError
        Shapes differ, or a value is neither a class nor ``ignore_index`` (label ids instead of
        train ids? see :func:`label_id_to_train_id`).

    Examples
    --------
    >>> gt = np.array([[0, 0, 1, 255]]); pred = np.array([[0, 1, 1, 0]])
    >>> confusion_matrix(pred, gt, 2).tolist()
    [[1, 1, 0], [0, 1, 0]]
    """
    if isinstance(num_classes, bool) or not isinstance(num_classes, (int, np.integer)) or num_classes < 1:
        raise FogsimInputError(f"num_classes={num_classes!r}: expected an integer >= 1")
    if num_classes > MAX_CLASSES:
        raise FogsimInputError(f"num_classes={num_classes}: expected at most {MAX_CLASSES} (the "
                               "(K, K + 1) confusion matrix is dense)")
    k = int(num_classes)
    if ignore_index is not None:
        if isinstance(ignore_index, bool) or not isinstance(ignore_index, (int, np.integer)):
            raise FogsimInputError(f"ignore_index={ignore_index!r}: expected an integer or None")
        if 0 <= ignore_index < k:
            raise FogsimInputError(f"ignore_index={ignore_index}: is one of the classes 0..{k - 1}; "
                                   "use a value outside them (255) or None")
    p = _check_labels(pred, "pred")
    g = _check_labels(gt, "gt")
    if p.shape != g.shape:
        raise FogsimInputError(f"pred shape {p.shape} does not match gt shape {g.shape}")

    def not_a_class(name: str, v: int) -> FogsimInputError:
        return FogsimInputError(f"{name}: value {v} is not a class 0..{k - 1}"
                                + (f" nor ignore_index {ignore_index}" if ignore_index is not None else "")
                                + " (Cityscapes label ids? convert them with label_id_to_train_id)")

    # uint64 values beyond int64 would wrap (to negative ids, or onto a negative ignore_index) in
    # the int64 arithmetic below: none is a class, report the true value
    big = np.iinfo(np.int64).max
    for name, a in (("gt", g), ("pred", p)):
        if a.dtype == np.uint64 and a.size and int(a.max()) > big:
            raise not_a_class(name, int(a.ravel()[np.argmax(a.ravel() > big)]))
    g = g.astype(np.int64, copy=False).ravel()
    p = p.astype(np.int64, copy=False).ravel()
    if ignore_index is not None:
        keep = g != ignore_index
        g, p = g[keep], p[keep]
    bad_g = (g < 0) | (g >= k)
    if bad_g.any():
        raise not_a_class("gt", int(g[bad_g][0]))
    ign = p == ignore_index if ignore_index is not None else np.zeros(p.shape, bool)
    bad_p = ~ign & ((p < 0) | (p >= k))
    if bad_p.any():
        raise not_a_class("pred", int(p[bad_p][0]))
    p = np.where(ign, k, p)  # the last column: predicted as ignored
    return np.bincount(g * (k + 1) + p, minlength=k * (k + 1)).reshape(k, k + 1).astype(np.int64)


def _check_conf(conf) -> np.ndarray:
    c = np.asarray(conf)
    if c.ndim != 2 or c.shape[0] < 1 or c.shape[1] not in (c.shape[0], c.shape[0] + 1):
        raise FogsimInputError(f"conf: expected a (K, K) or (K, K + 1) confusion matrix, got shape "
                               f"{c.shape}")
    if c.dtype.kind not in "uif" or c.dtype == np.bool_:
        raise FogsimInputError(f"conf: expected counts, got dtype {c.dtype}")
    if c.dtype.kind == "f" and not np.isfinite(c).all():
        raise FogsimInputError("conf: holds NaN or infinite counts")
    if (c < 0).any():
        raise FogsimInputError("conf: holds negative counts")
    return c.astype(np.float64)


def iou_per_class(conf) -> np.ndarray:
    """IoU of each class from a confusion matrix: ``TP / (TP + FP + FN)``.

    ``TP = conf[c, c]``, ``FN`` = the rest of row ``c`` (including the last, "predicted as
    ignored", column of a (K, K + 1) matrix), ``FP`` = the rest of column ``c``. A class with
    ``TP + FP + FN = 0`` (absent from ground truth and prediction) is NaN.

    Parameters
    ----------
    conf : array, shape (K, K) or (K, K + 1)
        Rows ground truth, columns prediction (:func:`confusion_matrix`).

    Returns
    -------
    ndarray of float64, shape (K,)
    """
    c = _check_conf(conf)
    k = c.shape[0]
    tp = np.diag(c[:, :k])
    fn = c.sum(axis=1) - tp
    fp = c[:, :k].sum(axis=0) - tp
    denom = tp + fp + fn
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(denom > 0, tp / np.where(denom > 0, denom, 1), np.nan)


def miou(conf) -> float:
    """Mean IoU over the classes whose IoU is defined (NaN classes are left out, as Cityscapes'
    ``getScoreAverage`` does); NaN if no class is defined.

    Examples
    --------
    >>> conf = np.array([[3, 1], [0, 2]])          # IoU 3/4 and 2/3
    >>> round(miou(conf), 6)
    0.708333
    """
    iou = iou_per_class(conf)
    valid = ~np.isnan(iou)
    return float(iou[valid].mean()) if valid.any() else float("nan")


def pixel_accuracy(conf) -> float:
    """Share of the evaluated (not ignored) ground-truth pixels that are predicted right; NaN for
    an empty matrix."""
    c = _check_conf(conf)
    total = c.sum()
    return float(np.trace(c[:, :c.shape[0]]) / total) if total > 0 else float("nan")


def class_names_for(num_classes: int) -> tuple[str, ...]:
    """The Cityscapes training class names for 19 classes, else ``class_0``, ``class_1``, ..."""
    if num_classes == len(CITYSCAPES_TRAIN_CLASSES):
        return CITYSCAPES_TRAIN_CLASSES
    return tuple(f"class_{i}" for i in range(num_classes))


def class_iou(conf, class_names=None) -> dict[str, float]:
    """Per-class IoU as ``{name: IoU}`` (NaN for classes absent from ground truth and prediction).

    ``class_names`` defaults to the 19 Cityscapes training classes for a 19-class matrix (train
    id order: road, sidewalk, building, wall, fence, pole, traffic light, traffic sign,
    vegetation, terrain, sky, person, rider, car, truck, bus, train, motorcycle, bicycle) and to
    ``class_<i>`` otherwise.
    """
    iou = iou_per_class(conf)
    names = class_names_for(len(iou)) if class_names is None else tuple(str(n) for n in class_names)
    if len(names) != len(iou):
        raise FogsimInputError(f"class_names: {len(names)} names for {len(iou)} classes")
    if len(set(names)) != len(names):
        raise FogsimInputError("class_names: names repeat")
    return {n: float(v) for n, v in zip(names, iou)}
