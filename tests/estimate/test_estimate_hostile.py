"""``fogsim estimate``: bad inputs found by a hostile-input sweep get one line naming the option or
file (exit 2); fits that barely constrain the density say so in the printed summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.estimate.batch import read_truth
from fogsim.io.images import write_image
from tests.estimate.test_estimate_cli import run

H, W = 32, 64


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile")
    rng = np.random.default_rng(0)
    clear = (rng.random((H, W, 3)) * 0.8 + 0.1)
    d = rng.uniform(5.0, 200.0, (H, W))
    t = np.exp(-0.02 * d)[..., None]
    foggy = clear * t + 0.8 * (1 - t)
    write_image(root / "clear.png", np.rint(clear * 255).astype(np.uint8))
    write_image(root / "foggy.png", np.rint(foggy * 255).astype(np.uint8))
    np.save(root / "dist.npy", d)
    (root / "cam.json").write_text(json.dumps({"fx": 60, "fy": 60, "cx": 32, "cy": 16}))
    write_image(root / "sky_all.png", np.full((H, W), 255, np.uint8))
    return root


def _one_line(rc, err, needle):
    assert rc == 2, err
    assert needle in err and len(err.strip().splitlines()) == 1, err


def test_a_sky_mask_over_every_pixel(small, capsys):
    rc, _, err = run(["estimate", small / "foggy.png", "--depth", small / "dist.npy", "--depth-kind",
                      "distance", "--clear", small / "clear.png", "--sky-mask", small / "sky_all.png"], capsys)
    _one_line(rc, err, "sky mask covers every pixel")


@pytest.mark.parametrize("extra, needle", [(["--space", "srgb"], "--space"), (["--ci", "jacobian"], "--ci"),
                                           (["--sky-mask", "m.png"], "--sky-mask")])
def test_directional_refuses_options_it_does_not_use(small, capsys, extra, needle):
    base = ["estimate", small / "foggy.png", "--depth", small / "dist.npy", "--depth-kind", "distance",
            "--clear", small / "clear.png", "--camera", small / "cam.json", "--method", "directional"]
    rc, _, err = run(base + extra, capsys)
    _one_line(rc, err, needle)


def test_a_fit_at_the_bound_says_so_in_the_summary(small, capsys):
    rc, out, err = run(["estimate", small / "foggy.png", "--depth", small / "dist.npy", "--depth-kind",
                        "distance", "--clear", small / "foggy.png", "--camera", small / "cam.json",
                        "--method", "directional", "--no-fade"], capsys)
    assert rc == 0, err
    assert "flags: beta_at_bound, weak_signal" in out, out


@pytest.mark.parametrize("obj, needle", [
    ({"intrinsic": {"fx": 60, "u0": 32, "v0": 16}, "extrinsic": None}, None),      # null: no baseline
    ({"intrinsic": {"fx": 60, "u0": 32, "v0": 16}, "extrinsic": [1]}, "extrinsic"),
    ({"intrinsic": [60]}, "intrinsic"),
    ({"camera": {"intrinsic": None}}, "camera.intrinsic"),
    ({"fx": True, "fy": 60, "cx": 32, "cy": 16}, "fx=True"),
    ({"fx": 60, "fy": 60, "cx": 32, "cy": 16, "width": "abc", "height": 32}, "width"),
    ({"fx": 60, "fy": 60, "cx": 32, "cy": 16, "pixel_origin": 1.5}, "pixel_origin"),
    ({"fx": 60, "fy": 60, "cx": [1], "cy": 16}, "cx")])
def test_camera_json_fields(small, tmp_path, capsys, obj, needle):
    from fogsim.io.depth import read_camera_json

    p = tmp_path / "c.json"
    p.write_text(json.dumps(obj))
    if needle is None:
        assert read_camera_json(p).baseline_m is None
        return
    with pytest.raises(FogsimInputError, match=needle) as exc:
        read_camera_json(p)
    assert str(exc.value).startswith(str(p))
    rc, _, err = run(["estimate", small / "foggy.png", "--depth", small / "dist.npy", "--camera", p], capsys)
    _one_line(rc, err, str(p))


def test_a_camera_size_mismatch_says_where_the_size_comes_from(small, tmp_path, capsys):
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"fx": 60, "fy": 60, "cx": 32, "cy": 16, "width": 100, "height": 50}))
    rc, _, err = run(["estimate", small / "foggy.png", "--depth", small / "dist.npy", "--camera", p], capsys)
    _one_line(rc, err, "camera's width and height")


def test_a_truth_file_without_records(tmp_path):
    p = tmp_path / "truth.csv"
    p.write_text("hello, not a table\n")
    with pytest.raises(FogsimInputError, match="no records"):
        read_truth(p)
