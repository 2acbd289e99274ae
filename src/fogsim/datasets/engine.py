"""Engines that run one per-frame function over many tasks: in-process, a local process pool,
or a Ray cluster (optional extra ``fogsim[ray]``).

The per-frame function takes one task (a picklable dict) and returns a record dict. Exceptions
are caught per task and turned into a ``failed`` record with the reason, so one bad frame never
stops a run.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from fogsim.errors import FogsimDependencyError, FogsimInputError

ENGINES = ("local", "ray")


def safe_call(fn: Callable[[dict], dict], task: dict) -> dict:
    """Run ``fn(task)``; on an exception return a ``failed`` record naming the reason."""
    t0 = time.perf_counter()
    try:
        rec = fn(task)
        rec.setdefault("status", "ok")
        return rec
    except Exception as exc:  # noqa: BLE001 - one bad frame must not stop the run
        reason = str(exc) if isinstance(exc, FogsimInputError) else f"{type(exc).__name__}: {exc}"
        return {"frame": task.get("frame"), "status": "failed", "error": reason,
                "params_hash": task.get("params_hash"), "params": task.get("params"),
                "traceback": None if isinstance(exc, FogsimInputError) else traceback.format_exc(limit=4),
                "timings_s": {"total": round(time.perf_counter() - t0, 4)}}


def _iter_local(fn, tasks: list[dict], workers: int) -> Iterator[dict]:
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield safe_call(fn, t)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")  # safe with threads and numba in the parent
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futs = [pool.submit(safe_call, fn, t) for t in tasks]
        try:
            for f in as_completed(futs):
                yield f.result()
        except BaseException:
            for f in futs:
                f.cancel()
            raise


def _iter_ray(fn, tasks: list[dict], workers: int, address: str | None) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise FogsimDependencyError("--engine ray needs Ray: pip install 'fogsim[ray]'") from None
    started = False
    if not ray.is_initialized():
        kw: dict[str, Any] = {"ignore_reinit_error": True, "include_dashboard": False,
                              "log_to_driver": False}
        if address:
            kw["address"] = address
        else:
            kw["num_cpus"] = max(1, workers)
        ray.init(**kw)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(safe_call)
        fn_ref = ray.put(fn)
        pending = [remote.remote(fn_ref, t) for t in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for d in done:
                yield ray.get(d)
    finally:
        if started:
            ray.shutdown()


def run_tasks(fn: Callable[[dict], dict], tasks: Iterable[dict], *, workers: int = 1,
              engine: str = "local", ray_address: str | None = None, progress: bool = True,
              desc: str = "frames", on_result: Callable[[dict], None] | None = None) -> list[dict]:
    """Run ``fn`` over ``tasks`` and return the records (in completion order).

    Parameters
    ----------
    fn : callable
        A top-level (picklable) function ``task -> record``.
    workers : int
        Parallel workers (processes, or Ray CPUs for a local Ray instance).
    engine : {"local", "ray"}
    ray_address : str, optional
        Address of an existing Ray cluster (``ray://...`` or ``auto``).
    progress : bool
        Show a progress bar with frames per second and time left.
    on_result : callable, optional
        Called in this process with each record as it arrives (e.g. to append to a manifest).
    """
    if engine not in ENGINES:
        raise FogsimInputError(f"engine={engine!r}: expected one of {', '.join(ENGINES)}")
    if workers < 1:
        raise FogsimInputError(f"workers={workers}: expected >= 1")
    tasks = list(tasks)
    it = _iter_local(fn, tasks, workers) if engine == "local" else _iter_ray(fn, tasks, workers, ray_address)
    bar = None
    if progress and tasks:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc=desc, unit="frame", dynamic_ncols=True)
    out = []
    try:
        for rec in it:
            out.append(rec)
            if on_result is not None:
                on_result(rec)
            if bar is not None:
                bar.update(1)
                if rec.get("status") != "ok":
                    bar.set_postfix_str(f"failed: {rec.get('frame')}")
    finally:
        if bar is not None:
            bar.close()
    return out
