"""The Python API of the dataset generators against careless and hostile callers.

* ``workers``, ``seed``, ``limit``, ``scenes``, ``max_depth`` go through the shared validators
  (:mod:`fogsim.physics.checks`): a float, a bool or a string is one ``FogsimInputError`` naming
  the parameter, never a TypeError from deep inside, nor silently truncated (seed 1.5 was seed 1,
  ``limit=-1`` dropped the last frame).
* A lone string or number where a list is due (``refinements="guided"``) is refused by name
  instead of being read letter by letter; an empty fog or refinement list is refused (the run
  "succeeded" writing nothing, and never resumed).
* ``depth_kind`` / ``refine`` of ``run_folders`` are checked before any frame (a misspelt
  ``depth_kind`` was silently z-depth; a bad ``refine`` failed every frame).
* Manifest lines are strict JSON (NaN / inf as null, numpy numbers as numbers), and a record
  appended after a line truncated by an interrupted write is not lost with it.
* A run interrupted mid-way resumes doing exactly the missing frames; the others are untouched.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

import fogsim.datasets.folders as folders_mod
from fogsim.datasets.cityscapes import make_tasks, run_cityscapes
from fogsim.datasets.engine import run_tasks
from fogsim.datasets.folders import run_folders
from fogsim.datasets.manifest import Manifest
from fogsim.datasets.seeding import frame_rng, frame_seed
from fogsim.errors import FogsimInputError
from fogsim.io.images import write_image

from .test_cityscapes_dataset import make_tree

BAD_INTS = [1.5, 2.0, True, "2", None]


def _echo(task):
    return {"frame": task["frame"]}


def _pairs(root: Path, n: int = 4):
    imgs, deps = root / "img", root / "dep"
    rng = np.random.default_rng(0)
    deps.mkdir(parents=True)
    for i in range(n):
        write_image(imgs / f"f{i}.png", rng.integers(0, 256, (32, 64, 3), dtype=np.uint8))
        np.save(deps / f"f{i}.npy", np.linspace(5, 200, 32 * 64).reshape(32, 64))
    cam = root / "cam.json"
    cam.write_text(json.dumps({"fx": 30.0, "fy": 30.0, "cx": 31.5, "cy": 15.5}))
    return imgs, deps, cam


def _tree(out: Path) -> dict[str, str]:
    return {str(p.relative_to(out)): hashlib.md5(p.read_bytes()).hexdigest()
            for p in sorted(out.rglob("*")) if p.is_file() and p.name != "manifest.jsonl"}


def _strict(line: str):
    def refuse(c):
        raise ValueError(f"not JSON: {c}")
    return json.loads(line, parse_constant=refuse)


# --- counts and seeds ---------------------------------------------------------------------------

@pytest.mark.parametrize("workers", [1.5, 2.0, True, "2", 0, -1])
def test_workers_must_be_a_positive_int(workers, tmp_path):
    with pytest.raises(FogsimInputError, match=r"^workers="):
        run_tasks(_echo, [{"frame": "a"}], workers=workers, progress=False)
    imgs, deps, cam = _pairs(tmp_path, 1)
    with pytest.raises(FogsimInputError, match=r"^workers="):
        run_folders(imgs, deps, tmp_path / "o", mors=[100], camera=str(cam), workers=workers,
                    progress=False)
    root = make_tree(tmp_path / "cs")
    with pytest.raises(FogsimInputError, match=r"^workers="):
        run_cityscapes(root, tmp_path / "o", betas=[0.01], depth_method="nearest", workers=workers,
                       progress=False)
    assert not (tmp_path / "o").exists()


def test_more_workers_than_frames_is_not_an_error():
    recs = run_tasks(_echo, [{"frame": "a"}, {"frame": "b"}], workers=10**30, progress=False)
    assert sorted(r["frame"] for r in recs) == ["a", "b"]  # a pool of 2, not an OverflowError


@pytest.mark.parametrize("seed", [1.5, True, "3", None, -1])
def test_seed_must_be_a_nonnegative_int(seed, tmp_path):
    with pytest.raises(FogsimInputError, match=r"^seed="):
        frame_rng(seed, "f")
    with pytest.raises(FogsimInputError, match=r"^seed="):
        make_tasks(tmp_path, tmp_path, [], betas=[0.01], refinements=["guided"],
                   depth_method="nearest", seed=seed)
    from fogsim.datasets.render import run_render_dataset

    with pytest.raises(FogsimInputError, match=r"^seed="):
        run_render_dataset(tmp_path / "r", scenes=1, seed=seed, progress=False)
    assert not (tmp_path / "r").exists()


def test_seed_1_5_is_not_seed_1_and_big_seeds_work():
    assert frame_seed(np.int64(7), "f")[0] == 7
    assert frame_seed(2**70, "f")[0] == 2**70  # SeedSequence takes any int >= 0
    assert frame_rng(2**70, "f").integers(1 << 30) != frame_rng(2**70 + 1, "f").integers(1 << 30)


@pytest.mark.parametrize("limit", [-1, 0, 1.5, True])
def test_cityscapes_limit_must_be_a_positive_int(limit, tmp_path):
    root = make_tree(tmp_path / "cs")
    with pytest.raises(FogsimInputError, match=r"^limit="):
        run_cityscapes(root, tmp_path / "o", betas=[0.01], depth_method="nearest", limit=limit,
                       progress=False)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("kw", "name"), [({"scenes": True}, "scenes"), ({"scenes": 1.0}, "scenes"),
                                          ({"max_depth": 2.5}, "max_depth"),
                                          ({"workers": True}, "workers"),
                                          ({"mors": [True]}, "mors"), ({"mors": 150}, "mors"),
                                          ({"lightings": "day"}, "lightings")])
def test_render_dataset_counts_and_lists(kw, name, tmp_path):
    from fogsim.datasets.render import run_render_dataset

    with pytest.raises(FogsimInputError, match=rf"^{name}="):
        run_render_dataset(tmp_path / "r", **{"scenes": 1, **kw}, progress=False)
    assert not (tmp_path / "r").exists()


# --- lists of values ----------------------------------------------------------------------------

@pytest.mark.parametrize(("kw", "name"), [({"refinements": "guided"}, "refinements"),
                                          ({"splits": "train"}, "splits"),
                                          ({"betas": 0.01}, "betas"),
                                          ({"betas": []}, "betas"), ({"media": []}, "media"),
                                          ({"refinements": []}, "refinements"),
                                          ({"betas": ["0.01"]}, "--beta"),
                                          ({"betas": [True]}, "--beta")])
def test_cityscapes_lists_are_lists_of_something(kw, name, tmp_path):
    root = make_tree(tmp_path / "cs")
    kw = {"depth_method": "nearest", **kw}
    with pytest.raises(FogsimInputError, match=rf"^{name}="):
        run_cityscapes(root, tmp_path / "o", progress=False, **kw)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("mors", [[True], ["100"], 100, [float("nan")], [-5.0]])
def test_folders_mors_are_positive_numbers(mors, tmp_path):
    imgs, deps, cam = _pairs(tmp_path, 1)
    with pytest.raises(FogsimInputError, match=r"^mors="):
        run_folders(imgs, deps, tmp_path / "o", mors=mors, camera=str(cam), progress=False)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("kw", "name"), [({"depth_kind": "Distance"}, "depth_kind"),
                                          ({"depth_kind": "bogus"}, "depth_kind"),
                                          ({"refine": "bogus"}, "refine"),
                                          ({"depth_suffix": None}, "depth_suffix")])
def test_folders_options_are_checked_before_any_frame(kw, name, tmp_path):
    imgs, deps, cam = _pairs(tmp_path, 1)
    with pytest.raises(FogsimInputError, match=rf"^{name}="):
        run_folders(imgs, deps, tmp_path / "o", mors=[100], camera=str(cam), progress=False, **kw)
    assert not (tmp_path / "o").exists()


# --- manifests ----------------------------------------------------------------------------------

def test_manifest_lines_are_strict_json(tmp_path):
    m = Manifest(tmp_path / "m.jsonl")
    m.append({"frame": "a", "x": math.nan, "y": [math.inf, -math.inf], "z": np.float32(0.5),
              "i": np.int64(3), "arr": np.array([1.0, np.nan]), "t": (1, 2)})
    (line,) = (tmp_path / "m.jsonl").read_text().splitlines()
    rec = _strict(line)
    assert rec == {"frame": "a", "x": None, "y": [None, None], "z": 0.5, "i": 3, "arr": [1.0, None],
                   "t": [1, 2]}
    assert m.load()["a"]["i"] == 3


def test_a_record_after_a_truncated_line_is_kept(tmp_path):
    m = Manifest(tmp_path / "m.jsonl")
    m.append({"frame": "a", "status": "ok"})
    m.append({"frame": "b", "status": "ok"})
    blob = m.path.read_bytes()
    m.path.write_bytes(blob[:-7])  # an interrupted write: b's line cut, no newline
    m.append({"frame": "c", "status": "ok"})
    with pytest.warns(UserWarning, match="skipped 1 unreadable"):
        got = m.load()
    assert sorted(got) == ["a", "c"]


def test_manifest_of_a_run_is_strict_json_and_workers_do_not_change_bytes(tmp_path):
    imgs, deps, cam = _pairs(tmp_path, 3)
    kw = {"mors": [100, 30], "camera": str(cam), "transmittance": True, "progress": False}
    run_folders(imgs, deps, tmp_path / "w1", workers=1, **kw)
    run_folders(imgs, deps, tmp_path / "w2", workers=2, **kw)
    assert _tree(tmp_path / "w1") == _tree(tmp_path / "w2") and len(_tree(tmp_path / "w1")) == 12

    def records(out):
        lines = (out / "manifest.jsonl").read_text().splitlines()
        return {r["frame"]: {k: v for k, v in r.items() if k not in ("timings_s", "inputs")}
                for r in map(_strict, lines)}

    assert records(tmp_path / "w1") == records(tmp_path / "w2")


# --- interrupted runs ---------------------------------------------------------------------------

def test_resume_after_an_interrupt_redoes_exactly_the_missing_frames(tmp_path, monkeypatch):
    imgs, deps, cam = _pairs(tmp_path, 4)
    out = tmp_path / "o"
    kw = {"mors": [100], "camera": str(cam), "progress": False, "workers": 1}
    real = folders_mod.process_pair

    def interrupted(task):
        if task["frame"] == "f2":
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(folders_mod, "process_pair", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_folders(imgs, deps, out, **kw)
    monkeypatch.setattr(folders_mod, "process_pair", real)
    first = {p: (out / p).stat().st_mtime_ns for p in _tree(out)}
    assert sorted(first) == ["mor_100/f0.png", "mor_100/f1.png"]
    before = _tree(out)
    s = run_folders(imgs, deps, out, **kw)
    assert (s["skipped"], s["done"], s["failed"]) == (2, 2, 0)
    assert {p: (out / p).stat().st_mtime_ns for p in first} == first  # untouched
    assert {k: v for k, v in _tree(out).items() if k in before} == before
    # and a frame whose output went missing is the only one redone
    (out / "mor_100/f3.png").unlink()
    s = run_folders(imgs, deps, out, **kw)
    assert (s["skipped"], s["done"]) == (3, 1) and (out / "mor_100/f3.png").is_file()


def test_an_image_folder_without_images_is_refused(tmp_path):
    """A run over an empty (or wrongly named) IMAGES folder used to report success with 0
    frames; it is refused before any work, naming the folder and the accepted suffixes."""
    from fogsim.datasets.folders import run_folders
    from tests.checks import refused

    (tmp_path / "img").mkdir()
    (tmp_path / "dep").mkdir()
    (tmp_path / "img" / "notes.txt").write_text("not an image")
    msg = refused(run_folders, tmp_path / "img", tmp_path / "dep", tmp_path / "out",
                  mors=[100.0], depth_kind="distance", match=str(tmp_path / "img"))
    assert "no image found" in msg and ".png" in msg
    assert not (tmp_path / "out").exists()
