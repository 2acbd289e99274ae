"""Per-frame randomness that does not depend on worker count or order.

``rng = default_rng([run_seed, stable_hash(frame_id)])`` (the design's convention): a frame's
random stream depends only on the run seed and the frame's id.
"""

from __future__ import annotations

import hashlib

import numpy as np

from fogsim.errors import FogsimInputError


def stable_hash(text: str) -> int:
    """A 63-bit hash of ``text`` that is the same on every machine and Python run."""
    return int.from_bytes(hashlib.blake2b(text.encode("utf-8"), digest_size=8).digest(), "little") >> 1


def frame_seed(run_seed: int, frame_id: str) -> list[int]:
    """Seed sequence entropy for a frame: ``[run_seed, stable_hash(frame_id)]``.

    ``run_seed`` is an integer >= 0 (Python or numpy; never a bool, a float or a string: 1.5
    would silently be seed 1); anything else is a one-line :class:`~fogsim.FogsimInputError`.
    """
    from fogsim.physics.checks import int_scalar

    if not isinstance(frame_id, str):
        raise FogsimInputError(f"frame_id={frame_id!r}: expected a string")
    return [int_scalar(run_seed, "seed", lo=0), stable_hash(frame_id)]


def frame_rng(run_seed: int, frame_id: str) -> np.random.Generator:
    """The frame's own generator."""
    return np.random.default_rng(frame_seed(run_seed, frame_id))
