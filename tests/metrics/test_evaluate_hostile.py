"""`fogsim evaluate` against hostile and unusual inputs: malformed COCO json, mixed bit depths
with --data-range, repeated category names, label maps without labelled pixels, huge
--num-classes, several-array .npz files, palette label PNGs and options of another task.

Every refusal is one line on stderr, exit 2, naming the file or option."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from fogsim.cli import evaluate_cmd
from fogsim.errors import FogsimInputError
from fogsim.io.images import write_image
from fogsim.metrics import confusion_matrix, evaluate_folders, miou, psnr
from fogsim.metrics import segmentation as seg

from .test_evaluate_folders_cli import run  # the CLI with its exit code


def one_line_error(rc, err, *needles):
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    for n in needles:
        assert n in err, (n, err)


# --------------------------------------------------------------------------- 1. COCO json


GT = {"images": [{"id": 1, "width": 640, "height": 480}],
      "categories": [{"id": 1, "name": "car"}],
      "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 100, 100],
                       "area": 10000, "iscrowd": 0}]}
DT = [{"image_id": 1, "category_id": 1, "bbox": [20, 0, 100, 100], "score": 0.9}]


def _set(path, value):
    def edit(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return edit


@pytest.mark.parametrize("edit,needles", [
    (_set(("images", 0, "id"), [1]), ["images[0]", "id=[1]", "integer"]),
    (_set(("categories", 0, "id"), {"a": 1}), ["categories[0]", "integer"]),
    (_set(("categories", 0, "id"), True), ["categories[0]", "id=true"]),
    (_set(("annotations", 0, "image_id"), [1]), ["annotation 0", "image_id=[1]"]),
    (_set(("annotations", 0, "category_id"), {"x": 1}), ["annotation 0", "category_id="]),
    (_set(("annotations", 0, "bbox"), "abcd"), ["annotation 0", 'bbox="abcd"',
                                                "expected 4 finite numbers [x, y, w, h]"]),
    (_set(("annotations", 0, "bbox"), ["a", 1, 2, 3]), ["annotation 0", "4 finite numbers"]),
    (_set(("annotations", 0, "bbox"), [True, 0, 10, 10]), ["annotation 0", "4 finite numbers"]),
    (_set(("annotations", 0, "bbox"), [0, 0, 10]), ["annotation 0", "4 finite numbers"]),
    (_set(("annotations", 0, "bbox"), [0, 0, 1e400, 10]), ["annotation 0", "4 finite numbers"]),
    (_set(("annotations", 0, "bbox"), [0, 0, 10 ** 400, 10]), ["annotation 0", "4 finite"]),
    (_set(("annotations", 0, "bbox"), [0, 0, -10, 10]), ["annotation 0", "width and height"]),
    (_set(("annotations", 0, "area"), "big"), ["annotation 0", 'area="big"', "finite number"]),
    (_set(("annotations", 0, "area"), None), ["annotation 0", "area=null"]),
    (_set(("annotations", 0, "area"), -5), ["annotation 0", "area=-5"]),
    (_set(("annotations", 0, "area"), False), ["annotation 0", "area=false"]),
    (_set(("annotations", 0, "iscrowd"), "yes"), ["annotation 0", 'iscrowd="yes"', "0 or 1"]),
    (_set(("annotations", 0, "iscrowd"), None), ["annotation 0", "iscrowd=null"]),
    (_set(("annotations", 0, "iscrowd"), 2), ["annotation 0", "iscrowd=2"]),
    (lambda d: d["images"].append({"id": 1}), ["images[1]", "appears twice"]),
    (lambda d: d["images"].append({"id": "a"}), ["mixes integer and string ids"]),
    (lambda d: d["images"].append(7), ["images[1]", "expected an object"]),
])
def test_malformed_coco_ground_truth_is_one_line(tmp_path, capsys, edit, needles):
    pytest.importorskip("pycocotools")
    gt = json.loads(json.dumps(GT))
    edit(gt)
    (tmp_path / "gt.json").write_text(json.dumps(gt))
    (tmp_path / "dt.json").write_text(json.dumps(DT))
    rc, _, err = run(["evaluate", tmp_path / "dt.json", tmp_path / "gt.json", "--task",
                      "detection"], capsys)
    one_line_error(rc, err, "gt.json", *needles)


@pytest.mark.parametrize("change,needles", [
    ({"bbox": "abcd"}, ["result 0", 'bbox="abcd"', "4 finite numbers [x, y, w, h]"]),
    ({"bbox": [0, 0, 10, None]}, ["result 0", "4 finite numbers"]),
    ({"bbox": [0, 0, -1, 10]}, ["result 0", "width and height"]),
    ({"image_id": [1]}, ["result 0", "image_id=[1]"]),
    ({"category_id": [1]}, ["result 0", "category_id=[1]"]),
    ({"category_id": {"a": 1}}, ["result 0", "category_id="]),
    ({"score": True}, ["result 0", "score true"]),
    ({"score": "0.9"}, ["result 0", "score"]),
])
def test_malformed_coco_results_are_one_line(tmp_path, capsys, change, needles):
    pytest.importorskip("pycocotools")
    (tmp_path / "gt.json").write_text(json.dumps(GT))
    (tmp_path / "dt.json").write_text(json.dumps([{**DT[0], **change}]))
    rc, _, err = run(["evaluate", tmp_path / "dt.json", tmp_path / "gt.json", "--task",
                      "detection"], capsys)
    one_line_error(rc, err, "dt.json", *needles)


def test_valid_coco_still_scores_and_caller_data_unchanged():
    pytest.importorskip("pycocotools")
    from fogsim.metrics import coco_ap

    gt = json.loads(json.dumps(GT))
    del gt["annotations"][0]["area"], gt["annotations"][0]["iscrowd"]  # optional fields
    r = coco_ap(DT, gt)
    assert r["AP"] == pytest.approx(0.4)
    assert "area" not in gt["annotations"][0]
    with pytest.raises(FogsimInputError, match="4 finite numbers") as exc:
        coco_ap([{**DT[0], "bbox": [np.True_, 0, 1, 1]}], GT)
    assert "\n" not in str(exc.value)


# --------------------------------------------------------------------------- 2. --data-range


@pytest.fixture
def mixed_dirs(tmp_path):
    rng = np.random.default_rng(3)
    g = rng.integers(0, 256, (24, 24, 3), dtype=np.uint8)
    p8 = np.clip(g.astype(int) + rng.integers(-20, 21, g.shape), 0, 255).astype(np.uint8)
    for d in ("unit", "full", "int", "g"):
        (tmp_path / d).mkdir()
    write_image(tmp_path / "g" / "x.png", g)
    np.save(tmp_path / "unit" / "x.npy", p8 / 255.0)  # float in [0, 1]
    np.save(tmp_path / "full" / "x.npy", p8.astype(np.float32))  # float in [0, 255]
    np.save(tmp_path / "int" / "x.npy", p8.astype(np.int32))  # int32 in [0, 255]
    return tmp_path, psnr(p8, g)


@pytest.mark.parametrize("folder,opts", [
    ("unit", []), ("unit", ["--data-range", "1"]),
    ("full", ["--data-range", "255"]), ("int", ["--data-range", "255"]),
])
def test_float_or_int32_prediction_against_8bit_gt(mixed_dirs, capsys, folder, opts):
    root, expected = mixed_dirs
    rc, out, err = run(["evaluate", root / folder, root / "g", "--json", "-", *opts], capsys)
    assert rc == 0, err
    row = json.loads(out)["rows"][0]
    assert row["psnr"] == pytest.approx(expected, rel=1e-9)  # the same as the 8-bit prediction
    assert 0 < row["ssim"] < 1 and row["ciede2000"] > 0


@pytest.mark.parametrize("folder,opts,needles", [
    ("full", [], ["full/x.npy", "outside [0, 1]", "--data-range", "255"]),
    # a [0, 1] image under a range of 255 against a bright 8-bit partner: the reverse mistake
    ("unit", ["--data-range", "255"], ["unit/x.npy", "lies in [0, 1]", "data_range=1.0"]),
    ("int", [], ["int/x.npy", "int32", "--data-range"]),
    ("full", ["--data-range", "100"], ["full/x.npy", "outside [0, 100]", "--data-range"]),
])
def test_mixed_pairs_refused_when_out_of_range_or_reversed(mixed_dirs, capsys, folder, opts, needles):
    root, _ = mixed_dirs
    rc, _, err = run(["evaluate", root / folder, root / "g", *opts], capsys)
    if needles:
        one_line_error(rc, err, *needles)
    else:
        assert rc == 0, err


def test_library_mixed_pair_matches_8bit_scores(mixed_dirs):
    root, expected = mixed_dirs
    res = evaluate_folders(root / "full", root / "g", data_range=255)
    assert res.rows[0]["psnr"] == pytest.approx(expected, rel=1e-9)
    res = evaluate_folders(root / "g", root / "full", data_range=255)  # either side
    assert res.rows[0]["psnr"] == pytest.approx(expected, rel=1e-9)


def test_help_documents_the_scale_convention(capsys):
    rc, out, _ = run(["evaluate", "--help"], capsys)
    assert rc == 0 and "--data-range 255" in out and "8-bit against 16-bit is refused" in out


# --------------------------------------------------------------------------- 3. per-class AP


def test_per_class_keeps_categories_with_the_same_name(tmp_path, capsys):
    pytest.importorskip("pycocotools")
    gt = {"images": [{"id": 1}],
          "categories": [{"id": 1, "name": "car"}, {"id": 3, "name": "car"},
                         {"id": 4, "name": "bus"}],
          "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 100, 100]},
                          {"id": 2, "image_id": 1, "category_id": 3, "bbox": [200, 0, 100, 100]},
                          {"id": 3, "image_id": 1, "category_id": 4, "bbox": [0, 200, 100, 100]}]}
    dt = [{"image_id": 1, "category_id": 1, "bbox": [0, 0, 100, 100], "score": 0.9},
          {"image_id": 1, "category_id": 4, "bbox": [0, 200, 100, 100], "score": 0.9}]
    (tmp_path / "gt.json").write_text(json.dumps(gt))
    (tmp_path / "dt.json").write_text(json.dumps(dt))
    rc, out, err = run(["evaluate", tmp_path / "dt.json", tmp_path / "gt.json", "--task",
                        "detection", "--per-class", "--csv", tmp_path / "ap.csv", "--json",
                        tmp_path / "ap.json"], capsys)
    assert rc == 0, err
    assert "car (id 1)" in out and "car (id 3)" in out and "  bus " in out
    rows = list(csv.DictReader((tmp_path / "ap.csv").read_text().splitlines()))
    assert [(r["category"], r["category_id"]) for r in rows] == [
        ("car (id 1)", "1"), ("car (id 3)", "3"), ("bus", "4")]
    assert float(rows[0]["AP"]) == pytest.approx(1.0) and float(rows[1]["AP"]) == 0.0
    rec = json.loads((tmp_path / "ap.json").read_text())
    assert len(rec["per_class"]) == 3 and len(rec["categories"]) == 3


def test_category_labels_stay_unique():
    from fogsim.metrics.detection import category_labels

    cats = [{"id": 1, "name": "car"}, {"id": 3, "name": "car"}, {"id": 5, "name": "car (id 3)"}]
    labels = category_labels(cats)
    assert len(set(labels.values())) == 3
    assert category_labels([{"id": 2}]) == {2: "2"}


# --------------------------------------------------------------------------- 4. segmentation


def test_segmentation_gt_without_labelled_pixels(tmp_path, capsys):
    (tmp_path / "p").mkdir(), (tmp_path / "g").mkdir()
    write_image(tmp_path / "p" / "a.png", np.zeros((8, 8), np.uint8))
    write_image(tmp_path / "g" / "a.png", np.full((8, 8), 255, np.uint8))
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--task", "segmentation"],
                     capsys)
    one_line_error(rc, err, "g/a.png", "no labelled pixels")
    # in a folder with labelled ground truth too: scored, with a warning naming the empty one
    write_image(tmp_path / "p" / "b.png", np.zeros((8, 8), np.uint8))
    write_image(tmp_path / "g" / "b.png", np.zeros((8, 8), np.uint8))
    rc, out, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--task", "segmentation",
                        "--json", tmp_path / "s.json"], capsys)
    assert rc == 0 and "warning" in err and "g/a.png" in err and "no labelled pixels" in err
    assert "mIoU 1.0000" in out
    rec = json.loads((tmp_path / "s.json").read_text())
    assert rec["summary"]["gt_without_labels"] == 1 and rec["gt_without_labels"][0].endswith("a.png")
    res = evaluate_folders(tmp_path / "p", tmp_path / "g", task="segmentation")
    assert [f[-5:] for f in res.gt_without_labels] == ["a.png"]


@pytest.mark.parametrize("argv", [
    ["--num-classes", "10000000000", "--ignore-index", "none"],
    ["--num-classes", "3000000"],
    ["--num-classes", "4097", "--ignore-index", "none"],
])
def test_num_classes_out_of_range(tmp_path, capsys, argv):
    (tmp_path / "p").mkdir(), (tmp_path / "g").mkdir()
    write_image(tmp_path / "p" / "a.png", np.zeros((8, 8), np.uint8))
    write_image(tmp_path / "g" / "a.png", np.zeros((8, 8), np.uint8))
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--task", "segmentation", *argv],
                     capsys)
    one_line_error(rc, err, "--num-classes", "<= 4096")


def test_num_classes_limit_in_the_library():
    assert evaluate_cmd.MAX_CLASSES == seg.MAX_CLASSES
    with pytest.raises(FogsimInputError, match="at most 4096"):
        confusion_matrix(np.zeros(1, np.uint8), np.zeros(1, np.uint8), 10 ** 10, None)
    assert confusion_matrix(np.zeros(1, np.uint8), np.zeros(1, np.uint8), 4096, None).shape == (
        4096, 4097)


# --------------------------------------------------------------------------- 5. .npz


def test_npz_with_several_arrays_gives_an_evaluate_message(tmp_path, capsys):
    (tmp_path / "p").mkdir(), (tmp_path / "g").mkdir()
    np.savez(tmp_path / "p" / "x.npz", a=np.zeros((16, 16)), b=np.zeros((16, 16)))
    write_image(tmp_path / "g" / "x.png", np.zeros((16, 16), np.uint8))
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g"], capsys)
    one_line_error(rc, err, "x.npz", "one array", "'a'", "'b'")
    assert "--depth-key" not in err
    np.savez(tmp_path / "p" / "x.npz", only=np.zeros((16, 16)))  # one array: read
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--metrics", "psnr"], capsys)
    assert rc == 0, err


# --------------------------------------------------------------------------- 6. palette PNG


def test_palette_label_png_is_read_as_indices(tmp_path):
    from PIL import Image

    (tmp_path / "p").mkdir(), (tmp_path / "g").mkdir()
    rng = np.random.default_rng(1)
    gt = rng.integers(0, 3, (12, 16)).astype(np.uint8)
    gt[0, :4] = 255  # void, as in VOC
    pred = np.where(rng.random(gt.shape) < 0.8, gt, 1).astype(np.uint8)
    pal = [0, 0, 0, 128, 0, 0, 0, 128, 0] + [0] * (3 * 252) + [224, 224, 192]
    for folder, a in (("p", pred), ("g", gt)):
        img = Image.fromarray(a, mode="P")
        img.putpalette(pal)
        img.save(tmp_path / folder / "x.png")
    res = evaluate_folders(tmp_path / "p", tmp_path / "g", task="segmentation", num_classes=3)
    assert res.summary["miou"] == pytest.approx(miou(confusion_matrix(pred, gt, 3)))
    # a true colour image is still refused
    write_image(tmp_path / "g" / "x.png", np.zeros((12, 16, 3), np.uint8))
    with pytest.raises(FogsimInputError, match="single-channel label map"):
        evaluate_folders(tmp_path / "p", tmp_path / "g", task="segmentation", num_classes=3)


# --------------------------------------------------------------------------- 7. task options


@pytest.mark.parametrize("argv,flag", [
    (["--metrics", "psnr"], "--metrics"),
    (["--pred-suffix", "_x"], "--pred-suffix"),
    (["--gt-suffix", "_x"], "--gt-suffix"),
    (["--match", "path"], "--match"),
    (["--data-range", "1"], "--data-range"),
    (["--num-classes", "3"], "--num-classes"),
    (["--ignore-index", "none"], "--ignore-index"),
    (["--label-ids"], "--label-ids"),
])
def test_detection_refuses_options_of_other_tasks(tmp_path, capsys, argv, flag):
    (tmp_path / "gt.json").write_text(json.dumps(GT))
    (tmp_path / "dt.json").write_text(json.dumps(DT))
    rc, _, err = run(["evaluate", tmp_path / "dt.json", tmp_path / "gt.json", "--task",
                      "detection", *argv], capsys)
    one_line_error(rc, err, f"{flag}: only for --task")


@pytest.mark.parametrize("task,argv,flag", [
    ("image", ["--per-class"], "--per-class"),
    ("image", ["--num-classes", "3"], "--num-classes"),
    ("image", ["--ignore-index", "0"], "--ignore-index"),
    ("segmentation", ["--data-range", "1"], "--data-range"),
    ("segmentation", ["--per-class"], "--per-class"),
])
def test_image_and_segmentation_refuse_options_of_other_tasks(tmp_path, capsys, task, argv, flag):
    (tmp_path / "p").mkdir(), (tmp_path / "g").mkdir()
    write_image(tmp_path / "p" / "a.png", np.zeros((16, 16), np.uint8))
    write_image(tmp_path / "g" / "a.png", np.zeros((16, 16), np.uint8))
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--task", task, *argv], capsys)
    one_line_error(rc, err, f"{flag}: only for --task")
