"""Per-pixel variance / standard error of path-traced views, the denoiser's feature images, and
OIDN denoising (``fogsim[denoise]``)."""

from __future__ import annotations

import builtins
import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mitsuba")

from fogsim.errors import FogsimDependencyError  # noqa: E402
from fogsim.physics.fog import Fog  # noqa: E402
from fogsim.render import HomogeneousFog, render_view, write_view  # noqa: E402
from fogsim.render import _mitsuba  # noqa: E402
from fogsim.render import denoise as D  # noqa: E402
from fogsim.scene import default_intrinsics, generate_street_scene  # noqa: E402

from .test_furnace import furnace_scene  # noqa: E402

W, H = 16, 8


def _variants() -> list:
    llvm = pytest.param("llvm_ad_rgb", marks=pytest.mark.skipif(
        not _mitsuba.llvm_available(), reason="llvm_ad_rgb does not work here"))
    return ["scalar_rgb", llvm]


def _furnace(spp: int, variant: str, medium=None, seed: int = 2):
    return render_view(furnace_scene(), default_intrinsics(W, H), width=W, height=H, spp=spp,
                       seed=seed, medium=medium, variant=variant)


def _absorbing_fog() -> HomogeneousFog:
    # furnace sky and ground, fog that absorbs 20 % per scattering: bounded, positive variance
    return HomogeneousFog(Fog.from_beta(0.3, albedo=0.8, hg_g=0.87), top_m=10.0, extent_m=10.0)


@pytest.mark.parametrize("variant", _variants())
def test_variance_is_zero_where_exact_and_positive_in_fog(variant):
    clear = _furnace(16, variant)
    assert clear.variance.shape == (H, W, 3) and clear.variance.dtype == np.float32
    sky = ~np.isfinite(clear.distance_m)
    assert sky.any()
    # every sample of a pixel that sees the uniform sky is the sky's radiance: variance 0
    scale = float(clear.radiance_linear[sky].mean()) ** 2
    assert float(np.abs(clear.variance[sky]).max()) <= 1e-12 * scale
    assert clear.variance_dof == (15 if variant == "llvm_ad_rgb" else 7)
    fog = _furnace(16, variant, _absorbing_fog())
    assert (fog.variance > 0).mean() > 0.99
    assert np.isfinite(fog.standard_error).all()
    np.testing.assert_allclose(fog.standard_error, np.sqrt(fog.variance / 16), rtol=1e-6)
    assert 0 < fog.mean_relative_standard_error <= 1


@pytest.mark.parametrize("variant", _variants())
def test_standard_error_shrinks_like_one_over_sqrt_spp(variant):
    a = _furnace(16, variant, _absorbing_fog()).standard_error.astype(np.float64)
    b = _furnace(64, variant, _absorbing_fog(), seed=3).standard_error.astype(np.float64)
    ratio = a.mean() / b.mean()
    assert 1.75 < ratio < 2.3, ratio  # expected 2 (measured ~2.0 for both variants)


def test_spp_one_has_no_variance_estimate():
    r = _furnace(1, "scalar_rgb", _absorbing_fog())
    assert r.variance_dof == 0 and np.isnan(r.variance).all()
    assert np.isnan(r.mean_relative_standard_error)


def test_variance_is_bit_identical_across_threads():
    if not _mitsuba.llvm_available():
        pytest.skip("llvm_ad_rgb does not work here")
    import drjit as dr

    n = dr.thread_count()
    try:
        out = [render_view(furnace_scene(), default_intrinsics(W, H), width=W, height=H, spp=3,
                           seed=4, medium=_absorbing_fog(), variant="llvm_ad_rgb", threads=t,
                           samples_per_pass=200).variance.tobytes() for t in (1, 2)]
    finally:
        dr.set_thread_count(n)
    assert out[0] == out[1]


@pytest.fixture(scope="module")
def street():
    return generate_street_scene(0, length_m=60.0)


