"""Regression tests of the dataset-run audit: outputs through symlinks into the inputs, resume of
emptied / truncated outputs, fsync before rename, a full disk while appending to the manifest,
render params independent of --workers, Ray address and signal handling, messages and summaries."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fogsim.datasets.folders import run_folders
from fogsim.datasets.manifest import Manifest, params_hash
from fogsim.errors import FogsimInputError
from fogsim.io.images import write_image

from .test_cityscapes_dataset import make_tree
from .test_folders import make_pairs


def _md5(p: Path) -> str:
    return hashlib.md5(p.read_bytes()).hexdigest()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # nothing listens there once closed


# -- 1. an output folder linked into the inputs ------------------------------------------------

def _cross_frame_pairs(tmp_path: Path):
    """Frames ``a/f01`` and ``f01``; ``OUT/mor_100 -> ../img/a``: frame f01's output would be
    written over frame a/f01's input image."""
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    rng = np.random.default_rng(0)
    for name in ("a/f01", "f01"):
        write_image(imgs / f"{name}.png", rng.integers(0, 256, (8, 12, 3), dtype=np.uint8))
        (deps / name).parent.mkdir(parents=True, exist_ok=True)
        np.save(deps / f"{name}.npy", np.full((8, 12), 50.0, np.float32))
    out = tmp_path / "out"
    out.mkdir()
    (out / "mor_100").symlink_to(Path("..") / "img" / "a")
    return imgs, deps, out


def test_folders_output_folder_linked_into_the_inputs_is_refused_before_any_work(tmp_path):
    imgs, deps, out = _cross_frame_pairs(tmp_path)
    victim = imgs / "a" / "f01.png"
    before = _md5(victim)
    with pytest.raises(FogsimInputError) as e:
        run_folders(imgs, deps, out, mors=[100], depth_kind="distance", progress=False)
    msg = str(e.value)
    assert "\n" not in msg and "mor_100" in msg and str(imgs.resolve()) in msg
    assert _md5(victim) == before
    assert sorted(p.name for p in (imgs / "a").iterdir()) == ["f01.png"]
    assert not (out / "manifest.jsonl").exists()  # before any work


def test_cityscapes_output_folder_linked_into_the_inputs_is_refused(tmp_path):
    root = make_tree(tmp_path / "cs")
    out = tmp_path / "out"
    out.mkdir()
    (out / "leftImg8bit_foggy").symlink_to(root / "leftImg8bit")
    listing = sorted(str(p) for p in (root / "leftImg8bit").rglob("*"))
    with pytest.raises(FogsimInputError) as e:
        from fogsim.datasets.cityscapes import run_cityscapes

        run_cityscapes(root, out, betas=[0.01], depth_method="nearest", refinements=["guided"], progress=False)
    assert "\n" not in str(e.value) and "leftImg8bit_foggy" in str(e.value)
    assert sorted(str(p) for p in (root / "leftImg8bit").rglob("*")) == listing
    assert not (out / "manifest.jsonl").exists()


def test_a_link_into_an_input_root_made_during_the_run_fails_that_frame_only(tmp_path):
    """At write time too: an output resolving inside a task's input roots fails the frame."""
    from fogsim.datasets.engine import safe_call

    inputs, out = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    (inputs / "keep.png").write_bytes(b"input")
    out.mkdir()
    (out / "sub").symlink_to(inputs)
    task = {"frame": "f0", "out": str(out), "params": {}, "params_hash": "x",
            "input_files": {}, "input_areas": [str(inputs)]}
    rec = safe_call(_write_through_link, task)
    assert rec["status"] == "failed" and "input folder" in rec["error"] and "\n" not in rec["error"]
    assert sorted(p.name for p in inputs.iterdir()) == ["keep.png"]
    assert (inputs / "keep.png").read_bytes() == b"input"


def _write_through_link(task: dict) -> dict:
    from fogsim.io.atomic import atomic_write_bytes

    atomic_write_bytes(Path(task["out"]) / "sub" / "keep.png", b"foggy")
    return {"frame": task["frame"], "status": "ok", "outputs": ["sub/keep.png"]}


# -- 3. resume checks the recorded sizes; fsync before rename -----------------------------------

