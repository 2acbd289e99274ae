"""Dataset generation: layouts (Cityscapes, paired folders), per-frame tasks, engines, manifests.

The machinery is shared by every generator: frames -> tasks -> engine (local process pool or a
Ray cluster) -> a JSON-lines manifest that makes a run resumable. Per-frame seeds derive from the
frame id (:func:`frame_rng`), so outputs do not depend on the number of workers or their order.
"""

import lazy_loader as _lazy

# Lazy (SPEC 1): submodules and names are imported on first attribute access, so importing the
# package stays cheap (no numba kernels, SciPy, OpenCV or optional extras until needed).
__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["cityscapes", "engine", "fingerprint", "folders", "manifest", "ray_engine", "render", "seeding"],
    submod_attrs={
        "engine": [
            "run_tasks",
        ],
        "manifest": [
            "Manifest", "params_hash",
        ],
        "seeding": [
            "frame_rng", "frame_seed", "stable_hash",
        ],
    },
)

__all__ = [
    "Manifest", "frame_rng", "frame_seed", "params_hash", "run_tasks", "stable_hash",
]
