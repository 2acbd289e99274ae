"""Render-cache entries of the studies (``scripts/koschmieder_study.py``, ``defog_study.py``,
``train_fog_translator.py``): one ``.npz`` per view, written atomically, an unreadable entry
counted as missing (rendered again, with one warning), and the Mitsuba variant and the
renderer's revision recorded; with ``read_entry(..., revision=True)`` an entry of another
revision is stale (its scene or its light transport has changed since) and is rendered again,
with one warning.

Each variant is deterministic for its seeds, but scalar and LLVM draw different random numbers,
so a run whose views come from two variants carries other noise than a rerun
(docs/rendering.md, "Determinism"): :func:`warn_mixed_variants` says so.
"""

from __future__ import annotations

import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np

#: What reading a damaged entry raises: a truncated or overwritten zip (a run killed while an
#: older version wrote it in place), a bad CRC or deflate stream, a missing array.
ENTRY_ERRORS = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
#: Revision of what an entry holds, stored by :func:`write_entry` as ``render_revision``: 2 since
#: audit 24 (Russian roulette as late as the fog needs, exact albedos, street lamps, headlamps and
#: tail lamps whose glowing parts' light the spots give up); entries without one are revision 1.
RENDER_REVISION = 2


def read_entry(path: Path, names: tuple[str, ...], *, variant: bool = True,
               revision: bool = False) -> dict | None:
    """The arrays ``names`` of one cache entry, and with ``variant`` its recorded Mitsuba
    ``"variant"`` (``None`` for entries written before it was recorded); ``None`` when the entry
    is absent, unreadable or, with ``revision``, stale (of another :data:`RENDER_REVISION`, or
    written before it was recorded): such an entry warns once and counts as missing, so it is
    made again."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        # our own handle, closed on every way out: np.load leaks the file it opened when the zip
        # is truncated (numpy 2.4), and a bare .npy comes back as an array, not an archive
        with open(path, "rb") as fh:
            z = np.load(fh)  # allow_pickle False: a pickled entry is unreadable, never run
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ValueError(f"a {type(z).__name__} (.npy), not an .npz archive")
            with z:
                rev = int(z["render_revision"]) if "render_revision" in z.files else 1
                if revision and rev != RENDER_REVISION:
                    warnings.warn(f"{path}: render cache entry of renderer revision {rev}, now "
                                  f"{RENDER_REVISION} (fogsim.render.cache.RENDER_REVISION: its scene or "
                                  "light transport changed since); making it again",
                                  RuntimeWarning, stacklevel=2)
                    return None
                out = {n: z[n] for n in names}
                if variant:
                    out["variant"] = str(z["variant"]) if "variant" in z.files else None
    except ENTRY_ERRORS as exc:
        warnings.warn(f"{path}: unreadable render cache entry ({type(exc).__name__}: {exc}); "
                      "making it again", RuntimeWarning, stacklevel=2)
        return None
    return out


def write_entry(path: Path, **arrays: np.ndarray) -> None:
    """Write one cache entry atomically (:func:`fogsim.io.atomic.atomic_path`): a killed run
    leaves the complete entry or none, never a truncated file. Records :data:`RENDER_REVISION`
    as ``render_revision``."""
    from fogsim.io.atomic import atomic_path

    arrays = {**arrays, "render_revision": np.array(RENDER_REVISION)}
    with atomic_path(Path(path)) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def warn_mixed_variants(variants: set, cache: Path) -> None:
    """Warn when the views of one run come from renders of different Mitsuba variants
    (``None``: unrecorded, not counted)."""
    known = sorted(v for v in variants if v)
    if len(known) > 1:
        warnings.warn(f"--cache {cache}: the views mix renders of the Mitsuba variants {', '.join(known)} "
                      "(the same expected image, different noise); to reproduce a run to the digit, "
                      "render with one variant (FOGSIM_MITSUBA_VARIANT) or delete the cache",
                      RuntimeWarning, stacklevel=2)
