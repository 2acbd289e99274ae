"""Dataset runs that must not trust stale state, lose outputs or collide names."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from fogsim.cli.main import main as fogsim_main
from fogsim.datasets.cityscapes import run_cityscapes
from fogsim.datasets.folders import run_folders
from fogsim.datasets.manifest import Manifest
from fogsim.io.atomic import _HOST
from fogsim.io.images import write_image

from .test_cityscapes_dataset import FRAMES, digest, make_tree
from .test_folders import make_pairs

VICTIM = "train/aachen/aachen_000001_000019"


def _redone(out):
    """Frames whose last record says the depth was recomputed (not read from the cache)."""
    return {f for f, r in Manifest(out / "manifest.jsonl").load().items()
            if not r.get("timings_s", {}).get("depth_cached")}


@pytest.mark.parametrize("what", ["disparity", "camera", "left"])
def test_changed_input_content_is_redone_and_the_depth_cache_not_reused(tmp_path, what):
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    before = digest(out)
    split, city, fid = VICTIM.split("/")
    if what == "disparity":
        p = root / "disparity" / split / city / f"{fid}_disparity.png"
        d = np.zeros((48, 96), np.uint16)
        d[:] = 40 * 256 + 1  # a nearer scene, same file name
        write_image(p, d)
    elif what == "camera":
        p = root / "camera" / split / city / f"{fid}_camera.json"
        cam = json.loads(p.read_text())
        cam["extrinsic"]["baseline"] = 0.5
        p.write_text(json.dumps(cam))
    else:
        p = root / "leftImg8bit" / split / city / f"{fid}_leftImg8bit.png"
        write_image(p, np.full((48, 96, 3), 90, np.uint8))
    os.utime(p, ns=(0, 0))  # an old modification time must not fool the cache either
    s = run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    assert (s["skipped"], s["done"]) == (2, 1)
    after = digest(out)
    changed = {k for k in before if before[k] != after[k]}
    assert changed and all("aachen_000001_000019" in k for k in changed)
    rec = Manifest(out / "manifest.jsonl").load()[VICTIM]
    if what in ("disparity", "camera"):
        assert not rec["timings_s"].get("depth_cached"), "stale depth cache reused"
    else:  # the nearest fill does not read the left image: its cache stays valid
        assert rec["timings_s"].get("depth_cached")


def test_undecodable_manifest_lines_are_skipped_with_a_warning(tmp_path):
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    with open(out / "manifest.jsonl", "ab") as f:
        f.write(b"\xff\xfe garbage \x00\n[1, 2]\n{\"frame\": null}\n\"text\"\n")
    with pytest.warns(UserWarning, match="skipped 4 unreadable"):
        s = run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    assert (s["skipped"], s["failed"]) == (3, 0)


def test_manifest_outputs_outside_the_root_are_not_trusted(tmp_path):
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    m = Manifest(out / "manifest.jsonl")
    rec = m.load()[VICTIM]
    rec["outputs"] = ["../cs/leftImg8bit/train/aachen/aachen_000001_000019_leftImg8bit.png"]
    m.append(rec)
    s = run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    assert (s["skipped"], s["done"]) == (2, 1)


def test_stale_temporaries_are_removed_on_resume(tmp_path):
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    leftover = out / "leftImg8bit_foggy" / "train" / "aachen" / \
        f".x_leftImg8bit_foggy_beta_0.01.png.fogsim-{_HOST}-{dead}-k1ll9.tmp.png"
    leftover.write_bytes(b"half a png")
    run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    assert not leftover.exists()


def test_colliding_beta_names_are_refused_before_anything_is_written(tmp_path, capsys):
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    rc = fogsim_main(["cityscapes", str(root), "-o", str(out), "--beta", "0.005", "0.0050000001",
                      "--completion", "nearest", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--beta" in err[0] and "0.005" in err[0]
    assert not out.exists()


def test_a_frame_that_fails_late_leaves_none_of_its_outputs(tmp_path, monkeypatch):
    import fogsim.image.pipeline  # noqa: F401

    compose_mod = sys.modules["fogsim.image.pipeline"]  # the one image plan composes here
    real = compose_mod.compose_fog
    calls = {"n": 0}

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:  # the second beta of the first frame
            raise RuntimeError("disk hiccup")
        return real(*a, **k)

    monkeypatch.setattr(compose_mod, "compose_fog", flaky)
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    s = run_cityscapes(root, out, betas=[0.01, 0.02], depth_method="nearest", refinements=["guided"], progress=False)
    assert (s["done"], s["failed"]) == (2, 1)
    failed = s["failures"][0]["frame"].split("/")[-1]
    assert not [p for p in (out / "leftImg8bit_foggy").rglob("*") if failed in p.name]
    assert not [p for p in (out / "leftImg8bit_transmittance").rglob("*") if failed in p.name]
    assert not list(out.rglob("*.tmp*"))


def test_folders_changed_depth_is_redone(tmp_path):
    imgs, deps, cam = make_pairs(tmp_path)
    out = tmp_path / "out"
    run_folders(imgs, deps, out, mors=[100], camera=str(cam), progress=False)
    np.save(deps / "seq0/001.npy", np.full((20, 30), 7.0))
    s = run_folders(imgs, deps, out, mors=[100], camera=str(cam), progress=False)
    assert (s["skipped"], s["done"]) == (2, 1)
    cam.write_text(json.dumps({"fx": 60.0, "fy": 60.0, "cx": 14.5, "cy": 9.5}))
    s = run_folders(imgs, deps, out, mors=[100], camera=str(cam), progress=False)
    assert (s["skipped"], s["done"]) == (0, 3)
    s = run_folders(imgs, deps, out, mors=[100], camera=str(cam), depth_suffix="", progress=False)
    assert s["skipped"] == 3


def test_folders_same_stem_inputs_are_refused(tmp_path, capsys):
    imgs, deps, cam = make_pairs(tmp_path)
    write_image(imgs / "seq0/000.jpg", np.zeros((20, 30, 3), np.uint8))
    out = tmp_path / "out"
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(out), "--mor", "100",
                      "--camera", str(cam), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "000.jpg" in err[0] and "000.png" in err[0]
    assert not out.exists()


def test_folders_colliding_mor_names_are_refused(tmp_path, capsys):
    imgs, deps, cam = make_pairs(tmp_path)
    out = tmp_path / "out"
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(out), "--mor", "150", "150.0000001",
                      "--camera", str(cam), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--mor" in err[0]
    assert not out.exists()


def test_negative_seed_and_counts_are_refused(tmp_path, capsys):
    root = make_tree(tmp_path / "cs")
    for argv in (["cityscapes", str(root), "-o", str(tmp_path / "o"), "--seed", "-1"],
                 ["cityscapes", str(root), "-o", str(tmp_path / "o"), "--workers", "0"],
                 ["render", "--scenes", "1", "-o", str(tmp_path / "o"), "--seed", "-1"],
                 ["demo", "-o", str(tmp_path / "o"), "--seed", "-3"]):
        with pytest.raises(SystemExit) as e:
            fogsim_main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and ">=" in err[0]
    assert not (tmp_path / "o").exists()


def test_unreachable_ray_address_fails_fast_with_one_line(tmp_path, capsys):
    pytest.importorskip("ray")
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    imgs, deps, cam = make_pairs(tmp_path)
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(tmp_path / "o"), "--mor", "100",
                      "--camera", str(cam), "--engine", "ray", "--ray-address", f"127.0.0.1:{port}",
                      "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cannot reach" in err[0] and str(port) in err[0]


def test_frames_listed_in_the_manifest_match_the_tree(tmp_path):
    """After a run every ok record's outputs exist and nothing else was written."""
    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    recs = Manifest(out / "manifest.jsonl").load()
    listed = {o for r in recs.values() for o in r["outputs"]} | {r["depth_cache"] for r in recs.values()}
    written = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} - {"manifest.jsonl"}
    assert listed == written and len(recs) == len(FRAMES)


