"""What the samplers hand out: exactly the listed values, fog stated as the drawing stage
states densities (a curriculum too), and beta_to_mor on values outside its domain."""

import numpy as np
import pytest

from fogsim.augment import Curriculum, DiscreteBeta, DiscreteMOR, FixedBeta, FixedMOR, UniformMOR
from fogsim.errors import FogsimInputError


@pytest.mark.parametrize("values", [[0.02, 0.005, 0.01], [0.003, 0.02, 0.007], [0.1, 0.3, 0.7, 1e-3]])
def test_discrete_beta_draws_exactly_the_listed_values(values):
    draws = DiscreteBeta(values).sample_beta(0, size=400)
    assert set(np.unique(draws).tolist()) == set(values)


def test_curriculum_states_fog_as_its_stage():
    plain = DiscreteMOR([600, 300]).sample_fog(0).stated()
    assert Curriculum([DiscreteMOR([600, 300])]).sample_fog(0).stated() == plain
    assert "mor_m" in plain
    fixed = FixedMOR(150, contrast=0.02)
    assert Curriculum([fixed]).sample_fog(0).stated() == fixed.sample_fog(0).stated()
    cur = Curriculum([FixedMOR(600), DiscreteMOR([300, 150])], cumulative=True)
    cur.set_stage(1)
    for f in cur.sample_fog(1, size=8):
        assert set(f.stated()) == {"type", "mor_m"}
        assert min(abs(f.stated()["mor_m"] - m) for m in (600, 300, 150)) < 1e-9
    mixed = Curriculum([FixedBeta(0.005), DiscreteMOR([300])], cumulative=True)
    mixed.set_stage(1)
    assert all("beta_per_m" in f.stated() for f in mixed.sample_fog(1, size=4))


def test_curriculum_takes_a_generator_and_refuses_negative_milestones():
    assert Curriculum(x for x in [0.01, 0.02]).num_stages == 2
    with pytest.raises(FogsimInputError, match="milestones"):
        Curriculum([0.01, 0.02], [-5])


@pytest.mark.parametrize("bad", [-0.01, float("nan"), np.array([0.01, -1.0]), [np.nan]])
def test_beta_to_mor_refuses_bad_extinctions(bad):
    with pytest.raises(FogsimInputError, match="beta_per_m"):
        UniformMOR(1, 2).beta_to_mor(bad)