def test_resume_redoes_emptied_and_truncated_outputs(tmp_path):
    imgs, deps, cam = make_pairs(tmp_path)
    out = tmp_path / "out"
    kw = dict(mors=[100], camera=str(cam), progress=False)
    assert run_folders(imgs, deps, out, **kw)["done"] == 3
    (out / "mor_100/seq0/000.png").write_bytes(b"")  # emptied
    blob = (out / "mor_100/seq1/000.png").read_bytes()
    (out / "mor_100/seq1/000.png").write_bytes(blob[:50])  # truncated
    s = run_folders(imgs, deps, out, **kw)
    assert (s["skipped"], s["done"]) == (1, 2)
    assert (out / "mor_100/seq1/000.png").read_bytes() == blob
    rec = Manifest(out / "manifest.jsonl").load()["seq0/000"]
    assert rec["output_bytes"] == {"mor_100/seq0/000.png": (out / "mor_100/seq0/000.png").stat().st_size}


def test_records_without_sizes_keep_the_old_rule(tmp_path):
    """A manifest written before sizes were recorded: existence is enough, nothing is redone."""
    imgs, deps, cam = make_pairs(tmp_path)
    out = tmp_path / "out"
    kw = dict(mors=[100], camera=str(cam), progress=False)
    run_folders(imgs, deps, out, **kw)
    m = out / "manifest.jsonl"
    recs = [json.loads(x) for x in m.read_text().splitlines()]
    for r in recs:
        r.pop("output_bytes", None)
    m.write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert run_folders(imgs, deps, out, **kw)["skipped"] == 3


def test_outputs_are_fsynced_before_the_rename_unless_turned_off(tmp_path, monkeypatch):
    import fogsim.io.atomic as atomic

    synced: list[int] = []
    real = os.fsync
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: synced.append(fd) or real(fd))
    with atomic.atomic_path(tmp_path / "a.bin") as tmp:
        tmp.write_bytes(b"x" * 10)  # a writer that does not fsync (PIL, OpenCV, numpy)
    assert synced and (tmp_path / "a.bin").read_bytes() == b"x" * 10
    synced.clear()
    monkeypatch.setenv("FOGSIM_FSYNC", "0")
    with atomic.atomic_path(tmp_path / "b.bin") as tmp:
        tmp.write_bytes(b"y")
    assert not synced and (tmp_path / "b.bin").read_bytes() == b"y"


# -- 6. a full disk while appending to the manifest ---------------------------------------------

