r"""Curriculum schedules of fog density, in the spirit of CMAda (torch-free).

Curriculum Model Adaptation (Sakaridis et al., ECCV 2018 / IJCV 2020) trains on synthetic fog of
increasing density, e.g. :math:`\beta = 0.005 \to 0.01 \to 0.02` m\ :sup:`-1` (MOR about
600 -> 300 -> 150 m), each stage adapting the model of the previous one.

A :class:`Curriculum` is itself a fog-density sampler (it has :meth:`quantile_beta`), delegating
to the sampler of its current stage, so it plugs into ``fogsim.torch.PhysicalFog``, the
albumentations transform and the LiDAR augmentor unchanged. The stage changes during training
with :meth:`Curriculum.set_stage`, :meth:`Curriculum.advance` or :meth:`Curriculum.set_epoch`
(with ``milestones``). With ``shared=True`` the stage lives in shared memory
(``multiprocessing.Value``), so DataLoader worker processes created after the curriculum see
stage changes made in the main process.

References
----------
.. [1] C. Sakaridis, D. Dai, S. Hecker, L. Van Gool, "Model Adaptation with Synthetic and Real
       Data for Semantic Dense Foggy Scene Understanding", ECCV 2018.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from typing import Any

from fogsim.augment.samplers import FixedBeta, FogDensitySampler, as_density_sampler
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar
from fogsim.physics.fog import Fog

__all__ = ["Curriculum", "cmada_curriculum"]


class Curriculum(FogDensitySampler):
    """Stages of fog-density samplers; the current stage is changeable during training.

    Parameters
    ----------
    stages : sequence
        One sampler spec per stage (a :class:`~fogsim.augment.samplers.FogDensitySampler`, or a
        beta in 1/m for a fixed density), usually of increasing density. Every stage must state
        visibility at one ``contrast`` (the curriculum's :attr:`contrast`, with which
        :meth:`sample_mor` reports MOR): stages of different contrasts are refused.
    milestones : sequence of int, optional
        ``len(stages) - 1`` strictly increasing integer epochs (Python or numpy ints; floats such
        as ``1.5`` are refused) at which the next stage begins (for :meth:`set_epoch`); e.g.
        ``[10, 20]``: epochs 0-9 stage 0, 10-19 stage 1, 20+ stage 2.
    shared : bool
        Keep the stage index in shared memory so forked/spawned worker processes follow it.
    cumulative : bool
        If true, stage ``s`` draws uniformly from stages ``0..s`` (replay of lighter fog),
        instead of only from stage ``s``.

    Examples
    --------
    >>> cur = cmada_curriculum()
    >>> round(cur.sample_beta(0), 3)
    0.005
    >>> cur.set_stage(2); round(cur.sample_beta(0), 3)
    0.02
    """

    def __init__(self, stages: Sequence[Any], milestones: Sequence[int] | None = None, *,
                 shared: bool = False, cumulative: bool = False) -> None:
        if isinstance(stages, (str, bytes)) or not hasattr(stages, "__iter__"):
            raise FogsimInputError("stages: expected a non-empty sequence of samplers or betas")
        stages = list(stages)  # a generator too
        if not stages:
            raise FogsimInputError("stages: expected a non-empty sequence of samplers or betas")
        self.stages = tuple(as_density_sampler(s, name=f"stages[{i}]") for i, s in enumerate(stages))
        contrasts = [float(s.contrast) for s in self.stages]
        for i, c in enumerate(contrasts):
            if c != contrasts[0]:  # one MOR convention: sample_mor cannot tell which stage drew
                raise FogsimInputError(f"stages[{i}]: contrast {c:g} differs from stages[0]'s "
                                       f"{contrasts[0]:g}; a curriculum reports MOR at one contrast: "
                                       "give every stage the same contrast")
        if milestones is not None:
            if isinstance(milestones, (str, bytes, dict)) or not hasattr(milestones, "__iter__"):
                raise FogsimInputError(f"milestones={milestones!r}: expected {len(self.stages) - 1} "
                                       "strictly increasing integer epochs")
            ms = [int_scalar(m, f"milestones[{i}]", lo=0, expected="an integer epoch >= 0")
                  for i, m in enumerate(milestones)]
            if len(ms) != len(self.stages) - 1 or any(b <= a for a, b in zip(ms, ms[1:])):
                raise FogsimInputError(f"milestones={list(milestones)!r}: expected "
                                       f"{len(self.stages) - 1} strictly increasing epochs")
            self.milestones: tuple[int, ...] | None = tuple(ms)
        else:
            self.milestones = None
        self.cumulative = bool(cumulative)
        self.contrast = self.stages[0].contrast
        self._shared = multiprocessing.RawValue("i", 0) if shared else None  # no lock: any context
        self._stage = 0

    # -- the stage ------------------------------------------------------------------------------
    @property
    def stage(self) -> int:
        """Index of the current stage (0-based)."""
        return int(self._shared.value) if self._shared is not None else self._stage

    @stage.setter
    def stage(self, value: int) -> None:
        self.set_stage(value)

    @property
    def num_stages(self) -> int:
        return len(self.stages)

    def set_stage(self, stage: int) -> None:
        """Switch to stage ``stage`` (0-based)."""
        n = len(self.stages)
        s = int_scalar(stage, "stage", lo=0, hi=n - 1, expected=f"an int stage index 0..{n - 1}")
        if self._shared is not None:
            self._shared.value = s
        else:
            self._stage = s

    def advance(self) -> int:
        """Go to the next stage (stays at the last); returns the new stage index."""
        self.set_stage(min(self.stage + 1, len(self.stages) - 1))
        return self.stage

    def stage_for_epoch(self, epoch: int) -> int:
        """The stage the ``milestones`` assign to ``epoch`` (an integer: a float, NaN or a bool
        is refused)."""
        if self.milestones is None:
            raise FogsimInputError("milestones: this curriculum has none; pass milestones= or "
                                   "use set_stage()")
        e = int_scalar(epoch, "epoch", expected="an integer epoch")
        return sum(e >= m for m in self.milestones)

    def set_epoch(self, epoch: int) -> int:
        """Set the stage from the epoch through ``milestones``; returns the stage index."""
        self.set_stage(self.stage_for_epoch(epoch))
        return self.stage

    @property
    def current(self) -> FogDensitySampler:
        """The sampler of the current stage."""
        return self.stages[self.stage]

    # -- the sampler protocol ------------------------------------------------------------------
    def quantile_beta(self, u: Any) -> Any:
        s = self.stage
        if not self.cumulative or s == 0:
            return self.stages[s].quantile_beta(u)
        # stage j of 0..s with probability 1/(s+1); u is re-stretched inside the chosen stage
        n = s + 1
        out = u * 0.0
        for j in range(n):
            lo, hi = j / n, (j + 1) / n
            zero = u * 0.0  # indicators in u's dtype (numpy array or tensor alike)
            inside = (zero + (u >= lo)) * (zero + (u < hi)) if j < n - 1 else zero + (u >= lo)
            v = (u - lo) * n
            v = v * (zero + (v < 1.0)) + (zero + (v >= 1.0)) * 0.9999999999999999  # in [0, 1)
            v = v * (zero + (v >= 0.0))
            out = out + inside * self.stages[j].quantile_beta(v)
        return out

    def fog_from_beta(self, beta_per_m: float, **fog_fields: Any) -> Fog:
        """The medium stated as the stage that drew it states densities: the current stage's
        own rule; with ``cumulative`` (any stage 0..s may have drawn), as visibility when every
        one of those stages states visibility, else as beta."""
        s = self.stage
        if not self.cumulative or s == 0:
            return self.stages[s].fog_from_beta(beta_per_m, **fog_fields)
        b = float(beta_per_m)
        if b != 0.0 and all(st.states_visibility for st in self.stages[:s + 1]):
            return Fog.from_mor(float(self.beta_to_mor(b)), contrast=self.contrast, **fog_fields)
        return super().fog_from_beta(b, **fog_fields)

    def config(self) -> dict:
        return {"distribution": "Curriculum", "stage": self.stage,
                "stages": [s.config() for s in self.stages],
                "milestones": None if self.milestones is None else list(self.milestones),
                "cumulative": self.cumulative}

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        if self._shared is not None:
            state["_stage"] = self.stage
            # a shared Value travels only to a process being spawned; elsewhere (deepcopy,
            # pickle.dumps) the copy keeps a snapshot of the stage and stops following
            if multiprocessing.context.get_spawning_popen() is None:
                state["_shared"] = None
        return state


def cmada_curriculum(betas_per_m: Sequence[float] = (0.005, 0.01, 0.02),
                     milestones: Sequence[int] | None = None, *, shared: bool = False) -> Curriculum:
    """CMAda-style curriculum: fixed densities 0.005 -> 0.01 -> 0.02 1/m (MOR ~ 600/300/150 m)."""
    return Curriculum([FixedBeta(b) for b in betas_per_m], milestones, shared=shared)
