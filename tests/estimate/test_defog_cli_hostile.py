"""``fogsim defog`` on hostile input: one-line errors naming the option or the file, exit code 2;
valid input still runs (the sweep of /tmp/notes/sweep_report.md, items 3-6, 13, 14)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.io.images import write_image
from tests.estimate.conftest import frame_record, write_sequence_json

H, W = 32, 64
BETA, AIRLIGHT = 0.02, 0.8


def _foggy_srgb8(clear8: np.ndarray, dist_m: np.ndarray) -> np.ndarray:
    """Koschmieder fog of BETA and AIRLIGHT on an 8-bit sRGB image (gamma 2.2 is enough here)."""
    t = np.exp(-BETA * dist_m)[..., None]
    lin = (clear8 / 255.0) ** 2.2 * t + AIRLIGHT * (1 - t)
    return np.clip(np.rint(lin ** (1 / 2.2) * 255), 0, 255).astype(np.uint8)


@pytest.fixture()
def single(tmp_path):
    """foggy.png + dist.npy (3-400 m, fits) + near.npy (5-7 m: too few distance bins)
    + small.png (a clear image of the wrong size)."""
    g = np.random.default_rng(0)
    clear = (g.random((H, W, 3)) * 200 + 30).astype(np.uint8)
    dist = np.tile(np.geomspace(3.0, 400.0, W), (H, 1)).astype(np.float32)
    write_image(tmp_path / "foggy.png", _foggy_srgb8(clear, dist))
    np.save(tmp_path / "dist.npy", dist)
    # 5-7 m: two geometric bins of 1.2 (5-200 m linear made too few bins only because the old
    # fixed 20 px far-side margin left out most of this 64 px wide image)
    near = np.tile(np.linspace(5.0, 7.0, W), (H, 1)).astype(np.float32)
    write_image(tmp_path / "near.png", _foggy_srgb8(clear, near))
    np.save(tmp_path / "near.npy", near)
    write_image(tmp_path / "small.png", clear[: H // 2, : W // 2])
    return tmp_path


def _run(argv, capsys) -> tuple[int, str]:
    try:
        rc = main(["defog", *map(str, argv)])
    except SystemExit as exc:  # argparse refuses an option value: exit 2 with its message
        rc = exc.code
    err = capsys.readouterr().err.strip()
    return rc, err


def _one_line_error(rc: int, err: str, *names: str) -> None:
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err
    assert "internal error" not in err and "Traceback" not in err
    for n in names:
        assert n in err, err


def _image_args(d, depth="dist.npy", image="foggy.png"):
    return [d / image, "--depth", d / depth, "--depth-kind", "distance", "-o", d / "out"]


# -- options ---------------------------------------------------------------------------------------

@pytest.mark.parametrize(("option", "value"), [
    ("--points", "-5"), ("--points", "0"), ("--points", "10"), ("--points", "many"),
    ("--seed", "-1"), ("--seed", "1.5"),
    ("--t-min", "5"), ("--t-min", "1"), ("--t-min", "0"),
    ("--ground-height", "nan"), ("--ground-height", "inf"),
    ("--airlight", "nan"), ("--airlight", "0"), ("--airlight", "1,2"), ("--airlight", "=-1,1,1"),
    ("--denoise-px", "-1"), ("--denoise-px", "9"), ("--denoise-px", "1.5"), ("--sky", "maybe"),
])
def test_bad_option_values_are_refused_naming_the_option(single, capsys, option, value):
    arg = [option + value] if value.startswith("=") else [option, value]
    rc, err = _run([*_image_args(single), *arg], capsys)
    _one_line_error(rc, err, option)
    assert not (single / "out" / "fit.json").exists()


def test_bad_options_are_refused_for_a_sequence_too(single, capsys):
    # the sweep's traces: --points -5 (g.choice) and --seed -1 (default_rng) crashed a sequence
    seq = single / "seq.json"
    seq.write_text(json.dumps({"intrinsics": {"fx": 60, "fy": 60, "cx": 32, "cy": 16}, "frames": [
        {"image": "foggy.png", "depth": "dist.npy", "depth_kind": "distance", "pose": {"position_m": [0, 0, 1.5]}},
        {"image": "foggy.png", "depth": "dist.npy", "depth_kind": "distance", "pose": {"position_m": [2, 0, 1.5]}},
    ]}))
    for arg, name in ((["--points", "-5"], "--points"), (["--seed", "-1"], "--seed")):
        rc, err = _run(["--sequence", seq, "-o", single / "sq", *arg], capsys)
        _one_line_error(rc, err, name)


def test_airlight_far_above_the_image_is_refused(single, capsys):
    rc, err = _run([*_image_args(single), "--airlight", "1e9"], capsys)
    _one_line_error(rc, err, "--airlight 1e9:", "brightest pixel")
    assert "airlight=" not in err


def test_airlight_is_refused_with_a_directional_airlight_model(single, capsys):
    rc, err = _run([*_image_args(single), "--airlight", "0.8", "--airlight-model", "directional"], capsys)
    _one_line_error(rc, err, "--airlight", "--airlight-model")


def test_height_fog_on_one_image_names_the_option(single, capsys):
    rc, err = _run([*_image_args(single), "--medium", "height"], capsys)
    _one_line_error(rc, err, "--medium height", "--sequence")
    assert "medium=" not in err


# -- messages name the files, not the library's parameters -----------------------------------------

def test_too_few_distance_bins_names_the_depth_file(single, capsys):
    depth = single / "near.npy"
    rc, err = _run(_image_args(single, depth="near.npy", image="near.png"), capsys)
    _one_line_error(rc, err, f"--depth {depth}:", "distance bin")
    assert "distance_m" not in err and "min_bin_pixels" not in err


def test_clear_of_another_size_names_the_clear_file(single, capsys):
    rc, err = _run([*_image_args(single), "--clear", single / "small.png"], capsys)
    _one_line_error(rc, err, f"--clear {single / 'small.png'}:", "does not match")


# -- sequence JSON fields --------------------------------------------------------------------------

def _sequence(d, second: dict, name: str = "seq.json"):
    frame = {"image": "foggy.png", "depth": "dist.npy", "depth_kind": "distance",
             "pose": {"position_m": [0, 0, 1.5]}}
    seq = d / name
    seq.write_text(json.dumps({"intrinsics": {"fx": 60, "fy": 60, "cx": 32, "cy": 16},
                               "frames": [frame, {**frame, "pose": {"position_m": [2, 0, 1.5]}, **second}]}))
    return seq


@pytest.mark.parametrize(("field", "value"), [
    ("image", 5), ("image", ""), ("image", ["foggy.png"]), ("depth", 3.0), ("depth", None),
    ("depth_scale", "x"), ("depth_scale", True), ("depth_scale", -1), ("depth_scale", 0),
    ("depth_key", 7),
])
def test_bad_frame_fields_name_the_frame_and_the_key(single, capsys, field, value):
    seq = _sequence(single, {field: value})
    rc, err = _run(["--sequence", seq, "-o", single / "sq"], capsys)
    _one_line_error(rc, err, str(seq), "frames[1]", f'"{field}"')


def test_bad_frame_depth_names_the_frame_and_its_file(single, capsys):
    few = np.full((H, W), np.inf, np.float32)
    few[0, :5] = 50.0  # 5 pixels with a distance: fewer than the 16 the fit needs
    np.save(single / "few.npy", few)
    seq = _sequence(single, {"depth": "few.npy"})
    rc, err = _run(["--sequence", seq, "-o", single / "sq"], capsys)
    _one_line_error(rc, err, f"frame 1 ({single / 'few.npy'}):", "fewer than 16")
    assert "views[" not in err and "distance_m" not in err


def test_no_overlap_names_the_sequence_file(single, capsys):
    seq = _sequence(single, {"pose": {"position_m": [0, 0, 1.5], "yaw_rad": 3.14159}})
    rc, err = _run(["--sequence", seq, "-o", single / "sq"], capsys)
    _one_line_error(rc, err, f"--sequence {seq}:", "overlap")
    assert not err.split("error: ", 1)[1].startswith("views")


# -- the library's own checks (what the CLI relies on) ---------------------------------------------

def test_fit_medium_refuses_bad_seed_points_and_airlight(single):
    from fogsim.estimate.disentangle import View, fit_medium
    from fogsim.io.images import read_image_raw
    from fogsim.scene.model import CameraPose
    from fogsim.scene.raycast import default_intrinsics

    img = read_image_raw(single / "foggy.png")
    v = View(img[..., :3], np.load(single / "dist.npy").astype(np.float64), default_intrinsics(W, H), CameraPose())
    v2 = dataclasses.replace(v, pose=CameraPose(position_m=(1.0, 0.0, 0.0)))
    with pytest.raises(FogsimInputError, match=r"^rng=-1"):
        fit_medium([v, v2], rng=-1)
    with pytest.raises(FogsimInputError, match=r"^n_points=0"):
        fit_medium([v, v2], n_points=0)
    with pytest.raises(FogsimInputError, match=r"^airlight=.*brightest pixel"):
        fit_medium([v], airlight=1e9)


# -- valid input still runs ------------------------------------------------------------------------

def test_valid_single_image_still_runs(single, capsys):
    rc, err = _run([*_image_args(single), "--airlight", "0.8", "--t-min", "0.1"], capsys)
    assert rc == 0, err
    rec = json.loads((single / "out" / "fit.json").read_text())
    assert rec["method"] == "single_view"
    assert rec["airlight_rgb"] == pytest.approx([AIRLIGHT] * 3, rel=1e-3)  # the known one
    assert rec["mor_m"] == pytest.approx(np.log(20) / BETA, rel=0.25)
    assert (single / "out" / "foggy_clear.png").is_file()


def test_sequence_options_on_one_image_warn_but_run(single, capsys):
    rc, err = _run([*_image_args(single), "--seed", "3", "--points", "100"], capsys)
    assert rc == 0, err
    assert "warning" in err and "--points" in err and "--seed" in err
    plain_rc, _ = _run([*_image_args(single)[:-1], single / "out2"], capsys)
    assert plain_rc == 0
    a = json.loads((single / "out" / "fit.json").read_text())
    b = json.loads((single / "out2" / "fit.json").read_text())
    assert a["mor_m"] == b["mor_m"]  # they change nothing for one image


def test_valid_sequence_still_runs(tmp_path, capsys):
    seq, fog = _street_sequence(tmp_path)  # 16-bit frames, .npy distances, depth_scale 1
    rc, err = _run(["--sequence", seq, "-o", tmp_path / "out", "--points", "2000", "--seed", "1"], capsys)
    assert rc == 0, err
    rec = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert rec["method"] == "multi_view" and len(rec["frames"]) == 2
    assert rec["mor_m"] == pytest.approx(fog.mor_m, rel=0.1)


@pytest.mark.parametrize(("extra", "needle"), [(["--intrinsics", "60,60,32,16"], "--camera/--intrinsics"),
                                               (None, "intrinsics fx=True")])
def test_sequence_intrinsics_come_from_the_sequence_and_are_numbers(single, capsys, extra, needle):
    seq = _sequence(single, {} if extra else {"intrinsics": {"fx": True, "fy": 60, "cx": 32, "cy": 16}})
    rc, err = _run(["--sequence", seq, "-o", single / "sq"] + (extra or []), capsys)
    _one_line_error(rc, err, needle)


def test_sequence_options_on_one_image_warn_and_run(single, capsys):
    # --denoise-px and --sky belong to the fit across frames; one image says so and still runs
    rc, err = _run([*_image_args(single), "--denoise-px", "1", "--sky", "off"], capsys)
    assert rc == 0, err
    assert "warning: --denoise-px, --sky are not used for one IMAGE" in err
    assert (single / "out" / "fit.json").is_file()


# -- fifteenth-session audit: holes, typos, inputs overwritten, rigs ------------------------------

def _street_sequence(d, hole_value=None, hole_fraction=0.0, sub=("", "")):
    """Two 16-bit frames of street 3 in MOR 100 m fog with their distances (sky: inf, as fogsim
    writes it); ``hole_fraction`` of the surface pixels set to ``hole_value`` (NaN / 0: depth holes)."""
    from fogsim.physics.color import linear_to_srgb
    from fogsim.physics.fog import Fog
    from fogsim.scene import generate_street_scene, render_camera

    scene = generate_street_scene(3)
    base = scene.camera
    fog = Fog.from_mor(100.0)
    renders = [render_camera(scene, width=96, height=48, exposure=1.0, pose=dataclasses.replace(
        base, position_m=(base.position_m[0] + 6.0 * i, *base.position_m[1:]))) for i in range(2)]
    s = 0.18 / float(np.exp(np.mean(np.log(renders[0].rgb_linear.mean(-1) + 1e-4))))
    g = np.random.default_rng(7)
    frames = []
    for i, r in enumerate(renders):
        t = np.exp(-fog.sigma_t_per_m * r.distance_m)[..., None]
        img = r.rgb_linear * s * t + AIRLIGHT * (1 - t)
        (d / sub[i]).mkdir(exist_ok=True)
        name = f"{sub[i]}/f.png" if sub[i] else f"f{i}.png"
        write_image(d / name, np.rint(linear_to_srgb(np.clip(img, 0, 1)) * 65535).astype(np.uint16))
        dist = np.array(r.distance_m, np.float64)
        holes = np.isfinite(dist) & (g.random(dist.shape) < hole_fraction)
        dist[holes] = hole_value if hole_value is not None else dist[holes]
        np.save(d / f"d{i}.npy", dist)
        frames.append(frame_record(name, f"d{i}.npy", r.pose, depth_scale=1))
    return write_sequence_json(d, renders[0].intrinsics, frames), fog


@pytest.mark.parametrize("hole", [np.nan, 0.0])
def test_depth_holes_are_not_sky(tmp_path, capsys, hole):
    # 20 % of the surface pixels without a measurement: were read as sky, whose pixels the
    # constant airlight takes as its samples (MOR 57 m instead of 100 m at 10 % holes)
    seq, fog = _street_sequence(tmp_path, hole, 0.2)
    rc, err = _run(["--sequence", seq, "-o", tmp_path / "out", "--points", "2000"], capsys)
    assert rc == 0, err
    rec = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert rec["mor_m"] == pytest.approx(fog.mor_m, rel=0.05)
    assert rec["airlight_rgb"] == pytest.approx([AIRLIGHT] * 3, abs=0.02)


@pytest.mark.parametrize(("where", "key"), [("top", "fx_px"), ("frame", "depthkind"),
                                            ("pose", "yaw_deg"), ("intrinsics", "focal")])
def test_unknown_sequence_keys_are_refused(single, capsys, where, key):
    seq = _sequence(single, {})
    spec = json.loads(seq.read_text())
    target = {"top": spec, "frame": spec["frames"][1], "pose": spec["frames"][1]["pose"],
              "intrinsics": spec["intrinsics"]}[where]
    target[key] = 1
    seq.write_text(json.dumps(spec))
    rc, err = _run(["--sequence", seq, "-o", single / "sq"], capsys)
    _one_line_error(rc, err, str(seq), "unknown keys", key)


@pytest.mark.parametrize(("pose", "needle"), [({"position_m": [2, 0, 1.5], "yaw_rad": True}, "yaw_rad=True"),
                                              ({"position_m": [2, True, 1.5]}, "position_m"),
                                              ({"position_m": [2, 0]}, "position_m")])
def test_pose_values_must_be_numbers(single, capsys, pose, needle):
    seq = _sequence(single, {"pose": pose})
    rc, err = _run(["--sequence", seq, "-o", single / "sq"], capsys)
    _one_line_error(rc, err, "frames[1]", needle)


def test_intrinsics_size_must_match_the_frames(single, capsys):
    seq = _sequence(single, {"intrinsics": {"fx": 60, "fy": 60, "cx": 32, "cy": 16, "width": 640}})
    rc, err = _run(["--sequence", seq, "-o", single / "sq"], capsys)
    _one_line_error(rc, err, "frames[1]", "width=640")


def test_depth_key_needs_an_npz(single, capsys):
    seq = _sequence(single, {"depth_key": "depth"})
    rc, err = _run(["--sequence", seq, "-o", single / "sq"], capsys)
    _one_line_error(rc, err, "dist.npy", "key='depth'", ".npz")  # fogsim.io.depth.read_depth's check
    rc, err = _run([*_image_args(single), "--depth-key", "depth"], capsys)
    _one_line_error(rc, err, "dist.npy", "key='depth'", ".npz")


def test_outputs_never_replace_the_frames_of_the_sequence(single, capsys):
    # frame 1's image is named like frame 0's output in the sequence's own folder
    (single / "foggy_clear.png").write_bytes((single / "foggy.png").read_bytes())
    seq = _sequence(single, {"image": "foggy_clear.png"})
    before = (single / "foggy_clear.png").read_bytes()
    rc, err = _run(["--sequence", seq, "-o", single], capsys)
    _one_line_error(rc, err, "foggy_clear.png", "input")
    assert (single / "foggy_clear.png").read_bytes() == before


def test_frames_with_the_same_stem_get_indexed_outputs(tmp_path, capsys):
    # a rig: cam0/f.png and cam1/f.png
    seq, _ = _street_sequence(tmp_path, sub=("cam0", "cam1"))
    rc, err = _run(["--sequence", seq, "-o", tmp_path / "out", "--points", "2000"], capsys)
    assert rc == 0, err
    rec = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert [f["clear"] for f in rec["frames"]] == ["000_f_clear.png", "001_f_clear.png"]
    assert all((tmp_path / "out" / f["clear"]).is_file() for f in rec["frames"])


def test_library_refuses_bad_arguments_with_one_line(single):
    from fogsim.estimate.disentangle import View, defog, fit_medium, refog, view_transmittance
    from fogsim.physics.fog import Fog
    from fogsim.scene import default_intrinsics
    from fogsim.scene.model import CameraPose

    k = default_intrinsics(W, H)
    img, d = np.full((H, W, 3), 0.5), np.full((H, W), 20.0)
    v = View(img, d, k, CameraPose())
    fog = Fog.from_mor(100.0)
    for call, needle in [(lambda: refog(np.zeros((H, W, 3)), np.ones((10, 10)), [1, 1, 1]), "transmittance"),
                         (lambda: defog(v, fog, airlight=[1, 1]), "airlight"),
                         (lambda: defog(v, fog, airlight=[np.nan] * 3), "airlight"),
                         (lambda: defog(v, fog, airlight=-1), "airlight"),
                         (lambda: defog(v, "abc", airlight=1), "fit"),
                         (lambda: defog(v, fog, airlight=1, t_min="0.1"), "t_min"),
                         (lambda: view_transmittance(v, None), "medium"),
                         (lambda: fit_medium(None), "views"),
                         (lambda: fit_medium([View(img, "abc", k, CameraPose())]), "distance_m"),
                         (lambda: fit_medium([View(img, d.astype(complex), k, CameraPose())]), "distance_m"),
                         (lambda: fit_medium([v, v], airlight=1e-200), "airlight")]:
        with pytest.raises(FogsimInputError, match=needle) as info:
            call()
        assert "\n" not in str(info.value)
