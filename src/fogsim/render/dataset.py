"""Deprecated alias of :mod:`fogsim.datasets.render` (moved there; removed in the next release).

Importing it emits one ``DeprecationWarning`` naming the new location.
"""

from __future__ import annotations

import warnings

from fogsim.datasets.render import (SPLIT, frame_id, frame_outputs, mor_str, process_frame,
                                    run_render_dataset)

__all__ = ["SPLIT", "frame_id", "frame_outputs", "mor_str", "process_frame", "run_render_dataset"]

warnings.warn("fogsim.render.dataset is deprecated and will be removed in the next release: "
              "import from fogsim.datasets.render instead", DeprecationWarning, stacklevel=2)
