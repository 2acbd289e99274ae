"""JSON-lines run manifests: one record per frame attempt; the last record of a frame wins.

A record holds ``frame``, ``params_hash``, ``params``, ``outputs`` (paths relative to the output
root), ``status`` (``ok`` | ``failed``), ``error``, ``timings_s`` and ``fogsim_version``.
A re-run skips a frame only if its last record is ``ok``, its parameters hash matches and every
output it lists exists; everything else is regenerated.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any


def params_hash(params: dict[str, Any]) -> str:
    """Stable hash of a JSON-serialisable parameter dict (key order does not matter)."""
    blob = json.dumps(params, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:16]


class Manifest:
    """An append-only JSON-lines file (written by the coordinating process only)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def load(self) -> dict[str, dict]:
        """Last record per frame; a truncated last line (interrupted write) is ignored."""
        out: dict[str, dict] = {}
        if not self.path.exists():
            return out
        with open(self.path, encoding="utf-8") as f:
            for line in f:
                line = line.strip()
                if not line:
                    continue
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(rec, dict) and "frame" in rec:
                    out[str(rec["frame"])] = rec
        return out

    def append(self, record: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps(record, sort_keys=True, default=str) + "\n"
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())

    @staticmethod
    def is_complete(record: dict | None, phash: str, root: Path) -> bool:
        """True if ``record`` is an ``ok`` record for ``phash`` whose outputs all exist."""
        if not record or record.get("status") != "ok" or record.get("params_hash") != phash:
            return False
        outs = record.get("outputs") or []
        return bool(outs) and all((root / o).is_file() for o in outs)
