"""Import Mitsuba 3 on demand and pick a variant (nothing here runs at ``import fogsim``).

Variants tried, in order, unless one is asked for (argument or ``FOGSIM_MITSUBA_VARIANT``):

1. ``llvm_ad_rgb`` -- vectorised and JIT-compiled on the CPU, several times faster than scalar
   for the volumetric path tracer; it needs the LLVM shared library (``libLLVM.so``, e.g.
   ``apt-get install libllvm19``; ``DRJIT_LIBLLVM_PATH`` points Dr.Jit at a non-standard one);
2. ``scalar_rgb`` -- works everywhere Mitsuba installs, one ray at a time per thread.
"""

from __future__ import annotations

import os
from typing import Any

from fogsim.errors import FogsimDependencyError, FogsimInputError

#: Variants fogsim renders with, fastest first.
VARIANTS: tuple[str, ...] = ("llvm_ad_rgb", "scalar_rgb")

_INSTALL = "pip install 'fogsim[mitsuba]' (or: pip install mitsuba)"
_LLVM = ("the llvm_ad_rgb variant needs the LLVM shared library: apt-get install libllvm19 "
         "(or set DRJIT_LIBLLVM_PATH to libLLVM.so), or use variant='scalar_rgb'")


def import_mitsuba() -> Any:
    """Return the ``mitsuba`` module or raise :class:`FogsimDependencyError` saying what to install."""
    try:
        import mitsuba
    except ImportError:
        raise FogsimDependencyError(f"path-traced rendering needs Mitsuba 3: {_INSTALL}") from None
    return mitsuba


def llvm_available() -> bool:
    """True if Mitsuba is installed and Dr.Jit finds the LLVM backend (``libLLVM``)."""
    try:
        import drjit as dr

        import_mitsuba()
        return bool(dr.has_backend(dr.JitBackend.LLVM))
    except Exception:  # noqa: BLE001 - any failure means "not available"
        return False


def mitsuba_variant(variant: str | None = None) -> Any:
    """Import Mitsuba, select ``variant`` (default: the fastest available) and return ``mitsuba``.

    Parameters
    ----------
    variant : {"llvm_ad_rgb", "scalar_rgb"} or None
        None: ``$FOGSIM_MITSUBA_VARIANT`` if set, else ``llvm_ad_rgb`` when LLVM is available,
        else ``scalar_rgb``.

    Raises
    ------
    FogsimDependencyError
        Mitsuba is not installed, or ``llvm_ad_rgb`` was asked for and libLLVM is missing.
    FogsimInputError
        ``variant`` is not one of :data:`VARIANTS`.
    """
    mi = import_mitsuba()
    if variant is None:
        variant = os.environ.get("FOGSIM_MITSUBA_VARIANT") or None
    if variant is None:
        variant = "llvm_ad_rgb" if llvm_available() else "scalar_rgb"
    if variant not in VARIANTS:
        raise FogsimInputError(f"variant={variant!r}: expected one of {', '.join(VARIANTS)}")
    if variant not in mi.variants():
        raise FogsimDependencyError(f"this Mitsuba build has no {variant} variant: {_INSTALL}")
    if variant.startswith("llvm") and not llvm_available():
        raise FogsimDependencyError(_LLVM)
    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi
