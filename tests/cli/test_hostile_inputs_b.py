"""Hostile inputs of ``evaluate``, ``translate``, ``splat`` and the shared ``--angstrom``.

Refused calls exit with 2 and one stderr line naming the option or file; inputs stay unchanged
byte for byte. One valid run per command shows that valid inputs still work. All inputs are
generated here (tiny images, a 3-splat PLY, a tiny translator).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.io.images import write_image
from tests.cli.test_image_cli_hostile import run
from tests.learn.test_translate_cli import tiny_translator

H, W = 16, 24


def refused(rc, err, *needles):
    assert rc == 2, err
    assert err.count("\n") == 1, err
    for n in needles:
        assert n in err, err


def _rgb(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


# -- evaluate: reports never overwrite inputs (#9) ----------------------------------------------

@pytest.fixture()
def folders(tmp_path):
    pred, gt = tmp_path / "pred", tmp_path / "gt"
    pred.mkdir()
    gt.mkdir()
    write_image(pred / "a.png", _rgb(1))
    write_image(gt / "a.png", _rgb(2))
    write_image(gt / "b.png", _rgb(3))  # unpaired
    return pred, gt


@pytest.mark.parametrize("option, target", [
    ("--json", "pred/a.png"), ("--csv", "gt/b.png"), ("--json", "gt/a.png"),
    ("--csv", "pred/a.png"), ("--json", "report.txt"), ("--csv", "report.json"),
])
def test_evaluate_report_onto_input_or_wrong_suffix_refused(folders, tmp_path, capsys, option,
                                                            target):
    pred, gt = folders
    before = {p: p.read_bytes() for p in [*pred.iterdir(), *gt.iterdir()]}
    rc, _out, err = run(["evaluate", pred, gt, option, tmp_path / target, "--no-progress"], capsys)
    refused(rc, err, option, target.split("/")[-1])
    assert {p: p.read_bytes() for p in [*pred.iterdir(), *gt.iterdir()]} == before
    assert not (tmp_path / "report.txt").exists() and not (tmp_path / "report.json").exists()


def test_evaluate_valid_reports_still_written(folders, tmp_path, capsys):
    pred, gt = folders
    rc, out, _err = run(["evaluate", pred, gt, "--metrics", "psnr", "--json", tmp_path / "r.JSON",
                         "--csv", tmp_path / "r.csv", "--no-progress"], capsys)
    assert rc == 0 and "1 pair" in out
    rec = json.loads((tmp_path / "r.JSON").read_text())
    assert rec["summary"]["files"] == 1
    assert (tmp_path / "r.csv").read_text().splitlines()[0].count(",") >= 1


# -- translate: --work-width bound (#8), weights messages (#20) ---------------------------------

@pytest.fixture()
def clear_png(tmp_path):
    p = tmp_path / "clear.png"
    write_image(p, _rgb(4))
    return p


@pytest.fixture()
def tiny_weights(tmp_path):
    return tiny_translator(tmp_path / "tiny.npz", work_width=16)


@pytest.mark.parametrize("ww, needle", [("100000", "<= 8192"), ("8193", "<= 8192"),
                                        ("25", "at most 24 px")])
def test_translate_work_width_bounded(clear_png, tiny_weights, tmp_path, capsys, ww, needle):
    out = tmp_path / "f.png"
    rc, _o, err = run(["translate", clear_png, "--mor", "100", "-o", out, "--weights", tiny_weights,
                       "--work-width", ww], capsys)
    refused(rc, err, "--work-width", needle)
    assert not out.exists()


def test_translate_work_width_up_to_image_or_training_width(clear_png, tiny_weights, tmp_path,
                                                            capsys):
    for ww in ("24", "16", "8"):  # the image width, the training width, the smallest
        out = tmp_path / f"f{ww}.png"
        rc, stdout, err = run(["translate", clear_png, "--mor", "100", "-o", out, "--weights",
                               tiny_weights, "--work-width", ww], capsys)
        assert rc == 0, err
        assert "wrote" in stdout and out.is_file()


def test_translate_training_width_above_image_width_stays_valid(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from fogsim.learn.translator import build_translator, save_translator

    torch.manual_seed(0)
    w = save_translator(build_translator("structured", widths=(4, 8), cond_dim=4),
                        tmp_path / "wide.npz", {"work_width": 40})
    src = tmp_path / "c.png"
    write_image(src, _rgb(5))
    rc, _o, err = run(["translate", src, "--mor", "100", "-o", tmp_path / "f.png", "--weights", w,
                       "--work-width", "40"], capsys)
    assert rc == 0, err
    rc, _o, err = run(["translate", src, "--mor", "100", "-o", tmp_path / "g.png", "--weights", w,
                       "--work-width", "41"], capsys)
    refused(rc, err, "--work-width 41", "at most 40 px")


def _not_weights(tmp_path, kind):
    if kind == "text":
        p = tmp_path / "text.png"
        p.write_text("just some text\n")
    elif kind == "multi":
        p = tmp_path / "multi.npz"
        np.savez(p, a=np.zeros(2), b=np.ones(2))
    elif kind == "npy":
        p = tmp_path / "one.npy"
        np.save(p, np.zeros(3))
    else:
        p = tmp_path / "list_meta.npz"
        np.savez(p, __meta__=np.array("[1, 2]"))
    return p


@pytest.mark.parametrize("kind, needle", [("text", "not a .npz archive"),
                                          ("multi", "no __meta__ record (arrays: a, b)"),
                                          ("npy", "not a .npz archive"),
                                          ("list", "__meta__ is not a JSON object")])
def test_translate_non_weights_file_says_what_was_expected(clear_png, tmp_path, capsys, kind,
                                                           needle):
    pytest.importorskip("torch")
    w = _not_weights(tmp_path, kind)
    before = w.read_bytes()
    rc, _o, err = run(["translate", clear_png, "--mor", "100", "-o", tmp_path / "f.png",
                       "--weights", w], capsys)
    refused(rc, err, w.name, needle, "fogsim translator weights .npz", "__meta__", "kind, widths")
    assert w.read_bytes() == before


def test_weights_metadata_messages_without_torch(tmp_path):
    from fogsim.errors import FogsimInputError
    from fogsim.learn.translator import weights_metadata

    for kind in ("text", "multi", "npy", "list"):
        with pytest.raises(FogsimInputError, match="expected a fogsim translator weights .npz"):
            weights_metadata(_not_weights(tmp_path, kind))
    good = tmp_path / "good.npz"
    np.savez(good, __meta__=np.array(json.dumps({"kind": "structured", "work_width": 8})))
    assert weights_metadata(good) == {"kind": "structured", "work_width": 8}


# -- splat: --size bound, a folder as PLY (#22), --angstrom (#7) --------------------------------

@pytest.fixture()
def ply(tmp_path):
    from fogsim.splat import Splats, write_ply

    n = 3
    s = Splats(np.array([[0.0, 0.0, 5.0], [0.5, 0.0, 6.0], [-0.5, 0.2, 7.0]]),
               np.full((n, 3), 0.3), [[1.0, 0.0, 0.0, 0.0]] * n, [0.8] * n,
               np.full((n, 1, 3), 0.5))
    return write_ply(tmp_path / "s.ply", s)


def test_splat_size_bounded_per_side(capsys, tmp_path, ply):
    from fogsim.cli.splat_cmd import _size

    assert _size("16384x2") == (16384, 2) and _size("2x16384") == (2, 16384)
    for size in ("16385x8", "8x16385", "200000x100000"):
        rc, _o, err = run(["splat", ply, "--size", size, "--mor", "50", "-o", tmp_path / "o"],
                          capsys)
        refused(rc, err, "--size", "16384")
    assert not (tmp_path / "o").exists()


def test_splat_folder_as_ply(tmp_path, capsys):
    folder = tmp_path / "scene"
    folder.mkdir()
    rc, _o, err = run(["splat", folder, "--size", "16x8", "--mor", "50", "-o", tmp_path / "o"],
                      capsys)
    refused(rc, err, str(folder), "expected a .ply file, found a directory")
    rc, _o, err = run(["splat", tmp_path / "none.ply", "--size", "16x8", "--mor", "50", "-o",
                       tmp_path / "o"], capsys)
    refused(rc, err, "none.ply", "no such PLY file")


@pytest.mark.parametrize("q", ["1e308", "=-1e308", "8.5", "=-4.5"])
def test_splat_angstrom_out_of_range(ply, tmp_path, capsys, q):
    opt = f"--angstrom{q}" if q.startswith("=") else ["--angstrom", q]
    argv = ["splat", ply, "--size", "16x8", "--mor", "50", "-o", tmp_path / "o", "--no-progress"]
    argv += [opt] if isinstance(opt, str) else opt
    rc, _o, err = run(argv, capsys)
    refused(rc, err, "--angstrom", "[-4, 8]", q.lstrip("="))
    assert not (tmp_path / "o").exists()


def test_splat_valid_angstrom_renders(ply, tmp_path, capsys):
    out = tmp_path / "o"
    rc, _o, err = run(["splat", ply, "--size", "16x8", "--mor", "50", "--angstrom", "1.3", "--airlight", "0.8",
                       "--no-gif", "--no-progress", "-o", out], capsys)
    assert rc == 0, err
    assert len(list((out / "frames").glob("*.png"))) == 1


@pytest.fixture()
def image_inputs(tmp_path):
    src, dist = tmp_path / "clear.png", tmp_path / "dist.npy"
    write_image(src, _rgb(6))
    np.save(dist, np.linspace(5.0, 200.0, H * W).reshape(H, W))
    return src, dist


def test_image_angstrom_out_of_range_names_option(image_inputs, tmp_path, capsys):
    src, dist = image_inputs
    base = ["image", src, "--depth", dist, "--depth-kind", "distance", "--mor", "100"]
    rc, _o, err = run([*base, "--angstrom", "1e308", "-o", tmp_path / "a.png"], capsys)
    refused(rc, err, "--angstrom", "1e308", "[-4, 8]")
    assert not (tmp_path / "a.png").exists()
    # negative exponent-form values need '=' (argparse takes -1e-1 for an option): --help says so
    rc, out, _err = run(["image", "--help"], capsys)
    assert rc == 0 and "--angstrom=-1e-1" in out
    rc, _o, err = run([*base, "--angstrom=-1e-1", "-o", tmp_path / "b.png"], capsys)
    assert rc == 0, err
    assert (tmp_path / "b.png").is_file()


@pytest.mark.parametrize("argv, opt", [
    (["estimate", "x.png", "--depth", "d.npy", "--intrinsics", "-60,60,32,16"], "--intrinsics"),
    (["image", "x.png", "--mor", "100", "--angstrom", "-1e-1"], "--angstrom")])
def test_a_negative_option_value_gets_the_equals_hint(capsys, argv, opt):
    rc, _, err = run(argv, capsys)
    refused(rc, err, f"{opt}=-1,2,3")
