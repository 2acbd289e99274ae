"""``fogsim translate``: end to end with a tiny model and the shipped weights; one-line errors."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.io.images import read_rgb, write_image


def _rc(argv) -> int:
    """Exit code of ``fogsim ARGV`` (argparse's errors raise SystemExit)."""
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code)


@pytest.fixture()
def clear_png(tmp_path):
    from fogsim.scene import generate_street_scene, render_camera

    p = tmp_path / "street.png"
    write_image(p, render_camera(generate_street_scene(9100), width=64, height=32).rgb_srgb)
    return p


def tiny_translator(path, work_width: int):
    """A small untrained translator's weights file (torch needed)."""
    torch = pytest.importorskip("torch")
    from fogsim.learn.translator import build_translator, save_translator

    torch.manual_seed(0)
    return save_translator(build_translator("structured", widths=(4, 8), cond_dim=4), path,
                           {"work_width": work_width})


@pytest.fixture()
def tiny_weights(tmp_path):
    return tiny_translator(tmp_path / "tiny.npz", work_width=32)


def test_translate_tiny_model_writes_all_outputs(clear_png, tiny_weights, tmp_path, capsys):
    out, dist, t = tmp_path / "foggy.png", tmp_path / "d.npy", tmp_path / "t.png"
    rc = main(["translate", str(clear_png), "--mor", "80", "-o", str(out), "--weights", str(tiny_weights),
               "--distance", str(dist), "--transmittance", str(t)])
    assert rc == 0 and "wrote" in capsys.readouterr().out
    foggy, clear = read_rgb(out), read_rgb(clear_png)
    d, tt = np.load(dist), read_rgb(t)[..., 0] / 255.0
    assert foggy.shape == clear.shape and d.shape == clear.shape[:2] and d.dtype == np.float32
    beta = -np.log(0.05) / 80.0
    np.testing.assert_allclose(tt, np.exp(-beta * d), atol=0.6 / 255)
    assert np.abs(foggy.astype(int) - clear).mean() > 1  # fog changed the image


@pytest.mark.skipif(not __import__("fogsim.learn.translator", fromlist=["x"]).DEFAULT_WEIGHTS.is_file(),
                    reason="no shipped translator weights (rebuild: docs/learned_fog.md)")
def test_translate_shipped_weights_denser_is_foggier(clear_png, tmp_path):
    pytest.importorskip("torch")
    clear = read_rgb(clear_png).astype(float)
    diffs = []
    for mor in (500, 50):
        out = tmp_path / f"f{mor}.png"
        assert main(["translate", str(clear_png), "--mor", str(mor), "-o", str(out)]) == 0
        diffs.append(np.abs(read_rgb(out) - clear).mean())
    assert diffs[1] > diffs[0] > 0


def test_translate_default_output_name(clear_png, tiny_weights):
    assert main(["translate", str(clear_png), "--mor", "150", "--weights", str(tiny_weights)]) == 0
    assert (clear_png.parent / "street_translated_mor150.png").is_file()


@pytest.mark.parametrize("argv, needle", [
    (["--mor", "-3"], "--mor must be > 0"),
    (["--mor", "100", "--distance", "d.png"], "--distance"),
    (["--mor", "100", "-o", "x.unknownsuffix"], "no image encoder"),
])
def test_translate_bad_arguments_one_line(clear_png, tiny_weights, tmp_path, capsys, argv, needle, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = _rc(["translate", str(clear_png), "--weights", str(tiny_weights), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1


def test_translate_missing_image_and_weights(tmp_path, clear_png, capsys):
    pytest.importorskip("torch")
    rc = main(["translate", str(tmp_path / "nope.png"), "--mor", "100", "-o", str(tmp_path / "o.png")])
    assert rc == 2 and "nope.png" in capsys.readouterr().err
    rc = main(["translate", str(clear_png), "--mor", "100", "-o", str(tmp_path / "o.png"),
               "--weights", str(tmp_path / "none.npz")])
    err = capsys.readouterr().err
    assert rc == 2 and "none.npz" in err and err.count("\n") == 1
    assert not (tmp_path / "o.png").exists()


def test_translate_without_torch_is_dependency_error(clear_png, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)  # `import torch` raises ImportError
    rc = main(["translate", str(clear_png), "--mor", "100", "-o", str(tmp_path / "o.png")])
    err = capsys.readouterr().err
    assert rc == 2 and "PyTorch" in err and "fogsim[learn]" in err and err.count("\n") == 1
    assert not (tmp_path / "o.png").exists()


def test_translate_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["translate", "--help"])
    assert e.value.code == 0 and "--mor" in capsys.readouterr().out
