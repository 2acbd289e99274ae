"""The multi-view fit's bootstrap interval (``fit_medium(ci="bootstrap")``, ``fogsim defog --ci``):
the precision of a sequence's density given its points' noise. Independent path-traced renders
of one sequence at 4096 spp read beta 20 points apart (docs/defog.md), which a point estimate
alone did not show."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.estimate.disentangle import fit_medium
from fogsim.physics.fog import Fog
from fogsim.physics.heterogeneous import ExponentialHeightFog
from tests.estimate.conftest import fog_sequence, street_sequence, write_sequence

@pytest.fixture(scope="module")
def clear_views():
    return list(street_sequence(96, 48))


def _foggy(clear_views, medium, noise, seed):
    return fog_sequence(clear_views, medium, noise, seed)


def test_the_interval_is_the_spread_of_independent_noise_and_grows_with_it(clear_views):
    """The interval's width is the fit's spread over independent noise draws (what another render
    of the same sequence would read), and it grows with the noise. It is not the noise's bias: the
    estimates here read up to 4 % high at 4 % noise, as docs/defog.md says."""
    fog = Fog.from_mor(100.0)
    half, spread = {}, {}
    for noise in (0.01, 0.04):
        est, hw = [], []
        for seed in range(4):
            fit = fit_medium(_foggy(clear_views, fog, noise, seed), ci="bootstrap", n_boot=30, rng=seed,
                             colour_tolerance=None)  # noisy views: no texture check
            lo, hi = fit.info["beta_ci95"]
            assert lo <= fit.beta_per_m <= hi and fit.info["n_boot"] == 30
            est.append(np.log(fit.beta_per_m))
            hw.append(np.log(hi / lo) / 2 / 1.96)  # the interval as a standard deviation of ln beta
        half[noise], spread[noise] = float(np.median(hw)), float(np.std(est, ddof=1))
        assert abs(np.exp(np.mean(est)) / fog.sigma_t_per_m - 1) < 0.05
    assert half[0.04] > 2.0 * half[0.01]
    for noise in half:
        assert 1 / 3 < half[noise] / spread[noise] < 3, (half, spread)


def test_the_interval_is_seeded_and_off_by_default(clear_views):
    views = _foggy(clear_views, Fog.from_mor(100.0), 0.02, 0)
    a = fit_medium(views, ci="bootstrap", n_boot=20, rng=3)
    b = fit_medium(views, ci="bootstrap", n_boot=20, rng=3)
    assert a.info["beta_ci95"] == b.info["beta_ci95"]
    plain = fit_medium(views, rng=3)
    assert "beta_ci95" not in plain.info and plain.beta_per_m == a.beta_per_m  # the estimate is the same


def test_height_fog_gets_a_scale_height_interval(clear_views):
    med = ExponentialHeightFog(Fog.from_mor(60.0), scale_height_m=8.0)
    fit = fit_medium(_foggy(clear_views, med, 0.005, 0), medium="height", ci="bootstrap", n_boot=20)
    lo, hi = fit.info["scale_height_ci95"]
    assert lo <= fit.scale_height_m <= hi


def test_bad_interval_options_are_refused(clear_views):
    views = _foggy(clear_views, Fog.from_mor(100.0), 0.01, 0)
    with pytest.raises(FogsimInputError, match="ci='nope'"):
        fit_medium(views, ci="nope")
    with pytest.raises(FogsimInputError, match="n_boot"):
        fit_medium(views, ci="bootstrap", n_boot=3)
    with pytest.raises(FogsimInputError, match="jacobian"):
        fit_medium(views, ci="jacobian")
    one = fit_medium(views[1:2], ci="none")  # one view: estimate_fog's own interval options
    assert one.method == "single_view" and all(np.isnan(one.info["beta_ci95"]))


def test_cli_prints_and_records_the_interval(clear_views, tmp_path, capsys):
    import json
    import warnings

    from fogsim.cli.main import main

    fog = Fog.from_mor(100.0)
    write_sequence(_foggy(clear_views, fog, 0.005, 0), tmp_path)
    argv = ["defog", "--sequence", str(tmp_path / "seq.json"), "--out", str(tmp_path / "o")]
    assert main(argv + ["--ci", "bootstrap", "--n-boot", "20"]) == 0
    out = capsys.readouterr().out
    rec = json.loads((tmp_path / "o" / "fit.json").read_text())
    lo, hi = rec["beta_ci95"]
    assert lo <= rec["beta_per_m"] <= hi and rec["n_boot"] == 20
    assert f"95 % [{lo:.4g}, {hi:.4g}]" in out
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(argv[:-1] + [str(tmp_path / "o2"), "--n-boot", "20"]) == 0  # auto: no interval
    err = capsys.readouterr().err + " ".join(str(w.message) for w in caught)
    assert "--n-boot has no effect" in err
    assert "beta_ci95" not in json.loads((tmp_path / "o2" / "fit.json").read_text())
