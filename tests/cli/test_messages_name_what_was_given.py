"""Error messages name what the user gave (the option, the JSON key, the file) and offer a fix
that exists; records say what produced an output (outside-in audit, nineteenth session)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.io.images import write_image


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.fixture()
def frame(tmp_path):
    rng = np.random.default_rng(0)
    write_image(tmp_path / "rgb.png", rng.integers(0, 256, (16, 24, 3), dtype=np.uint8))
    np.save(tmp_path / "depth.npy", np.full((16, 24), 30.0))
    return ["image", str(tmp_path / "rgb.png"), "--depth", str(tmp_path / "depth.npy"), "--intrinsics",
            "30,30,11.5,7.5"]


def test_an_unknown_fog_field_option_lists_the_known_ones(frame, tmp_path, capsys):
    # was: "fbm_banks() got an unexpected keyword argument 'cov'" (a Python function's name)
    rc = main(frame + ["--mor", "50", "--fog-field", "banks:cov=0.5", "-o", str(tmp_path / "o.png")])
    assert rc == 2
    line = _err(capsys)
    assert "--fog-field banks: unknown option 'cov' (expected" in line and "coverage" in line
    assert "fbm_banks" not in line


def test_the_image_record_names_the_camera_model(frame, tmp_path, capsys):
    rc = main(frame + ["--mor", "50", "--camera-model", "phone", "-o", str(tmp_path / "o.png"), "--json"])
    assert rc == 0
    rec = json.loads(capsys.readouterr().out)
    cam = rec["camera_model"]
    assert cam["model"] == "phone" and cam["seed"] == 0 and cam["exposure_s"] > 0 and cam["iso"] > 0
    assert main(frame + ["--mor", "1e308", "-o", str(tmp_path / "o.png")]) == 0
    assert "MOR 1e+308 m" in capsys.readouterr().out  # not 309 digits


def test_cityscapes_root_not_found(tmp_path, capsys):
    assert main(["cityscapes", str(tmp_path / "missing"), "-o", str(tmp_path / "o")]) == 2
    assert _err(capsys).endswith("missing: Cityscapes root not found")


def test_a_sequence_frame_error_names_the_json_key(tmp_path, capsys):
    from tests.estimate.conftest import fog_sequence, street_sequence, write_sequence
    from fogsim.physics.fog import Fog

    seq = write_sequence(fog_sequence(street_sequence(64, 32), Fog.from_mor(100.0)), tmp_path)
    doc = json.loads(seq.read_text())
    write_image(tmp_path / "d0.png", np.full((32, 64), 2560, np.uint16))  # a KITTI-style depth PNG
    doc["frames"][0]["depth"] = "d0.png"
    seq.write_text(json.dumps(doc))
    assert main(["defog", "--sequence", str(seq), "-o", str(tmp_path / "o")]) == 2
    line = _err(capsys)
    assert 'frames[0]' in line and '"depth_scale"' in line and "--depth-scale" not in line, line