def _street_fog(street) -> HomogeneousFog:
    return HomogeneousFog(Fog.from_mor(150.0), top_m=60.0, extent_m=300.0,
                          center_xy_m=tuple(street.camera.position_m[:2]))


def test_feature_buffers(street):
    w, h = 32, 16
    k = default_intrinsics(w, h)
    alb, nrm = D.feature_buffers(street, k, street.camera, w, h)
    assert alb.shape == nrm.shape == (h, w, 3) and alb.dtype == nrm.dtype == np.float32
    assert alb.min() >= 0 and alb.max() <= 1 and np.abs(nrm).max() <= 1
    again = D.feature_buffers(street, k, street.camera, w, h)
    assert np.array_equal(alb, again[0]) and np.array_equal(nrm, again[1])
    from fogsim.render import surface_aovs

    dist, _, _ = surface_aovs(street, k, street.camera, w, h)
    sky = ~np.isfinite(dist)
    assert sky.any() and not sky.all()
    # one ray per pixel (its centre, as surface_aovs): sky is albedo 0 and the null normal
    a1, n1 = D.feature_buffers(street, k, street.camera, w, h, subpixels=1)
    assert np.abs(a1[sky]).max() == 0 and np.abs(n1[sky]).max() == 0
    assert (np.linalg.norm(n1[~sky], axis=1) > 0.99).all()
    # in fog: sky pixels show the fog (albedo 1, it does not absorb) in front of the sky (0),
    # albedo 1 - T; surfaces fade into the fog and their normals to 0 with distance
    fog = _street_fog(street)
    fa1, _ = D.feature_buffers(street, k, street.camera, w, h, medium=fog, subpixels=1)
    dirs, _ = street.camera.pixel_rays(k, w, h)
    t = D.fog_transmittance(fog, street.camera.position_m, dirs.reshape(-1, 3), dist.reshape(-1))
    t = t.reshape(h, w)
    assert 0 < t[sky].min() and t[sky].max() < 1
    np.testing.assert_allclose(fa1[sky], np.repeat((1 - t[sky])[:, None], 3, axis=1), atol=1e-6)
    falb, fnrm = D.feature_buffers(street, k, street.camera, w, h, medium=_street_fog(street))
    near, far = dist < 20, np.isfinite(dist) & (dist > 100)
    if near.any() and far.any():
        ln = np.linalg.norm(fnrm, axis=2)
        assert ln[near].mean() > ln[far].mean()


def test_fog_transmittance_is_beer_lambert():
    med = HomogeneousFog(Fog.from_beta(0.01), top_m=100.0, extent_m=1000.0)
    d = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    t = D.fog_transmittance(med, (0.0, 0.0, 10.0), d, np.array([50.0, np.inf]))
    np.testing.assert_allclose(t, np.exp([-0.5, -0.9]), rtol=1e-9)


def test_denoising_a_low_spp_fog_render_moves_it_towards_the_converged_one(street):
    pytest.importorskip("pyoidn")
    w, h = 64, 32
    k = default_intrinsics(w, h)
    fog = _street_fog(street)
    ref = render_view(street, k, width=w, height=h, spp=512, seed=99, medium=fog).radiance_linear
    low = render_view(street, k, width=w, height=h, spp=4, seed=1, medium=fog, denoise=True)
    assert low.albedo.shape == low.normal.shape == low.radiance_denoised.shape == (h, w, 3)

    def rmse(a):
        return float(np.sqrt(np.mean((np.asarray(a, np.float64) - ref) ** 2)))

    raw, den = rmse(low.radiance_linear), rmse(low.radiance_denoised)
    # measured 0.19 raw vs 0.03 denoised (reference at 1024 spp); the reference's own noise
    # puts a floor of ~0.02 under both
    assert den < 0.5 * raw, (raw, den)
    # the raw radiance is untouched; the denoised one is a different (biased) image
    again = render_view(street, k, width=w, height=h, spp=4, seed=1, medium=fog)
    assert np.array_equal(again.radiance_linear, low.radiance_linear)
    # without features OIDN still helps, with features at least as well (in clear air better)
    assert rmse(D.denoise(low.radiance_linear)) < raw


