"""Audit 23, fogsim.estimate.disentangle / fogsim defog: the multi-view fit does not depend on the
images' brightness scale, fit.json records the PNGs' encoding scale, the --help examples run
without their own warning, refog refuses a NaN transmittance."""

from __future__ import annotations

import dataclasses
import json
import math
import shlex
import warnings

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.estimate.disentangle import _BETA_GRID, View, defog, fit_medium, refog
from fogsim.physics.fog import Fog
from tests.estimate.conftest import A_TRUE, fog_sequence, street_sequence


@pytest.fixture(scope="module")
def clear_views():
    return list(street_sequence(128, 64))


def _between_grid_nodes() -> Fog:
    """A density half-way (in log) between two nodes of the fit's start grid (MOR ~95 m): a fit
    that stops at its start reads a grid node, ~7 % off."""
    i = int(np.searchsorted(_BETA_GRID, 0.03))
    return Fog(sigma_t_per_m=math.sqrt(_BETA_GRID[i - 1] * _BETA_GRID[i]))


def _scaled(views, s):
    return [dataclasses.replace(v, image=np.asarray(v.image) * s) for v in views]


def test_multi_view_fit_does_not_depend_on_the_image_scale(clear_views):
    fog = _between_grid_nodes()
    views = fog_sequence(clear_views, fog)  # noise-free
    fits = {s: fit_medium(_scaled(views, s), n_points=1500) for s in (1.0, 1e-6, 1e6)}
    base = fits[1.0]
    assert base.beta_per_m == pytest.approx(fog.sigma_t_per_m, rel=0.02)
    for s, fit in fits.items():
        # before: x 1e-6 stopped the refinement at the start grid (beta -6.9 %, no flag)
        assert fit.beta_per_m == pytest.approx(base.beta_per_m, rel=1e-5), s
        assert np.asarray(fit.airlight_rgb) / s == pytest.approx(np.asarray(base.airlight_rgb), rel=1e-5)
        assert fit.residual_rms / s == pytest.approx(base.residual_rms, rel=1e-3, abs=1e-9)
        assert fit.info["points_rejected"] == base.info["points_rejected"] > 0  # trimming at any scale
        assert fit.info["flags"] == []


def test_known_airlight_is_scaled_with_the_images(clear_views):
    fog = _between_grid_nodes()
    views = fog_sequence(clear_views, fog)
    s = 2.0 ** -40  # a power of two: the normalised fit is the same bit for bit
    a = fit_medium(views, airlight=A_TRUE, n_points=1500)
    b = fit_medium(_scaled(views, s), airlight=A_TRUE * s, n_points=1500)
    assert b.beta_per_m == a.beta_per_m
    assert np.asarray(b.airlight_rgb) == pytest.approx(A_TRUE * s, rel=1e-12)
    assert a.beta_per_m == pytest.approx(fog.sigma_t_per_m, rel=0.02)


def _one_image(clear_views, tmp_path):
    """The middle view in fog (MOR 100 m) as an 8-bit sRGB PNG and as linear .npy, with its ray
    distance (0: sky) and z-depth; returns the folder's paths."""
    from fogsim.camera.geometry import distance_to_z_depth
    from fogsim.camera.intrinsics import Intrinsics
    from fogsim.io.images import write_image
    from fogsim.physics.color import linear_to_srgb

    v = fog_sequence(clear_views, Fog.from_mor(100.0))[1]
    img = np.asarray(v.image)
    write_image(tmp_path / "foggy.png",
                np.clip(np.rint(linear_to_srgb(np.clip(img, 0, 1)) * 255), 0, 255).astype(np.uint8))
    np.save(tmp_path / "foggy.npy", (img * 3.7).astype(np.float32))  # another, arbitrary scale
    d = np.asarray(v.distance_m, np.float64)
    np.save(tmp_path / "dist.npy", np.where(np.isfinite(d), d, 0.0))
    k = Intrinsics(fx=1000, fy=1000, cx=512, cy=256)
    z = distance_to_z_depth(np.where(np.isfinite(d), d, 1.0), k)
    np.save(tmp_path / "z.npy", np.where(np.isfinite(d), z, 0.0))
    return v


