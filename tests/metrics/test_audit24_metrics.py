"""Audit 24, metrics: a folder inside the other one, a prediction linked to its ground truth,
label maps read as stored (EXIF orientation not applied, on every path), a palette's
transparency, torchmetrics' ``area <= 0`` rule and COCOeval's closed area ranges."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fogsim.errors import FogsimInputError
from fogsim.io.images import AlphaChannelWarning, exif_orientation, write_image
from fogsim.metrics import evaluate_folders, psnr
from fogsim.metrics.folders import pair_by_stem

from .test_evaluate_folders_cli import run  # the CLI with its exit code
from .test_evaluate_hostile import one_line_error

REPO = Path(__file__).resolve().parents[2]


def _image(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (16, 16, 3), dtype=np.uint8)


# --------------------------------------------------------------------------- 1. nested folders


def test_prediction_folder_inside_ground_truth_folder_is_not_its_own_truth(tmp_path, capsys):
    gt = tmp_path / "gt"
    pred = gt / "dehazed"
    pred.mkdir(parents=True)
    g = _image()
    write_image(gt / "a_clear.png", g)
    write_image(pred / "a.png", g // 2)  # a poor prediction
    pairs, lone_pred, lone_gt = pair_by_stem(pred, gt)
    assert pairs == []  # the old rule paired dehazed/a.png with itself (PSNR inf)
    assert lone_pred == [pred / "a.png"] and lone_gt == [gt / "a_clear.png"]
    rc, _, err = run(["evaluate", pred, gt, "--no-progress"], capsys)
    one_line_error(rc, err, "no file pairs", "1 predictions and 1 ground truths")
    r = evaluate_folders(pred, gt, gt_suffix="_clear")
    assert [(row["pred"], row["gt"]) for row in r.rows] == [(str(pred / "a.png"),
                                                             str(gt / "a_clear.png"))]
    assert r.summary["psnr"] == pytest.approx(psnr(g // 2, g)) and r.summary["psnr"] < 20


def test_ground_truth_folder_inside_prediction_folder(tmp_path):
    pred = tmp_path / "out"
    gt = pred / "clear"
    gt.mkdir(parents=True)
    g = _image(1)
    write_image(pred / "a.png", g // 2)
    write_image(gt / "a.png", g)
    # the old rule found out/clear/a.png among the predictions too: "two prediction files"
    pairs, lone_pred, lone_gt = pair_by_stem(pred, gt)
    assert pairs == [("a", pred / "a.png", gt / "a.png")] and not lone_pred and not lone_gt
    assert evaluate_folders(pred, gt).summary["psnr"] == pytest.approx(psnr(g // 2, g))


@pytest.mark.parametrize("link", ["symlink", "hardlink"])
def test_prediction_linked_to_its_ground_truth_is_refused(tmp_path, capsys, link):
    (tmp_path / "pred").mkdir()
    (tmp_path / "gt").mkdir()
    write_image(tmp_path / "gt" / "x.png", _image(2))
    try:
        (os.symlink if link == "symlink" else os.link)(tmp_path / "gt" / "x.png",
                                                        tmp_path / "pred" / "x.png")
    except (OSError, NotImplementedError) as exc:  # pragma: no cover - a file system without links
        pytest.skip(f"no {link}: {exc}")
    with pytest.raises(FogsimInputError, match="same file") as e:
        pair_by_stem(tmp_path / "pred", tmp_path / "gt")
    assert str(tmp_path / "pred" / "x.png") in str(e.value)
    assert str(tmp_path / "gt" / "x.png") in str(e.value)
    rc, _, err = run(["evaluate", tmp_path / "pred", tmp_path / "gt", "--no-progress"], capsys)
    one_line_error(rc, err, "same file", str(tmp_path / "pred" / "x.png"))


def test_symlinked_inner_folder_is_still_left_out(tmp_path):
    """The prediction folder given through a link to a folder inside the ground truth."""
    gt = tmp_path / "gt"
    (gt / "dehazed").mkdir(parents=True)
    write_image(gt / "a_clear.png", _image(3))
    write_image(gt / "dehazed" / "a.png", _image(4))
    os.symlink(gt / "dehazed", tmp_path / "pred")
    pairs, lone_pred, lone_gt = pair_by_stem(tmp_path / "pred", gt)
    assert pairs == [] and lone_gt == [gt / "a_clear.png"]


# --------------------------------------------------------------------------- 3. label EXIF


def _labels(h: int = 6, w: int = 10, dtype=np.uint8) -> np.ndarray:
    """Classes 1 (top) and 2 (bottom), with class 0 on the left column: no turn keeps it."""
    lab = np.ones((h, w), dtype)
    lab[h // 2:] = 2
    lab[:, 0] = 0
    return lab


def _save(path: Path, lab: np.ndarray, kind: str, orientation: int | None) -> None:
    img = Image.fromarray(lab)
    if kind == "palette":
        img = img.convert("P")
        img.putpalette([0, 0, 0, 255, 0, 0, 0, 255, 0] + [0] * 759)
        assert np.array_equal(np.asarray(img), lab)
    kwargs = {}
    if orientation is not None:
        exif = Image.Exif()
        exif[0x0112] = orientation
        kwargs["exif"] = exif
    img.save(path, **kwargs)
    if orientation is not None:
        assert exif_orientation(path) == orientation


@pytest.mark.parametrize("orientation", [3, 6, 5])
@pytest.mark.parametrize("kind,suffix,dtype", [("grey", ".png", np.uint8),
                                               ("grey", ".png", np.uint16),
                                               ("palette", ".png", np.uint8),
                                               ("grey", ".tif", np.uint8),
                                               ("grey", ".tif", np.uint16)])
def test_label_map_exif_orientation_is_not_applied(tmp_path, kind, suffix, dtype, orientation):
    lab = _labels(dtype=dtype)
    (tmp_path / "pred").mkdir()
    (tmp_path / "gt").mkdir()
    _save(tmp_path / "pred" / f"x{suffix}", lab, kind, orientation)  # the same labels + a tag
    _save(tmp_path / "gt" / "x.png", lab, "grey", None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = evaluate_folders(tmp_path / "pred", tmp_path / "gt", task="segmentation",
                             num_classes=3)
    assert r.summary["pixel_accuracy"] == 1.0 and r.summary["miou"] == 1.0


def test_both_label_maps_with_a_tag_are_read_alike(tmp_path):
    """A palette prediction and a grey ground truth, both tagged: read as stored, both."""
    lab = _labels(8, 8)
    (tmp_path / "pred").mkdir()
    (tmp_path / "gt").mkdir()
    _save(tmp_path / "pred" / "x.png", lab, "palette", 3)
    _save(tmp_path / "gt" / "x.png", lab, "grey", 3)
    r = evaluate_folders(tmp_path / "pred", tmp_path / "gt", task="segmentation", num_classes=3)
    assert r.summary["pixel_accuracy"] == 1.0
    # against untagged labels turned by 180 degrees, as stored they differ everywhere but the
    # rows where the turn keeps the class (none: top and bottom swap)
    _save(tmp_path / "gt" / "x.png", lab[::-1, ::-1].copy(), "grey", None)
    r = evaluate_folders(tmp_path / "pred", tmp_path / "gt", task="segmentation", num_classes=3)
    assert r.summary["pixel_accuracy"] == 0.0


def test_palette_tiff_with_an_orientation_is_refused(tmp_path):
    lab = _labels()
    (tmp_path / "pred").mkdir()
    (tmp_path / "gt").mkdir()
    _save(tmp_path / "pred" / "x.tif", lab, "palette", 6)
    _save(tmp_path / "gt" / "x.png", lab, "grey", None)
    with pytest.raises(FogsimInputError, match=r"x\.tif.*palette image with an EXIF orientation"):
        evaluate_folders(tmp_path / "pred", tmp_path / "gt", task="segmentation", num_classes=3)


# --------------------------------------------------------------------------- palette tRNS


def test_palette_transparency_is_no_alpha_warning(tmp_path, capsys):
    lab = np.random.default_rng(0).integers(0, 19, (12, 20)).astype(np.uint8)
    (tmp_path / "p").mkdir()
    (tmp_path / "g").mkdir()
    im = Image.fromarray(lab, "P")
    im.putpalette(list(np.random.default_rng(1).integers(0, 256, 768)))
    im.save(tmp_path / "p" / "x.png", transparency=0)
    Image.fromarray(lab).save(tmp_path / "g" / "x.png")
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        r = evaluate_folders(tmp_path / "p", tmp_path / "g", task="segmentation")
    assert r.summary["miou"] == 1.0
    assert [str(w.message) for w in said] == []  # was: "alpha channel is ignored (fog is ..."
    rc, out, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--task", "segmentation",
                        "--no-progress"], capsys)
    assert rc == 0 and err == "" and "1 pair" in out


def test_label_map_alpha_warning_speaks_of_labels(tmp_path):
    """A grey + alpha label PNG (read by Pillow here, for its EXIF tag): the warning is about
    labels, not fog."""
    lab = _labels()
    (tmp_path / "p").mkdir()
    (tmp_path / "g").mkdir()
    la = np.stack([lab, np.full_like(lab, 128)], axis=-1)
    exif = Image.Exif()
    exif[0x0112] = 1
    Image.fromarray(la, "LA").save(tmp_path / "p" / "x.png", exif=exif)
    _save(tmp_path / "g" / "x.png", lab, "grey", None)
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        r = evaluate_folders(tmp_path / "p", tmp_path / "g", task="segmentation", num_classes=3)
    assert r.summary["miou"] == 1.0
    alpha = [str(w.message) for w in said if issubclass(w.category, AlphaChannelWarning)]
    assert all("fog" not in m and "label map" in m and "x.png" in m for m in alpha), alpha


# --------------------------------------------------------------------------- 4. area <= 0


@pytest.mark.parametrize("area", [0.0, -1.0])
def test_array_area_zero_or_less_is_the_box_area(area):
    """torchmetrics' rule (its default area is zeros): a 200 x 200 box is large, not small."""
    pytest.importorskip("pycocotools")
    from fogsim.metrics import coco_ap

    gt = [{"boxes": np.array([[0., 0., 200., 200.]]), "labels": np.array([1]),
           "area": np.array([area])}]
    dt = [{"boxes": np.array([[0., 0., 200., 200.]]), "scores": np.array([0.9]),
           "labels": np.array([1])}]
    r = coco_ap(dt, gt)
    assert r["APl"] == pytest.approx(1.0) and np.isnan(r["APs"]) and np.isnan(r["APm"])


