"""``fogsim --version``: fogsim's version and those of its key dependencies and optional extras.

Versions are read from the installed distributions' metadata (nothing is imported), so the
answer is instant and works even where an extra is broken.
"""

from __future__ import annotations

import platform
import sys
from importlib import metadata

#: The core dependencies and the optional extras as fogsim declares them (pyproject.toml), for a
#: source tree that is not installed; an installed fogsim reports its own metadata (:func:`_declared`)
#: so that the list cannot drift from the extras ``pip install 'fogsim[NAME]'`` knows.
CORE = ("numpy", "scipy", "opencv-python-headless", "scikit-image", "numba", "matplotlib", "tqdm",
        "pillow", "lazy_loader")
EXTRAS = (("exr", ("OpenEXR",)), ("ray", ("ray",)), ("las", ("laspy", "lazrs")), ("torch", ("torch",)),
          ("learn", ("torch",)), ("albumentations", ("albumentations",)), ("kornia", ("kornia",)),
          ("torchvision", ("torchvision",)), ("mmdet3d", ("mmengine",)),
          ("depth", ("transformers", "torch")), ("mitsuba", ("mitsuba", "OpenEXR")),
          ("denoise", ("pyoidn",)), ("vdb", ("warp-lang",)), ("datasets", ("pyarrow", "pandas")),
          ("metrics", ("pycocotools",)), ("view", ("starlette", "uvicorn")), ("rerun", ("rerun-sdk",)),
          ("gsplat", ("gsplat", "torch")))
#: Extras that are not features: the test tools and the developer's everything-extra.
_NOT_FEATURES = ("test", "dev")


def _declared() -> tuple[tuple[str, ...], tuple[tuple[str, tuple[str, ...]], ...]]:
    """(core distributions, ((extra, distributions), ...)) from the installed fogsim's metadata
    (``Requires-Dist``), else the lists above."""
    import re

    try:
        reqs = metadata.requires("fogsim") or []
    except metadata.PackageNotFoundError:
        return CORE, EXTRAS
    core: list[str] = []
    extras: dict[str, list[str]] = {}
    for req in reqs:
        name = re.match(r"[A-Za-z0-9._-]+", req)
        if name is None or name.group(0).lower() == "fogsim":
            continue
        extra = re.search(r"""extra\s*==\s*["']([^"']+)["']""", req)
        if extra is None:
            core.append(name.group(0))
        elif extra.group(1) not in _NOT_FEATURES:
            extras.setdefault(extra.group(1), []).append(name.group(0))
    if not core:  # pragma: no cover - metadata without requirements: an odd install
        return CORE, EXTRAS
    return tuple(core), tuple((k, tuple(v)) for k, v in extras.items())


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        if dist == "opencv-python-headless":  # any OpenCV wheel provides cv2
            for alt in ("opencv-python", "opencv-contrib-python-headless", "opencv-contrib-python"):
                try:
                    return metadata.version(alt)
                except metadata.PackageNotFoundError:
                    continue
        return None


def version_text() -> str:
    """The multi-line text printed by ``fogsim --version``."""
    from fogsim import __version__

    lines = [f"fogsim {__version__}",
             f"Python {platform.python_version()} ({sys.executable}) on {platform.system()} {platform.machine()}"]
    core, extras = _declared()
    lines.append("core: " + ", ".join(f"{d} {_version(d) or 'MISSING'}" for d in core))
    found, missing = [], []
    for extra, dists in extras:
        vers = [(d, _version(d)) for d in dists]
        if all(v is None for _, v in vers):
            missing.append(extra)
        else:
            found.append(f"{extra} (" + ", ".join(f"{d} {v or 'missing'}" for d, v in vers) + ")")
    lines.append("extras found: " + (", ".join(found) if found else "none"))
    lines.append("extras missing: " + (", ".join(missing) if missing else "none")
                 + ("  (pip install 'fogsim[NAME]')" if missing else ""))
    return "\n".join(lines)
