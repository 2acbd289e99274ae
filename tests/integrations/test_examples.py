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
    ("lidar_augmentor.py", []),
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