def test_full_disk_while_appending_names_the_manifest_and_leaves_no_half_record(tmp_path, monkeypatch):
    import fogsim.datasets.manifest as manifest_mod

    m = Manifest(tmp_path / "manifest.jsonl")
    m.append({"frame": "a", "status": "ok"})
    before = m.path.read_bytes()
    class _HalfOs:  # the manifest module's os, whose write fills the disk halfway (ENOSPC)
        def __getattr__(self, name):
            return getattr(os, name)

        @staticmethod
        def write(fd, data):
            if len(data) < 16:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return os.write(fd, bytes(data[: len(data) // 2]))

    monkeypatch.setattr(manifest_mod, "os", _HalfOs())
    with pytest.raises(OSError) as e:
        m.append({"frame": "b", "status": "ok", "outputs": ["x" * 200]})
    assert e.value.filename == str(m.path) and e.value.errno == errno.ENOSPC
    assert m.path.read_bytes() == before


# -- 4. render: the thread count is not a parameter -------------------------------------------

def test_render_params_do_not_depend_on_workers_and_hash_to_params_hash(tmp_path, monkeypatch):
    import fogsim.datasets.render as render

    monkeypatch.setenv("FOGSIM_MITSUBA_VARIANT", "scalar_rgb")
    seen: dict[int, list] = {}

    def fake_run_tasks(fn, tasks, *, workers=None, **kw):
        seen[workers] = list(tasks)
        return []

    monkeypatch.setattr(render, "run_tasks", fake_run_tasks)
    summaries = {}
    for w in (1, 2):
        summaries[w] = render.run_render_dataset(tmp_path / f"o{w}", scenes=2, mors=[150],
                                                 lightings=["day"], spp=1, width=8, height=4,
                                                 workers=w, progress=False)
    # two frames, so that two workers share the cores (one frame left would get them all)
    (t1, _), (t2, _) = seen[1], seen[2]
    assert t1["params"] == t2["params"] and "threads" not in t1["params"]
    assert params_hash(t1["params"]) == t1["params_hash"] == t2["params_hash"]
    assert t2["threads"] is not None
    # the summary has the other dataset commands' keys (and keeps the old ones)
    for key in ("frames", "skipped", "done", "failed", "failures", "seconds", "manifest",
                "rendered", "out"):
        assert key in summaries[2], key
    assert summaries[2]["manifest"] == str((tmp_path / "o2" / "manifest.jsonl").resolve())


# -- minor: messages and the progress bar -----------------------------------------------------

def test_a_wrong_size_depth_names_the_depth_file(tmp_path):
    imgs, deps, cam = make_pairs(tmp_path)
    np.save(deps / "seq0/001.npy", np.full((10, 15), 50.0))
    s = run_folders(imgs, deps, tmp_path / "out", mors=[100], camera=str(cam), progress=False)
    (f,) = s["failures"]
    assert f["frame"] == "seq0/001" and str(deps / "seq0/001.npy") in f["error"]
    assert s["done"] == 2


def test_progress_bar_counts_failed_frames(tmp_path, capsys):
    from fogsim.datasets.engine import run_tasks

    tasks = [{"frame": f"f{i}", "params_hash": "x"} for i in range(3)]
    run_tasks(_fail_odd_and_first, tasks, progress=True)
    err = capsys.readouterr().err
    assert "failed: 2" in err


def _fail_odd_and_first(task: dict) -> dict:
    if task["frame"] in ("f0", "f1"):
        raise FogsimInputError(f"{task['frame']}: bad")
    return {"frame": task["frame"], "status": "ok"}


# -- 2 and 5. Ray: signals, the address, the output root --------------------------------------

def test_signal_handlers_survive_what_ray_init_installs():
    from fogsim.datasets.ray_engine import keep_signal_handlers

    def mine(signum, frame):  # noqa: ARG001
        pass

    old = signal.signal(signal.SIGTERM, mine)
    try:
        with keep_signal_handlers():
            signal.signal(signal.SIGTERM, signal.SIG_DFL)  # what ray.init does
        assert signal.getsignal(signal.SIGTERM) is mine
    finally:
        signal.signal(signal.SIGTERM, old)


def test_refused_ray_address_leaves_no_output_folder_and_names_its_source(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    imgs, deps, cam = make_pairs(tmp_path)
    port = _closed_port()
    kw = dict(mors=[100], camera=str(cam), progress=False, engine="ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with pytest.raises(FogsimInputError) as e:
        run_folders(imgs, deps, tmp_path / "o1", ray_address=f"127.0.0.1:{port}", **kw)
    assert str(e.value).startswith(f"--ray-address 127.0.0.1:{port}: cannot reach")
    assert not (tmp_path / "o1").exists()
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    with pytest.raises(FogsimInputError) as e:
        run_folders(imgs, deps, tmp_path / "o2", **kw)
    assert str(e.value).startswith(f"RAY_ADDRESS=127.0.0.1:{port}: cannot reach")
    assert "--ray-address" not in str(e.value)
    assert not (tmp_path / "o2").exists()


def test_sigterm_of_a_ray_run_exits_143_with_one_line(tmp_path):
    """A private one-node Ray (1 CPU): SIGTERM mid-run ends it as the CLI promises (rc 143, one
    line "terminated"), not with Ray's exit status 15 or its C++ stack dump and SIGABRT."""
    pytest.importorskip("ray")
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    rng = np.random.default_rng(0)
    for i in range(40):
        write_image(imgs / f"f{i:02d}.png", rng.integers(0, 256, (8, 12, 3), dtype=np.uint8))
        deps.mkdir(exist_ok=True)
        np.save(deps / f"f{i:02d}.npy", np.full((8, 12), 50.0, np.float32))
    import shutil
    import tempfile

    out = tmp_path / "out"
    tmp = tempfile.mkdtemp(prefix="fsr", dir="/tmp")  # Ray's socket paths must stay short
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env.update(RAY_USAGE_STATS_ENABLED="0", RAY_TMPDIR=str(tmp))
    p = subprocess.Popen([sys.executable, "-m", "fogsim", "folders", str(imgs), str(deps), "-o",
                          str(out), "--mor", "100", "--depth-kind", "distance", "--no-progress",
                          "--engine", "ray", "--workers", "1"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         start_new_session=True)
    try:
        m = out / "manifest.jsonl"
        deadline = time.time() + 240
        while p.poll() is None and time.time() < deadline and not (m.exists() and m.read_bytes().count(b"\n")):
            time.sleep(0.05)
        assert p.poll() is None, p.communicate()
        os.kill(p.pid, signal.SIGTERM)
        _o, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        # Ray processes of this run only (its own session), never `ray stop`
        with __import__("contextlib").suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGKILL)
        shutil.rmtree(tmp, ignore_errors=True)
    lines = [x for x in err.strip().splitlines() if "warning: --engine ray" not in x]
    assert p.returncode == 143, err[-2000:]
    assert lines == ["fogsim folders: terminated"], err[-2000:]
    for line in m.read_text().splitlines():
        json.loads(line)
