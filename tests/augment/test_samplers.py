"""Torch-free fog-density samplers and curricula."""

from __future__ import annotations

import math
import multiprocessing
import pickle
import subprocess
import sys

import numpy as np
import pytest

from fogsim.augment import (
    Curriculum, DiscreteBeta, DiscreteMOR, FixedBeta, FixedMOR, LogUniformBeta, UniformBeta,
    UniformMOR, as_density_sampler, cmada_curriculum, foggy_cityscapes,
)
from fogsim.errors import FogsimInputError

N = 20_000


def test_uniform_mor_is_uniform_in_mor():
    s = UniformMOR(150.0, 600.0)
    mor = s.sample_mor(np.random.default_rng(0), N)
    assert mor.min() >= 150.0 and mor.max() <= 600.0
    assert mor.mean() == pytest.approx(375.0, rel=0.01)
    beta = s.sample_beta(np.random.default_rng(0), N)
    assert np.allclose(beta * mor, math.log(20.0))


def test_log_uniform_beta_is_uniform_in_log_beta():
    lb = np.log(LogUniformBeta(0.002, 0.05).sample_beta(1, N))
    assert lb.min() >= math.log(0.002) - 1e-12 and lb.max() <= math.log(0.05) + 1e-12
    assert np.histogram(lb, bins=5)[0].min() > N / 5 * 0.9


def test_discrete_and_fixed():
    b = foggy_cityscapes().sample_beta(2, N)
    vals, counts = np.unique(b, return_counts=True)
    assert vals.tolist() == [0.005, 0.01, 0.02] and counts.min() > N / 3 * 0.93
    w = DiscreteBeta([0.01, 0.03], weights=[1, 3]).sample_beta(3, N)
    assert (w == 0.03).mean() == pytest.approx(0.75, abs=0.02)
    assert DiscreteMOR([300.0]).sample_mor(0) == pytest.approx(300.0)
    assert FixedMOR(150.0).sample_beta(0) == pytest.approx(math.log(20) / 150.0)
    assert FixedMOR(150.0, contrast=0.02).sample_beta(0) == pytest.approx(-math.log(0.02) / 150.0)
    assert np.all(FixedBeta(0.02).sample_beta(0, 5) == 0.02)
    assert 0.01 <= UniformBeta(0.01, 0.02).sample_beta(0) <= 0.02
    assert isinstance(FixedBeta(0.01).sample_beta(0), float)


def test_seeding_is_reproducible():
    s = UniformMOR(50, 500)
    assert np.array_equal(s.sample_beta(7, 10), s.sample_beta(np.random.default_rng(7), 10))


def test_as_density_sampler_specs():
    assert as_density_sampler(0.01).sample_beta(0) == 0.01
    assert as_density_sampler("dense").sample_beta(0) == 0.02
    assert as_density_sampler("foggy_cityscapes").config()["values_per_m"] == [0.005, 0.01, 0.02]
    s = UniformMOR(1, 2)
    assert as_density_sampler(s) is s


@pytest.mark.parametrize("bad", [
    lambda: UniformMOR(0, 100), lambda: UniformMOR(200, 100), lambda: LogUniformBeta(-1, 1),
    lambda: DiscreteBeta([]), lambda: DiscreteBeta([0.01, 0.02], weights=[1]),
    lambda: FixedBeta(float("nan")), lambda: FixedMOR(150, contrast=2),
    lambda: as_density_sampler("thick"), lambda: as_density_sampler(True),
    lambda: UniformMOR(1, 2).sample_beta("seed"),
])
def test_bad_specs_raise_one_line(bad):
    with pytest.raises(FogsimInputError) as ei:
        bad()
    assert "\n" not in str(ei.value)