def test_fit_json_records_the_encode_scale_of_the_pngs(clear_views, tmp_path):
    from fogsim.cli.main import main
    from fogsim.io.images import read_image_raw
    from fogsim.physics.color import srgb_to_linear

    _one_image(clear_views, tmp_path)
    dist = ["--depth", str(tmp_path / "dist.npy"), "--depth-kind", "distance"]
    dist += ["--ci", "none"]  # no interval: faster
    assert main(["defog", str(tmp_path / "foggy.png"), *dist, "-o", str(tmp_path / "o8")]) == 0
    rec8 = json.loads((tmp_path / "o8" / "fit.json").read_text())
    assert rec8["encode_scale"] == 1.0  # sRGB frames: their own exposure
    assert main(["defog", str(tmp_path / "foggy.npy"), *dist, "-o", str(tmp_path / "ol")]) == 0
    rec = json.loads((tmp_path / "ol" / "fit.json").read_text())
    assert rec["encode_scale"] == pytest.approx(0.9 / max(rec["airlight_rgb"]), rel=1e-12)
    # the written clear PNG is sRGB(encode_scale x the linear clear scene): decoded and divided
    # it is defog()'s linear result with the fit fit.json states
    lin = np.load(tmp_path / "foggy.npy").astype(np.float64)
    d = np.load(tmp_path / "dist.npy")
    r = clear_views[1][1]
    res = defog(View(lin, np.where(d > 0, d, np.inf), r.intrinsics, r.pose),
                Fog(sigma_t_per_m=rec["beta_per_m"]), airlight=rec["airlight_rgb"])
    png = read_image_raw(tmp_path / "ol" / "foggy_clear.png").astype(np.float64) / 255.0
    valid = read_image_raw(tmp_path / "ol" / "foggy_valid.png") > 0
    back = srgb_to_linear(png) / rec["encode_scale"]
    unclipped = valid & (png < 0.99).all(-1) & (png > 0.05).all(-1)
    assert unclipped.mean() > 0.3
    rel = np.abs(back[unclipped] - res.clear_linear[unclipped]) / res.clear_linear[unclipped]
    assert np.median(rel) < 0.01  # 8-bit quantisation only


def _epilog_one_image_examples() -> list[list[str]]:
    from fogsim.cli.defog_cmd import EPILOG

    text = EPILOG.replace("\\\n", " ")  # continuation lines
    out = []
    for line in text.splitlines():
        line = line.split("#")[0].strip()
        if line.startswith("fogsim defog foggy.png"):
            out.append(shlex.split(line)[1:])
    return out


def test_help_one_image_examples_run_without_their_own_warning(clear_views, tmp_path, monkeypatch, capsys):
    from fogsim.cli.main import main

    _one_image(clear_views, tmp_path)
    monkeypatch.chdir(tmp_path)
    examples = _epilog_one_image_examples()
    assert len(examples) >= 1
    for i, argv in enumerate(examples):
        argv = [f"out{i}" if a == "defogged/" else a for a in argv] + ["--ci", "none"]  # faster
        capsys.readouterr()
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            assert main(argv) == 0, argv
        # fogsim's CLI prints each warning as one stderr line (before: "--intrinsics has no
        # effect with --depth-kind distance on one IMAGE" from the example itself)
        err = capsys.readouterr().err
        assert "no effect" not in err and "not used" not in err, (argv, err)
        assert (tmp_path / f"out{i}" / "fit.json").is_file()


def test_refog_refuses_a_nan_transmittance():
    j = np.full((4, 5, 3), 0.3)
    t = np.full((4, 5), 0.5)
    t[1, 2] = np.nan
    with pytest.raises(FogsimInputError, match=r"^transmittance: expected finite values in \[0, 1\]$"):
        refog(j, t, [0.8, 0.8, 0.8])
    good = np.full((4, 5), 0.5)
    with pytest.raises(FogsimInputError, match=r"^transmittance_in: expected finite values in \[0, 1\]$"):
        refog(j, good, [0.8, 0.8, 0.8], foggy_linear=np.full((4, 5, 3), 0.5), transmittance_in=t)
    assert np.isfinite(refog(j, good, [0.8, 0.8, 0.8])).all()
