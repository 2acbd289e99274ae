"""``fogsim render``: the paired dataset end to end (tiny), resume, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mitsuba")

from fogsim.cli.main import main  # noqa: E402
from fogsim.datasets.manifest import Manifest  # noqa: E402
from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.io.images import read_image_raw  # noqa: E402
from fogsim.datasets.render import run_render_dataset  # noqa: E402


def test_render_dataset_layout_pairs_and_resume(tmp_path, capsys):
    argv = ["render", "--scenes", "1", "--mor", "300", "150", "--lighting", "day", "night",
            "--spp", "2", "--size", "32x16", "--seed", "5", "-o", str(tmp_path), "--no-progress"]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["rendered"] == s["done"] == 2 and s["failed"] == 0
    recs = Manifest(tmp_path / "manifest.jsonl").load()
    assert set(recs) == {"street_day_000000_000000", "street_night_000000_000000"}
    day = recs["street_day_000000_000000"]
    assert len(day["outputs"]) == 8 + 3 * 2  # per frame 7 + clear stderr; per fog: png, exr, stderr
    assert all((tmp_path / o).is_file() for o in day["outputs"])
    # day and night frames are the same street, with the same labels
    assert day["scene_seed"] == recs["street_night_000000_000000"]["scene_seed"]
    base = "gtFine/train/street_{0}/street_{0}_000000_000000_gtFine_labelIds.png"
    assert np.array_equal(read_image_raw(tmp_path / base.format("day")),
                          read_image_raw(tmp_path / base.format("night")))
    clear = read_image_raw(tmp_path / "leftImg8bit/train/street_day/street_day_000000_000000_leftImg8bit.png")
    foggy = read_image_raw(tmp_path / "leftImg8bit_foggy/train/street_day/"
                           "street_day_000000_000000_leftImg8bit_foggy_mor_150.png")
    assert clear.shape == foggy.shape == (16, 32, 3)
    # resume: nothing to do
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["rendered"] == 0 and s["skipped"] == 2


@pytest.mark.parametrize("extra", [["--size", "1024"], ["--size", "0x10"], ["--spp", "0"],
                                   ["--lighting", "dusk"], ["--mor", "0"], ["--mor", "-5"],
                                   ["--scenes", "0"], ["--max-depth", "0"], ["--max-depth", "-2"],
                                   ["--max-depth", "lots"]])
def test_render_cli_bad_input(tmp_path, capsys, extra):
    argv = ["render", "--scenes", "1", "-o", str(tmp_path), *extra]
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and extra[0] in err


def test_run_render_dataset_bad_input(tmp_path):
    with pytest.raises(FogsimInputError, match="lighting"):
        run_render_dataset(tmp_path, scenes=1, lightings=["dusk"])
    with pytest.raises(FogsimInputError, match="mor"):
        run_render_dataset(tmp_path, scenes=1, mors=[0.0])
    with pytest.raises(FogsimInputError, match="fog"):
        run_render_dataset(tmp_path, scenes=1, fog="smoke")


def test_render_cli_max_depth_defaults_to_unbounded_paths(tmp_path, capsys):
    """Unbiased by default (Russian roulette only); 'unlimited' and -1 say the same, a number limits."""
    argv = ["render", "--scenes", "1", "--mor", "150", "--lighting", "day", "--spp", "1",
            "--size", "8x4", "-o", str(tmp_path / "a"), "--no-progress"]
    assert main(argv) == 0
    capsys.readouterr()
    rec = next(iter(Manifest(tmp_path / "a" / "manifest.jsonl").load().values()))
    assert rec["params"]["max_depth"] == -1
    argv[-2] = str(tmp_path / "b")
    assert main([*argv, "--max-depth", "unlimited"]) == 0
    rec_b = next(iter(Manifest(tmp_path / "b" / "manifest.jsonl").load().values()))
    assert rec_b["params"]["max_depth"] == -1
    argv[-2] = str(tmp_path / "c")
    assert main([*argv, "--max-depth", "8"]) == 0
    rec_c = next(iter(Manifest(tmp_path / "c" / "manifest.jsonl").load().values()))
    assert rec_c["params"]["max_depth"] == 8


def test_fog_banks_are_one_field_scaled_across_densities_and_lightings():
    """Every fog level of a street sees the same banks (only the extinction scale differs), and the
    day and night frames too; another street gets other banks."""
    from fogsim.datasets.render import frame_fog_medium
    from fogsim.physics.fog import Fog

    a = frame_fog_medium("banks", Fog.from_mor(300.0), 7, 0, (0.0, -1.75))
    b = frame_fog_medium("banks", Fog.from_mor(50.0), 7, 0, (0.0, -1.75))
    other = frame_fog_medium("banks", Fog.from_mor(300.0), 7, 1, (0.0, -1.75))
    assert np.array_equal(a.density, b.density)
    assert b.fog.sigma_t_per_m == pytest.approx(6 * a.fog.sigma_t_per_m)
    assert not np.array_equal(a.density, other.density)
