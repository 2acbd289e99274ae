"""``fogsim view``: a local web app to look at fog (frames, LiDAR scans, dataset runs).

Modules (the web stack, starlette + uvicorn from the optional extra ``fogsim[view]``, is imported
only by :mod:`fogsim.view.app` and :mod:`fogsim.view.server`):

* :mod:`fogsim.view.paths` -- files under the served root only (path traversal refused);
* :mod:`fogsim.view.params` -- validation of the numeric query parameters;
* :mod:`fogsim.view.frame` -- the frame view: ``fogsim image``'s own arguments and fog call,
  with the loaded frame cached;
* :mod:`fogsim.view.lidar` -- the LiDAR view: scans before/after :func:`fogsim.lidar.fog_points`;
* :mod:`fogsim.view.dataset` -- the dataset browser: a run's ``manifest.jsonl``;
* :mod:`fogsim.view.app` -- the ASGI app; :mod:`fogsim.view.server` -- running it;
* :mod:`fogsim.view.rerun_export` -- ``fogsim lidar --rerun out.rrd`` (``fogsim[rerun]``).

See docs/viewer.md.
"""
