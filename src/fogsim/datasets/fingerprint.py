"""Content fingerprints of a frame's inputs, for resume records and caches.

A resumed run reuses an output or a cached depth only when the *content* of every input that
produced it is unchanged (not its name or modification time): each input file is hashed with
BLAKE2b, and the digests are part of the parameters hashed into ``params_hash``.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from pathlib import Path

from fogsim.errors import FogsimInputError

_CHUNK = 1 << 20


def file_digest(path: str | os.PathLike[str]) -> str:
    """BLAKE2b-128 hex digest of a file's bytes (``"missing"`` if the file does not exist)."""
    p = Path(path)
    h = hashlib.blake2b(digest_size=16)
    try:
        with open(p, "rb") as f:
            while chunk := f.read(_CHUNK):
                h.update(chunk)
    except FileNotFoundError:
        return "missing"
    except IsADirectoryError:
        raise FogsimInputError(f"{p}: expected a file, found a folder") from None
    except OSError as exc:
        raise FogsimInputError(f"{p}: cannot read ({exc.strerror})") from None
    return h.hexdigest()


def inputs_digest(files: Mapping[str, str | os.PathLike[str] | None]) -> dict[str, str]:
    """``{role: digest}`` for every named input (``None`` entries are left out)."""
    return {role: file_digest(p) for role, p in sorted(files.items()) if p is not None}
