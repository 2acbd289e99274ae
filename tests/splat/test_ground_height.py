"""``fogsim splat --ground-height``: a trained scene's ground is seldom at its origin; height fog
and ground fog fields stand on the ground given, so a scene lifted by Z metres with its camera
and ``--ground-height Z`` renders as the unlifted one."""

import dataclasses
import json

import numpy as np
import pytest
from PIL import Image

from fogsim.cli.main import main
from fogsim.splat import write_ply


def _street(tmp_path, lift_m):
    from fogsim.scene import generate_street_scene
    from fogsim.splat.build import splats_from_scene

    built = splats_from_scene(generate_street_scene(2), width=64, height=32, stride=2)
    splats = dataclasses.replace(built.splats, positions_m=built.splats.positions_m + [0.0, 0.0, lift_m])
    ply = tmp_path / f"street_{lift_m:g}.ply"
    write_ply(ply, splats)
    p0 = built.poses[0]
    poses = tmp_path / f"poses_{lift_m:g}.json"
    poses.write_text(json.dumps([{"position_m": [p0.position_m[0], p0.position_m[1], p0.position_m[2] + lift_m],
                                  "yaw_rad": p0.yaw_rad, "pitch_rad": p0.pitch_rad, "roll_rad": p0.roll_rad}]))
    return ply, poses


def _frame(out):
    return np.asarray(Image.open(out / "frames" / "frame_0000.png")).astype(int)


@pytest.mark.parametrize("fog", [["--height-fog", "3", "--fog-top", "6"],
                                 ["--fog-field", "ground:scale_height_m=3,top_m=6"]])
def test_lifted_scene_on_its_ground_renders_as_the_scene_at_zero(tmp_path, fog):
    lift = 7.5
    base = ["--mor", "40", "--background", "0.6", "--size", "64x32", "--no-gif", "--no-progress"]
    ply0, poses0 = _street(tmp_path, 0.0)
    ply1, poses1 = _street(tmp_path, lift)
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert main(["splat", str(ply0), "--poses", str(poses0), *base, *fog, "-o", str(a)]) == 0
    assert main(["splat", str(ply1), "--poses", str(poses1), *base, *fog, "--ground-height", str(lift),
                 "-o", str(b)]) == 0
    assert main(["splat", str(ply1), "--poses", str(poses1), *base, *fog, "-o", str(c)]) == 0
    fa, fb, fc = _frame(a), _frame(b), _frame(c)
    assert fa.std() > 5
    assert np.abs(fa - fb).max() <= 1
    # without it the camera stands 7.5 m up, above the 6 m layer: another (clearer) picture
    assert np.abs(fa - fc).mean() > 5
    rec = json.loads((b / "manifest.jsonl").read_text().splitlines()[0])
    assert str(lift) in json.dumps(rec["medium"])  # the record says where the fog's ground was
    assert rec["ground_height_m"] == lift
    if "--fog-field" in fog:  # the medium as given still rebuilds from its spec
        from fogsim.physics.medium import medium_from_dict

        assert rec["medium_given"]["type"] == "FogFieldSpec"
        assert medium_from_dict(rec["medium_given"]).bounds_min_m[2] == rec["medium"]["bounds_min_m"][2] - lift


def test_ground_height_without_height_fog_warns(tmp_path, capsys):
    ply, poses = _street(tmp_path, 0.0)
    assert main(["splat", str(ply), "--poses", str(poses), "--mor", "50", "--ground-height", "3",
                 "--size", "32x16", "--no-gif", "--no-progress", "-o", str(tmp_path / "o")]) == 0
    assert "--ground-height has no effect without --height-fog or --fog-field" in capsys.readouterr().err
    assert main(["splat", "--procedural", "0", "--ground-height", "3", "--size", "16x8", "--no-gif",
                 "--no-progress", "-o", str(tmp_path / "p")]) == 0
    assert "--ground-height has no effect with --procedural" in capsys.readouterr().err


def test_ground_height_must_be_finite(tmp_path, capsys):
    ply, _ = _street(tmp_path, 0.0)
    with pytest.raises(SystemExit) as exc:
        main(["splat", str(ply), "--mor", "50", "--height-fog", "3", "--ground-height", "nan",
              "-o", str(tmp_path / "o")])
    assert exc.value.code == 2 and "--ground-height" in capsys.readouterr().err
