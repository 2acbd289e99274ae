"""Per-frame randomness that does not depend on worker count or order.

``rng = default_rng([run_seed, stable_hash(frame_id)])`` (the design's convention): a frame's
random stream depends only on the run seed and the frame's id.
"""

from __future__ import annotations

import hashlib

import numpy as np


def stable_hash(text: str) -> int:
    """A 63-bit hash of ``text`` that is the same on every machine and Python run."""
    return int.from_bytes(hashlib.blake2b(text.encode("utf-8"), digest_size=8).digest(), "little") >> 1


def frame_seed(run_seed: int, frame_id: str) -> list[int]:
    """Seed sequence entropy for a frame: ``[run_seed, stable_hash(frame_id)]``."""
    return [int(run_seed), stable_hash(frame_id)]


def frame_rng(run_seed: int, frame_id: str) -> np.random.Generator:
    """The frame's own generator."""
    return np.random.default_rng(frame_seed(run_seed, frame_id))