def test_array_positive_area_is_kept():
    pytest.importorskip("pycocotools")
    from fogsim.metrics import coco_ap

    gt = [{"boxes": [[0, 0, 200, 200], [300, 300, 400, 400]], "labels": [1, 1],
           "area": [500.0, 0.0]}]  # a given segment area, and a default
    dt = [{"boxes": [[0, 0, 200, 200], [300, 300, 400, 400]], "scores": [0.9, 0.8],
           "labels": [1, 1]}]
    r = coco_ap(dt, gt)
    assert r["APs"] == pytest.approx(1.0) and r["APl"] == pytest.approx(1.0)


# --------------------------------------------------------------------------- 6. area ranges


@pytest.mark.parametrize("side,sizes", [(32, ("APs", "APm")), (96, ("APm", "APl"))])
def test_area_ranges_are_closed_as_documented(side, sizes):
    """COCOeval's areaRng is closed at both ends: a 32 x 32 box is small and medium."""
    pytest.importorskip("pycocotools")
    from fogsim.metrics import coco_ap

    gt = [{"boxes": [[0, 0, side, side]], "labels": [1]}]
    dt = [{"boxes": [[0, 0, side, side]], "scores": [0.9], "labels": [1]}]
    r = coco_ap(dt, gt)
    for k in ("APs", "APm", "APl"):
        assert (r[k] == pytest.approx(1.0)) if k in sizes else np.isnan(r[k]), (k, r[k])
    doc = " ".join((REPO / "docs" / "metrics.md").read_text(encoding="utf-8").split())
    assert "small [0, 32^2], medium [32^2, 96^2], large [96^2, 1e10]" in doc
    assert "small < 32^2 <= medium" not in doc


