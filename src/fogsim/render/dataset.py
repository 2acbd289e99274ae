"""Deprecated alias of :mod:`fogsim.datasets.render` (moved there in 0.2; removed in 0.3).

Importing it emits one ``FutureWarning`` naming the new location.
"""

from __future__ import annotations

import warnings

from fogsim.datasets.render import (
    SPLIT,
    frame_id,
    frame_outputs,
    mor_str,
    process_frame,
    run_render_dataset,
)

__all__ = ["SPLIT", "frame_id", "frame_outputs", "mor_str", "process_frame", "run_render_dataset"]

warnings.warn("fogsim.render.dataset is deprecated and will be removed in fogsim 0.3: "
              "import from fogsim.datasets.render instead", FutureWarning, stacklevel=2)
