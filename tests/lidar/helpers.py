"""Shared fixtures of the LiDAR tests: the licensed reference data lives outside the repo."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import SHARED_DATA

#: ../shared/data/lidar (or $FOGSIM_SHARED_DATA/lidar; never copied into the repo).
LIDAR_DATA = SHARED_DATA / "lidar"


def require_lidar_data() -> Path:
    if not (LIDAR_DATA / "reference" / "runs_index.csv").is_file():
        pytest.skip(f"reference LiDAR data not found at {LIDAR_DATA.resolve()} "
                    "(licensed, not in the repository)")
    return LIDAR_DATA


def synthetic_cloud(n: int = 5000, seed: int = 0, columns: int = 5) -> np.ndarray:
    """A synthetic HDL-64-like cloud: ranges 2-100 m, KITTI-style [0,1] intensity, ring column."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.deg2rad(rng.uniform(-24.8, 2.0, n))
    r = rng.uniform(2.0, 100.0, n)
    xyz = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], 1)
    cols = [xyz, rng.uniform(0.0, 0.99, n)[:, None]]
    if columns >= 5:
        cols.append(rng.integers(0, 64, n)[:, None].astype(float))
    for k in range(5, columns):
        cols.append(np.full((n, 1), 7.0 + k))
    return np.hstack(cols).astype(np.float32)