def test_cmada_curriculum_stages_and_milestones():
    cur = cmada_curriculum(milestones=[5, 10])
    assert [cur.set_epoch(e) for e in (0, 4, 5, 9, 10, 99)] == [0, 0, 1, 1, 2, 2]
    cur.set_stage(0)
    assert cur.sample_beta(0) == 0.005
    assert cur.advance() == 1 and cur.sample_beta(0) == 0.01
    cur.stage = 2
    assert np.all(cur.sample_beta(0, 4) == 0.02)
    assert cur.advance() == 2
    assert cur.config()["stage"] == 2
    with pytest.raises(FogsimInputError):
        cur.set_stage(3)
    with pytest.raises(FogsimInputError):
        Curriculum([0.005, 0.01], milestones=[3, 4])
    with pytest.raises(FogsimInputError):
        Curriculum([0.005]).set_epoch(1)


def test_cumulative_curriculum_replays_earlier_stages():
    cur = Curriculum([0.005, 0.01, 0.02], cumulative=True)
    assert np.all(cur.sample_beta(0, 100) == 0.005)
    cur.set_stage(2)
    vals, counts = np.unique(cur.sample_beta(0, N), return_counts=True)
    assert vals.tolist() == [0.005, 0.01, 0.02] and counts.min() > N / 3 * 0.93
    cur2 = Curriculum([UniformMOR(500, 600), UniformMOR(100, 200)], cumulative=True)
    cur2.set_stage(1)
    mor = cur2.sample_mor(1, N)
    assert ((mor >= 100) & (mor <= 200) | (mor >= 500) & (mor <= 600)).all()


def _worker_reads_stage(cur, q):
    q.put(cur.stage)


def test_shared_curriculum_is_seen_by_a_spawned_worker():
    ctx = multiprocessing.get_context("spawn")
    cur = cmada_curriculum(shared=True)
    q = ctx.Queue()
    cur.set_stage(2)  # changed after creation, before the worker starts
    proc = ctx.Process(target=_worker_reads_stage, args=(cur, q))
    proc.start()
    assert q.get(timeout=60) == 2
    proc.join(60)
    # outside spawning a pickled copy is a snapshot
    snap = pickle.loads(pickle.dumps(cur))
    cur.set_stage(0)
    assert snap.stage == 2


def test_core_never_imports_torch_or_albumentations():
    code = ("import sys, fogsim, fogsim.image, fogsim.physics, fogsim.camera, fogsim.augment\n"
            "from fogsim.augment import UniformMOR, cmada_curriculum\n"
            "UniformMOR(1, 2).sample_beta(0)\n"
            "bad = [m for m in ('torch', 'albumentations') if m in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_every_sampler_round_trips_through_a_plain_dict():
    import json

    from fogsim.augment import Curriculum, DiscreteMOR, FixedMOR, UniformBeta, sampler_from_dict

    samplers = [FixedBeta(0.01), FixedMOR(250.0), UniformMOR(150, 600), UniformBeta(0.001, 0.02),
                LogUniformBeta(0.002, 0.05, contrast=0.02), DiscreteBeta([0.005, 0.02], [3, 1]),
                DiscreteMOR([150, 600]), cmada_curriculum(),
                Curriculum([UniformMOR(400, 800), LogUniformBeta(0.005, 0.03)], [5], cumulative=True)]
    samplers[-1].set_stage(1)
    for s in samplers:
        back = sampler_from_dict(json.loads(json.dumps(s.config())))  # as a YAML/JSON file holds it
        assert type(back) is type(s) and back.config() == s.config()
        assert np.array_equal(back.sample_beta(0, 50), s.sample_beta(0, 50))
    assert sampler_from_dict({"type": "UniformMOR", "low_m": 150, "high_m": 600}).config()["low_m"] == 150


def test_density_sampler_ranges():
    from fogsim.augment import density_sampler

    assert density_sampler(mor_range=[150, 600]).config()["distribution"] == "UniformMOR"
    assert density_sampler(beta_range=(0.005, 0.02)).config()["distribution"] == "UniformBeta"
    assert density_sampler().config()["values_per_m"] == [0.005, 0.01, 0.02]
    for bad in (lambda: density_sampler(0.01, mor_range=(1, 2)), lambda: density_sampler(mor_range=5),
                lambda: density_sampler(beta_range=(0.02, 0.01)),
                lambda: as_density_sampler({"type": "Gaussian"})):
        with pytest.raises(FogsimInputError):
            bad()
