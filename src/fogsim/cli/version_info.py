"""``fogsim --version``: fogsim's version and those of its key dependencies and optional extras.

Versions are read from the installed distributions' metadata (nothing is imported), so the
answer is instant and works even where an extra is broken.
"""

from __future__ import annotations

import platform
import sys
from importlib import metadata

#: (distribution, what it is for) of the core dependencies.
CORE = (("numpy", "arrays"), ("scipy", "filters"), ("opencv-python-headless", "image I/O"),
        ("scikit-image", "SLIC"), ("numba", "kernels"), ("matplotlib", "plots"), ("tqdm", "progress"))
#: (extra, distributions) of the optional extras.
EXTRAS = (("torch", ("torch",)), ("albumentations", ("albumentations",)),
          ("mitsuba", ("mitsuba", "drjit")), ("ray", ("ray",)), ("exr", ("OpenEXR",)),
          ("las", ("laspy", "lazrs")), ("denoise", ("pyoidn",)),
          ("vdb", ("warp-lang",)), ("datasets", ("pyarrow", "pandas")),
          ("metrics", ("pycocotools",)), ("gsplat", ("gsplat",)))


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
    lines.append("core: " + ", ".join(f"{d} {_version(d) or 'MISSING'}" for d, _ in CORE))
    found, missing = [], []
    for extra, dists in EXTRAS:
        vers = [(d, _version(d)) for d in dists]
        if all(v is None for _, v in vers):
            missing.append(extra)
        else:
            found.append(f"{extra} (" + ", ".join(f"{d} {v or 'missing'}" for d, v in vers) + ")")
    lines.append("extras found: " + (", ".join(found) if found else "none"))
    lines.append("extras missing: " + (", ".join(missing) if missing else "none")
                 + ("  (pip install 'fogsim[NAME]')" if missing else ""))
    return "\n".join(lines)
