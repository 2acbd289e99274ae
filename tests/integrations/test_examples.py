"""The examples under examples/ run end to end on their own tiny data."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("name, needs", [
    ("torch_transform.py", ["torch"]),
    ("albumentations_depth.py", ["albumentations"]),
    ("torch_dataloader.py", ["torch"]),
    ("lidar_augmentor.py", []),
    ("kornia_fog.py", ["kornia"]),
    ("torchvision_fog.py", ["torchvision"]),
    ("openpcdet_fog.py", []),
    ("mmdet3d_fog.py", ["mmengine"]),
    ("image_fog.py", []),
    ("lidar_fog.py", []),
    ("one_fog_two_sensors.py", []),
])
def test_example_runs(name, needs, tmp_path):
    for mod in needs:
        pytest.importorskip(mod)
    args = [str(tmp_path)] if name in ("image_fog.py", "lidar_fog.py", "one_fog_two_sensors.py") else []  # their output folder
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True,
                          text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "MOR" in proc.stdout
