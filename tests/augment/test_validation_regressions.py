"""Regressions of the input audit (samplers and curriculum): an explicit rng, clear air, a bad
field, mixed contrasts and non-integer epochs give the right result or a one-line
FogsimInputError naming the parameter."""

import math
import warnings

import numpy as np
import pytest

from fogsim.augment import (
    Curriculum,
    DiscreteBeta,
    DiscreteMOR,
    FixedBeta,
    FixedMOR,
    FogFieldSampler,
    UniformBeta,
    UniformMOR,
    sampler_from_dict,
)
from fogsim.augment._checks import as_generator
from tests.checks import refused


def _refused(fn, name):
    return refused(fn, match=name)


# -- bug 11 / 17: randomness only from an explicit generator or seed ------------------------------

@pytest.mark.parametrize("draw", [
    lambda s: s.sample_beta(), lambda s: s.sample_mor(), lambda s: s.sample_fog(),
    lambda s: s.sample_beta(None, 3),
])
def test_samplers_refuse_a_missing_rng(draw):
    _refused(lambda: draw(UniformMOR(100.0, 200.0)), "rng=None")


def test_field_sampler_refuses_a_missing_rng():
    _refused(lambda: FogFieldSampler(UniformMOR(60.0, 120.0), ["banks"]).sample_fog(), "rng=None")


@pytest.mark.parametrize("rng", [-1, True, np.bool_(True), 1.5, "3", np.random.RandomState(0)])
def test_one_rng_check_refuses_bad_seeds(rng):
    _refused(lambda: as_generator(rng), "rng=")
    _refused(lambda: UniformMOR(100.0, 200.0).sample_beta(rng), "rng=")


def test_seeds_and_generators_draw_the_same():
    s = UniformMOR(100.0, 200.0)
    assert s.sample_beta(np.int64(5), 4).tolist() == s.sample_beta(np.random.default_rng(5), 4).tolist()
    assert as_generator(None, default_seed=0).random() == np.random.default_rng(0).random()


# -- bug 20: clear air has an infinite visibility ---------------------------------------------------

def test_zero_beta_gives_infinite_mor_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert FixedBeta(0).sample_mor(0) == math.inf
        assert FixedBeta(0.0).sample_mor(0, 2).tolist() == [math.inf, math.inf]
        assert UniformBeta(0, 0).sample_mor(0) == math.inf
        assert FixedBeta(0.0).beta_to_mor(np.zeros(3)).tolist() == [math.inf] * 3
        assert FixedBeta(0.0).beta_to_mor(np.float64(0.0)) == math.inf
    assert FixedBeta(0.01).beta_to_mor(0.01) == pytest.approx(math.log(20) / 0.01)


# -- bug 21: bad fields name the field --------------------------------------------------------------

@pytest.mark.parametrize("make, name", [
    (lambda: sampler_from_dict({"type": "FixedBeta", "beta_per_m": "abc"}), "beta_per_m='abc'"),
    (lambda: FixedBeta(None), "beta_per_m=None"),
    (lambda: FixedBeta(True), "beta_per_m=True"),
    (lambda: FixedBeta(0.01, contrast=None), "contrast=None"),
    (lambda: FixedBeta(0.01, contrast="x"), "contrast='x'"),
    (lambda: FixedMOR("150"), "mor_m='150'"),
    (lambda: UniformMOR(None, 200), "low_m=None"),
    (lambda: UniformBeta(0.01, "b"), "high_per_m='b'"),
    (lambda: DiscreteBeta(0.01), "values_per_m=0.01"),
    (lambda: DiscreteBeta([0.01, "x"]), "values_per_m[1]='x'"),
    (lambda: DiscreteBeta([0.01], weights=3), "weights=3"),
    (lambda: DiscreteBeta([0.01, 0.02], weights=[1, None]), "weights[1]=None"),
    (lambda: DiscreteMOR(300.0), "values_m=300.0"),
    (lambda: sampler_from_dict({"type": "DiscreteBeta", "values_per_m": 0.01}), "values_per_m"),
])
def test_bad_fields_are_named(make, name):
    _refused(make, name)


def test_numpy_contrasts_are_accepted():
    assert FixedBeta(0.01, contrast=np.float32(0.05)).contrast == 0.05
    assert UniformMOR(100, 200, contrast=np.float64(0.02)).contrast == 0.02


# -- bug 3: a curriculum reports MOR at one contrast -----------------------------------------------

def test_curriculum_refuses_mixed_contrasts():
    msg = _refused(lambda: Curriculum([UniformMOR(100, 100), UniformMOR(100, 100, contrast=0.02)]),
                   "stages[1]")
    assert "contrast" in msg
    _refused(lambda: sampler_from_dict({"type": "Curriculum", "stages": [
        {"type": "FixedMOR", "mor_m": 100}, {"type": "FixedMOR", "mor_m": 100, "contrast": 0.02}]}),
        "contrast")


def test_curriculum_mor_at_its_stages_contrast():
    cur = Curriculum([UniformMOR(100, 100, contrast=0.02), UniformMOR(50, 50, contrast=0.02)])
    assert cur.contrast == 0.02
    cur.set_stage(1)
    assert cur.sample_mor(0) == pytest.approx(50.0)


# -- bug 22: epochs and stages are integers --------------------------------------------------------

@pytest.mark.parametrize("milestones, name", [([float("nan")], "milestones[0]=nan"),
                                              ([1.5], "milestones[0]=1.5"),
                                              (["x"], "milestones[0]='x'"),
                                              ([True], "milestones[0]=True"),
                                              (3, "milestones=3")])
def test_curriculum_refuses_non_integer_milestones(milestones, name):
    _refused(lambda: Curriculum([0.01, 0.02], milestones), name)


def test_curriculum_takes_numpy_milestones_and_epochs():
    cur = Curriculum([0.01, 0.02], [np.int64(2)])
    assert cur.milestones == (2,)
    assert cur.set_epoch(np.int32(3)) == 1 and cur.set_epoch(0) == 0


@pytest.mark.parametrize("epoch", [float("nan"), 1.5, 2.0, "1", True, None])
def test_set_epoch_refuses_non_integers(epoch):
    cur = Curriculum([0.01, 0.02], [1])
    _refused(lambda: cur.set_epoch(epoch), "epoch=")
    assert cur.stage == 0


@pytest.mark.parametrize("stage", ["x", 1.7, 1.0, None])
def test_curriculum_dict_refuses_non_integer_stages(stage):
    _refused(lambda: sampler_from_dict({"type": "Curriculum", "stages": [0.01, 0.02], "stage": stage}),
             "stage=")


# -- bug 30: FogFieldSampler's specs name the Python parameter -------------------------------------

def test_field_sampler_takes_one_spec_string():
    s = FogFieldSampler(0.01, "banks")
    assert s.specs == ("banks",)
    assert s.sample_fog(0) is not None


@pytest.mark.parametrize("specs, name", [("bnaks", "specs[0]='bnaks'"), (["banks", 3], "specs[1]=3"),
                                         (3, "specs=3"), ([], "specs")])
def test_field_sampler_bad_specs_name_the_parameter(specs, name):
    msg = _refused(lambda: FogFieldSampler(0.01, specs), name)
    assert "--fog-field" not in msg