def test_resume_does_not_reread_unchanged_inputs_but_rehashes_touched_ones(tmp_path, monkeypatch):
    import fogsim.datasets.fingerprint as fp

    root, out = make_tree(tmp_path / "cs"), tmp_path / "out"
    run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    calls = []
    real = fp.file_digest
    monkeypatch.setattr(fp, "file_digest", lambda p: calls.append(str(p)) or real(p))
    s = run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    assert s["skipped"] == 3 and calls == []  # the stat signatures vouch for the content
    cam = root / "camera" / "val" / "bonn" / "bonn_000000_000019_camera.json"
    os.utime(cam)  # touched, same bytes: hashed again, found equal, still skipped
    s = run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    assert s["skipped"] == 3 and calls == [str(cam)]


def test_an_output_root_that_is_a_file_is_one_line_for_every_dataset_command(tmp_path, capsys):
    root = make_tree(tmp_path / "cs")
    imgs, deps, cam = make_pairs(tmp_path)
    blocker = tmp_path / "afile"
    blocker.write_text("keep me")
    for argv in (["cityscapes", str(root), "-o", str(blocker), "--completion", "nearest", "--no-progress"],
                 ["cityscapes", str(root), "-o", str(blocker / "sub"), "--no-progress"],
                 ["folders", str(imgs), str(deps), "-o", str(blocker), "--mor", "100", "--camera", str(cam),
                  "--no-progress"],
                 ["render", "--scenes", "1", "--size", "8x8", "--spp", "1", "-o", str(blocker), "--no-progress"]):
        assert fogsim_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "is a file" in err[-1] and "afile" in err[-1], err
    assert blocker.read_text() == "keep me"


def test_old_flag_spellings_work_for_one_release_with_a_warning_line(tmp_path, capsys):
    root = make_tree(tmp_path / "cs")
    new = ["cityscapes", str(root), "-o", str(tmp_path / "new"), "--beta", "0.01", "--completion", "nearest",
           "--completion-preset", "physical", "--no-progress"]
    old = ["cityscapes", str(root), "-o", str(tmp_path / "old"), "--beta", "0.01", "--depth", "nearest",
           "--preset", "physical", "--no-progress"]
    assert fogsim_main(new) == 0
    assert "deprecated" not in capsys.readouterr().err
    assert fogsim_main(old) == 0
    err = [x for x in capsys.readouterr().err.splitlines() if "deprecated" in x]
    assert len(err) == 2 and all(x.startswith("fogsim cityscapes: warning: --") for x in err)
    assert "use --completion" in err[0] and "use --completion-preset" in err[1]
    assert digest(tmp_path / "new") == digest(tmp_path / "old")
