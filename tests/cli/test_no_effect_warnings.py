"""Options given where they change nothing say so (one warning naming them), and the same run
without them writes the same bytes: a CLI audit found about twenty flags silently ignored."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest

from fogsim.cli.main import main


@pytest.fixture
def inputs(tmp_path):
    rng = np.random.default_rng(0)
    cv2.imwrite(str(tmp_path / "c.png"), rng.integers(0, 256, (16, 24, 3)).astype(np.uint8))
    np.save(tmp_path / "d.npy", rng.uniform(5, 80, (16, 24)))
    pts = rng.uniform(-30, 30, (500, 4)).astype(np.float32)
    pts[:, 3] = rng.uniform(0, 1, 500)
    pts.tofile(tmp_path / "s.bin")
    return tmp_path


def _quiet(argv):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the plain run warns about nothing
        assert main(argv) == 0


@pytest.mark.parametrize("extra, named", [
    (["--white-nits", "50"], "--white-nits has no effect without --night or --lights"),
    (["--camera-seed", "4"], "--camera-seed has no effect without --camera-model"),
    (["--seed", "5", "--completion-preset", "physical"], "--completion-preset, --seed have no effect with --depth"),
    (["--pitch", "0.3", "--camera-height", "3"], "--camera-height, --pitch have no effect in homogeneous fog"),
    (["--fog-seed", "3"], "--fog-seed has no effect without --fog-field"),
])
def test_image_options_without_effect_warn_and_change_nothing(inputs, capsys, extra, named):
    base = ["image", str(inputs / "c.png"), "--depth", str(inputs / "d.npy"), "--depth-kind",
            "distance", "--mor", "60"]
    _quiet(base + ["-o", str(inputs / "a.png")])
    capsys.readouterr()
    assert main(base + extra + ["-o", str(inputs / "b.png")]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"fogsim image: warning: {named}" in err, err
    assert (inputs / "a.png").read_bytes() == (inputs / "b.png").read_bytes()


def test_image_pose_options_are_used_and_recorded_in_a_fog_field(inputs, capsys):
    base = ["image", str(inputs / "c.png"), "--depth", str(inputs / "d.npy"), "--depth-kind",
            "distance", "--mor", "60", "--fog-field", "banks:coverage=0.5", "--json",
            "--intrinsics", "20,20,12,8"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # used here: no warning
        assert main(base + ["--camera-height", "3", "--pitch", "0.1", "-o", str(inputs / "f.png")]) == 0
    out = capsys.readouterr().out
    assert '"camera_height_m": 3.0' in out and '"camera_pitch_rad": 0.1' in out


def test_estimate_fit_options_without_geometry_warn(inputs, capsys):
    assert main(["estimate", str(inputs / "c.png"), "--space", "srgb", "--ci", "jacobian",
                 "--seed", "3", "--json", "-"]) == 0
    assert "--space, --ci, --seed have no effect without --depth" in capsys.readouterr().err
    assert main(["estimate", str(inputs / "c.png"), "--depth", str(inputs / "d.npy"),
                 "--depth-kind", "distance", "--ci", "none", "--seed", "4", "--n-boot", "50",
                 "--json", "-"]) == 0
    assert "--seed, --n-boot have no effect with --ci none" in capsys.readouterr().err


def test_lidar_options_without_effect_warn(inputs, capsys):
    base = ["lidar", str(inputs / "s.bin"), "--mor", "30", "--seed", "1"]
    _quiet(base + ["-o", str(inputs / "a.bin")])
    capsys.readouterr()
    assert main(base + ["--sensor-position", "0,0,5", "--fog-seed", "5", "--trust-pickle",
                        "-o", str(inputs / "b.bin")]) == 0
    text = capsys.readouterr().err
    assert "--sensor-position has no effect in homogeneous fog" in text
    assert "--fog-seed has no effect without --fog-field" in text
    assert "--trust-pickle has no effect for a kitti file" in text
    assert (inputs / "a.bin").read_bytes() == (inputs / "b.bin").read_bytes()


def test_demo_quick_and_size_together_are_refused(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path / "d"), "--quick", "--size", "64x32"]) == 2
    assert "--quick sets the size to 320x160" in capsys.readouterr().err


def test_an_option_given_at_its_default_value_counts_as_given(inputs, capsys):
    # "given" is what the command line says, not a value that differs from the default
    assert main(["image", str(inputs / "c.png"), "--depth", str(inputs / "d.npy"), "--depth-kind",
                 "distance", "--mor", "60", "--white-nits", "10", "-o", str(inputs / "e.png")]) == 0
    assert "--white-nits has no effect" in capsys.readouterr().err


def test_the_negative_value_hint_only_when_a_negative_value_follows(capsys):
    for argv, hint in ((["lidar", "x.bin", "--mor", "30", "-o", "y.bin", "--sensor-position", "-1,2,3"], True),
                       (["evaluate", "a", "b", "--json"], False)):
        with pytest.raises(SystemExit):
            main(argv)
        err = capsys.readouterr().err
        assert "expected one argument" in err and (("needs '='" in err) == hint), err
