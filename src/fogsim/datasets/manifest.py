"""JSON-lines run manifests: one record per frame attempt; the last record of a frame wins.

A record holds ``frame``, ``params_hash``, ``params``, ``outputs`` (paths relative to the output
root; ``[]`` in a failed record), ``status`` (``ok`` | ``failed``), ``timings_s`` (where the
frame ran) and ``fogsim_version``; ``inputs``, the content digests of the frame's input files
(:mod:`fogsim.datasets.fingerprint`), in every ``ok`` record of a run that reads files
(``cityscapes``, ``folders``) and in a failed one where the worker could read them (not for a
frame whose worker died); a failed record adds ``error`` and
``traceback`` (:func:`fogsim.datasets.engine.failed_record`).
``output_bytes`` maps each output to its size in bytes when the frame finished.
A re-run skips a frame only if its last record is ``ok``, its parameters hash matches and every
output it lists exists with the recorded size (older records without sizes: exists); everything
else is regenerated.

Every line is strict JSON (RFC 8259): a non-finite number (NaN, inf) is written as ``null`` and
numpy scalars and arrays as plain numbers and lists, so ``json.loads`` with any strict parser (jq,
JavaScript) reads every record.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import stat
import warnings
from pathlib import Path
from typing import Any

from fogsim.errors import FogsimInputError


def params_hash(params: dict[str, Any]) -> str:
    """Stable hash of a JSON-serialisable parameter dict (key order does not matter)."""
    blob = json.dumps(params, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:16]


def check_output_root(path: str | os.PathLike[str]) -> Path:
    """Resolve a dataset run's output root and refuse one that cannot be a folder (nothing is
    created here: a refused run leaves no trace)."""
    from fogsim.io.atomic import check_output_folder

    root = Path(path).resolve()
    check_output_folder(root, f"{path}: expected an output folder")
    return root


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float as None and numpy scalars / arrays as Python numbers
    and lists (dict keys as strings), so that ``json.dumps(..., allow_nan=False)`` succeeds and a
    number stays a number (not the string ``default=str`` would make of it)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    elif not isinstance(value, (str, bytes, int, float, bool)) and callable(getattr(value, "tolist", None)):
        return json_safe(value.tolist())  # a torch tensor or another array type
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class Manifest:
    """An append-only JSON-lines file (written by the coordinating process only)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def load(self) -> dict[str, dict]:
        """Last record per frame.

        Lines that cannot be decoded (a truncated last line from an interrupted write, bytes that
        are not UTF-8, text that is not a JSON object with a ``frame``) are skipped with one
        warning naming the file and their line numbers; their frames are simply redone.
        """
        out: dict[str, dict] = {}
        if not self.path.exists():
            return out
        if not self.path.is_file():
            raise FogsimInputError(f"{self.path}: the run manifest is not a regular file")
        try:
            blob = self.path.read_bytes()
        except OSError as exc:
            raise FogsimInputError(f"{self.path}: cannot read the run manifest ({exc.strerror})") from None
        bad: list[int] = []
        for n, raw in enumerate(blob.split(b"\n"), 1):
            raw = raw.strip()
            if not raw:
                continue
            try:
                rec = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
                bad.append(n)
                continue
            if isinstance(rec, dict) and isinstance(rec.get("frame"), (str, int)):
                out[str(rec["frame"])] = rec
            else:
                bad.append(n)
        if bad:
            shown = ", ".join(map(str, bad[:5])) + (" ..." if len(bad) > 5 else "")
            warnings.warn(f"{self.path}: skipped {len(bad)} unreadable line(s) ({shown}); "
                          "their frames are redone", stacklevel=2)
        return out

    def append(self, record: dict) -> None:
        """Append one record as one line of strict JSON (:func:`json_safe`: NaN and inf become
        null). A last line left unterminated by an interrupted write is closed first, so the new
        record never glues onto it (it would be lost with it)."""
        from fogsim.io.atomic import _write_error_naming

        line = json.dumps(json_safe(record), sort_keys=True, default=str, allow_nan=False) + "\n"
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # on the raw descriptor: a buffered file reports a full disk only at its flush, and its
            # truncate flushes the unwritten rest first, fails again and leaves the half line
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o666)
            try:
                size = os.lseek(fd, 0, os.SEEK_END)
                if size > 0 and os.pread(fd, 1, size - 1) != b"\n":
                    line = "\n" + line
                try:
                    view = memoryview(line.encode("utf-8"))
                    while view:  # a short write is followed by the write that raises
                        view = view[os.write(fd, view):]
                    os.fsync(fd)
                except OSError:
                    # a full disk mid-record: cut the file back to its last complete line, so no
                    # half record is left (the frame has no record and is redone on resume)
                    with contextlib.suppress(OSError):
                        os.ftruncate(fd, size)
                        os.fsync(fd)
                    raise
            finally:
                os.close(fd)
        except OSError as exc:
            named = _write_error_naming(exc, self.path, self.path)
            raise named from exc

    @staticmethod
    def is_complete(record: dict | None, phash: str, root: Path) -> bool:
        """True if ``record`` is an ``ok`` record for ``phash`` whose outputs all exist, each with
        the size in bytes the record lists (``output_bytes``; records written before sizes were
        recorded: existence only), so an emptied or truncated output is redone.

        ``phash`` covers the parameters *and* the content digests of the frame's inputs
        (:mod:`fogsim.datasets.fingerprint`), so a changed input is regenerated.
        """
        if not isinstance(record, dict) or record.get("status") != "ok" or record.get("params_hash") != phash:
            return False
        outs = record.get("outputs") or []
        if not isinstance(outs, list) or not all(isinstance(o, str) for o in outs):
            return False
        sizes = record.get("output_bytes")  # absent in older manifests: existence only
        if sizes is not None and not (isinstance(sizes, dict) and all(o in sizes for o in outs)):
            return False
        root = Path(root).resolve()
        for o in outs:  # a record can only vouch for files inside the output root
            p = (root / o).resolve()
            if root not in p.parents:
                return False
            try:
                st = p.stat()
            except OSError:
                return False
            if not stat.S_ISREG(st.st_mode):
                return False
            if sizes is not None and st.st_size != sizes[o]:  # emptied or truncated since
                return False
        return bool(outs)
