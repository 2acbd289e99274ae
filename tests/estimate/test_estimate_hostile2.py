"""``fogsim estimate``, second hostile-input sweep: outputs never overwrite a folder run's inputs,
folder runs honour --depth-key and --airlight, malformed --truth tables get one line, reports keep
the flags, 16-bit images are estimated like 8-bit ones, and the fits flag what they cannot see."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.estimate.batch import estimate_folder, read_truth
from fogsim.estimate.density import estimate_fog
from fogsim.io.images import write_image
from tests.estimate.test_estimate_cli import run

H, W = 48, 96
BETA = 0.02


def _scene(seed: int = 0):
    """(clear uint8, foggy uint8, distance): a random scene under beta 0.02 fog, composed on
    sRGB values."""
    rng = np.random.default_rng(seed)
    clear = rng.random((H, W, 3)) * 0.8 + 0.1
    d = np.tile(np.geomspace(5.0, 250.0, W), (H, 1)) * rng.uniform(0.95, 1.05, (H, W))
    t = np.exp(-BETA * d)[..., None]
    foggy = clear * t + 0.8 * (1 - t)
    return np.rint(clear * 255).astype(np.uint8), np.rint(foggy * 255).astype(np.uint8), d


@pytest.fixture()
def folder(tmp_path):
    """img/{clear,foggy_mor150}.png, depth/<same>.npy (ray distance), npz/<same>.npz (two arrays)."""
    clear, foggy, d = _scene()
    for sub in ("img", "depth", "npz"):
        (tmp_path / sub).mkdir()
    write_image(tmp_path / "img" / "clear.png", clear)
    write_image(tmp_path / "img" / "foggy_mor150.png", foggy)
    for name in ("clear", "foggy_mor150"):
        np.save(tmp_path / "depth" / f"{name}.npy", d)
        np.savez(tmp_path / "npz" / f"{name}.npz", dist=d, other=2 * d)
    return tmp_path


def _one_line(rc, err, needle):
    assert rc == 2, err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert "internal error" not in err and "Traceback" not in err, err


def _folder_args(root, *extra):
    return ["estimate", "--folder", root / "img", "--depth-dir", root / "depth", "--depth-kind",
            "distance", "--no-progress", "--no-fade", "--ci", "none", *extra]


# -- 1: outputs over inputs --------------------------------------------------------------------

@pytest.mark.parametrize("opt, target, needle", [
    ("--plot", "img/clear.png", "input image"),
    ("--plot", "img/sub/p.png", "inside the image folder"),
    ("-o", "depth/clear.csv", None),  # not an input: fine (a .csv is no depth map)
])
def test_a_folder_run_never_writes_over_its_inputs(folder, capsys, opt, target, needle):
    before = (folder / "img" / "clear.png").read_bytes()
    args = _folder_args(folder, "--truth", "filenames")
    if opt == "--plot":
        args += ["-o", folder / "r.csv", "--plot", folder / target]
    else:
        args += ["-o", folder / target]
    rc, _, err = run(args, capsys)
    if needle is None:
        assert rc == 0, err
    else:
        _one_line(rc, err, needle)
        assert not (folder / "r.csv").exists()
    assert (folder / "img" / "clear.png").read_bytes() == before


def test_the_library_refuses_outputs_over_inputs(folder):
    kw = {"depth_kind": "distance", "progress": False, "fade": False, "ci": "none"}
    t = folder / "truth.csv"
    t.write_text("file,mor_m\nfoggy_mor150.png,150\n")
    with pytest.raises(FogsimInputError, match="report .*truth file"):
        estimate_folder(folder / "img", folder / "depth", truth=t, report=t, **kw)
    with pytest.raises(FogsimInputError, match="plot .*input image"):
        estimate_folder(folder / "img", folder / "depth", truth="filenames",
                        plot=folder / "img" / "foggy_mor150.png", **kw)
    (folder / "link.png").hardlink_to(folder / "img" / "clear.png")  # the same file, another name
    with pytest.raises(FogsimInputError, match="input image"):
        estimate_folder(folder / "img", folder / "depth", truth="filenames", plot=folder / "link.png", **kw)
    assert t.read_text() == "file,mor_m\nfoggy_mor150.png,150\n"


# -- 2: --depth-key and --airlight in folder runs ----------------------------------------------

def test_folder_runs_use_depth_key_and_airlight(folder, capsys):
    args = ["estimate", "--folder", folder / "img", "--depth-dir", folder / "npz", "--depth-kind",
            "distance", "--no-progress", "--no-fade", "--ci", "none", "-o", folder / "r.csv"]
    rc, _, err = run(args, capsys)
    assert rc == 1 and "--depth-key" in err  # several arrays: every image fails, says which option
    rc, _, err = run(args + ["--depth-key", "dist", "--airlight", "0.5,0.6,0.7"], capsys)
    assert rc == 0, err
    rows = list(csv.DictReader(open(folder / "r.csv", newline="")))
    assert all(r["error"] == "" for r in rows), rows
    for r in rows:
        assert [float(r[f"airlight_{c}"]) for c in "rgb"] == pytest.approx([0.5, 0.6, 0.7], rel=1e-3)
    rc, _, err = run(args + ["--depth-key", "dist", "--airlight", "0"], capsys)
    _one_line(rc, err, "--airlight")
    with pytest.raises(FogsimInputError, match="airlight"):
        estimate_folder(folder / "img", folder / "npz", depth_kind="distance", depth_key="dist",
                        airlight="abc", progress=False)


# -- 3: malformed truth tables -----------------------------------------------------------------

@pytest.mark.parametrize("name, body, needle", [
    ("t.csv", "file,visibility_m,contrast\nfoggy_mor150.png,150,abc\n",
     "record 1: contrast='abc' is not a number"),
    ("t.csv", "file,visibility_m,contrast\nfoggy_mor150.png,150,2\n", "contrast=2.0"),
    ("t.json", '{"foggy_mor150.png": true}', "mor_m=True is not a number"),
    ("t.json", '[{"file": "foggy_mor150.png", "mor_m": [1]}]', "is not a number"),
    ("t.csv", b"file,mor_m\nfoggy_mor150.png,150\n\xff\xfe,3\n", "not UTF-8"),
])
def test_malformed_truth_tables_get_one_line(tmp_path, name, body, needle):
    p = tmp_path / name
    if isinstance(body, bytes):
        p.write_bytes(body)
    else:
        p.write_text(body)
    with pytest.raises(FogsimInputError, match=f"--truth {p}") as exc:
        read_truth(p)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_empty_optional_truth_fields_are_absent(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("file,visibility_m,contrast\nfoggy_mor150.png,150,\n")
    assert read_truth(p)["foggy_mor150.png"] == pytest.approx(150.0)
    q = tmp_path / "t.json"
    q.write_text('[{"file": "foggy_mor150.png", "visibility_m": 150, "contrast": null}]')
    assert read_truth(q)["foggy_mor150.png"] == pytest.approx(150.0)


def test_a_truth_table_that_names_no_image_fails(folder, capsys):
    t = folder / "t.json"
    t.write_text('{"elsewhere/nothing.png": 100}')
    rc, _, err = run(_folder_args(folder, "-o", folder / "r.csv", "--truth", t), capsys)
    _one_line(rc, err, "none of its 1 names matches an image")
    assert not (folder / "r.csv").exists()


# -- 4: the single-image report keeps the flags --------------------------------------------------

@pytest.mark.parametrize("suffix", [".csv", ".json"])
def test_a_single_image_report_keeps_the_flags(folder, capsys, suffix):
    out = folder / f"s{suffix}"
    rc, stdout, err = run(["estimate", folder / "img" / "clear.png", "--depth", folder / "depth" / "clear.npy",
                           "--depth-kind", "distance", "--no-fade", "--ci", "none", "-o", out], capsys)
    assert rc == 0, err
    assert "flags: " in stdout and "weak_signal" in stdout
    if suffix == ".csv":
        flags = next(csv.DictReader(open(out, newline="")))["flags"]
    else:
        flags = json.loads(out.read_text())[0]["flags"]
    assert "weak_signal" in flags.split(";"), flags


# -- 5: 16-bit images -------------------------------------------------------------------------

def test_16_bit_images_give_the_8_bit_estimate(folder, capsys):
    foggy8 = folder / "img" / "foggy_mor150.png"
    (folder / "img16").mkdir()
    (folder / "depth16").mkdir()
    from fogsim.io.images import read_rgb

    a = read_rgb(foggy8)
    write_image(folder / "img16" / "foggy_mor150.png", a.astype(np.uint16) * 257)
    np.save(folder / "depth16" / "foggy_mor150.npy", np.load(folder / "depth" / "foggy_mor150.npy"))
    recs = []
    for img in (foggy8, folder / "img16" / "foggy_mor150.png"):
        rc, out, err = run(["estimate", img, "--depth", folder / "depth" / "foggy_mor150.npy",
                            "--depth-kind", "distance", "--ci", "none", "--json"], capsys)
        assert rc == 0, err
        recs.append(json.loads(out))
    assert recs[1]["mor_m"] == pytest.approx(recs[0]["mor_m"], rel=0.01)
    assert recs[1]["fade_density"] == pytest.approx(recs[0]["fade_density"], rel=0.01)
    rows = estimate_folder(folder / "img16", folder / "depth16", depth_kind="distance", ci="none",
                           progress=False, fade=False)
    assert rows[0]["error"] == "" and rows[0]["mor_m"] == pytest.approx(recs[0]["mor_m"], rel=0.01)


def test_16_bit_images_with_the_cnn(folder, capsys):
    pytest.importorskip("torch")
    from fogsim.io.images import read_rgb

    a = read_rgb(folder / "img" / "foggy_mor150.png")
    write_image(folder / "f16.png", a.astype(np.uint16) * 257)
    mors = []
    for img in (folder / "img" / "foggy_mor150.png", folder / "f16.png"):
        rc, out, err = run(["estimate", img, "--method", "cnn", "--no-fade", "--json"], capsys)
        assert rc == 0, err
        mors.append(json.loads(out)["mor_m"])
    assert mors[1] == pytest.approx(mors[0], rel=0.01)


# -- 6: the lower bound, airlight 0, a negative airlight ----------------------------------------

def test_no_fog_is_flagged_at_the_lower_bound():
    from fogsim.estimate.density import BETA_BOUNDS

    clear, _, d = _scene()
    k = np.random.default_rng(1).integers(0, 3, clear.shape[:2])
    np.put_along_axis(clear, k[..., None], 3, axis=2)  # a dark channel everywhere, no fog
    est = estimate_fog(clear, d, ci="none")
    assert est.beta_per_m == pytest.approx(BETA_BOUNDS[0], rel=0.01)
    assert "beta_at_bound" in est.flags, (est.beta_per_m, est.flags)


def test_airlight_zero_is_refused_with_and_without_the_clear_image(folder, capsys):
    base = ["estimate", folder / "img" / "foggy_mor150.png", "--depth", folder / "depth" / "foggy_mor150.npy",
            "--depth-kind", "distance", "--airlight", "0"]
    for extra in ([], ["--clear", folder / "img" / "clear.png"]):
        rc, _, err = run(base + extra, capsys)
        _one_line(rc, err, "--airlight 0")
    clear, foggy, d = _scene()
    with pytest.raises(FogsimInputError, match="airlight=0"):
        estimate_fog(foggy, d, clear=clear, airlight=0)


def test_a_black_foggy_image_with_the_clear_one_is_flagged(folder):
    clear, _, d = _scene()
    est = estimate_fog(np.zeros_like(clear), d, clear=clear, ci="none")
    # the fit's airlight is 0 to its precision or below (the sign of ~1e-13 is rounding)
    assert min(est.airlight_rgb) < 1e-6 and "airlight_negative" in est.flags, est
    _, foggy, _ = _scene()
    assert "airlight_negative" not in estimate_fog(foggy, d, clear=clear, ci="none").flags


# -- 7: the CNN on a constant image -----------------------------------------------------------

@pytest.mark.parametrize("value", [0, 255])
def test_the_cnn_flags_a_constant_image(tmp_path, capsys, value):
    pytest.importorskip("torch")
    from fogsim.estimate.cnn import estimate_mor_cnn

    img = np.full((64, 128, 3), value, np.uint8)
    assert "weak_signal" in estimate_mor_cnn(img).flags
    _, foggy, _ = _scene()
    assert estimate_mor_cnn(foggy).flags == ()
    write_image(tmp_path / "c.png", img)
    rc, out, err = run(["estimate", tmp_path / "c.png", "--method", "cnn", "--no-fade", "-o",
                        tmp_path / "r.csv"], capsys)
    assert rc == 0 and "flags: weak_signal" in out, err
    assert next(csv.DictReader(open(tmp_path / "r.csv", newline="")))["flags"] == "weak_signal"
    rows = estimate_folder(tmp_path, method="cnn", fade=False, progress=False)
    assert rows[0]["flags"] == "weak_signal"


# -- 8: messages name the file and the real cause ----------------------------------------------

@pytest.mark.parametrize("extra", [[], ["--method", "cnn", "--no-fade"]])
def test_a_tiny_image_is_named(tmp_path, capsys, extra):
    if extra:
        pytest.importorskip("torch")
    p = tmp_path / "tiny1.png"
    write_image(p, np.zeros((1, 1, 3), np.uint8))
    rc, _, err = run(["estimate", p, *extra], capsys)
    _one_line(rc, err, str(p))


@pytest.mark.parametrize("with_clear", [False, True])
def test_a_white_image_is_blamed_on_the_image(folder, capsys, with_clear):
    p = folder / "white.png"
    write_image(p, np.full((H, W, 3), 255, np.uint8))
    extra = ["--clear", folder / "img" / "clear.png"] if with_clear else []
    rc, _, err = run(["estimate", p, "--depth", folder / "depth" / "clear.npy", "--depth-kind",
                      "distance", "--no-fade", *extra], capsys)
    _one_line(rc, err, f"{p}: no usable pixel")
    assert "clear.npy" not in err


def test_folder_rows_name_the_depth_file(folder):
    d = np.full((H, W), 50.0)  # one distance: one bin
    np.save(folder / "depth" / "clear.npy", d)
    rows = {r["file"]: r for r in estimate_folder(folder / "img", folder / "depth", depth_kind="distance",
                                                  ci="none", fade=False, progress=False)}
    err = rows["clear.png"]["error"]
    assert err.startswith(str(folder / "depth" / "clear.npy") + ":") and "distance_m" not in err, err


# -- 9: the Python API names its parameters ----------------------------------------------------

@pytest.mark.parametrize("kw, needle", [
    ({"max_bins": 0}, "max_bins"), ({"max_bins": -1}, "max_bins"), ({"max_bins": "a"}, "max_bins"),
    ({"saturation": "x"}, "saturation"), ({"saturation": float("nan")}, "saturation"),
    ({"airlight": "abc"}, "airlight"), ({"airlight": [1.0, 2.0]}, "airlight"),
])
def test_estimate_fog_refuses_bad_parameters(kw, needle):
    _, foggy, d = _scene()
    with pytest.raises(FogsimInputError, match=needle) as exc:
        estimate_fog(foggy, d, ci="none", **kw)
    assert "\n" not in str(exc.value)


def test_fade_refuses_negative_floats():
    from fogsim.estimate.fade import fade_density

    _, foggy, _ = _scene()
    with pytest.raises(FogsimInputError, match=r"image: float values in \[-0"):
        fade_density(-foggy.astype(np.float64) / 255.0)


# -- 10: --json of a folder run uses null -------------------------------------------------------

def test_folder_json_uses_null(folder, capsys):
    rc, out, err = run(_folder_args(folder, "-o", folder / "r.json", "--json"), capsys)
    assert rc == 0, err
    recs = json.loads(out)
    assert recs == json.loads((folder / "r.json").read_text())
    assert all("" not in r.values() for r in recs), recs
    assert recs[0]["fade_density"] is None and recs[0]["error"] is None


def test_a_folder_run_with_a_failed_image_exits_1_and_names_it(folder, capsys):
    # rc was 0 unless every image failed (folders / cityscapes: 1 when any frame fails), and the
    # warning line gave the library's message without the image
    (folder / "img" / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    np.save(folder / "depth" / "bad.npy", np.full((4, 4), 10.0))
    rc, out, err = run(_folder_args(folder, "-o", folder / "r.csv"), capsys)
    assert rc == 1, err
    assert "3 images, 2 estimated" in out
    warn = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "bad.png" in warn[0], err
