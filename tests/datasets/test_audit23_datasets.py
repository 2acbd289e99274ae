"""Audit 23, dataset runs: each test failed before its fix.

1. ``fogsim folders`` reads an ``.npz`` member named ``distance`` as ray distance (as ``fogsim
   image`` does) unless ``--depth-kind`` says otherwise, and records the kind it used.
2. ``--split train train`` processes each frame once.
3. A Cityscapes root (or ``--list``) without a frame of the splits is refused in one line.
4. ``fogsim render --workers N`` shares the cores among the frames that run, not among N.
5. A run with nothing to do starts no engine (no private Ray).
6. Depth suffixes are matched whatever their case (``F.PNG`` + ``F.NPY``).
7. A symlinked folder aliasing another is processed under its own name; a real loop is cut.
8. A failed frame's record holds ``fogsim_version``, ``outputs`` and ``inputs``.
Minor: the API's ``depth_method`` error, ``transmittance`` a bool, a ``--list`` line outside
``leftImg8bit/``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from fogsim import __version__
from fogsim.cli.main import main as fogsim_main
from fogsim.datasets.cityscapes import discover_frames, make_tasks, run_cityscapes
from fogsim.datasets.folders import pair_folders, run_folders
from fogsim.datasets.manifest import Manifest, params_hash
from fogsim.errors import FogsimInputError
from fogsim.io.images import read_image_raw, write_image

from .test_cityscapes_dataset import make_tree

H, W = 16, 32
MOR_M = 100.0
BETA = math.log(20) / MOR_M  # Koschmieder, 5 % contrast


def _npz_frame(tmp_path: Path, member: str = "distance", value_m: float = 80.0):
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    write_image(imgs / "f.png", np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8))
    deps.mkdir(parents=True)
    np.savez(deps / "f.npz", **{member: np.full((H, W), value_m)})
    cam = tmp_path / "cam.json"  # a wide camera: the corner ray is ~1.4x the z-depth
    cam.write_text(json.dumps({"fx": 16.0, "fy": 16.0, "cx": 15.5, "cy": 7.5}))
    return imgs, deps, cam


def _t(path: Path) -> np.ndarray:
    return read_image_raw(path).astype(float) / 255


# -- 1. an .npz member named `distance` ---------------------------------------------------------

def test_folders_reads_an_npz_distance_member_as_ray_distance(tmp_path):
    imgs, deps, cam = _npz_frame(tmp_path)
    out = tmp_path / "out"
    s = run_folders(imgs, deps, out, mors=[MOR_M], camera=str(cam), transmittance=True, progress=False)
    assert (s["done"], s["failed"]) == (1, 0)
    t = _t(out / "transmittance_mor_100/f.png")
    want = math.exp(-BETA * 80.0)  # 0.0910: ray distance 80 m at every pixel
    assert abs(t[0, 0] - want) <= 1 / 255 and abs(t[H // 2, W // 2] - want) <= 1 / 255
    (rec,) = Manifest(out / "manifest.jsonl").load().values()
    assert rec["depth_kind"] == "distance" and rec["params"]["depth_kind_from_file"] is True
    assert rec["params_hash"] == params_hash(rec["params"])
    # a re-run skips it (the per-frame key is stable)
    s = run_folders(imgs, deps, out, mors=[MOR_M], camera=str(cam), transmittance=True, progress=False)
    assert (s["skipped"], s["done"]) == (1, 0)
    # stated explicitly, the kind wins over the member's name: z-depth 80 m, longer rays off-axis
    out_z = tmp_path / "out_z"
    run_folders(imgs, deps, out_z, mors=[MOR_M], camera=str(cam), depth_kind="z", transmittance=True,
                progress=False)
    tz = _t(out_z / "transmittance_mor_100/f.png")
    assert tz[0, 0] < want - 0.02
    rec_z, = Manifest(out_z / "manifest.jsonl").load().values()
    assert rec_z["depth_kind"] == "z" and "depth_kind_from_file" not in rec_z["params"]


def test_folders_cli_agrees_with_image_cli_on_an_npz_distance_member(tmp_path, capsys):
    imgs, deps, cam = _npz_frame(tmp_path)
    assert fogsim_main(["image", str(imgs / "f.png"), "--depth", str(deps / "f.npz"), "--camera", str(cam),
                        "--mor", "100", "-o", str(tmp_path / "i.png"),
                        "--transmittance", str(tmp_path / "i_t.png")]) == 0
    assert fogsim_main(["folders", str(imgs), str(deps), "-o", str(tmp_path / "o"), "--camera", str(cam),
                        "--mor", "100", "--transmittance", "--no-progress"]) == 0
    a, b = _t(tmp_path / "i_t.png"), _t(tmp_path / "o/transmittance_mor_100/f.png")
    assert np.array_equal(a, b)
    # --depth-kind z given on the command line is obeyed by both
    assert fogsim_main(["folders", str(imgs), str(deps), "-o", str(tmp_path / "oz"), "--camera", str(cam),
                        "--mor", "100", "--transmittance", "--depth-kind", "z", "--no-progress"]) == 0
    assert _t(tmp_path / "oz/transmittance_mor_100/f.png")[0, 0] < a[0, 0] - 0.02


def test_npz_distance_needs_no_camera_but_z_depth_files_still_do(tmp_path):
    imgs, deps, _ = _npz_frame(tmp_path)
    s = run_folders(imgs, deps, tmp_path / "out", mors=[MOR_M], progress=False)
    assert (s["done"], s["failed"]) == (1, 0)
    np.save(deps / "g.npy", np.full((H, W), 80.0))
    write_image(imgs / "g.png", np.zeros((H, W, 3), np.uint8))
    with pytest.raises(FogsimInputError, match=r"--camera is needed.*g\.npy") as e:
        run_folders(imgs, deps, tmp_path / "out2", mors=[MOR_M], progress=False)
    assert "\n" not in str(e.value) and not (tmp_path / "out2").exists()
    # an npz member named `z` without a camera fails that frame, naming its file
    imgs2, deps2, _ = _npz_frame(tmp_path / "z", member="z")
    s = run_folders(imgs2, deps2, tmp_path / "out3", mors=[MOR_M], progress=False)
    (f,) = s["failures"]
    assert str(deps2 / "f.npz") in f["error"] and "--camera" in f["error"]


def test_npy_frames_keep_their_resume_key(tmp_path):
    """Only .npz frames gained a parameter: a .npy run of an earlier version is not redone."""
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    write_image(imgs / "a.png", np.zeros((H, W, 3), np.uint8))
    deps.mkdir()
    np.save(deps / "a.npy", np.full((H, W), 50.0))
    out = tmp_path / "out"
    run_folders(imgs, deps, out, mors=[MOR_M], depth_kind="distance", progress=False)
    rec, = Manifest(out / "manifest.jsonl").load().values()
    assert set(rec["params"]) == {"media", "camera", "depth_scale", "depth_kind", "depth_suffix",
                                  "mode", "refine", "transmittance"}
    assert rec["depth_kind"] == "distance"


# -- 2. duplicate splits ---------------------------------------------------------------------

def test_a_split_given_twice_is_processed_once(tmp_path):
    root = make_tree(tmp_path / "cs")
    assert [f.frame_id for f in discover_frames(root, ("train", "train"))] == \
        ["aachen_000000_000019", "aachen_000001_000019"]
    s = run_cityscapes(root, tmp_path / "out", betas=[0.01], splits=["train", "val", "train"],
                       depth_method="nearest", progress=False)
    assert (s["frames"], s["done"]) == (3, 3)
    assert len((tmp_path / "out" / "manifest.jsonl").read_text().splitlines()) == 3


# -- 3. a Cityscapes run over nothing ----------------------------------------------------------

def test_a_cityscapes_root_without_frames_is_refused(tmp_path):
    flat = tmp_path / "flat"  # the <city> level missing
    write_image(flat / "leftImg8bit/train/a_000000_000001_leftImg8bit.png", np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(FogsimInputError) as e:
        run_cityscapes(flat, tmp_path / "out", betas=[0.01], depth_method="nearest", progress=False)
    msg = str(e.value)
    assert str(flat) in msg and "train val test" in msg and \
        "leftImg8bit/<split>/<city>/<id>_leftImg8bit.png" in msg and "\n" not in msg
    assert not (tmp_path / "out").exists()
    root = make_tree(tmp_path / "cs")
    with pytest.raises(FogsimInputError, match="--split test"):
        run_cityscapes(root, tmp_path / "out", betas=[0.01], splits=["test"], depth_method="nearest",
                       progress=False)
    lst = tmp_path / "list.txt"
    lst.write_text("leftImg8bit/val/bonn/bonn_000000_000019_leftImg8bit.png\n")
    with pytest.raises(FogsimInputError, match=rf"--list {lst}: no line of --split train"):
        run_cityscapes(root, tmp_path / "out", betas=[0.01], splits=["train"], list_file=lst,
                       depth_method="nearest", progress=False)


def test_a_finished_cityscapes_run_resumed_is_not_empty(tmp_path):
    root = make_tree(tmp_path / "cs")
    kw = dict(betas=[0.01], splits=["val"], depth_method="nearest", progress=False)
    assert run_cityscapes(root, tmp_path / "out", **kw)["done"] == 1
    s = run_cityscapes(root, tmp_path / "out", **kw)
    assert (s["frames"], s["skipped"], s["done"]) == (1, 1, 0)


def test_cli_refuses_a_root_without_frames_in_one_line(tmp_path, capsys):
    (tmp_path / "cs/leftImg8bit/train").mkdir(parents=True)
    assert fogsim_main(["cityscapes", str(tmp_path / "cs"), "-o", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no frame of --split" in err


# -- 4. render threads --------------------------------------------------------------------------

@pytest.mark.parametrize(("workers", "scenes", "threads"), [(2, 1, None), (4, 2, 4), (2, 3, 4)])
def test_render_threads_share_the_cores_among_the_frames_left(tmp_path, monkeypatch, workers, scenes,
                                                              threads):
    import fogsim.datasets.render as render

    monkeypatch.setenv("FOGSIM_MITSUBA_VARIANT", "scalar_rgb")
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    seen: list = []
    monkeypatch.setattr(render, "run_tasks", lambda fn, tasks, **kw: seen.extend(tasks) or [])
    render.run_render_dataset(tmp_path / "o", scenes=scenes, mors=[150], lightings=["day"], spp=1,
                              width=8, height=4, workers=workers, progress=False)
    assert len(seen) == scenes and {t["threads"] for t in seen} == {threads}


# -- 5. nothing to do -------------------------------------------------------------------------

def test_nothing_to_do_starts_no_engine(tmp_path, monkeypatch):
    import fogsim.datasets.engine as engine
    import fogsim.datasets.ray_engine as ray_engine

    def no_ray(*a, **k):
        raise AssertionError("a Ray cluster was started for 0 frames")

    monkeypatch.setattr(ray_engine, "iter_ray", no_ray)
    monkeypatch.setattr(engine, "_new_pool", no_ray)
    assert engine.run_tasks(dict, [], engine="ray", workers=2, output_root=str(tmp_path)) == []
    assert engine.run_tasks(dict, [], engine="local", workers=2) == []
    with pytest.raises(FogsimInputError, match="engine='spark'"):  # still checked
        engine.run_tasks(dict, [], engine="spark")


# -- 6. depth suffixes in another case ------------------------------------------------------------

def test_depth_suffixes_match_whatever_their_case(tmp_path):
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    write_image(imgs / "F.png", np.zeros((H, W, 3), np.uint8))
    (imgs / "F.png").rename(imgs / "F.PNG")
    deps.mkdir()
    np.save(deps / "F.npy", np.full((H, W), 50.0))
    (deps / "F.npy").rename(deps / "F.NPY")
    ((rel, img, d),) = pair_folders(imgs, deps)
    assert (rel, img.name, d) == ("F", "F.PNG", deps / "F.NPY")
    s = run_folders(imgs, deps, tmp_path / "out", mors=[MOR_M], depth_kind="distance", progress=False)
    assert (s["done"], s["failed"]) == (1, 0) and (tmp_path / "out/mor_100/F.png").is_file()
    # the stem is still matched exactly: f.npy is not F's depth
    (deps / "F.NPY").rename(deps / "f.npy")
    assert pair_folders(imgs, deps)[0][2] is None
    # two files differing only in the suffix's case: refused, naming both
    np.save(deps / "F.npy", np.full((H, W), 50.0))
    (deps / "f.npy").rename(deps / "F.NPY")
    if len(list(deps.iterdir())) == 2:  # a case-sensitive file system
        with pytest.raises(FogsimInputError, match=r"F\.NPY.*F\.npy|F\.npy.*F\.NPY"):
            pair_folders(imgs, deps)


# -- 7. symlinked aliases and loops -------------------------------------------------------------

def test_a_linked_alias_folder_is_processed_under_its_own_name(tmp_path):
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    write_image(imgs / "a/x.png", np.zeros((H, W, 3), np.uint8))
    (deps / "a").mkdir(parents=True)
    np.save(deps / "a/x.npy", np.full((H, W), 50.0))
    (imgs / "b").symlink_to("a")
    (deps / "b").symlink_to("a")
    (imgs / "a/up").symlink_to("..")  # a loop: still cut
    assert [rel for rel, _, _ in pair_folders(imgs, deps)] == ["a/x", "b/x"]
    s = run_folders(imgs, deps, tmp_path / "out", mors=[MOR_M], depth_kind="distance", progress=False)
    assert (s["frames"], s["done"]) == (2, 2)
    assert (tmp_path / "out/mor_100/a/x.png").is_file() and (tmp_path / "out/mor_100/b/x.png").is_file()


# -- 8. failed records ----------------------------------------------------------------------------

def test_a_failed_record_holds_version_outputs_and_inputs(tmp_path):
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    write_image(imgs / "a.png", np.zeros((H, W, 3), np.uint8))
    (imgs / "b.png").write_bytes(b"")  # an empty image: fails
    deps.mkdir()
    for n in ("a", "b"):
        np.save(deps / f"{n}.npy", np.full((H, W), 50.0))
    out = tmp_path / "out"
    s = run_folders(imgs, deps, out, mors=[MOR_M], depth_kind="distance", progress=False)
    assert (s["done"], s["failed"]) == (1, 1)
    recs = Manifest(out / "manifest.jsonl").load()
    bad = recs["b"]
    assert bad["status"] == "failed" and bad["fogsim_version"] == __version__ and bad["outputs"] == []
    assert set(bad["inputs"]) == {"image", "depth"} == set(recs["a"]["inputs"])
    assert bad["inputs"]["depth"]["digest"] == recs["a"]["inputs"]["depth"]["digest"]  # same bytes
    # a worker that died has no digests, but the version and outputs
    from fogsim.datasets.engine import failed_record

    rec = failed_record({"frame": "f"}, "the worker process died")
    assert rec["fogsim_version"] == __version__ and rec["outputs"] == [] and "inputs" not in rec


# -- minor ------------------------------------------------------------------------------------------

def test_api_depth_method_error_names_the_parameter_not_the_deprecated_flag(tmp_path):
    with pytest.raises(FogsimInputError) as e:
        make_tasks(tmp_path, tmp_path / "o", [], betas=[0.01], refinements=["guided"],
                   depth_method="bogus", seed=0)
    assert "depth_method='bogus'" in str(e.value) and "--completion" in str(e.value)
    assert "--depth " not in str(e.value)


def test_folders_transmittance_must_be_a_bool(tmp_path):
    imgs, deps, cam = _npz_frame(tmp_path)
    with pytest.raises(FogsimInputError, match=r"transmittance='no': expected True or False"):
        run_folders(imgs, deps, tmp_path / "out", mors=[MOR_M], camera=str(cam), transmittance="no",
                    progress=False)
    assert not (tmp_path / "out").exists()


def test_a_list_line_outside_leftimg8bit_is_refused(tmp_path):
    root = make_tree(tmp_path / "cs")
    lst = tmp_path / "list.txt"
    lst.write_text("leftImg8bit/val/bonn/bonn_000000_000019_leftImg8bit.png\n"
                   "gtFine/train/aachen/aachen_000000_000019_leftImg8bit.png\n")
    with pytest.raises(FogsimInputError, match=rf"{lst}:2: 'gtFine/.*expected leftImg8bit/") as e:
        discover_frames(root, list_file=lst)
    assert "\n" not in str(e.value)