# -- a Netpbm picture's white is its header's maxval (image task); label maps keep stored values --

def test_image_task_scales_a_pgm_by_its_maxval(tmp_path):
    (tmp_path / "p").mkdir()
    (tmp_path / "g").mkdir()
    a = np.full((16, 16), 100, np.uint8)
    (tmp_path / "p" / "x.pgm").write_bytes(b"P5\n16 16\n100\n" + a.tobytes())
    Image.fromarray(np.full((16, 16), 255, np.uint8)).save(tmp_path / "g" / "x.png")
    r = evaluate_folders(tmp_path / "p", tmp_path / "g", metrics=["psnr"])
    assert r.rows[0]["psnr"] == float("inf")  # white vs white (was 4.32 dB: 100/255 vs 1)
    # a label map in PGM keeps its stored ids (100), not rescaled to 255
    lab = np.full((16, 16), 7, np.uint8)
    (tmp_path / "lp").mkdir()
    (tmp_path / "lg").mkdir()
    (tmp_path / "lp" / "x.pgm").write_bytes(b"P5\n16 16\n10\n" + lab.tobytes())
    Image.fromarray(lab).save(tmp_path / "lg" / "x.png")
    s = evaluate_folders(tmp_path / "lp", tmp_path / "lg", task="segmentation", label_ids=False)
    assert s.summary["pixel_accuracy"] == 1.0
