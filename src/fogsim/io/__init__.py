"""File formats and output guarantees: images, depth maps, point clouds, ``.npy`` headers, atomic writes.

* :mod:`fogsim.io.images` -- reading and writing 8/16-bit images (size limits, colour order);
* :mod:`fogsim.io.depth` -- metric depth from ``.npy/.npz``, scaled 16-bit PNG, EXR, disparity;
* :mod:`fogsim.io.pointcloud` -- KITTI ``.bin``, nuScenes, PCD, PLY, LAS/LAZ point clouds;
* :mod:`fogsim.io.lidar_datasets` -- Waymo v2, Argoverse 2, ONCE and PandaSet LiDAR frames;
* :mod:`fogsim.io.npy` -- one ``.npy`` header reader (shape, dtype) before loading, and
  :func:`~fogsim.io.npy.quiet_nans` for the float data every reader returns;
* :mod:`fogsim.io.native_output` -- what native decoders (libjpeg, OpenEXR) print, caught into
  fogsim's one-line error or a ``DecoderWarning``;
* :mod:`fogsim.io.atomic` -- all-or-nothing writes (docs/reliability.md).
* :mod:`fogsim.io.vdb` -- NanoVDB (``.nvdb``) fog fields through NVIDIA Warp (the ``vdb`` extra).
"""

import lazy_loader as _lazy

# Lazy (SPEC 1): submodules load on first attribute access (OpenCV only with fogsim.io.images).
# Nothing is exported with ``import *`` (as before).
__getattr__, __dir__, _ = _lazy.attach(__name__,
                                       submodules=["atomic", "depth", "images", "lidar_datasets",
                                                   "native_output", "npy", "pointcloud", "vdb"])

__all__: list[str] = []
