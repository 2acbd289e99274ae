"""Folder evaluation: the white level of 10/12-bit data in 16-bit files (int_peak, --int-peak),
the reverse range mistake against an 8-bit partner, and non-UTF-8 file names in the CSV."""

from __future__ import annotations

import csv
import io
import json
import os
import warnings

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.io.images import write_image
from fogsim.metrics import evaluate_folders, psnr, ssim

from .test_evaluate_folders_cli import run  # the CLI with its exit code
from .test_evaluate_hostile import one_line_error


@pytest.fixture
def twelve_bit(tmp_path):
    """12-bit ground truth in a 16-bit PNG; a noisy 12-bit prediction as float .npy in [0, 1]
    and as a 16-bit PNG."""
    rng = np.random.default_rng(0)
    g = rng.integers(0, 4096, (32, 32, 3)).astype(np.uint16)
    p = np.clip(g.astype(np.int64) + rng.integers(-60, 61, g.shape), 0, 4095).astype(np.uint16)
    for d in ("f", "u", "g"):
        (tmp_path / d).mkdir()
    write_image(tmp_path / "g" / "a.png", g)
    write_image(tmp_path / "u" / "a.png", p)
    np.save(tmp_path / "f" / "a.npy", p / 4095.0)
    return tmp_path, p, g


# --------------------------------------------------------------------------- 1. int_peak


def test_float_prediction_against_12bit_gt_scores_with_int_peak(twelve_bit, capsys):
    root, p, g = twelve_bit
    want_psnr, want_ssim = psnr(p, g, data_range=4095), ssim(p, g, data_range=4095)
    for pred, gt in ((root / "f", root / "g"), (root / "g", root / "f")):  # either side
        row = evaluate_folders(pred, gt, int_peak=4095).rows[0]
        assert row["psnr"] == pytest.approx(want_psnr, rel=1e-9)
        assert row["ssim"] == pytest.approx(want_ssim, rel=1e-9)
    # the CLI: the same numbers
    rc, out, err = run(["evaluate", root / "f", root / "g", "--no-progress", "--int-peak", "4095",
                        "--json", "-"], capsys)
    assert rc == 0, err
    assert json.loads(out)["rows"][0]["psnr"] == pytest.approx(want_psnr, rel=1e-6)


@pytest.mark.parametrize("opts", [[], ["--data-range", "4095"]])
def test_float_against_a_16bit_file_that_peaks_at_12_bits_needs_int_peak(twelve_bit, opts,
                                                                         capsys):
    """Scored as 16-bit (PSNR 5 dB), and --data-range (the float's peak) gave 28.7 dB."""
    root, _, _ = twelve_bit
    with pytest.raises(FogsimInputError, match=r"g/a\.png: a 16-bit file whose values peak at "
                                               r"4095.*int_peak.*4095 for 12-bit.*1023 for 10-bit"
                                               r".*65535 for a dark 16-bit image"):
        evaluate_folders(root / "f", root / "g",
                         data_range=4095 if opts else None)
    rc, _, err = run(["evaluate", root / "f", root / "g", "--no-progress", *opts], capsys)
    one_line_error(rc, err, "g/a.png", "--int-peak", "4095 for 12-bit")


def test_int_peak_65535_scores_a_dark_16bit_file_as_16bit(twelve_bit):
    root, p, g = twelve_bit
    row = evaluate_folders(root / "f", root / "g", int_peak=65535).rows[0]
    # the float prediction p / 4095 against g / 65535: 16 times brighter
    assert row["psnr"] == pytest.approx(psnr(p / 4095.0, g / 65535.0, data_range=1.0), rel=1e-9)


def test_int_peak_is_the_range_of_two_16bit_files(twelve_bit):
    root, p, g = twelve_bit
    want = psnr(p, g, data_range=4095)
    assert evaluate_folders(root / "u", root / "g", int_peak=4095).rows[0]["psnr"] == \
        pytest.approx(want, rel=1e-12)
    assert evaluate_folders(root / "u", root / "g", int_peak=4095, data_range=4095).rows[0][
        "psnr"] == pytest.approx(want, rel=1e-12)
    with pytest.raises(FogsimInputError, match=r"data_range=4000 and int_peak=4095: both name"):
        evaluate_folders(root / "u", root / "g", int_peak=4095, data_range=4000)


def test_two_16bit_files_at_12_bits_warn_once(twelve_bit):
    root, p, g = twelve_bit
    write_image(root / "g" / "b.png", g)
    write_image(root / "u" / "b.png", p)
    with pytest.warns(UserWarning) as rec:
        res = evaluate_folders(root / "u", root / "g")
    msgs = [str(w.message) for w in rec if "peak at or below 4095" in str(w.message)]
    assert len(msgs) == 1 and "and 1 more" in msgs[0] and "int_peak" in msgs[0], msgs
    assert res.rows[0]["psnr"] == pytest.approx(psnr(p, g), rel=1e-12)  # 65535, as warned
    for kw in ({"int_peak": 4095}, {"data_range": 4095}):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            evaluate_folders(root / "u", root / "g", **kw)


