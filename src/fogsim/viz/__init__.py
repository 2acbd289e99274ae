"""Pictures for people: contact sheets, depth and transmittance colour maps."""

import lazy_loader as _lazy

# Lazy (SPEC 1): submodules and names are imported on first attribute access, so importing the
# package stays cheap (no numba kernels, SciPy, OpenCV or optional extras until needed).
__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["pictures"],
    submod_attrs={
        "pictures": [
            "colorize_depth", "colorize_scalar", "contact_sheet",
        ],
    },
)

__all__ = [
    "colorize_depth", "colorize_scalar", "contact_sheet",
]
