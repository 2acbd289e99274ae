"""Content fingerprints of a frame's inputs, for resume records and caches.

A resumed run reuses an output or a cached depth only when the *content* of every input that
produced it is unchanged (not its name or modification time): the worker that processes a frame
hashes each input file with BLAKE2b (in parallel with the other workers) and stores the digests,
with each file's stat signature, in the frame's manifest record; the Cityscapes depth cache keys on
the same digests. On resume a file whose stat signature (size, mtime, ctime, inode) is unchanged is
trusted without reading it; any other is hashed again and compared.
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


def stat_signature(path: str | os.PathLike[str]) -> list[int] | None:
    """``[size, mtime_ns, ctime_ns, inode]`` of a file, or None if it is missing.

    The change time cannot be set by users (any write, rename or ``utime`` updates it), so a file
    whose signature is unchanged has unchanged content (the stat cache of git and make).
    """
    try:
        st = os.stat(path)
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]


def inputs_record(files: Mapping[str, str | os.PathLike[str] | None]) -> dict[str, dict]:
    """``{role: {"digest": ..., "stat": ...}}`` of a frame's inputs, stored in its manifest record
    (computed by the worker that processes the frame, so hashing runs in parallel)."""
    out = {}
    for role, p in sorted(files.items()):
        if p is None:
            continue
        sig = stat_signature(p)
        out[role] = {"digest": file_digest(p), "stat": sig}
    return out


def inputs_unchanged(recorded: object, files: Mapping[str, str | os.PathLike[str] | None]) -> bool:
    """True if every input has the content recorded in a previous run's manifest record.

    A file whose stat signature equals the recorded one is trusted without reading it; any other
    is hashed again and compared by content.
    """
    want = {r: p for r, p in files.items() if p is not None}
    if not isinstance(recorded, dict) or set(recorded) != set(want):
        return False
    for role, p in want.items():
        rec = recorded[role]
        if not isinstance(rec, dict) or not isinstance(rec.get("digest"), str):
            return False
        sig = stat_signature(p)
        if sig is None:
            return False
        if sig == rec.get("stat"):
            continue
        if file_digest(p) != rec["digest"]:
            return False
    return True