def test_int_peak_is_checked(twelve_bit, tmp_path, capsys):
    root, _, _ = twelve_bit
    with pytest.raises(FogsimInputError, match=r"values reach 4095, above int_peak=4000"):
        evaluate_folders(root / "f", root / "g", int_peak=4000)
    with pytest.raises(FogsimInputError, match=r"int_peak=70000: expected"):
        evaluate_folders(root / "f", root / "g", int_peak=70000)
    with pytest.raises(FogsimInputError, match=r"int_peak: only for the image task"):
        evaluate_folders(root / "u", root / "g", task="segmentation", int_peak=4095)
    # an 8-bit file cannot reach 4095
    (tmp_path / "p8").mkdir(), (tmp_path / "g8").mkdir()
    img = np.random.default_rng(1).integers(0, 256, (16, 16, 3)).astype(np.uint8)
    write_image(tmp_path / "p8" / "a.png", img)
    write_image(tmp_path / "g8" / "a.png", img)
    with pytest.raises(FogsimInputError, match=r"a uint8 file cannot reach int_peak=4095"):
        evaluate_folders(tmp_path / "p8", tmp_path / "g8", int_peak=4095)
    # no 8- or 16-bit file at all: the option is refused, not ignored
    (tmp_path / "pf").mkdir(), (tmp_path / "gf").mkdir()
    np.save(tmp_path / "pf" / "a.npy", img / 255.0)
    np.save(tmp_path / "gf" / "a.npy", img / 255.0)
    with pytest.raises(FogsimInputError, match=r"int_peak=4095: no pair has an 8- or 16-bit file"):
        evaluate_folders(tmp_path / "pf", tmp_path / "gf", data_range=1.0, int_peak=4095)
    rc, _, err = run(["evaluate", root / "u", root / "g", "--task", "segmentation",
                      "--int-peak", "4095"], capsys)
    one_line_error(rc, err, "--int-peak", "--task image")


# --------------------------------------------------------------------------- 2. reverse range


@pytest.fixture
def eight_bit(tmp_path):
    rng = np.random.default_rng(2)
    g = rng.integers(0, 256, (32, 32, 3)).astype(np.uint8)
    for d in ("f", "g"):
        (tmp_path / d).mkdir()
    write_image(tmp_path / "g" / "a.png", g)
    np.save(tmp_path / "f" / "a.npy", g / 255.0)
    return tmp_path


def test_float_in_0_1_against_8bit_under_data_range_255_is_refused(eight_bit, capsys):
    """PSNR 4.6 dB instead of inf, rc 0; two float images were already refused."""
    root = eight_bit
    for pred, gt in ((root / "f", root / "g"), (root / "g", root / "f")):
        with pytest.raises(FogsimInputError, match=r"data_range=255: every value of .*a\.npy "
                                                   r"lies in \[0, 1\].*data_range=1\.0"):
            evaluate_folders(pred, gt, data_range=255)
        assert evaluate_folders(pred, gt).rows[0]["psnr"] == np.inf
    rc, _, err = run(["evaluate", root / "f", root / "g", "--no-progress", "--data-range", "255"],
                     capsys)
    one_line_error(rc, err, "f/a.npy", "lies in [0, 1]", "data_range=1.0")


def test_a_dark_pair_under_data_range_255_is_not_refused(tmp_path):
    """A float image in [0, 255] that happens to stay below 1 against a dark 8-bit partner
    (below 5% of 255) is a valid (dark) pair."""
    g = np.zeros((16, 16, 3), np.uint8)
    g[::2] = 10
    p = np.zeros((16, 16, 3))
    p[::3] = 1.0
    (tmp_path / "f").mkdir(), (tmp_path / "g").mkdir()
    write_image(tmp_path / "g" / "a.png", g)
    np.save(tmp_path / "f" / "a.npy", p)
    row = evaluate_folders(tmp_path / "f", tmp_path / "g", data_range=255, metrics=["psnr"]).rows[0]
    assert row["psnr"] == pytest.approx(psnr(p, g.astype(np.float64), data_range=255), rel=1e-9)


# --------------------------------------------------------------------------- 4. file names


def test_csv_keeps_a_file_name_that_is_not_utf8(tmp_path, capsys):
    """--csv (and -o OUT.csv) crashed (internal error, rc 1, no CSV) on b'caf\\xe9.png'."""
    import cv2

    png = cv2.imencode(".png", np.random.default_rng(3).integers(0, 256, (16, 16, 3),
                                                                  dtype=np.uint8))[1].tobytes()
    root = os.fsencode(tmp_path)
    try:
        for d in (b"p", b"g"):
            os.mkdir(os.path.join(root, d))
            with open(os.path.join(root, d, b"caf\xe9.png"), "wb") as fh:
                fh.write(png)
    except OSError as exc:  # pragma: no cover - a file system that takes only UTF-8 names
        pytest.skip(f"non-UTF-8 file names not supported here: {exc}")
    pred, gt = tmp_path / "p", tmp_path / "g"
    for opts, name in ((["--csv", tmp_path / "s.csv"], "s.csv"),
                       (["-o", tmp_path / "o.csv"], "o.csv")):
        rc, _, err = run(["evaluate", pred, gt, "--no-progress", *opts], capsys)
        assert rc == 0, err
        data = (tmp_path / name).read_bytes()
        assert b"caf\xe9.png" in data  # the name's own bytes
        row = next(csv.DictReader(io.StringIO(data.decode("utf-8", "surrogateescape"))))
        assert os.fsencode(row["pred"]) == os.path.join(root, b"p", b"caf\xe9.png")
        assert os.path.isfile(row["gt"]) and row["psnr"] == "inf"
    rc, _, err = run(["evaluate", pred, gt, "--no-progress", "-o", tmp_path / "o.json"], capsys)
    assert rc == 0, err
    row = json.loads((tmp_path / "o.json").read_text(encoding="ascii"))["rows"][0]
    assert os.fsencode(row["name"]) == b"caf\xe9"


def test_csv_escapes_other_lone_surrogates():
    """A lone surrogate that is no escaped byte (from a json string) cannot be written as a
    byte: it is written as an escape instead of crashing."""
    from fogsim.io.csv_text import csv_bytes as _csv_bytes

    assert _csv_bytes("a\ud800b\udce9c") == b"a\\ud800b\xe9c"
