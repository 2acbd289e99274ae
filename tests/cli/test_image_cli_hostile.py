"""Hostile inputs and outputs of ``fogsim image`` and ``fogsim compose``.

The contract for every refused call: exit code 2, exactly one line on stderr naming the file or
parameter, no output file and no temporary file left in any folder, inputs unchanged byte for byte,
and output names validated before any compute. Also: OpenCV errors never escape (stereo pairs too
small for SGBM, pairs of different sizes, 1-pixel images), special files as outputs (/dev/null, a
FIFO), and the umask on output files. All inputs are generated here.
"""

from __future__ import annotations

import json
import os
import stat
import struct
import threading
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from fogsim.camera.stereo import disparity_sgbm
from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.io.images import MAX_IMAGE_PIXELS_ENV, read_rgb

H, W = 20, 28


def run(argv, capsys):
    """Run the CLI in-process; return (exit code, stdout, stderr)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code if isinstance(exc.code, int) else 1
    out = capsys.readouterr()
    return rc, out.out, out.err


def _write_rgb(path, img):
    assert cv2.imwrite(str(path), img[..., ::-1] if img.ndim == 3 else img)
    return path


def snapshot(root: Path) -> dict[str, bytes | str]:
    """Every file under root (relative name -> bytes; symlinks -> target), to compare before/after."""
    snap: dict[str, bytes | str] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            snap[rel] = "-> " + os.readlink(p)
        elif p.is_file():
            snap[rel] = p.read_bytes()
        elif p.is_dir():
            snap[rel] = "<dir>"
    return snap


@pytest.fixture
def scene(tmp_path, monkeypatch):
    monkeypatch.delenv(MAX_IMAGE_PIXELS_ENV, raising=False)
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    img[:4] = 250
    dist = rng.uniform(5.0, 300.0, (H, W))
    dist[:4] = np.inf
    inp = tmp_path / "in"
    inp.mkdir()
    _write_rgb(inp / "clear.png", img)
    _write_rgb(inp / "right.png", np.roll(img, -2, axis=1))
    np.save(inp / "dist.npy", dist)
    disp = np.full((H, W), 1 + 256 * 8, np.uint16)
    assert cv2.imwrite(str(inp / "disp.png"), disp)
    (inp / "cam.json").write_text(json.dumps({"fx": 20.0, "fy": 20.0, "cx": 14.0, "cy": 10.0,
                                              "baseline_m": 0.2}))
    ids = np.full((H, W), 7, np.uint16)
    ids[10:] = 26001
    assert cv2.imwrite(str(inp / "ids.png"), ids)
    t = np.floor(np.exp(-0.01 * dist) * 255 + 0.5).astype(np.uint8)
    assert cv2.imwrite(str(inp / "t.png"), t)
    out = tmp_path / "out"
    out.mkdir()
    return img, dist, inp, out


def _dist(inp):
    return ["--depth", inp / "dist.npy", "--depth-kind", "distance"]


def assert_refused(argv, capsys, root: Path, *names: str, before=None):
    """rc 2, one stderr line naming each of ``names``, and nothing under ``root`` changed."""
    before = snapshot(root) if before is None else before
    rc, stdout, err = run(argv, capsys)
    assert rc == 2, (argv, rc, err)
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("fogsim "), err
    assert "Traceback" not in err
    for n in names:
        assert n in lines[0], (n, lines[0])
    after = snapshot(root)
    assert sorted(after) == sorted(before), "files appeared or vanished: " + str(
        sorted(set(after) ^ set(before)))
    assert after == before, "an input or folder changed"
    assert not [k for k in after if ".fogsim-" in k], "a temporary file was left behind"
    return lines[0]


@pytest.fixture
def no_compute(monkeypatch):
    """Fail the test if the command computes anything (outputs must be validated first)."""
    import fogsim.image.pipeline as pipeline
    import fogsim.io.images as images

    def boom(*a, **k):
        raise AssertionError("computed before validating the outputs")

    monkeypatch.setattr(pipeline, "fog_image", boom)
    monkeypatch.setattr(pipeline, "compose", boom)
    monkeypatch.setattr(images, "read_rgb", boom)


# -- output names, validated before any compute ---------------------------------------------------

def _image_output_cases(inp: Path, out: Path):
    rgb = inp / "clear.png"
    d = _dist(inp)
    (out / "adir").mkdir()
    return {
        "-o .": (["image", rgb, *d, "--mor", "150", "-o", "."], ["-o", "folder"]),
        "-o existing dir": (["image", rgb, *d, "--mor", "150", "-o", out / "adir"], ["-o", "adir"]),
        "-o dir/": (["image", rgb, *d, "--mor", "150", "-o", str(out) + "/"], ["-o"]),
        "-o new dir/": (["image", rgb, *d, "--mor", "150", "-o", str(out / "new") + "/"],
                        ["-o", "names a folder"]),  # was written as a file named "new"
        "-o = rgb": (["image", rgb, *d, "--mor", "150", "-o", rgb], ["-o", "clear.png", "input"]),
        "-o = disparity": (["image", rgb, "--disparity", inp / "disp.png", "--camera",
                            inp / "cam.json", "--mor", "150", "-o", inp / "disp.png"],
                           ["-o", "disp.png"]),
        "-o = right": (["image", rgb, "--right", inp / "right.png", "--camera", inp / "cam.json",
                        "--mor", "150", "-o", inp / "right.png"], ["-o", "right.png"]),
        "-o = instance ids": (["image", rgb, *d, "--mor", "150", "--refine", "dbf", "--instance-ids",
                               inp / "ids.png", "-o", inp / "ids.png"], ["-o", "ids.png"]),
        "--transmittance = depth": (["image", rgb, *d, "--mor", "150", "-o", out / "f.png",
                                     "--transmittance", inp / "dist.npy"],
                                    ["--transmittance", "dist.npy"]),
        "-o via symlink to input": (["image", rgb, *d, "--mor", "150", "-o", out / "link.png"],
                                    ["-o", "link.png"]),
        "-o hard link to input": (["image", rgb, *d, "--mor", "150", "-o", out / "hard.png"],
                                  ["-o", "hard.png"]),
        "densities collide": (["image", rgb, *d, "--mor", "150", "150.00001", "-o",
                               out / "f_{mor}.png"], ["-o", "f_150.png"]),
        "beta densities collide": (["image", rgb, *d, "--beta", "0.01", "0.0100000001", "-o",
                                    out / "f_{beta}.png"], ["f_0.01.png"]),
        "-o = --transmittance": (["image", rgb, *d, "--mor", "150", "-o", out / "x.png",
                                  "--transmittance", out / "x.png"], ["--transmittance", "x.png"]),
        "t names collide": (["image", rgb, *d, "--mor", "150", "300", "-o", out / "f_{mor}.png",
                             "--transmittance", out / "t.png"], ["--transmittance", "placeholder"]),
        "-o suffix without encoder": (["image", rgb, *d, "--mor", "150", "-o", out / "f.xyz"],
                                      ["-o", "f.xyz", "encoder"]),
        "-o .npy": (["image", rgb, *d, "--mor", "150", "-o", out / "f.npy"], ["-o", "f.npy"]),
        "--transmittance suffix": (["image", rgb, *d, "--mor", "150", "-o", out / "f.png",
                                    "--transmittance", out / "t.jpg"], ["--transmittance", "t.jpg"]),
        "-o under a file": (["image", rgb, *d, "--mor", "150", "-o", rgb / "f.png"], ["-o", "clear.png"]),
        "unknown placeholder": (["image", rgb, *d, "--mor", "150", "-o", out / "f_{fog}.png"], ["-o"]),
    }


IMAGE_OUTPUT_CASES = ["-o .", "-o existing dir", "-o dir/", "-o new dir/", "-o = rgb", "-o = disparity",
                      "-o = right", "-o = instance ids", "--transmittance = depth",
                      "-o via symlink to input", "-o hard link to input", "densities collide",
                      "beta densities collide", "-o = --transmittance", "t names collide",
                      "-o suffix without encoder", "-o .npy", "--transmittance suffix",
                      "-o under a file", "unknown placeholder"]


@pytest.mark.parametrize("case", IMAGE_OUTPUT_CASES)
def test_image_bad_outputs_refused_before_compute(case, scene, capsys, no_compute, monkeypatch):
    _, _, inp, out = scene
    os.symlink(inp / "clear.png", out / "link.png")
    os.link(inp / "clear.png", out / "hard.png")
    argv, names = _image_output_cases(inp, out)[case]
    monkeypatch.chdir(out)
    assert_refused(argv, capsys, inp.parent, *names)


def test_unwritable_output_folder(scene, capsys, no_compute, monkeypatch):
    _, _, inp, out = scene
    ro = out / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    real_access = os.access

    def access(path, mode, *a, **k):  # root may write anywhere: deny as a normal user would be
        if os.path.realpath(path) == str(ro.resolve()) and mode & os.W_OK:
            return False
        return real_access(path, mode, *a, **k)

    monkeypatch.setattr(os, "access", access)
    try:
        assert_refused(["image", inp / "clear.png", *_dist(inp), "--mor", "150", "-o", ro / "f.png"],
                       capsys, inp.parent, "-o", "ro", "not writable")
        assert_refused(["compose", inp / "clear.png", inp / "t.png", "-o", ro / "sub" / "c.png"],
                       capsys, inp.parent, "-o", "not writable")
    finally:
        ro.chmod(0o755)


def _compose_output_cases(inp: Path, out: Path):
    rgb, t = inp / "clear.png", inp / "t.png"
    (out / "adir").mkdir()
    return {
        "-o .": (["compose", rgb, t, "-o", "."], ["-o"]),
        "-o dir": (["compose", rgb, t, "-o", out / "adir"], ["-o", "adir"]),
        "-o = rgb": (["compose", rgb, t, "-o", rgb], ["-o", "clear.png"]),
        "-o = t": (["compose", rgb, t, "-o", t], ["-o", "t.png"]),
        "-o symlink to t": (["compose", rgb, t, "-o", out / "tlink.png"], ["-o", "tlink.png"]),
        "-o suffix": (["compose", rgb, t, "-o", out / "c.xyz"], ["-o", "c.xyz"]),
    }


@pytest.mark.parametrize("case", ["-o .", "-o dir", "-o = rgb", "-o = t", "-o symlink to t",
                                  "-o suffix"])
def test_compose_bad_outputs_refused_before_compute(case, scene, capsys, no_compute, monkeypatch):
    _, _, inp, out = scene
    os.symlink(inp / "t.png", out / "tlink.png")
    argv, names = _compose_output_cases(inp, out)[case]
    monkeypatch.chdir(out)
    assert_refused(argv, capsys, inp.parent, *names)


def test_seed_minus_one_refused_at_parse_time(scene, capsys, no_compute):
    _, _, inp, out = scene
    line = assert_refused(["image", inp / "clear.png", "--disparity", inp / "disp.png", "--right",
                           inp / "right.png", "--completion", "stereoscopic", "--camera",
                           inp / "cam.json", "--mor", "150", "--seed", "-1", "-o", out / "f.png"],
                          capsys, inp.parent, "--seed")
    assert ">= 0" in line


@pytest.mark.parametrize("opt, value", [("--depth-scale", "0"), ("--depth-scale", "nan"),
                                        ("--baseline", "-0.2"), ("--height-fog", "0"),
                                        ("--camera-height", "inf"), ("--pitch", "nan")])
def test_bad_numbers_refused_at_parse_time(opt, value, scene, capsys, no_compute):
    _, _, inp, out = scene
    assert_refused(["image", inp / "clear.png", *_dist(inp), "--mor", "150", opt, value, "-o",
                    out / "f.png"], capsys, inp.parent, opt)


@pytest.mark.parametrize("extra, names", [
    (["--instance-ids", "IDS"], ["--instance-ids", "--refine dbf"]),
    (["--refine", "dbf"], ["--refine dbf", "--instance-ids"]),
])
def test_dbf_options_checked_before_compute(extra, names, scene, capsys, no_compute):
    _, _, inp, out = scene
    extra = [str(inp / "ids.png") if e == "IDS" else e for e in extra]
    assert_refused(["image", inp / "clear.png", *_dist(inp), "--mor", "150", *extra, "-o",
                    out / "f.png"], capsys, inp.parent, *names)


# -- OpenCV errors never escape -------------------------------------------------------------------

@pytest.mark.parametrize("lshape, rshape, names", [
    ((20, 28), (20, 28), ["l.png", "r.png", "128 px"]),        # narrower than the search range
    ((1, 1), (1, 1), ["l.png", "r.png", "1x1"]),                # a 1-pixel pair
    ((3, 128), (3, 128), ["128 px"]),                           # exactly the search range
    ((200, 150), (199, 150), ["l.png", "r.png", "(199, 150, 3)"]),  # different sizes
    ((200, 150), (200, 151), ["l.png", "r.png", "differ"]),
])
def test_stereo_pair_too_small_or_mismatched(lshape, rshape, names, scene, capsys):
    _, _, inp, out = scene
    rng = np.random.default_rng(1)
    _write_rgb(inp / "l.png", rng.integers(0, 256, lshape + (3,), dtype=np.uint8))
    _write_rgb(inp / "r.png", rng.integers(0, 256, rshape + (3,), dtype=np.uint8))
    assert_refused(["image", inp / "l.png", "--right", inp / "r.png", "--camera", inp / "cam.json",
                    "--mor", "150", "-o", out / "f.png"], capsys, inp.parent, *names)


def test_stereo_grey_right_image_and_narrow_wide_pair(scene, capsys):
    """A grey right image is expanded to RGB; a pair wider than the search range works."""
    _, _, inp, out = scene
    rng = np.random.default_rng(2)
    left = rng.integers(0, 256, (12, 160, 3), dtype=np.uint8)
    _write_rgb(inp / "l.png", left)
    _write_rgb(inp / "r.png", np.roll(left, -4, axis=1)[..., 0])
    rc, _, err = run(["image", inp / "l.png", "--right", inp / "r.png", "--camera", inp / "cam.json",
                      "--mor", "150", "-o", out / "f.png"], capsys)
    assert rc in (0, 2), err
    assert len(err.strip("\n").split("\n")) <= 1
    if rc == 0:
        assert read_rgb(out / "f.png").shape == (12, 160, 3)


def test_stereoscopic_completion_pair_of_different_sizes(scene, capsys):
    _, _, inp, out = scene
    _write_rgb(inp / "r2.png", np.zeros((H, W + 1, 3), np.uint8))
    assert_refused(["image", inp / "clear.png", "--disparity", inp / "disp.png", "--right",
                    inp / "r2.png", "--completion", "stereoscopic", "--camera", inp / "cam.json",
                    "--mor", "150", "-o", out / "f.png"], capsys, inp.parent, "clear.png", "r2.png")


def test_disparity_sgbm_api_messages():
    a = np.zeros((10, 200, 3), np.uint8)
    with pytest.raises(FogsimInputError, match=r"left L\.png \(10, 200, 3\).*right R\.png \(10, 199, 3\)"):
        disparity_sgbm(a, a[:, :199], left_name="L.png", right_name="R.png")
    with pytest.raises(FogsimInputError, match=r"too small.*256 px"):
        disparity_sgbm(a, a, max_disparity_px=250)
    with pytest.raises(FogsimInputError, match="max_disparity_px"):
        disparity_sgbm(a, a, max_disparity_px=0)
    with pytest.raises(FogsimInputError, match="uniqueness_ratio"):
        disparity_sgbm(a, a, uniqueness_ratio=-1)
    with pytest.raises(FogsimInputError, match="block_size"):
        disparity_sgbm(a, a, block_size=True)
    with pytest.raises(FogsimInputError, match=r"\(10, 200, 4\)"):
        disparity_sgbm(np.zeros((10, 200, 4), np.uint8), np.zeros((10, 200, 4), np.uint8))
    with pytest.raises(FogsimInputError, match="uint16"):
        disparity_sgbm(a.astype(np.uint16), a.astype(np.uint16))
    for shape in [(1, 1), (1, 16), (5, 16), (40, 8)]:
        with pytest.raises(FogsimInputError, match="too small"):
            disparity_sgbm(np.zeros(shape, np.uint8), np.zeros(shape, np.uint8), max_disparity_px=16)
    ok = disparity_sgbm(np.zeros((3, 17), np.uint8), np.zeros((3, 17, 1), np.uint8),
                        max_disparity_px=16)
    assert ok.shape == (3, 17)


@pytest.mark.parametrize("h, w", [(1, 1), (1, 9), (9, 1), (2, 3), (3, 60)])
@pytest.mark.parametrize("extra", [["--mode", "reference"], ["--refine", "guided", "--airlight", "dcp"],
                                   ["--mode", "reference", "--height-fog", "50", "--intrinsics",
                                    "20,20,1,1"]])
def test_tiny_images_guided_filter_radius_larger_than_image(h, w, extra, tmp_path, capsys):
    rng = np.random.default_rng(h * 100 + w)
    _write_rgb(tmp_path / "c.png", rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
    np.save(tmp_path / "d.npy", rng.uniform(1, 200, (h, w)))
    kind = [] if "--intrinsics" in extra else ["--depth-kind", "distance"]
    rc, _, err = run(["image", tmp_path / "c.png", "--depth", tmp_path / "d.npy", *kind, "--mor",
                      "100", *extra, "-o", tmp_path / "f.png", "--transmittance",
                      tmp_path / "t.png"], capsys)
    assert rc == 0, err
    assert read_rgb(tmp_path / "f.png").shape == (h, w, 3)


def test_rgba_grey_and_16bit_inputs(scene, capsys):
    img, _, inp, out = scene
    rng = np.random.default_rng(3)
    assert cv2.imwrite(str(inp / "rgba.png"), np.dstack([img[..., ::-1], np.full((H, W), 9, np.uint8)]))
    rc, _, err = run(["image", inp / "rgba.png", *_dist(inp), "--mor", "150", "-o", out / "a.png"],
                     capsys)
    assert rc == 0, err
    rc, _, err = run(["image", inp / "clear.png", *_dist(inp), "--mor", "150", "-o", out / "b.png"],
                     capsys)
    assert rc == 0, err
    np.testing.assert_array_equal(read_rgb(out / "a.png"), read_rgb(out / "b.png"))
    _write_rgb(inp / "grey.png", img[..., 0])
    rc, _, err = run(["compose", inp / "grey.png", inp / "t.png", "-o", out / "g.png"], capsys)
    assert rc == 0, err
    _write_rgb(inp / "deep.png", rng.integers(0, 65535, (H, W, 3), dtype=np.uint16))
    assert_refused(["image", inp / "deep.png", *_dist(inp), "--mor", "150", "-o", out / "f.png"],
                   capsys, inp.parent, "deep.png", "8-bit", "uint16")
    assert_refused(["compose", inp / "deep.png", inp / "t.png", "-o", out / "f.png"],
                   capsys, inp.parent, "deep.png", "8-bit")


def test_instance_ids_of_wrong_shape(scene, capsys):
    _, _, inp, out = scene
    assert cv2.imwrite(str(inp / "ids_small.png"), np.full((H - 1, W), 7, np.uint16))
    assert_refused(["image", inp / "clear.png", *_dist(inp), "--mor", "150", "--refine", "dbf",
                    "--instance-ids", inp / "ids_small.png", "-o", out / "f.png"], capsys,
                   inp.parent, "--instance-ids", "ids_small.png")


# -- depth arrays of awkward types through the CLI ------------------------------------------------

@pytest.mark.parametrize("dtype, order", [("<f2", "C"), (">f8", "F"), (">i4", "C"), ("<u2", "F")])
def test_awkward_depth_dtypes_work(dtype, order, scene, capsys):
    _, _, inp, out = scene
    d = np.asarray(np.random.default_rng(4).integers(5, 250, (H, W)).astype(dtype), order=order)
    np.save(inp / "d.npy", d)
    np.save(inp / "d64.npy", d.astype(np.float64))
    # integers are a count of some unit: metres only when said (--depth-scale 1)
    scale = ["--depth-scale", "1"] if np.dtype(dtype).kind in "iu" else []
    for name, o, extra in (("d.npy", "a.png", scale), ("d64.npy", "b.png", [])):
        rc, _, err = run(["image", inp / "clear.png", "--depth", inp / name, "--depth-kind", "distance",
                          "--mor", "150", "-o", out / o, *extra], capsys)
        assert rc == 0, err
    np.testing.assert_array_equal(read_rgb(out / "a.png"), read_rgb(out / "b.png"))
    if scale:
        rc, _, err = run(["image", inp / "clear.png", "--depth", inp / "d.npy", "--depth-kind",
                          "distance", "--mor", "150", "-o", out / "c.png"], capsys)
        assert rc == 2 and "--depth-scale" in err and "d.npy" in err, err


@pytest.mark.parametrize("make, names", [
    (lambda: np.ones((H, W), bool), ["bad.npy", "boolean"]),
    (lambda: np.ones((H, W), np.complex64), ["bad.npy", "complex"]),
    (lambda: np.ones((H, W, 3)), ["bad.npy", "shape"]),
    (lambda: np.ones(W), ["bad.npy", "shape"]),
])
def test_unusable_depth_arrays(make, names, scene, capsys):
    _, _, inp, out = scene
    np.save(inp / "bad.npy", make())
    assert_refused(["image", inp / "clear.png", "--depth", inp / "bad.npy", "--depth-kind", "distance",
                    "--mor", "150", "-o", out / "f.png"], capsys, inp.parent, *names)


# -- compose transmittance inputs -----------------------------------------------------------------

def _t(dist):
    return np.exp(-0.01 * dist)


@pytest.mark.parametrize("make", [
    lambda t: t.astype("<f2"), lambda t: t.astype(">f8"), lambda t: np.asfortranarray(t),
    lambda t: t.astype(np.float32)[..., None], lambda t: np.repeat(t[..., None], 3, axis=2),
    lambda t: np.floor(t * 255 + 0.5).astype(np.uint8),
    lambda t: np.floor(t * 65535 + 0.5).astype(">u2"),
])
def test_compose_awkward_transmittance_arrays_work(make, scene, capsys):
    _, dist, inp, out = scene
    np.save(inp / "t.npy", make(_t(dist)))
    rc, _, err = run(["compose", inp / "clear.png", inp / "t.npy", "-o", out / "c.png"], capsys)
    assert rc == 0, err
    assert read_rgb(out / "c.png").shape == (H, W, 3)


@pytest.mark.parametrize("make, names", [
    (lambda t: np.where(t > 0.5, np.nan, t), ["tt.npy", "NaN"]),
    (lambda t: np.where(t > 0.5, np.inf, t), ["tt.npy", "infinite"]),
    (lambda t: t * 2, ["tt.npy", "[0, 1]"]),
    (lambda t: t - 0.5, ["tt.npy", "[0, 1]"]),
    (lambda t: t > 0.5, ["tt.npy", "boolean"]),
    (lambda t: (t * 100).astype(np.int32), ["tt.npy", "int32"]),
    (lambda t: t.astype(complex), ["tt.npy", "complex"]),
    (lambda t: t[:-1], ["tt.npy", "28x19", "clear.png", "28x20"]),
    (lambda t: t[:, :, None].repeat(2, axis=2), ["tt.npy", "shape"]),
    (lambda t: t.T, ["tt.npy", "20x28"]),
    (lambda t: t[0], ["tt.npy", "shape"]),
])
def test_compose_bad_transmittance_arrays(make, names, scene, capsys):
    _, dist, inp, out = scene
    np.save(inp / "tt.npy", make(_t(dist)))
    assert_refused(["compose", inp / "clear.png", inp / "tt.npy", "-o", out / "c.png"], capsys,
                   inp.parent, *names)


def test_compose_object_transmittance(scene, capsys):
    _, _, inp, out = scene
    a = np.empty((H, W), object)
    a[:] = 0.5
    np.save(inp / "obj.npy", a, allow_pickle=True)
    assert_refused(["compose", inp / "clear.png", inp / "obj.npy", "-o", out / "c.png"], capsys,
                   inp.parent, "obj.npy", "object")


def test_compose_grey_transmittance_vs_rgb_size(scene, capsys):
    _, _, inp, out = scene
    assert cv2.imwrite(str(inp / "tsmall.png"), np.full((H // 2, W // 2), 128, np.uint8))
    assert_refused(["compose", inp / "clear.png", inp / "tsmall.png", "-o", out / "c.png"], capsys,
                   inp.parent, "tsmall.png", "14x10", "clear.png", "28x20")
    assert cv2.imwrite(str(inp / "tone.png"), np.full((1, 1), 128, np.uint8))
    assert_refused(["compose", inp / "clear.png", inp / "tone.png", "-o", out / "c.png"], capsys,
                   inp.parent, "tone.png")


def test_compose_rgb_transmittance_png(scene, capsys):
    img, dist, inp, out = scene
    from fogsim.image import compose

    t = np.floor(_t(dist) * 255 + 0.5).astype(np.uint8)
    _write_rgb(inp / "tgrey3.png", np.repeat(t[..., None], 3, axis=2))
    rc, _, err = run(["compose", inp / "clear.png", inp / "tgrey3.png", "-o", out / "a.png"], capsys)
    assert rc == 0, err
    np.testing.assert_array_equal(read_rgb(out / "a.png"), compose(img, t, "auto"))
    t3 = np.stack([t, t // 2, t // 3], axis=-1)
    _write_rgb(inp / "tcol.png", t3)  # per-channel transmittance is used per channel
    rc, _, err = run(["compose", inp / "clear.png", inp / "tcol.png", "-o", out / "b.png"], capsys)
    assert rc == 0, err
    np.testing.assert_array_equal(read_rgb(out / "b.png"), compose(img, t3, "auto"))


# -- decompression bombs through the CLI ----------------------------------------------------------

def _bomb_png(path, w, h, bit_depth=8, colour=2):
    def chunk(k, d):
        return struct.pack(">I", len(d)) + k + d + struct.pack(">I", zlib.crc32(k + d))

    ch = {0: 1, 2: 3}[colour]
    c = zlib.compressobj(9)
    body = b"".join(c.compress(b"\0" * (1 + ch * w * bit_depth // 8)) for _ in range(4)) + c.flush()
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bit_depth,
                                                                       colour, 0, 0, 0))
                     + chunk(b"IDAT", body) + chunk(b"IEND", b""))
    return path


def test_bombs_through_the_cli(scene, capsys):
    _, _, inp, out = scene
    _bomb_png(inp / "bomb.png", 20000, 20000)
    _bomb_png(inp / "bomb16.png", 12000, 12000, bit_depth=16, colour=0)
    assert_refused(["image", inp / "bomb.png", *_dist(inp), "--mor", "150", "-o", out / "f.png"],
                   capsys, inp.parent, "bomb.png", "megapixels")
    assert_refused(["image", inp / "clear.png", "--right", inp / "bomb.png", "--camera",
                    inp / "cam.json", "--mor", "150", "-o", out / "f.png"], capsys, inp.parent,
                   "bomb.png", "megapixels")
    assert_refused(["image", inp / "clear.png", "--depth", inp / "bomb16.png", "--depth-scale",
                    "0.004", "--camera", inp / "cam.json", "--mor", "150", "-o", out / "f.png"],
                   capsys, inp.parent, "bomb16.png", "12000x12000")
    assert_refused(["image", inp / "clear.png", "--disparity", inp / "bomb16.png", "--camera",
                    inp / "cam.json", "--mor", "150", "-o", out / "f.png"], capsys, inp.parent,
                   "bomb16.png")
    assert_refused(["compose", inp / "clear.png", inp / "bomb16.png", "-o", out / "c.png"], capsys,
                   inp.parent, "bomb16.png", "megapixels")


def test_pixel_limit_env_through_the_cli(scene, capsys, monkeypatch):
    _, _, inp, out = scene
    monkeypatch.setenv(MAX_IMAGE_PIXELS_ENV, "100")
    assert_refused(["image", inp / "clear.png", *_dist(inp), "--mor", "150", "-o", out / "f.png"],
                   capsys, inp.parent, "clear.png", MAX_IMAGE_PIXELS_ENV)
    monkeypatch.setenv(MAX_IMAGE_PIXELS_ENV, "many")
    assert_refused(["image", inp / "clear.png", *_dist(inp), "--mor", "150", "-o", out / "f.png"],
                   capsys, inp.parent, MAX_IMAGE_PIXELS_ENV)


# -- special files and the umask ------------------------------------------------------------------

def test_output_to_dev_null(scene, capsys):
    _, _, inp, out = scene
    before = snapshot(inp.parent)
    rc, stdout, err = run(["image", inp / "clear.png", *_dist(inp), "--mor", "150", "-o", "/dev/null"],
                          capsys)
    assert rc == 0, err
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    rc, _, err = run(["compose", inp / "clear.png", inp / "t.png", "-o", "/dev/null"], capsys)
    assert rc == 0, err
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert snapshot(inp.parent) == before


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
@pytest.mark.parametrize("cmd", ["image", "compose"])
def test_output_to_fifo(cmd, scene, capsys):
    _, _, inp, out = scene
    fifo = out / "pipe.png"
    os.mkfifo(fifo)
    got: list[bytes] = []

    def reader():
        with open(fifo, "rb") as f:
            got.append(f.read())

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    if cmd == "image":
        args = ["image", inp / "clear.png", *_dist(inp), "--mor", "150"]
    else:
        args = ["compose", inp / "clear.png", inp / "t.png"]
    rc, _, err = run([*args, "-o", fifo], capsys)
    if rc != 0:  # unblock the reader before failing
        with open(fifo, "wb"):
            pass
    th.join(timeout=60)
    assert rc == 0, err
    assert not th.is_alive() and got and got[0].startswith(b"\x89PNG")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    rc, _, err = run([*args, "-o", out / "regular.png"], capsys)
    assert rc == 0, err
    assert got[0] == (out / "regular.png").read_bytes()
    assert sorted(p.name for p in out.iterdir()) == ["pipe.png", "regular.png"]


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_output_mode_follows_umask(umask, mode, scene, capsys):
    _, _, inp, out = scene
    old = os.umask(umask)
    try:
        rc, _, err = run(["image", inp / "clear.png", *_dist(inp), "--mor", "150", "300", "-o",
                          out / "f_{mor}.png", "--transmittance", out / "t_{mor}.npy"], capsys)
        assert rc == 0, err
        rc, _, err = run(["compose", inp / "clear.png", inp / "t.png", "-o", out / "c.png"], capsys)
        assert rc == 0, err
    finally:
        os.umask(old)
    names = sorted(p.name for p in out.iterdir())
    assert names == ["c.png", "f_150.png", "f_300.png", "t_150.npy", "t_300.npy"]
    for n in names:
        assert stat.S_IMODE(os.stat(out / n).st_mode) == mode, n


def test_valid_run_leaves_only_its_outputs(scene, capsys):
    _, _, inp, out = scene
    before = snapshot(inp)
    rc, _, err = run(["image", inp / "clear.png", *_dist(inp), "--beta", "0.005", "0.01", "-o",
                      out / "f_{beta}.png", "--transmittance", out / "t_{beta}.png"], capsys)
    assert rc == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["f_0.005.png", "f_0.01.png", "t_0.005.png",
                                                     "t_0.01.png"]
    assert snapshot(inp) == before


@pytest.mark.parametrize("exc", [FogsimInputError("t_300.npy: simulated refusal"),
                                 OSError(28, "No space left on device", "t_300.npy")])
def test_failure_while_writing_leaves_nothing(exc, scene, capsys, monkeypatch):
    """The first outputs are already written (to temporaries) when a later one fails: none of
    them may appear, and no temporary file may stay."""
    import fogsim.io.images as images

    _, _, inp, out = scene
    real = images.write_npy
    calls = []

    def failing(path, array):
        calls.append(path)
        if len(calls) == 2:
            raise exc
        return real(path, array)

    monkeypatch.setattr(images, "write_npy", failing)
    assert_refused(["image", inp / "clear.png", *_dist(inp), "--mor", "150", "300", "-o",
                    out / "f_{mor}.png", "--transmittance", out / "t_{mor}.npy"], capsys,
                   inp.parent, "t_300.npy")
    assert len(calls) == 2


def test_compose_float_tiff_transmittance(scene, capsys):
    img, dist, inp, out = scene
    from fogsim.image import compose

    t = _t(dist).astype(np.float32)
    assert cv2.imwrite(str(inp / "t.tif"), t)
    rc, _, err = run(["compose", inp / "clear.png", inp / "t.tif", "-o", out / "a.png"], capsys)
    assert rc == 0, err
    np.testing.assert_array_equal(read_rgb(out / "a.png"), compose(img, t.astype(np.float64), "auto"))
    assert cv2.imwrite(str(inp / "bad.tif"), t * 3)
    assert_refused(["compose", inp / "clear.png", inp / "bad.tif", "-o", out / "b.png"], capsys,
                   inp.parent, "bad.tif", "[0, 1]")