def test_denoise_checks_its_input():
    pytest.importorskip("pyoidn")
    from fogsim.errors import FogsimInputError

    x = np.ones((4, 4, 3), np.float32)
    with pytest.raises(FogsimInputError, match="albedo"):
        D.denoise(x, normal=x)
    with pytest.raises(FogsimInputError, match="quality"):
        D.denoise(x, quality="best")
    with pytest.raises(FogsimInputError, match="expected an"):
        D.denoise(x[..., 0])
    with pytest.raises(FogsimInputError, match=">= 0"):
        D.denoise(-x)


def test_missing_pyoidn_says_what_to_install(monkeypatch, street):
    real = builtins.__import__

    def fake(name, *a, **kw):
        if name == "pyoidn" or name.startswith("pyoidn."):
            raise ImportError("No module named 'pyoidn'")
        return real(name, *a, **kw)

    monkeypatch.delitem(sys.modules, "pyoidn", raising=False)
    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(FogsimDependencyError, match=r"pip install 'fogsim\[denoise\]'"):
        D.denoise(np.ones((4, 4, 3), np.float32))
    with pytest.raises(FogsimDependencyError, match="denoise"):
        render_view(street, width=8, height=4, spp=1, denoise=True)


def test_core_does_not_import_pyoidn():
    code = ("import sys, fogsim, fogsim.render, fogsim.render.denoise, fogsim.render.render, "
            "fogsim.datasets.render; print('pyoidn' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_write_view_writes_stderr_and_denoised(tmp_path, street):
    pytest.importorskip("pyoidn")
    import OpenEXR

    r = render_view(street, default_intrinsics(W, H), width=W, height=H, spp=4, seed=1,
                    medium=_street_fog(street), denoise=True)
    paths = write_view(r, tmp_path, "v")
    for key in ("stderr", "denoised_radiance", "denoised_png", "radiance", "png"):
        assert paths[key].is_file(), key
    with OpenEXR.File(str(paths["stderr"])) as f:
        ch = f.channels()
        se = ch["RGB"].pixels if "RGB" in ch else np.stack([ch[c].pixels for c in "RGB"], axis=-1)
    np.testing.assert_array_equal(np.asarray(se, np.float32), r.standard_error)


def test_render_cli_denoise_writes_the_files(tmp_path, capsys):
    pytest.importorskip("pyoidn")
    from fogsim.cli.main import main
    from fogsim.datasets.manifest import Manifest

    argv = ["render", "--scenes", "1", "--mor", "150", "--lighting", "day", "--spp", "2",
            "--size", "32x16", "--seed", "5", "--denoise", "-o", str(tmp_path), "--no-progress"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rendered"] == 1
    rec = Manifest(tmp_path / "manifest.jsonl").load()["street_day_000000_000000"]
    assert rec["denoised"] is True and rec["params"]["denoise"] is True
    assert set(rec["rel_stderr"]) == {"clear", "mor_150"}
    assert all(0 < v <= 1 for v in rec["rel_stderr"].values())
    outs = rec["outputs"]
    assert len(outs) == 8 + 3 + 2 + 2  # raw frame + fog level + denoised clear + denoised fog
    assert all((tmp_path / o).is_file() for o in outs)
    fid = "street_day_000000_000000"
    for rel in (f"leftImg8bit_denoised/train/street_day/{fid}_leftImg8bit_denoised.png",
                f"leftImg8bitHDR_foggy_denoised/train/street_day/{fid}_leftImg8bit_foggy_mor_150_denoised.exr",
                f"leftImg8bit_foggy/train/street_day/{fid}_leftImg8bit_foggy_mor_150.png",
                f"stderr/train/street_day/{fid}_leftImg8bit_foggy_mor_150_stderr.exr"):
        assert rel in outs
