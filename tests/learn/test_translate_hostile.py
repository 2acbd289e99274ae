"""Hostile inputs of ``fogsim translate`` and :mod:`fogsim.learn.translator`: absurd densities,
damaged weights files, extreme aspect ratios, a folder as output. Every refusal is one line
naming the parameter or file, exit code 2, and nothing is written."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.cli.main import main  # noqa: E402
from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.io.images import write_image  # noqa: E402
from fogsim.learn import translator as T  # noqa: E402
from fogsim.torch.functional import linear_to_srgb_u8, round_half_away_u8  # noqa: E402


def _run(argv, capsys):
    """(exit code, stdout, stderr) of ``fogsim ARGV`` (argparse's errors raise SystemExit)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = int(e.code)
    out, err = capsys.readouterr()
    return rc, out, err


def _refused(rc, err, *needles):
    assert rc == 2, err
    assert err.count("\n") == 1, err  # one line
    assert "Traceback" not in err and "internal error" not in err, err
    for n in needles:
        assert n in err, (n, err)


@pytest.fixture()
def clear_png(tmp_path):
    rng = np.random.default_rng(0)
    p = tmp_path / "clear.png"
    write_image(p, rng.integers(0, 256, (16, 24, 3), dtype=np.uint8))
    return p


def _tiny(path, meta=None):
    torch.manual_seed(0)
    return T.save_translator(T.build_translator("structured", widths=(4, 8), cond_dim=4), path,
                             {"work_width": 16, **(meta or {})})


@pytest.fixture()
def tiny_weights(tmp_path):
    return _tiny(tmp_path / "tiny.npz")


def _rewrite(src, dst, *, meta=None, arrays=None, drop=()):
    """A copy of the weights file ``src`` with ``__meta__`` keys and arrays replaced."""
    with np.load(src) as z:
        d = {k: z[k] for k in z.files if k not in drop}
    m = json.loads(str(d["__meta__"]))
    m.update(meta or {})
    d["__meta__"] = np.array(json.dumps(m))
    d.update(arrays or {})
    np.savez(dst, **d)
    return dst


# -- 1. the density: MOR / beta range; NaN never reaches the 8-bit encoder -----------------------

@pytest.mark.parametrize("mor, needle", [("1e-300", ">= 1 m"), ("1e-39", ">= 1 m"),
                                         ("1e-30", ">= 1 m"), ("0.5", ">= 1 m"),
                                         ("inf", "finite"), ("nan", "finite"), ("0", "> 0")])
def test_cli_absurd_mor_refused(clear_png, tiny_weights, tmp_path, capsys, mor, needle):
    out = tmp_path / "o.png"
    rc, _o, err = _run(["translate", clear_png, "--mor", mor, "-o", out, "--weights", tiny_weights],
                       capsys)
    _refused(rc, err, "--mor", needle, mor)
    assert not out.exists()


def test_cli_huge_mor_is_thin_fog(clear_png, tiny_weights, tmp_path, capsys):
    out = tmp_path / "o.png"
    rc, _o, err = _run(["translate", clear_png, "--mor", "1e300", "-o", out, "--weights",
                        tiny_weights], capsys)
    assert rc == 0 and out.is_file() and "training range" in err


def test_cli_mor_outside_training_range_warns_once(clear_png, tiny_weights, tmp_path, capsys):
    out = tmp_path / "o.png"
    rc, stdout, err = _run(["translate", clear_png, "--mor", "5", "-o", out, "--weights",
                            tiny_weights], capsys)
    assert rc == 0 and out.is_file() and "wrote" in stdout
    assert err.count("training range") == 1 and "--mor 5" in err


@pytest.mark.parametrize("mor", [1e-300, 1e-39, 0.5, float("nan"), float("inf"), 0.0, -5.0,
                                 True, "100"])
def test_api_absurd_mor_refused(mor):
    m = T.build_translator("structured", widths=(4, 8), cond_dim=4).eval()
    with pytest.raises(FogsimInputError, match=r"mor_m=.*expected a (finite )?visibility"):
        T.translate(np.zeros((8, 8, 3), np.uint8), mor, model=m)


def test_api_extrapolation_warns_and_bounds_accepted():
    m = T.build_translator("structured", widths=(4, 8), cond_dim=4).eval()
    img = np.full((8, 8, 3), 100, np.uint8)
    for mor in (T.MIN_MOR_M, 1e300):
        with pytest.warns(T.ExtrapolationWarning, match="training range"):
            res = T.translate(img, mor, model=m)
        assert res.foggy.dtype == np.uint8 and np.isfinite(res.transmittance).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error", T.ExtrapolationWarning)
        T.translate(img, 100.0, model=m)


def test_linear_to_srgb_u8_nan_and_inf_are_safe():
    v = torch.tensor([0.5, float("nan"), float("inf"), -float("inf"), 0.0, 1.0, 2.0, -1.0])
    for dtype in (torch.float32, torch.float64):
        code = linear_to_srgb_u8(v.to(dtype))
        assert code.tolist() == [188, 0, 255, 0, 0, 255, 255, 0]
    nan_img = torch.full((1, 3, 4, 5), float("nan"))
    assert int(linear_to_srgb_u8(nan_img).max()) == 0
    assert round_half_away_u8(torch.tensor([float("nan"), float("inf"), -float("inf"), 127.5])
                              ).tolist() == [0, 255, 0, 128]


def test_non_finite_network_output_refused_not_encoded():
    m = T.build_translator("structured", widths=(4, 8), cond_dim=4).eval()
    with torch.no_grad():
        m.residual.out.bias.fill_(float("nan"))
    with pytest.raises(FogsimInputError, match="model: the translator produced NaN"):
        T.translate(np.zeros((8, 8, 3), np.uint8), 100.0, model=m)


# -- 2. damaged weights files ----------------------------------------------------------------

def _damaged(kind, src, tmp_path):
    p = tmp_path / f"bad_{kind}.npz"
    if kind == "truncated":
        p.write_bytes(src.read_bytes()[:500])
        return p, "truncated or damaged zip"
    if kind == "nan":
        return _rewrite(src, p, arrays={"distance.bias": np.array([np.nan], np.float16)}), \
            "'distance.bias' holds NaN"
    if kind == "huge":  # finite in float64, infinite in float32
        return _rewrite(src, p, arrays={"distance.bias": np.array([1e300])}), "'distance.bias'"
    if kind == "strings":
        return _rewrite(src, p, arrays={"distance.bias": np.array(["a"])}), "holds <U1 values"
    if kind == "missing":
        return _rewrite(src, p, drop=("distance.weight",)), "missing (distance.weight)"
    if kind == "extra":
        return _rewrite(src, p, arrays={"zzz": np.zeros(2)}), "unknown array(s) (zzz)"
    if kind == "shape":
        return _rewrite(src, p, arrays={"distance.bias": np.zeros(2, np.float16)}), \
            "'distance.bias' has shape (2,); expected (1,)"
    meta = {"widths_abc": {"widths": "abc"}, "widths_neg": {"widths": [4, -8]},
            "widths_float": {"widths": [4, 8.5]}, "widths_huge": {"widths": [4, 10 ** 9]},
            "cond_neg": {"cond_dim": -1}, "cond_str": {"cond_dim": "4"},
            "kind": {"kind": "xxx"}, "ww_big": {"work_width": "big"}, "ww_zero": {"work_width": 0},
            "ww_huge": {"work_width": 10 ** 6}}[kind]
    key = next(iter(meta))
    return _rewrite(src, p, meta=meta), f"__meta__ {key}="


KINDS = ["truncated", "nan", "huge", "strings", "missing", "extra", "shape", "widths_abc",
         "widths_neg", "widths_float", "widths_huge", "cond_neg", "cond_str", "kind", "ww_big",
         "ww_zero", "ww_huge"]


@pytest.mark.parametrize("kind", KINDS)
def test_cli_damaged_weights_one_line_naming_file(clear_png, tiny_weights, tmp_path, capsys, kind):
    bad, needle = _damaged(kind, tiny_weights, tmp_path)
    out = tmp_path / "o.png"
    rc, _o, err = _run(["translate", clear_png, "--mor", "100", "-o", out, "--weights", bad], capsys)
    _refused(rc, err, bad.name, needle, "expected")
    assert not out.exists()


@pytest.mark.parametrize("kind", KINDS)
def test_api_damaged_weights(tiny_weights, tmp_path, kind):
    bad, needle = _damaged(kind, tiny_weights, tmp_path)
    with pytest.raises(FogsimInputError) as e:
        T.translate(np.zeros((8, 8, 3), np.uint8), 100.0, weights=bad)
    msg = str(e.value)
    assert bad.name in msg and needle in msg and "\n" not in msg


def test_cli_damaged_work_width_with_explicit_work_width(tmp_path, capsys):
    w = _tiny(tmp_path / "w.npz", {"work_width": "big"})
    src = tmp_path / "c.png"
    write_image(src, np.zeros((8, 8, 3), np.uint8))
    rc, _o, err = _run(["translate", src, "--mor", "100", "-o", tmp_path / "o.png", "--weights", w,
                        "--work-width", "16"], capsys)
    _refused(rc, err, "w.npz", "__meta__ work_width='big'")


def test_shipped_weights_still_load():
    for p in (T.DEFAULT_WEIGHTS, T.BASELINE_WEIGHTS):
        if p.is_file():
            assert T.load_translator(p).kind in T.KINDS


# -- 3. extreme aspect ratios: the working size is bounded ------------------------------------

def test_api_very_tall_image_refused_before_running():
    tall = np.zeros((30000, 2, 3), np.uint8)  # 180 kB; the network would run at 96 x 1440000
    m = T.build_translator("structured", widths=(4, 8), cond_dim=4).eval()
    with pytest.raises(FogsimInputError, match=r"image: 2x30000 px would run the network at "
                                               r"96x1440000 px.*at most 8192 px a side"):
        T.translate(tall, 100.0, model=m)
    with pytest.raises(FogsimInputError, match="work_width"):
        T.translate(np.zeros((8, 8, 3), np.uint8), 100.0, model=m, work_width=T.MAX_WORK_SIDE + 1)


def test_api_tall_image_within_bound_runs():
    m = T.build_translator("structured", widths=(4, 8), cond_dim=4).eval()
    res = T.translate(np.zeros((200, 2, 3), np.uint8), 100.0, model=m, work_width=8)
    assert res.foggy.shape == (200, 2, 3) and res.working_size == (800, 8)


def test_cli_very_tall_image_names_the_file(tmp_path, tiny_weights, capsys):
    src = tmp_path / "tall.png"
    write_image(src, np.zeros((30000, 2, 3), np.uint8))
    out = tmp_path / "o.png"
    rc, _o, err = _run(["translate", src, "--mor", "100", "-o", out, "--weights", tiny_weights],
                       capsys)
    _refused(rc, err, "tall.png: 2x30000 px would run the network at 16x240000 px", "8192 px")
    assert not out.exists()


# -- 4. a folder as output ------------------------------------------------------------------

@pytest.mark.parametrize("option, name", [("-o", "dirout/"), ("--distance", "dd/"),
                                          ("--transmittance", "tt/")])
def test_cli_output_ending_in_separator_refused(clear_png, tiny_weights, tmp_path, capsys,
                                                monkeypatch, option, name):
    monkeypatch.chdir(tmp_path)
    argv = ["translate", clear_png, "--mor", "100", "--weights", tiny_weights, option, name]
    if option != "-o":
        argv += ["-o", "o.png"]
    rc, _o, err = _run(argv, capsys)
    _refused(rc, err, f"{option} {name}: names a folder", "expected a file name")
    assert not (tmp_path / name.rstrip("/")).exists() and not (tmp_path / "o.png").exists()


def test_cli_existing_folder_as_output_refused(clear_png, tiny_weights, tmp_path, capsys):
    d = tmp_path / "exist"
    d.mkdir()
    rc, _o, err = _run(["translate", clear_png, "--mor", "100", "--weights", tiny_weights,
                        "-o", d], capsys)
    _refused(rc, err, "is an existing folder")
    assert d.is_dir() and not any(d.iterdir())
