"""Shared, cached data of the estimator tests: procedural street views (rendered once per test
process) and the paths of the licensed and cached data (skipped with the reason when absent)."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import SHARED_DATA

#: Path-traced renders of scripts/koschmieder_study.py (not in the repository).
RENDER_CACHE = Path(os.environ.get("FOGSIM_RENDER_CACHE", "/tmp/studies/kos_cache"))


@functools.cache
def street(seed: int, width: int = 512, height: int = 256):
    """A procedural street's day view (fogsim.scene.render_camera), cached."""
    from fogsim.estimate.validation import street_view

    return street_view(seed, (width, height))


#: The airlight of the defog tests' sequences (linear).
A_TRUE = np.array([0.80, 0.83, 0.88])


@functools.cache
def street_sequence(width: int = 160, height: int = 80, scene: int = 3) -> tuple:
    """Three clear views 6 m apart along a procedural street, in one exposure (the first view's
    log-average at 0.18): ``((rgb_linear, render), ...)``, cached."""
    import dataclasses

    from fogsim.scene import generate_street_scene, render_camera

    sc = generate_street_scene(scene)
    base = sc.camera
    out = []
    for k in range(3):
        pose = dataclasses.replace(base, position_m=(base.position_m[0] + 6.0 * k, *base.position_m[1:]))
        out.append(render_camera(sc, pose=pose, width=width, height=height, exposure=1.0))
    s = 0.18 / float(np.exp(np.mean(np.log(out[0].rgb_linear.mean(-1) + 1e-4))))
    return tuple((r.rgb_linear * s, r) for r in out)


def fog_sequence(clear_views, medium, noise: float = 0.0, seed: int = 1) -> list:
    """The views of ``street_sequence`` in ``medium`` with airlight :data:`A_TRUE` (Koschmieder),
    plus Gaussian noise of standard deviation ``noise`` (seeded)."""
    from fogsim.estimate.disentangle import View, view_transmittance

    g = np.random.default_rng(seed)
    views = []
    for lin, r in clear_views:
        t = view_transmittance(View(lin, r.distance_m, r.intrinsics, r.pose), medium)[..., None]
        img = lin * t + A_TRUE * (1 - t)
        if noise:
            img = img + g.normal(0, noise, img.shape)
        views.append(View(np.maximum(img, 0), r.distance_m, r.intrinsics, r.pose))
    return views


def write_sequence(views, folder: Path) -> Path:
    """``views`` as ``fogsim defog --sequence`` input in ``folder``: 16-bit sRGB PNGs, ray
    distances (.npy, 0 for the sky) and ``seq.json`` (returned)."""
    from fogsim.io.images import write_image
    from fogsim.physics.color import linear_to_srgb

    frames = []
    for i, v in enumerate(views):
        srgb = np.clip(np.rint(linear_to_srgb(np.clip(np.asarray(v.image), 0, 1)) * 65535), 0, 65535)
        write_image(folder / f"f{i}.png", srgb.astype(np.uint16))
        np.save(folder / f"d{i}.npy", np.where(np.isfinite(v.distance_m), v.distance_m, 0.0))
        frames.append(frame_record(f"f{i}.png", f"d{i}.npy", v.pose))
    return write_sequence_json(folder, views[0].intrinsics, frames)


def frame_record(image: str, depth: str, pose, **extra) -> dict:
    """One frame of a ``fogsim defog --sequence`` file: ray-distance depth, ``extra`` keys (e.g.
    ``depth_scale``) before the pose."""
    return {"image": image, "depth": depth, "depth_kind": "distance", **extra,
            "pose": {"position_m": list(pose.position_m), "yaw_rad": pose.yaw_rad,
                     "pitch_rad": pose.pitch_rad, "roll_rad": pose.roll_rad}}


def write_sequence_json(folder: Path, k, frames: list) -> Path:
    """``folder/seq.json`` with the intrinsics ``k`` and the ``frames`` (returned)."""
    import json

    seq = folder / "seq.json"
    seq.write_text(json.dumps({"intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
                                              "pixel_origin": k.pixel_origin}, "frames": frames}))
    return seq


def cityscapes_root() -> Path:
    root = SHARED_DATA / "cityscapes"
    if not (root / "hamburg_000000_046078").is_dir():
        pytest.skip(f"reference data not available: {root} (the real-frame tests need "
                    "../shared/data/cityscapes)")
    return root


def render_cache() -> Path:
    if not any(RENDER_CACHE.glob("fog_s*_day_mor*.npz")):
        pytest.skip(f"path-traced render cache not available: {RENDER_CACHE} (written by "
                    "scripts/koschmieder_study.py; set FOGSIM_RENDER_CACHE to use another)")
    return RENDER_CACHE


def add_noise(img: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian sensor noise of ``sigma`` 8-bit codes, rounded and clipped."""
    return np.clip(np.rint(img + rng.normal(0.0, sigma, img.shape)), 0, 255).astype(np.uint8)
