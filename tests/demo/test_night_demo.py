"""The demo's night part: plain 2-D model vs night model (vs path-traced truth with Mitsuba)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from fogsim.demo.night_demo import night_part
from fogsim.io.images import read_rgb
from fogsim.physics.color import srgb_to_linear


def _lum(path) -> float:
    x = srgb_to_linear(read_rgb(path).astype(np.float64) / 255.0)
    return float((x @ np.array([0.2126, 0.7152, 0.0722])).mean())


def test_night_model_lights_the_fog_beyond_the_plain_veil(tmp_path):
    secs, rows = night_part(tmp_path, seed=0, width=128, height=64, path_traced=False, log=lambda s: None)
    sec, cam_sec = secs
    assert sec.numbers["lights"] > 0
    # the density read back from the night image: the fit with the lights finds the demo's MOR
    mor = sec.numbers["mor_m"]
    assert abs(sec.numbers["mor_estimated_with_lights_m"] / mor - 1) < 0.1
    assert abs(sec.numbers["mor_estimated_with_lights_m"] / mor - 1) < abs(
        sec.numbers["mor_estimated_without_lights_m"] / mor - 1)
    # the camera part: the same frame through the ideal, automotive and phone cameras
    assert len(cam_sec.images) == 3 and len(rows[1][0]) == 3
    ideal, auto = (read_rgb(tmp_path / f"night/camera_{n}.png").astype(np.float64)
                   for n in ("ideal", "automotive"))
    from fogsim.camera.camera_model import camera_preset

    auto_cam = camera_preset("automotive")  # a dark frame: the gain goes up
    assert cam_sec.numbers["automotive_iso"] > auto_cam.sensor.base_iso
    # sensor noise: neighbouring pixels of the automotive capture differ more than the ideal's
    assert np.abs(np.diff(auto, axis=1)).mean() > np.abs(np.diff(ideal, axis=1)).mean()
    for _, rel in sec.images:
        assert (tmp_path / rel).is_file(), rel
    clear, plain, night = (_lum(tmp_path / f"night/{n}.png") for n in ("clear", "plain_asm", "night_model"))
    # the plain model veils the street with one airlight (the clear image's brightest sky-like
    # pixels); the lamps' and headlights' in-scattered light makes the night model much brighter
    assert clear > 0 and plain > 0
    assert night > plain * 1.5
    assert len(rows[0][0]) == len(rows[0][1]) == 3


@pytest.mark.skipif(importlib.util.find_spec("mitsuba") is None, reason="needs fogsim[mitsuba]")
def test_night_model_is_nearer_the_path_traced_truth_than_the_plain_model(tmp_path):
    _secs, rows = night_part(tmp_path, seed=0, width=64, height=32, path_traced=True, pt_width=64,
                            pt_height=32, spp=16, log=lambda s: None)
    truth = _lum(tmp_path / "night/path_traced.png")
    plain = _lum(tmp_path / "night/plain_asm.png")
    night = _lum(tmp_path / "night/night_model.png")
    assert abs(night - truth) < abs(plain - truth)
    assert len(rows[0][0]) == 4
