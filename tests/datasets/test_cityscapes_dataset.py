"""Dataset generation on a synthetic Cityscapes-layout tree made in the test."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from fogsim.cli.main import main as fogsim_main
from fogsim.datasets.cityscapes import beta_str, discover_frames, run_cityscapes
from fogsim.datasets.manifest import Manifest, params_hash
from fogsim.datasets.seeding import frame_rng, stable_hash
from fogsim.io.images import write_image

H, W = 48, 96
FRAMES = [("train", "aachen", "aachen_000000_000019"), ("train", "aachen", "aachen_000001_000019"),
          ("val", "bonn", "bonn_000000_000019")]


def make_tree(root: Path, rng_seed: int = 0) -> Path:
    rng = np.random.default_rng(rng_seed)
    for split, city, fid in FRAMES:
        img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        img[:10] = 250  # bright sky
        write_image(root / "leftImg8bit" / split / city / f"{fid}_leftImg8bit.png", img)
        write_image(root / "rightImg8bit" / split / city / f"{fid}_rightImg8bit.png", img)
        disp = np.zeros((H, W), np.uint16)
        disp[:10] = 1  # valid infinity (sky)
        disp[10:] = (np.linspace(2, 60, H - 10)[:, None] * 256 + 1).astype(np.uint16)
        disp[20:25, 30:40] = 0  # a hole
        write_image(root / "disparity" / split / city / f"{fid}_disparity.png", disp)
        cam = {"extrinsic": {"baseline": 0.22}, "intrinsic": {"fx": 100.0, "fy": 100.0, "u0": W / 2, "v0": H / 2}}
        p = root / "camera" / split / city / f"{fid}_camera.json"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(cam))
        inst = np.full((H, W), 7, np.uint16)
        inst[:10] = 23
        inst[30:40, 10:30] = 26001
        write_image(root / "gtFine" / split / city / f"{fid}_gtFine_instanceIds.png", inst)
    return root


def digest(out: Path) -> dict[str, str]:
    return {str(p.relative_to(out)): hashlib.md5(p.read_bytes()).hexdigest()
            for p in sorted(out.rglob("*.png"))}


def test_beta_names_like_matlab():
    assert [beta_str(b) for b in (0.005, 0.01, 0.02, 0.03, 0.06)] == ["0.005", "0.01", "0.02", "0.03", "0.06"]


def test_seeds_depend_on_frame_only():
    assert stable_hash("train/aachen/x") == stable_hash("train/aachen/x")
    assert stable_hash("a") != stable_hash("b")
    a = frame_rng(3, "f1").random(4)
    assert np.array_equal(a, frame_rng(3, "f1").random(4))
    assert not np.array_equal(a, frame_rng(3, "f2").random(4))
    assert not np.array_equal(a, frame_rng(4, "f1").random(4))


def test_discover_and_list_file(tmp_path):
    root = make_tree(tmp_path / "cs")
    assert len(discover_frames(root)) == 3
    assert len(discover_frames(root, ("val",))) == 1
    lst = tmp_path / "list.txt"
    lst.write_text("leftImg8bit/train/aachen/aachen_000001_000019_leftImg8bit.png\n")
    (f,) = discover_frames(root, list_file=lst)
    assert f.frame_id == "aachen_000001_000019"


def test_layout_names_and_manifest(tmp_path):
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    s = run_cityscapes(root, out, betas=[0.01, 0.02], refinements=["guided"], depth_method="nearest",
                       progress=False)
    assert (s["done"], s["failed"], s["skipped"]) == (3, 0, 0)
    for split, city, fid in FRAMES:
        for b in ("0.01", "0.02"):
            assert (out / "leftImg8bit_foggy" / split / city / f"{fid}_leftImg8bit_foggy_beta_{b}.png").is_file()
            assert (out / "leftImg8bit_transmittance" / split / city
                    / f"{fid}_leftImg8bit_transmittance_beta_{b}.png").is_file()
        assert (out / "depth_nearest" / split / city / f"{fid}_depth_nearest.npz").is_file()
    recs = Manifest(out / "manifest.jsonl").load()
    assert set(recs) == {f"{s}/{c}/{f}" for s, c, f in FRAMES}
    r = next(iter(recs.values()))
    assert r["status"] == "ok" and r["fogsim_version"] and "total" in r["timings_s"]
    assert r["params_hash"] == params_hash(r["params"])
    assert not list(out.rglob("*.tmp*")), "temporary files left behind"


def test_resume_skips_complete_and_redoes_the_rest(tmp_path):
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    before = digest(out)
    # an interrupted run: one output lost, and a half-written last manifest line
    victim = out / "leftImg8bit_foggy/val/bonn/bonn_000000_000019_leftImg8bit_foggy_beta_0.01.png"
    victim.unlink()
    with open(out / "manifest.jsonl", "a") as f:
        f.write('{"frame": "train/aachen/aach')
    s = run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    assert (s["skipped"], s["done"]) == (2, 1)
    assert digest(out) == before  # regenerated identically
    s = run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    assert (s["skipped"], s["done"]) == (3, 0)
    # changed parameters: everything is regenerated
    s = run_cityscapes(root, out, betas=[0.01, 0.005], depth_method="nearest", refinements=["guided"], progress=False)
    assert (s["skipped"], s["done"]) == (0, 3)


def test_bad_frame_is_reported_and_run_goes_on(tmp_path, capsys):
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    bad = root / "disparity/train/aachen/aachen_000001_000019_disparity.png"
    bad.write_bytes(b"not a png at all")
    rc = fogsim_main(["cityscapes", str(root), "--out", str(out), "--beta", "0.01", "--completion", "nearest",
                      "--no-progress"])
    assert rc == 1
    err = capsys.readouterr().err
    assert "aachen_000001_000019" in err and "cannot decode" in err
    recs = Manifest(out / "manifest.jsonl").load()
    assert recs["train/aachen/aachen_000001_000019"]["status"] == "failed"
    assert sum(r["status"] == "ok" for r in recs.values()) == 2
    assert not list((out / "leftImg8bit_foggy").rglob("aachen_000001_000019*"))


def test_worker_count_does_not_change_outputs(tmp_path):
    root = make_tree(tmp_path / "cs")
    run_cityscapes(root, tmp_path / "o1", betas=[0.02], depth_method="nearest", workers=1, progress=False)
    run_cityscapes(root, tmp_path / "o2", betas=[0.02], depth_method="nearest", workers=2, progress=False)
    d1, d2 = digest(tmp_path / "o1"), digest(tmp_path / "o2")
    assert d1 == d2 and len(d1) == 6


def test_ray_engine_matches_local(tmp_path):
    pytest.importorskip("ray")
    root = make_tree(tmp_path / "cs")
    run_cityscapes(root, tmp_path / "local", betas=[0.01], depth_method="nearest", progress=False)
    s = run_cityscapes(root, tmp_path / "ray", betas=[0.01], depth_method="nearest", workers=2,
                       engine="ray", progress=False)
    assert s["done"] == 3
    assert digest(tmp_path / "local") == digest(tmp_path / "ray")


def test_bad_arguments(tmp_path):
    from fogsim.errors import FogsimInputError

    with pytest.raises(FogsimInputError, match="leftImg8bit"):
        run_cityscapes(tmp_path, tmp_path / "o", progress=False)
    root = make_tree(tmp_path / "cs")
    with pytest.raises(FogsimInputError, match="beta"):
        run_cityscapes(root, tmp_path / "o", betas=[-1], depth_method="nearest", refinements=["guided"], progress=False)
    with pytest.raises(FogsimInputError, match="split"):
        run_cityscapes(root, tmp_path / "o", splits=("nope",), progress=False)


def test_completion_preset_is_a_parameter(tmp_path):
    import warnings

    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tiny frames: no visible segment, nearest fallback warns
        s = run_cityscapes(root, out, betas=[0.01], splits=("val",), completion_preset="physical",
                           progress=False)
        assert s["done"] == 1
        rec = next(iter(Manifest(out / "manifest.jsonl").load().values()))
        assert rec["params"]["completion_preset"] == "physical"
        # the reference preset is another parameter set: regenerated, not skipped
        s = run_cityscapes(root, out, betas=[0.01], splits=("val",), progress=False)
        assert (s["skipped"], s["done"]) == (0, 1)


def test_frame_outputs_are_what_the_run_writes(tmp_path):
    from fogsim.datasets.cityscapes import frame_outputs

    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    run_cityscapes(root, out, betas=[0.005, 0.02], refinements=["guided", "dbf"], splits=("val",),
                   depth_method="nearest", progress=False)
    (f,) = discover_frames(root, ("val",))
    rec = next(iter(Manifest(out / "manifest.jsonl").load().values()))
    assert rec["outputs"] == frame_outputs(f, [0.005, 0.02], ["guided", "dbf"])
    assert "leftImg8bit_foggyDBF/val/bonn/bonn_000000_000019_leftImg8bit_foggy_beta_0.005.png" in rec["outputs"]


def test_camera_mount_reads_cityscapes_extrinsics(tmp_path):
    from fogsim.datasets.cityscapes import camera_mount
    from fogsim.errors import FogsimInputError

    p = tmp_path / "c.json"
    p.write_text(json.dumps({"extrinsic": {"pitch": 0.05, "z": 1.18}, "intrinsic": {}}))
    assert camera_mount(p) == {"camera_height_m": 1.18, "camera_pitch_rad": -0.05}  # down is negative
    p.write_text(json.dumps({"camera": {"extrinsic": {"pitch": 0.038, "z": 1.22}}}))  # Synscapes
    assert camera_mount(p) == {"camera_height_m": 1.22, "camera_pitch_rad": -0.038}
    p.write_text(json.dumps({"extrinsic": {"z": -3}}))
    with pytest.raises(FogsimInputError, match="c.json"):
        camera_mount(p)


def test_cityscapes_cli_fog_field_traces_each_pixel_and_names_by_medium(tmp_path, capsys):
    """--fog-field on the Foggy Cityscapes runner: the field goes through the released pipeline
    (guided refinement, reference airlight), files are named by the medium, the field differs from
    the homogeneous fog of its reference density, and a resumed run skips the frame."""
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    argv = ["cityscapes", str(root), "-o", str(out), "--mor", "60", "--fog-field",
            "banks:coverage=0.5,bank_size_m=20", "--fog-seed", "2", "--split", "val",
            "--completion", "nearest", "--refine", "guided", "--no-progress"]
    assert fogsim_main(argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["done"] == 1 and s["failed"] == 0
    rec = next(iter(Manifest(out / "manifest.jsonl").load().values()))
    assert rec["params"]["media"][0]["seed"] == 2
    name = "leftImg8bit_foggy/val/bonn/bonn_000000_000019_leftImg8bit_foggy_mor_60_banks_bank_size_m20_coverage0.5_seed2.png"
    assert name in rec["outputs"] and (out / name).is_file()
    from fogsim.io.images import read_image_raw

    field_img = read_image_raw(out / name).astype(int)
    run_cityscapes(root, tmp_path / "homog", betas=[np.log(20) / 60], splits=("val",),
                   depth_method="nearest", refinements=["guided"], progress=False)
    homog = read_image_raw(next((tmp_path / "homog" / "leftImg8bit_foggy").rglob("*.png"))).astype(int)
    assert field_img.shape == homog.shape and np.abs(field_img - homog).mean() > 1.0
    assert fogsim_main(argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["skipped"] == 1
