"""Hostile arguments to the samplers and the curriculum: one-line FogsimInputError."""

import numpy as np
import pytest

from fogsim.augment import Curriculum, UniformMOR, cmada_curriculum
from fogsim.augment.samplers import FixedBeta
from fogsim.errors import FogsimInputError


@pytest.mark.parametrize("stage", [1.5, 1.0, "1", True, None])
def test_set_stage_refuses_non_integers(stage):
    cur = cmada_curriculum()
    with pytest.raises(FogsimInputError) as e:
        cur.set_stage(stage)
    assert "stage=" in str(e.value) and "\n" not in str(e.value)
    assert cur.stage == 0


def test_set_stage_takes_ints_and_numpy_ints():
    cur = Curriculum([FixedBeta(0.01), FixedBeta(0.02)])
    cur.set_stage(np.int64(1))
    assert cur.stage == 1
    cur.stage = 0
    assert cur.stage == 0


@pytest.mark.parametrize("size", [-1, (2, -1), 1.5, True, "3"])
def test_sample_beta_refuses_bad_sizes(size):
    with pytest.raises(FogsimInputError) as e:
        UniformMOR(150, 600).sample_beta(0, size)
    assert "size=" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("rng", [-1, True, 1.5])
def test_sample_beta_refuses_bad_seeds(rng):
    with pytest.raises(FogsimInputError) as e:
        UniformMOR(150, 600).sample_beta(rng)
    assert "rng=" in str(e.value) and "\n" not in str(e.value)


def test_good_sizes_and_seeds():
    s = UniformMOR(150, 600)
    assert s.sample_beta(0, 0).shape == (0,)
    assert s.sample_beta(0, (2, 3)).shape == (2, 3)
    assert s.sample_beta(np.int64(3), np.int64(2)).shape == (2,)
    assert s.sample_beta(0) == s.sample_beta(np.random.default_rng(0))
