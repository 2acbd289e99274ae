"""Dataset generation: layouts (Cityscapes, paired folders), per-frame tasks, engines, manifests.

The machinery is shared by every generator: frames -> tasks -> engine (local process pool or a
Ray cluster) -> a JSON-lines manifest that makes a run resumable. Per-frame seeds derive from the
frame id (:func:`frame_rng`), so outputs do not depend on the number of workers or their order.
"""

from fogsim.datasets.engine import run_tasks
from fogsim.datasets.manifest import Manifest, params_hash
from fogsim.datasets.seeding import frame_rng, frame_seed, stable_hash

__all__ = ["Manifest", "frame_rng", "frame_seed", "params_hash", "run_tasks", "stable_hash"]
