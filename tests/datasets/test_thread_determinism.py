"""Dataset outputs do not depend on the number of threads or workers (numba, OpenCV, BLAS)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from fogsim.io.images import write_image

from .test_cityscapes_dataset import make_tree

THREAD_VARS = ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENCV_FOR_THREADS_NUM", "OPENBLAS_NUM_THREADS",
               "MKL_NUM_THREADS")


def _run(args, cwd, threads: int | None):
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS and k != "RAY_ADDRESS"}
    if threads is not None:
        env.update({k: str(threads) for k in THREAD_VARS})
    p = subprocess.run([sys.executable, "-m", "fogsim", *args], cwd=cwd, env=env, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return p


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.md5(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != "manifest.jsonl"}


def test_cityscapes_stereoscopic_dbf_same_bytes_for_any_thread_and_worker_count(tmp_path):
    make_tree(tmp_path / "cs")
    base = ["cityscapes", "cs", "--beta", "0.01", "0.02", "--refine", "guided", "dbf", "--no-progress"]
    _run(base + ["-o", "t1", "--workers", "1"], tmp_path, threads=1)
    _run(base + ["-o", "tn", "--workers", "2"], tmp_path, threads=None)
    a, b = _digest(tmp_path / "t1"), _digest(tmp_path / "tn")
    assert a == b and len(a) >= 3 * 8


def test_folders_same_bytes_for_any_thread_count(tmp_path):
    rng = np.random.default_rng(7)
    for i in range(3):
        write_image(tmp_path / "img" / f"{i}.png", rng.integers(0, 256, (64, 96, 3), dtype=np.uint8))
        (tmp_path / "dep").mkdir(exist_ok=True)
        np.save(tmp_path / "dep" / f"{i}.npy", rng.uniform(2, 300, (64, 96)))
    base = ["folders", "img", "dep", "--mor", "300", "80", "--depth-kind", "distance", "--mode",
            "reference", "--refine", "guided", "--transmittance", "--no-progress"]
    _run(base + ["-o", "t1"], tmp_path, threads=1)
    _run(base + ["-o", "tn", "--workers", "2"], tmp_path, threads=None)
    assert _digest(tmp_path / "t1") == _digest(tmp_path / "tn")
