"""``fogsim render`` speaks the shared fog vocabulary: --beta names files as stated, and a
--fog-field reaches the path tracer as the same field the camera and LiDAR plans see."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mitsuba")

from fogsim.cli.main import main  # noqa: E402
from fogsim.datasets.manifest import Manifest  # noqa: E402
from fogsim.io.images import read_image_raw  # noqa: E402

FOGGY = "leftImg8bit_foggy/train/street_day/street_day_000000_000000_leftImg8bit_foggy_{}.png"


def test_render_takes_beta_and_a_fog_field(tmp_path, capsys):
    argv = ["render", "--scenes", "1", "--beta", "0.02", "--lighting", "day", "--spp", "2",
            "--size", "24x12", "--seed", "1", "--no-progress"]
    assert main(argv + ["-o", str(tmp_path / "b")]) == 0
    assert read_image_raw(tmp_path / "b" / FOGGY.format("beta_0.02")).shape == (12, 24, 3)
    assert main(argv[:3] + ["--mor", "60", "--fog-field", "banks:coverage=0.6,extent_m=300",
                            "--fog-seed", "2", "--lighting", "day", "--spp", "2", "--size", "24x12",
                            "--seed", "1", "--no-progress", "-o", str(tmp_path / "f")]) == 0
    capsys.readouterr()
    rec = Manifest(tmp_path / "f" / "manifest.jsonl").load()["street_day_000000_000000"]
    (stated,) = rec["params"]["media"]
    assert stated["type"] == "FogFieldSpec" and stated["seed"] == 2
    banks = read_image_raw(tmp_path / "f" / FOGGY.format("mor_60_banks_coverage0.6_extent_m300_seed2"))
    clear = read_image_raw(tmp_path / "f" / "leftImg8bit/train/street_day/"
                           "street_day_000000_000000_leftImg8bit.png")
    assert banks.shape == clear.shape and not np.array_equal(banks, clear)
    assert json.dumps(stated)  # the record is plain JSON
