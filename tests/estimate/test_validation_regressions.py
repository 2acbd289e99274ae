"""Regressions of the input audit (fogsim.estimate): the function ``defog`` is not hidden by a
submodule, one rng/seed check, contrast thresholds, radiance-scale independence, validated
helpers (distance_bins, global_fit, agreement, fade models) and numpy scalars accepted."""

import inspect
import math
import subprocess
import sys

import numpy as np
import pytest

from fogsim.estimate import (
    agreement,
    default_models,
    distance_bins,
    estimate_fog,
    estimate_fog_directional,
    fade_density,
    global_fit,
)
from tests.estimate.test_directional import _model, view  # noqa: F401  (the fixture)
from tests.checks import refused


def _refused(fn, name):
    return refused(fn, match=name)


def _scene(seed=1):
    rng = np.random.default_rng(seed)
    d = np.tile(np.geomspace(5.0, 300.0, 64), (48, 1))
    J = rng.uniform(0.0, 0.6, (48, 64, 3))
    t = np.exp(-0.02 * d)[..., None]
    return J * t + 0.8 * (1 - t), d, J


# -- bug 2: fogsim.estimate.defog is the function ---------------------------------------------------

def test_defog_is_the_function_not_a_submodule():
    import fogsim.estimate.disentangle as mod  # importing the module must not hide the function
    from fogsim.estimate import defog

    assert inspect.isfunction(defog) and defog is mod.defog
    code = ("import inspect; from fogsim.estimate import defog; assert inspect.isfunction(defog); "
            "import fogsim.estimate as e; assert inspect.isfunction(e.defog)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr


# -- bug 4: the directional fit's contrast -----------------------------------------------------------

@pytest.mark.parametrize("contrast", [2.0, float("nan"), 0.0, 1.0, -0.05, "0.05", None, True])
def test_directional_refuses_a_bad_contrast(view, contrast):
    clear, d, dirs, pix = view
    _refused(lambda: estimate_fog_directional(clear, d, clear, dirs, pixel_angle_rad=pix,
                                              contrast=contrast), "contrast=")


def test_directional_mor_at_its_contrast_and_int_seeds(view):
    clear, d, dirs, pix = view
    foggy = _model(clear, d, dirs, pix, 0.02, 0.87)
    kw = {"pixel_angle_rad": pix, "max_pixels": 2000, "ci": "none"}  # a seeded subsample
    a = estimate_fog_directional(foggy, d, clear, dirs, rng=3, contrast=0.02, **kw)   # bug 17
    b = estimate_fog_directional(foggy, d, clear, dirs, rng=np.random.default_rng(3),
                                 contrast=np.float32(0.02), **kw)
    assert a.beta_per_m == b.beta_per_m
    assert a.mor_m == pytest.approx(-math.log(0.02) / a.beta_per_m) and a.mor_m > 0


@pytest.mark.parametrize("rng", [-1, True, 1.5, "x"])
def test_directional_refuses_bad_seeds(view, rng):
    clear, d, dirs, pix = view
    _refused(lambda: estimate_fog_directional(clear, d, clear, dirs, pixel_angle_rad=pix, rng=rng),
             "rng=")


# -- bug 17: estimate_fog's seeds ---------------------------------------------------------------------

@pytest.mark.parametrize("rng", [-1, True, np.bool_(False), 1.5, "x"])
def test_estimate_fog_refuses_bad_seeds(rng):
    I, d, J = _scene()
    _refused(lambda: estimate_fog(I, d, clear=J, rng=rng), "rng=")


def test_estimate_fog_numpy_seed_equals_generator():
    I, d, J = _scene()
    a = estimate_fog(I, d, clear=J, rng=np.int64(4), n_boot=20)
    b = estimate_fog(I, d, clear=J, rng=np.random.default_rng(4), n_boot=20)
    assert a.beta_ci95 == b.beta_ci95


# -- bug 8: any radiance scale ----------------------------------------------------------------------

@pytest.mark.parametrize("with_clear", [True, False])
def test_estimate_fog_does_not_depend_on_the_radiance_scale(with_clear):
    I, d, J = _scene()
    ref = estimate_fog(I, d, clear=J if with_clear else None, ci="none")
    for k in (1e-15, 1e-12, 1e6):
        e = estimate_fog(I * k, d, clear=J * k if with_clear else None, ci="none")
        assert e.beta_per_m == pytest.approx(ref.beta_per_m, rel=1e-6), k
        assert np.asarray(e.airlight_rgb) / k == pytest.approx(np.asarray(ref.airlight_rgb), rel=1e-5)
    assert ref.beta_per_m == pytest.approx(0.02, rel=0.05)


def test_black_foggy_image_is_flagged_at_any_scale():
    _, d, J = _scene()
    for k in (1e-12, 1.0, 1e6):
        e = estimate_fog(np.zeros_like(J), d, clear=J * k, ci="none")
        assert "airlight_negative" in e.flags, k
    assert "airlight_negative" not in estimate_fog(*_scene()[:2], clear=_scene()[2] * 1e-12, ci="none").flags


def test_global_fit_does_not_depend_on_the_scale():
    I, d, J = _scene()
    i, j, dd = I.reshape(-1, 3), J.reshape(-1, 3), d.reshape(-1)
    beta, A, _ = global_fit(i, j, dd)
    for k in (1e-12, 1e6):
        bk, Ak, _ = global_fit(i * k, j * k, dd)
        assert bk == pytest.approx(beta, rel=1e-6) and Ak / k == pytest.approx(A, rel=1e-6)


# -- bug 18 / 19: the helpers validate their input -------------------------------------------------

@pytest.mark.parametrize("call, name", [
    (lambda: distance_bins(np.linspace(0, 10, 100)), "d:"),
    (lambda: distance_bins(np.linspace(-1, 10, 100)), "d:"),
    (lambda: distance_bins(np.array([1.0, np.nan, 3.0])), "d:"),
    (lambda: distance_bins(np.array([1.0, np.inf])), "d:"),
    (lambda: distance_bins(np.ones((2, 3))), "d:"),
    (lambda: distance_bins(np.linspace(1, 10, 100), ratio=1.0), "ratio="),
    (lambda: distance_bins(np.linspace(1, 10, 100), ratio=float("nan")), "ratio="),
    (lambda: distance_bins(np.linspace(1, 10, 100), min_pixels=0), "min_pixels="),
    (lambda: distance_bins(np.linspace(1, 10, 100), max_bins=1.5), "max_bins="),
    (lambda: global_fit(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)), "I:"),
    (lambda: global_fit(np.ones((10, 3)), np.ones((10, 3)), np.full(10, np.nan)), "d:"),
    (lambda: global_fit(np.ones((10, 3)), np.ones((10, 3)), np.zeros(10)), "d:"),
    (lambda: global_fit(np.ones((10, 3)), np.ones((9, 3)), np.ones(10)), "J (9, 3)"),
    (lambda: global_fit(np.ones((10, 3)), np.ones((10, 3)), np.ones(9)), "d (9,)"),
    (lambda: global_fit(np.ones((10, 2)), np.ones((10, 2)), np.ones(10)), "I:"),
    (lambda: global_fit(np.full((10, 3), np.nan), np.ones((10, 3)), np.ones(10)), "I:"),
])
def test_helpers_refuse_bad_input(call, name):
    _refused(call, name)


