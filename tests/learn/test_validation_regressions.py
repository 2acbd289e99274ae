"""Regressions of the input audit (fogsim.learn.translator): a negative or NaN extinction or
distance, a zero transmittance floor and a model that is not a translator are one-line
FogsimInputErrors naming the parameter."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.learn import translator as T  # noqa: E402
from tests.checks import refused  # noqa: E402


def _refused(fn, name):
    return refused(fn, match=name)


def _parts(beta=0.01, d=10.0):
    g = torch.Generator().manual_seed(0)
    clear = torch.rand(2, 3, 4, 4, generator=g)
    dist = torch.full((2, 1, 4, 4), d) if not torch.is_tensor(d) else d
    beta = torch.full((2,), beta) if not torch.is_tensor(beta) else beta
    return clear, dist, torch.ones(2, 3), torch.zeros(2, 3, 4, 4), beta


@pytest.mark.parametrize("beta, d, name", [
    (torch.tensor([-0.5, 0.01]), 10.0, "beta_per_m"),
    (torch.tensor([float("nan"), 0.01]), 10.0, "beta_per_m"),
    (torch.tensor([float("inf"), 0.01]), 10.0, "beta_per_m"),
    (0.01, -10.0, "distance_m"),
    (0.01, float("nan"), "distance_m"),
])
def test_compose_translation_refuses_unphysical_fog(beta, d, name):
    _refused(lambda: T.compose_translation(*_parts(beta, d)), name)


def test_compose_translation_keeps_zero_fog_and_the_sky():
    clear, d, L, r, _ = _parts()
    out = T.compose_translation(clear, d, L, r, torch.zeros(2))
    assert torch.equal(out.foggy_linear, clear) and float(out.transmittance.max()) == 1.0
    sky = T.compose_translation(clear, torch.full_like(d, float("inf")), L, r, torch.full((2,), 0.01))
    assert float(sky.transmittance.max()) == 0.0
    fog = T.compose_translation(clear, d, L, r, torch.full((2,), 0.01))
    assert 0.0 <= float(fog.transmittance.max()) <= 1.0


@pytest.mark.parametrize("floor", [0, -1, float("nan"), 1.5, "1e-6", True])
def test_defog_with_refuses_a_bad_floor(floor):
    out = T.compose_translation(*_parts())
    _refused(lambda: T.defog_with(out, min_transmittance=floor), "min_transmittance=")


def test_defog_with_inverts_and_takes_numpy_floors():
    parts = _parts()
    out = T.compose_translation(*parts)
    back = T.defog_with(out, min_transmittance=np.float32(1e-6))
    assert torch.allclose(back, parts[0], atol=1e-5)
    _refused(lambda: T.defog_with("not outputs"), "outputs")


@pytest.mark.parametrize("model", ["abc", 3, torch.nn.Linear(2, 2)])
def test_translate_refuses_a_model_that_is_not_a_translator(model):
    _refused(lambda: T.translate(np.zeros((16, 16, 3), np.uint8), 100.0, model=model), "model=")
