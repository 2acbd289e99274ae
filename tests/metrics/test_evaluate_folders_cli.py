"""evaluate_folders and `fogsim evaluate` end to end: pairing, per-file rows, summaries, JSON/CSV
outputs and the bad-input contract (exit 2, one line on stderr naming the files)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.io.images import write_image
from fogsim.metrics import (
    ciede2000,
    confusion_matrix,
    evaluate_folders,
    label_id_to_train_id,
    miou,
    pair_by_stem,
    psnr,
    ssim,
)
from tests.checks import run_cli as run


@pytest.fixture
def image_dirs(tmp_path):
    rng = np.random.default_rng(5)
    pred, gt = tmp_path / "pred", tmp_path / "gt"
    (gt / "sub").mkdir(parents=True)
    pred.mkdir()
    imgs = {}
    for name in ("a", "b", "c"):
        g = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
        p = np.clip(g.astype(int) + rng.integers(-15, 16, g.shape), 0, 255).astype(np.uint8)
        write_image(pred / f"{name}.png", p)
        write_image((gt / "sub" if name == "b" else gt) / f"{name}.png", g)
        imgs[name] = (p, g)
    write_image(pred / "extra.png", imgs["a"][0])  # no ground truth
    write_image(gt / "lonely.png", imgs["a"][1])  # no prediction
    (pred / "notes.txt").write_text("not an image")
    write_image(pred / ".hidden.png", imgs["a"][0])
    return pred, gt, imgs


def test_evaluate_folders_image_rows_and_summary(image_dirs):
    pred, gt, imgs = image_dirs
    res = evaluate_folders(pred, gt)
    assert [r["name"] for r in res.rows] == ["a", "b", "c"]
    for r in res.rows:
        p, g = imgs[r["name"]]
        assert r["psnr"] == psnr(p, g) and r["ssim"] == ssim(p, g)
        assert r["ciede2000"] == pytest.approx(ciede2000(p, g), rel=1e-12)
    assert res.summary["psnr"] == pytest.approx(np.mean([r["psnr"] for r in res.rows]))
    assert res.summary["files"] == 3
    assert [p.rsplit("/", 1)[-1] for p in res.unpaired_pred] == ["extra.png"]
    assert [p.rsplit("/", 1)[-1] for p in res.unpaired_gt] == ["lonely.png"]
    only = evaluate_folders(pred, gt, metrics=["psnr"])
    assert set(only.rows[0]) == {"name", "pred", "gt", "psnr"}


def test_pairing_rule_suffixes_and_paths(tmp_path):
    pred, gt = tmp_path / "p", tmp_path / "g"
    (gt / "frankfurt").mkdir(parents=True)
    pred.mkdir()
    lab = np.zeros((4, 4), np.uint8)
    write_image(pred / "frankfurt_000000_000294_leftImg8bit.png", lab)
    for kind in ("labelIds", "color", "instanceIds"):
        write_image(gt / "frankfurt" / f"frankfurt_000000_000294_gtFine_{kind}.png", lab)
    pairs, lp, lg = pair_by_stem(pred, gt, task="segmentation", pred_suffix="_leftImg8bit",
                                 gt_suffix="_gtFine_labelIds")
    assert [k for k, _, _ in pairs] == ["frankfurt_000000_000294"] and not lp and not lg
    assert pairs[0][2].name == "frankfurt_000000_000294_gtFine_labelIds.png"
    pairs, _, _ = pair_by_stem(pred, gt, pred_suffix="_leftImg8bit", gt_suffix="_gtFine_labelIds",
                               match="path")
    assert pairs == []  # by relative path, frankfurt/... is not ./...
    (pred / "x").mkdir()
    write_image(pred / "x" / "frankfurt_000000_000294_leftImg8bit.png", lab)
    with pytest.raises(FogsimInputError, match="two prediction files with the key"):
        pair_by_stem(pred, gt, pred_suffix="_leftImg8bit", gt_suffix="_gtFine_labelIds")
    with pytest.raises(FogsimInputError, match="folders are the same"):
        pair_by_stem(gt, gt)
    one = tmp_path / "one"
    one.mkdir()
    write_image(one / "x_pred.png", lab)
    write_image(one / "x_gt.png", lab)
    assert [k for k, _, _ in pair_by_stem(one, one, pred_suffix="_pred", gt_suffix="_gt")[0]] == ["x"]
    # JPEG is never a label map
    write_image(tmp_path / "p" / "y.jpg", np.zeros((4, 4, 3), np.uint8))
    pairs, lp, _ = pair_by_stem(pred, gt, task="segmentation", match="path")
    assert all(not p.name.endswith(".jpg") for p in lp)


def test_cli_image_end_to_end_json_and_csv(image_dirs, capsys, tmp_path):
    pred, gt, imgs = image_dirs
    out_json, out_csv = tmp_path / "o" / "scores.json", tmp_path / "o" / "scores.csv"
    (tmp_path / "o").mkdir()
    rc, out, err = run(["evaluate", pred, gt, "--json", out_json, "--csv", out_csv, "--no-progress"],
                       capsys)
    assert rc == 0, err
    assert "3 pairs (1 predictions and 1 ground truths unpaired)" in out
    assert "mean psnr" in out and "ssim" in out and "ciede2000" in out
    assert "extra.png: prediction without ground truth" in err
    assert "lonely.png: ground truth without prediction" in err
    rec = json.loads(out_json.read_text())
    assert rec["task"] == "image" and len(rec["rows"]) == 3
    p, g = imgs["a"]
    assert rec["rows"][0]["psnr"] == pytest.approx(psnr(p, g))
    assert rec["summary"]["ssim"] == pytest.approx(np.mean([ssim(*imgs[k]) for k in "abc"]))
    rows = list(csv.DictReader(out_csv.read_text().splitlines()))
    assert [r["name"] for r in rows] == ["a", "b", "c"]
    assert float(rows[1]["ciede2000"]) == pytest.approx(ciede2000(*imgs["b"]))
    rc, out, _ = run(["evaluate", pred, gt, "--metrics", "psnr", "--json", "-"], capsys)
    assert rc == 0 and json.loads(out)["summary"]["psnr"] > 20
    rc, _, err = run(["evaluate", pred, gt, "-o", tmp_path / "o" / "again.json", "--no-progress"],
                     capsys)
    assert rc == 0 and json.loads((tmp_path / "o" / "again.json").read_text()) == rec, err
    rc, _, err = run(["evaluate", pred, gt, "-o", tmp_path / "o" / "again.csv"], capsys)
    assert rc == 0 and (tmp_path / "o" / "again.csv").read_text() == out_csv.read_text(), err


def test_cli_identical_images_give_inf_psnr_and_null_in_json(tmp_path, capsys):
    (tmp_path / "p").mkdir(), (tmp_path / "g").mkdir()
    img = np.full((16, 16, 3), 80, np.uint8)
    write_image(tmp_path / "p" / "x.png", img)
    write_image(tmp_path / "g" / "x.png", img)
    rc, out, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--json", "-"], capsys)
    assert rc == 0, err
    rec = json.loads(out)  # strict JSON: inf is null
    assert rec["rows"][0]["psnr"] is None and rec["rows"][0]["ssim"] == 1.0


def test_float_npy_predictions(tmp_path, capsys):
    (tmp_path / "p").mkdir(), (tmp_path / "g").mkdir()
    g = np.random.default_rng(0).integers(0, 256, (16, 16, 3), dtype=np.uint8)
    np.save(tmp_path / "p" / "x.npy", g / 255.0)
    write_image(tmp_path / "g" / "x.png", g)
    res = evaluate_folders(tmp_path / "p", tmp_path / "g")  # uint8 gt scaled to [0, 1]
    assert res.rows[0]["psnr"] == math.inf and res.rows[0]["ciede2000"] == pytest.approx(0, abs=1e-9)
    np.save(tmp_path / "g" / "y.npy", g / 255.0)
    np.save(tmp_path / "p" / "y.npy", g / 255.0)
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g"], capsys)
    assert rc == 2 and "explicit data_range" in err and "y.npy" in err
    # one explicit data range serves a float-vs-8-bit and a float-vs-float pair at once: the
    # 8-bit image keeps its own scale and is rescaled to [0, data_range]
    rc, out, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--data-range", "1"], capsys)
    assert rc == 0 and "2 pairs" in out, err
    (tmp_path / "p" / "x.npy").unlink()
    rc, out, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--data-range", "1"], capsys)
    assert rc == 0 and "1 pair (0 predictions and 1 ground truths unpaired)" in out, err


@pytest.fixture
def seg_dirs(tmp_path):
    rng = np.random.default_rng(2)
    pred, gt = tmp_path / "pred", tmp_path / "gt"
    pred.mkdir(), gt.mkdir()
    maps = {}
    for i in range(3):
        g = rng.choice([0, 7, 8, 11, 21, 23, 26], (12, 16)).astype(np.uint8)  # label ids
        p = np.where(rng.random(g.shape) < 0.7, g, rng.choice([7, 8, 26, 4], g.shape)).astype(np.uint8)
        write_image(pred / f"f{i}_leftImg8bit.png", p)
        write_image(gt / f"f{i}_gtFine_labelIds.png", g)
        write_image(gt / f"f{i}_gtFine_color.png", np.zeros((12, 16, 3), np.uint8))
        maps[f"f{i}"] = (p, g)
    return pred, gt, maps


def test_cli_segmentation_label_ids_end_to_end(seg_dirs, capsys, tmp_path):
    pred, gt, maps = seg_dirs
    out_json = tmp_path / "seg.json"
    rc, out, err = run(["evaluate", pred, gt, "--task", "segmentation", "--label-ids",
                        "--pred-suffix", "_leftImg8bit", "--gt-suffix", "_gtFine_labelIds",
                        "--json", out_json, "--csv", tmp_path / "seg.csv"], capsys)
    assert rc == 0, err
    conf = sum(confusion_matrix(label_id_to_train_id(p), label_id_to_train_id(g), 19)
               for p, g in maps.values())
    rec = json.loads(out_json.read_text())
    assert rec["summary"]["miou"] == pytest.approx(miou(conf))
    assert rec["confusion"] == conf.tolist()
    iou = rec["summary"]["per_class_iou"]
    assert iou["bicycle"] is None  # absent from gt and prediction: NaN -> null
    assert iou["road"] is not None and 0 < iou["road"] <= 1
    assert f"mIoU {miou(conf):.4f}" in out and "not averaged" in out
    assert "road" in out and len(rec["rows"]) == 3
    # without --label-ids, label id 26 is not a train id: one line naming both files
    rc, _, err = run(["evaluate", pred, gt, "--task", "segmentation", "--pred-suffix",
                      "_leftImg8bit", "--gt-suffix", "_gtFine_labelIds"], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "f0_leftImg8bit.png vs" in err and "f0_gtFine_labelIds.png" in err
    assert "label_id_to_train_id" in err


def test_cli_shape_mismatch_names_both_files(tmp_path, capsys):
    (tmp_path / "p").mkdir(), (tmp_path / "g").mkdir()
    write_image(tmp_path / "p" / "x.png", np.zeros((16, 20, 3), np.uint8))
    write_image(tmp_path / "g" / "x.png", np.zeros((16, 24, 3), np.uint8))
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--json", tmp_path / "o.json"],
                     capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "p/x.png (20x16x3) and" in err and "g/x.png (24x16x3): shapes differ" in err
    assert not (tmp_path / "o.json").exists()  # nothing written on failure


@pytest.mark.parametrize("argv,msg", [
    (["--metrics", "psnr,lpips"], "unknown 'lpips'"),
    (["--task", "segmentation", "--num-classes", "0"], "--num-classes must be >= 1"),
    (["--task", "segmentation", "--ignore-index", "3"], "is one of the classes"),
    (["--task", "segmentation", "--ignore-index", "x"], "--ignore-index must be an integer"),
    (["--task", "segmentation", "--metrics", "psnr"], "only for --task image"),
    (["--label-ids"], "only for --task segmentation"),
    (["--data-range", "-1"], "--data-range must be > 0"),
    (["--csv", "-"], "--csv -"),
    (["-o", "x.txt"], "expected a .json or .csv"),
    (["-o", "x.json", "--json", "y.json"], "not both"),
])
def test_cli_bad_options_are_one_line(image_dirs, capsys, argv, msg):
    pred, gt, _ = image_dirs
    rc, _, err = run(["evaluate", pred, gt, *argv], capsys)
    assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1


def test_cli_hostile_folders_and_files(tmp_path, capsys):
    (tmp_path / "p").mkdir(), (tmp_path / "g").mkdir()
    rc, _, err = run(["evaluate", tmp_path / "nope", tmp_path / "g"], capsys)
    assert rc == 2 and "nope: prediction folder not found" in err
    (tmp_path / "file.png").write_bytes(b"x")
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "file.png"], capsys)
    assert rc == 2 and "expected a folder" in err
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g"], capsys)
    assert rc == 2 and "no file pairs" in err
    (tmp_path / "p" / "x.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")  # corrupt
    write_image(tmp_path / "g" / "x.png", np.zeros((16, 16, 3), np.uint8))
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g"], capsys)
    assert rc == 2 and "p/x.png" in err and len(err.strip().splitlines()) == 1
    # a colour image as a label map
    write_image(tmp_path / "p" / "x.png", np.zeros((16, 16, 3), np.uint8))
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--task", "segmentation"], capsys)
    assert rc == 2 and "single-channel label map" in err
    # 8-bit against 16-bit
    write_image(tmp_path / "g" / "x.png", np.zeros((16, 16, 3), np.uint16))
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g"], capsys)
    assert rc == 2 and "same bit depth" in err
    # --json onto a folder
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--json", tmp_path], capsys)
    assert rc == 2 and "--json" in err and "folder" in err


def test_cli_help(capsys):
    rc, out, _ = run(["evaluate", "--help"], capsys)
    assert rc == 0 and "--task" in out and "pairing" in out and "--label-ids" in out


def test_cli_detection(tmp_path, capsys):
    pytest.importorskip("pycocotools")
    gt = {"images": [{"id": 1}], "categories": [{"id": 1, "name": "car"}],
          "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 100, 100],
                           "area": 10000, "iscrowd": 0}]}
    res = [{"image_id": 1, "category_id": 1, "bbox": [20, 0, 100, 100], "score": 0.9}]
    (tmp_path / "gt.json").write_text(json.dumps(gt))
    (tmp_path / "res.json").write_text(json.dumps(res))
    rc, out, err = run(["evaluate", tmp_path / "res.json", tmp_path / "gt.json", "--task",
                        "detection", "--per-class", "--json", tmp_path / "ap.json", "--csv",
                        tmp_path / "ap.csv"], capsys)
    assert rc == 0, err
    assert "AP 0.4000  AP50 1.0000  AP75 0.0000  APs nan  APm nan  APl 0.4000" in out
    assert "car" in out
    rec = json.loads((tmp_path / "ap.json").read_text())
    assert rec["summary"]["AP"] == pytest.approx(0.4) and rec["summary"]["APs"] is None
    assert next(csv.DictReader((tmp_path / "ap.csv").read_text().splitlines()))["category"] == "car"
    rc, _, err = run(["evaluate", tmp_path / "gt.json", tmp_path / "gt.json", "--task",
                      "detection"], capsys)
    assert rc == 2 and "gt.json" in err and len(err.strip().splitlines()) == 1


def test_images_in_0_1_under_a_range_of_255_are_refused():
    """The reverse of the range check: PSNR 74 dB instead of 26 dB, silently."""
    rng = np.random.default_rng(0)
    g = rng.random((16, 16, 3))
    p = np.clip(g + rng.normal(0, 0.05, g.shape), 0, 1)
    for metric in (psnr, ssim, ciede2000):
        with pytest.raises(FogsimInputError, match=r"data_range=255: every value of both images lies in \[0, 1\]"):
            metric(p, g, data_range=255)
        metric(p, g, data_range=1.0)
    assert psnr(p * 255, g * 255, data_range=255) == pytest.approx(psnr(p, g, data_range=1.0))


def test_fog_density_of_a_folder_uses_the_stated_data_range(tmp_path, capsys):
    """12-bit data in 16-bit PNGs: fog density was computed on the values read as full 16-bit
    (16 times too dark) while PSNR used --data-range 4095."""
    from fogsim.metrics.density import fog_density

    rng = np.random.default_rng(1)
    img8 = rng.integers(40, 220, (48, 64, 3), dtype=np.uint8)
    twelve = (img8.astype(np.uint16) * 16)  # 12-bit codes, 0..4080
    for d in ("p", "g"):
        (tmp_path / d).mkdir()
        write_image(tmp_path / d / "a.png", twelve)
    rows = evaluate_folders(tmp_path / "p", tmp_path / "g", data_range=4095,
                            metrics=["psnr", "fog_density"], progress=False).rows
    assert rows[0]["fog_density"] == pytest.approx(fog_density(twelve / 4095.0), rel=1e-9)
    assert rows[0]["fog_density"] != pytest.approx(fog_density(twelve), rel=1e-3)


@pytest.mark.parametrize("bits", [1, 2, 4])
def test_low_bit_grey_label_maps_keep_their_values(tmp_path, bits):
    """OpenCV reads a 1-bit PNG's class 1 as 255, the ignore label: class 1 vanished from the
    score (IoU nan, "absent") without a word."""
    from PIL import Image

    gt = np.zeros((16, 16), np.uint8)
    gt[:, 8:] = 1
    pred = gt.copy()
    pred[:4, :] = 1 - pred[:4, :]
    for d, a in (("p", pred), ("g", gt)):
        (tmp_path / d).mkdir()
        im = Image.fromarray(a.astype(bool)) if bits == 1 else Image.fromarray(a)
        if bits == 1:
            im.save(tmp_path / d / "m.png", bits=1)
        else:
            im.save(tmp_path / d / "m.png", bits=bits)
    ev = evaluate_folders(tmp_path / "p", tmp_path / "g", task="segmentation", num_classes=2,
                          progress=False)
    want = confusion_matrix(pred, gt, 2, 255)
    assert ev.rows[0]["pixels"] == 256 and ev.summary["miou"] == pytest.approx(miou(want))


def test_label_ids_need_the_ignore_index_they_map_void_to(seg_dirs, capsys):
    pred, gt = seg_dirs[:2]
    rc, _, err = run(["evaluate", pred, gt, "--task", "segmentation", "--label-ids",
                      "--pred-suffix", "_leftImg8bit", "--gt-suffix", "_gtFine_labelIds",
                      "--ignore-index", "250", "--no-progress"], capsys)
    assert rc == 2 and "--ignore-index 250" in err and "255" in err and len(err.strip().splitlines()) == 1


def test_grey_images_under_the_default_metrics_say_how_to_score_them(tmp_path, capsys):
    for d in ("p", "g"):
        (tmp_path / d).mkdir()
        write_image(tmp_path / d / "a.png", np.full((16, 16), 100, np.uint8))
    rc, _, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--no-progress"], capsys)
    assert rc == 2 and "--metrics psnr,ssim" in err, err
    rc, out, err = run(["evaluate", tmp_path / "p", tmp_path / "g", "--metrics", "psnr,ssim",
                        "--no-progress"], capsys)
    assert rc == 0, err


def test_dark_8bit_frames_keep_their_stated_range():
    """The [0, 1]-under-255 refusal is for floats: a near-black uint8 frame or a 0/1 mask with
    data_range=255 is valid."""
    g = np.zeros((16, 16), np.uint8)
    p = g.copy()
    p[3, 4] = 1
    assert psnr(p, g, data_range=255) == pytest.approx(psnr(p, g))