def test_distance_bins_still_bins():
    assert distance_bins(np.zeros(0)) == []
    assert [len(b) for b in distance_bins(np.linspace(10.0, 100.0, 1000), ratio=np.float32(1.5),
                                          min_pixels=np.int64(50))] == \
        [len(b) for b in distance_bins(np.linspace(10.0, 100.0, 1000), ratio=1.5, min_pixels=50)]


# -- bug 25: agreement ----------------------------------------------------------------------------

JUDGED = [{"left": "a", "right": "b", "choice": "left"}, {"left": "b", "right": "c", "choice": "left"}]


@pytest.mark.parametrize("level", [1.5, 0, 1, -0.5, float("nan"), "0.95", True])
def test_agreement_refuses_a_bad_level(level):
    _refused(lambda: agreement(JUDGED, {"a": 3, "b": 2, "c": 1}, level=level), "level=")


@pytest.mark.parametrize("scores, name", [({"a": "3", "b": 2, "c": 1}, "scores['a']"),
                                          ({"a": 3, "b": True, "c": 1}, "scores['b']"),
                                          ([1, 2, 3], "scores")])
def test_agreement_refuses_non_numeric_scores(scores, name):
    _refused(lambda: agreement(JUDGED, scores), name)


def test_agreement_takes_numpy_scores_and_non_finite_as_unscored():
    r = agreement(JUDGED, {"a": np.float32(3), "b": np.int64(2), "c": 1.0}, level=np.float64(0.9))
    assert r["concordant"] == 2 and r["level"] == 0.9
    assert agreement(JUDGED, {"a": float("nan"), "b": 2, "c": math.inf})["unscored"] == 2


# -- bug 29: fade_density's models -------------------------------------------------------------------

@pytest.mark.parametrize("models", [default_models() + default_models()[:1], "ab",
                                    (default_models()[0], 3), 5])
def test_fade_refuses_bad_models(models):
    img = np.random.default_rng(0).integers(0, 256, (64, 96, 3), dtype=np.uint8)
    _refused(lambda: fade_density(img, models=models), "models:")


# -- bug 30: numpy scalars are numbers ---------------------------------------------------------------

def test_estimate_fog_takes_numpy_scalars():
    I, d, _ = _scene()
    a = estimate_fog(I, d, ci="none", percentile=2.0, bin_ratio=1.2, max_bins=48, above_weight=0.1)
    b = estimate_fog(I, d, ci="none", percentile=np.float32(2.0), bin_ratio=np.float64(1.2),
                     max_bins=np.int64(48), above_weight=np.float32(0.1))
    assert b.beta_per_m == pytest.approx(a.beta_per_m, rel=1e-6)
    _refused(lambda: estimate_fog(I, d, percentile=True), "percentile=")
    _refused(lambda: estimate_fog(I, d, max_bins=True), "max_bins=")


def test_estimate_mor_cnn_takes_numpy_scalars():
    pytest.importorskip("torch")
    from fogsim.estimate import estimate_mor_cnn

    img = np.random.default_rng(0).integers(0, 256, (2, 64, 128, 3), dtype=np.uint8)
    a = estimate_mor_cnn(img, level=0.9, batch_size=1)
    b = estimate_mor_cnn(img, level=np.float32(0.9), batch_size=np.int64(1))
    assert np.allclose(a.mor_m, b.mor_m) and b.level == pytest.approx(0.9)
    _refused(lambda: estimate_mor_cnn(img, level=True), "level=")
    _refused(lambda: estimate_mor_cnn(img, batch_size=True), "batch_size=")
