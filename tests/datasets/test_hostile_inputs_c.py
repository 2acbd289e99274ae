"""Dataset runs (``fogsim folders``, the engine) against hostile inputs, third round.

* Ctrl-C that lands in compiled code comes back wrapped (``SystemError: ... returned a result
  with an exception set``, caused by the KeyboardInterrupt): the run stops (exit 130) instead of
  recording a failed frame and carrying on.
* An output root equal to or inside IMAGES/DEPTH is refused (a later run would read its own
  outputs as frames); with images and depth in one folder, a frame's depth image is not a frame.
* ``--depth-scale`` and ``--camera`` are validated before any frame (one line, exit 2, nothing
  written).
* An alpha channel dropped from the frames is said once per run.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.cli.main import main as fogsim_main
from fogsim.datasets.engine import run_tasks
from fogsim.io.images import write_image


def _interrupted_in_kernel(task):
    """What numba's dispatcher gives when SIGINT lands inside a kernel: a SystemError whose
    cause is the KeyboardInterrupt."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as exc:
        raise SystemError("CPUDispatcher(<function k>) returned a result with an exception set") from exc


def _interrupt_as_context(task):
    """An exception raised while the interrupt was being handled (implicit __context__)."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt:
        raise RuntimeError("cleanup failed")  # noqa: B904 - the implicit context is the point


def _plain_failure(task):
    raise RuntimeError("a real bug in this frame")


@pytest.mark.parametrize("fn", [_interrupted_in_kernel, _interrupt_as_context])
def test_wrapped_interrupt_stops_a_single_worker_run(fn):
    seen = []
    with pytest.raises(KeyboardInterrupt):
        run_tasks(fn, [{"frame": "a"}, {"frame": "b"}], workers=1, progress=False,
                  on_result=seen.append)
    assert seen == []  # no bogus failed record, the second frame never ran


def test_ordinary_exceptions_are_still_failed_frames():
    recs = run_tasks(_plain_failure, [{"frame": "a"}, {"frame": "b"}], workers=1, progress=False)
    assert [r["status"] for r in recs] == ["failed", "failed"]


def _pairs(root, n=2, alpha=False):
    imgs, deps = root / "img", root / "dep"
    rng = np.random.default_rng(3)
    for i in range(n):
        img = rng.integers(0, 256, (12, 16, 4 if alpha else 3), dtype=np.uint8)
        if alpha:
            import cv2

            imgs.mkdir(parents=True, exist_ok=True)
            assert cv2.imwrite(str(imgs / f"f{i}.png"), img)
        else:
            write_image(imgs / f"f{i}.png", img)
        deps.mkdir(parents=True, exist_ok=True)
        np.save(deps / f"f{i}.npy", np.full((12, 16), 40.0))
    return imgs, deps


def test_folders_interrupt_in_a_kernel_exits_130(tmp_path, capsys, monkeypatch):
    import fogsim.datasets.folders as folders

    imgs, deps = _pairs(tmp_path)
    monkeypatch.setattr(folders, "process_pair", _interrupted_in_kernel)
    out = tmp_path / "o"
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(out), "--mor", "50",
                      "--depth-kind", "distance", "--no-progress"])
    assert rc == 130
    assert "interrupted" in capsys.readouterr().err
    manifest = out / "manifest.jsonl"
    assert not manifest.exists() or manifest.read_text().strip() == ""


@pytest.mark.parametrize("where", ["img/out", "img", "dep/o", "dep"])
def test_output_root_inside_an_input_folder_is_refused(tmp_path, capsys, where):
    imgs, deps = _pairs(tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(tmp_path / where), "--mor", "50",
                      "--depth-kind", "distance", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "error:" in err[0]
    assert ("IMAGES" if where.startswith("img") else "DEPTH") in err[0]
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_one_folder_for_images_and_depth_skips_the_depth_images(tmp_path, capsys):
    same = tmp_path / "same"
    rng = np.random.default_rng(0)
    for i in range(2):
        write_image(same / f"f{i}.png", rng.integers(0, 256, (10, 14, 3), dtype=np.uint8))
        write_image(same / f"f{i}_depth.png", np.full((10, 14), 40 * 256, np.uint16))
    out = tmp_path / "o"
    rc = fogsim_main(["folders", str(same), str(same), "-o", str(out), "--mor", "50",
                      "--depth-kind", "distance", "--depth-suffix", "_depth",
                      "--depth-scale", "0.00390625", "--no-progress"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    summary = json.loads(cap.out.strip().splitlines()[-1])
    assert (summary["frames"], summary["done"], summary["failed"]) == (2, 2, 0)
    assert sorted(p.name for p in (out / "mor_50").iterdir()) == ["f0.png", "f1.png"]


@pytest.mark.parametrize("scale", ["nan", "-1", "0", "inf", "-inf"])
def test_bad_depth_scale_refused_before_any_frame(tmp_path, capsys, scale):
    imgs, deps = _pairs(tmp_path)
    out = tmp_path / "o"
    try:  # refused at parse time (argparse's usage error, exit 2)
        rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(out), "--mor", "50",
                          f"--depth-scale={scale}", "--depth-kind", "distance", "--no-progress"])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--depth-scale" in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("text", ["[]", '{"fx": 1' + "0" * 400 + ', "fy": 1, "cx": 1, "cy": 1}',
                                  "[" * 100000 + "]" * 100000,
                                  '{"fx": 200, "fy": 200, "cx": 8, "cy": 6, "baseline": 0.2}'])
def test_bad_camera_refused_before_any_frame(tmp_path, capsys, text):
    imgs, deps = _pairs(tmp_path)
    cam = tmp_path / "cam.json"
    cam.write_text(text)
    out = tmp_path / "o"
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(out), "--mor", "50",
                      "--camera", str(cam), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cam.json" in err[0] and "internal" not in err[0], err
    assert not out.exists()


def test_alpha_channel_said_once_per_run(tmp_path, capsys):
    imgs, deps = _pairs(tmp_path, n=3, alpha=True)
    rc = fogsim_main(["folders", str(imgs), str(deps), "-o", str(tmp_path / "o"), "--mor", "50",
                      "--depth-kind", "distance", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 0
    alpha = [x for x in err if "alpha channel" in x]
    assert len(alpha) == 1 and "3 image(s)" in alpha[0] and "warning:" in alpha[0], err
