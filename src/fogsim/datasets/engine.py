"""Engines that run one per-frame function over many tasks: in-process, a local process pool,
or a Ray cluster (:mod:`fogsim.datasets.ray_engine`, optional extra ``fogsim[ray]``).

The per-frame function takes one task (a picklable dict) and returns a record dict. Exceptions
are caught per task and turned into a ``failed`` record with the reason, so one bad frame never
stops a run.
"""

from __future__ import annotations

import contextlib
import time
import traceback
from collections.abc import Callable, Iterable, Iterator

from fogsim.errors import FogsimInputError

ENGINES = ("local", "ray")


def failed_record(task: dict, error: str, *, seconds: float | None = None,
                  tb: str | None = None, inputs: dict | None = None) -> dict:
    """The manifest record of a frame that failed (any engine, any cause).

    It holds the fields of an ``ok`` record that a failure has (:mod:`fogsim.datasets.manifest`):
    ``frame``, ``params_hash``, ``params``, ``outputs`` (``[]``: a failed frame leaves none),
    ``fogsim_version`` and, where the worker could read them, ``inputs`` (the content digests of
    its input files when it failed); plus ``error`` and ``traceback``."""
    from fogsim import __version__

    rec = {"frame": task.get("frame"), "status": "failed", "error": error,
           "params_hash": task.get("params_hash"), "params": task.get("params"), "traceback": tb,
           "outputs": [], "fogsim_version": __version__}
    if inputs is not None:
        rec["inputs"] = inputs
    if seconds is not None:
        rec["timings_s"] = {"total": round(seconds, 4)}
    return rec


def _failure_inputs(task: dict) -> dict | None:
    """The content digests of a failed frame's inputs (those that exist; a missing one is
    ``"missing"``), or None where they cannot be read (the failure may be that very file)."""
    files = task.get("input_files")
    if not isinstance(files, dict) or not files:
        return None
    from fogsim.datasets.fingerprint import inputs_record

    try:
        return inputs_record(files)
    except Exception:  # noqa: BLE001 - bookkeeping only: the frame's own error is what counts
        return None


def safe_call(fn: Callable[[dict], dict], task: dict) -> dict:
    """Run ``fn(task)``; on an exception return a ``failed`` record naming the reason.

    The frame runs inside :func:`fogsim.io.atomic.all_or_nothing`: its outputs appear together
    when it succeeds and none of them when it fails; an output resolving to one of the task's
    ``input_files`` is refused. The warnings it raises are not shown where it runs (a worker
    process, a Ray node) but recorded, ``raised_warnings``, and shown by :func:`run_tasks` in the
    coordinator, naming the frame, whatever the engine and the number of workers.
    """
    import warnings

    with warnings.catch_warnings(record=True) as caught:  # the filters in force still apply
        rec = _safe_call(fn, task)
    raised: list[dict] = []
    for w in caught:
        item = {"category": f"{w.category.__module__}.{w.category.__qualname__}",
                "message": " ".join(str(w.message).split())}
        if item not in raised:
            raised.append(item)
    if raised:
        rec["raised_warnings"] = raised
    return rec


def show_raised_warnings(rec: dict) -> None:
    """Re-raise, here, the warnings a frame raised where it ran (:func:`safe_call`), each as
    ``<frame>: <message>`` with its category (UserWarning where that is not imported here)."""
    import sys
    import warnings

    for item in rec.get("raised_warnings") or ():
        module, _, name = str(item.get("category", "")).rpartition(".")
        found = getattr(sys.modules.get(module), name, None)  # only classes already imported here
        category = found if isinstance(found, type) and issubclass(found, Warning) else UserWarning
        warnings.warn(f"{rec.get('frame')}: {item.get('message')}", category, stacklevel=2)


def _safe_call(fn: Callable[[dict], dict], task: dict) -> dict:
    from fogsim.io.atomic import all_or_nothing

    t0 = time.perf_counter()
    try:
        inputs = [(p, f"input {role}") for role, p in (task.get("input_files") or {}).items() if p]
        with all_or_nothing(inputs, areas=task.get("input_areas") or ()):
            rec = fn(task)
        rec.setdefault("status", "ok")
        if rec.get("status") == "ok" and task.get("out"):
            sizes = output_sizes(task["out"], rec.get("outputs"))
            if sizes is not None:
                rec["output_bytes"] = sizes
        worker = _worker_identity()
        if worker:
            rec["worker"] = {**worker, **(rec.get("worker") or {})}
        return rec
    except Exception as exc:  # noqa: BLE001 - one bad frame must not stop the run
        interrupt = pending_interrupt(exc)
        if interrupt is not None:  # Ctrl-C that surfaced wrapped (e.g. inside a numba kernel)
            raise interrupt from None
        seconds = time.perf_counter() - t0
        if isinstance(exc, MemoryError):
            return failed_record(task, "out of memory", seconds=seconds)
        if isinstance(exc, FogsimInputError):
            return failed_record(task, str(exc), seconds=seconds, inputs=_failure_inputs(task))
        return failed_record(task, f"{type(exc).__name__}: {exc}", seconds=seconds,
                             tb=traceback.format_exc(limit=4), inputs=_failure_inputs(task))


def output_sizes(root, outputs) -> dict[str, int] | None:
    """``{output: size in bytes}`` of a finished frame's outputs (paths relative to ``root``),
    recorded in its ``ok`` record so that a resumed run does not take a truncated or emptied file
    for a finished one (:meth:`fogsim.datasets.manifest.Manifest.is_complete`). None when the
    record lists no outputs or one cannot be stat'ed (then the old rule, existence, applies)."""
    import os

    if not isinstance(outputs, list) or not outputs or not all(isinstance(o, str) for o in outputs):
        return None
    try:
        return {o: os.stat(os.path.join(root, o)).st_size for o in outputs}
    except OSError:
        return None


def pending_interrupt(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C (or SIGTERM, raised as a :class:`KeyboardInterrupt` subclass) hidden behind
    ``exc``, if any: an interrupt that lands inside compiled code (a numba kernel) can come back
    as ``SystemError: ... returned a result with an exception set`` whose cause is the
    :class:`KeyboardInterrupt`, and an exception raised while one was being handled carries it as
    its context. Such an exception is the interrupt, not a failed frame."""
    seen: set[int] = set()
    todo: list[BaseException | None] = [exc]
    while todo:
        e = todo.pop()
        if e is None or id(e) in seen:
            continue
        seen.add(id(e))
        if isinstance(e, KeyboardInterrupt):
            return e
        todo.extend((e.__cause__, e.__context__))
    return None


def _worker_identity() -> dict | None:
    """Which Ray node ran this task (None outside Ray): recorded in the manifest."""
    import sys

    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return None
    try:
        import socket

        return {"node": ray.get_runtime_context().get_node_id()[:12], "host": socket.gethostname()}
    except Exception:  # noqa: BLE001 - bookkeeping only
        return None


def _iter_local(fn, tasks: list[dict], workers: int) -> Iterator[dict]:
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield safe_call(fn, t)
        return
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    # At most `workers` frames are in the pool at a time, so when a worker process dies (killed
    # by the system for memory, a crash in native code) the frames it may have held are known:
    # each is run again alone in a one-process pool, where a second death names the frame
    # (recorded failed); the others go on in a fresh pool.
    todo = list(range(len(tasks)))[::-1]  # a stack: pop() gives the next task in order
    while todo:
        pool = _new_pool(workers)
        suspects: list[int] = []
        try:
            running: dict = {}
            while todo or running:
                while todo and len(running) < workers:
                    i = todo.pop()
                    running[pool.submit(safe_call, fn, tasks[i])] = i
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                broken = False
                for f in done:
                    i = running.pop(f)
                    try:
                        rec = f.result()
                    except BrokenProcessPool:
                        suspects.append(i)
                        broken = True
                    else:
                        yield rec
                if broken:
                    suspects.extend(running.values())  # their futures fail the same way
                    running.clear()
                    break
        except BaseException:
            # Ctrl-C, SIGTERM (raised as an exception by the CLI) or a closed generator: stop the
            # workers now, so none keeps writing after the run is over. A frame interrupted this
            # way has no manifest record and leaves no output (temporary files, removed on resume).
            _stop_pool(pool)
            raise
        if suspects:
            _stop_pool(pool)
        else:
            pool.shutdown(wait=True)
        for i in sorted(suspects):
            yield _run_alone(fn, tasks[i])


def _new_pool(workers: int):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")  # safe with threads and numba in the parent
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)


def _run_alone(fn, task: dict) -> dict:
    """``task`` in a pool of one process of its own: its record, or a failed one if the process
    dies (the frame that took a worker down with it)."""
    from concurrent.futures.process import BrokenProcessPool

    t0 = time.perf_counter()
    pool = _new_pool(1)
    try:
        rec = pool.submit(safe_call, fn, task).result()
    except BrokenProcessPool:
        _stop_pool(pool)
        return failed_record(task, "the worker process died while running this frame (killed by "
                             "the system, e.g. out of memory, or a crash in native code)",
                             seconds=time.perf_counter() - t0)
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)
    return rec


def _worker_init() -> None:
    """Worker processes leave SIGINT to the coordinator (which stops them), die on SIGTERM, and
    die with the coordinator (a ``kill -9`` of it must not leave them writing outputs)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
    _die_with_parent()


def _die_with_parent() -> None:
    import multiprocessing as mp
    import os
    import sys
    import threading

    proc = mp.parent_process()
    parent = proc.pid if proc is not None and proc.pid else os.getppid()
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        with contextlib.suppress(Exception):  # PR_SET_PDEATHSIG: the kernel kills us at once
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:  # elsewhere (and as a fallback): poll
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="fogsim-parent-watch", daemon=True).start()


def _stop_pool(pool) -> None:
    procs = list((getattr(pool, "_processes", None) or {}).values())
    with contextlib.suppress(Exception):
        pool.shutdown(wait=False, cancel_futures=True)  # pending tasks never start
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(timeout=10)
            if p.is_alive():
                p.kill()


def run_tasks(fn: Callable[[dict], dict], tasks: Iterable[dict], *, workers: int | None = 1,
              engine: str = "local", ray_address: str | None = None, progress: bool = True,
              desc: str = "frames", on_result: Callable[[dict], None] | None = None,
              output_root: str | None = None, input_roots: dict[str, str] | None = None,
              env: dict[str, str] | None = None) -> list[dict]:
    """Run ``fn`` over ``tasks`` and return the records (in completion order).

    With no task (a finished run resumed) it returns ``[]`` at once: no process pool, and no Ray
    cluster connected to or started (a private Ray costs seconds and a warning).

    Parameters
    ----------
    fn : callable
        A top-level (picklable) function ``task -> record``.
    workers : int or None
        An int >= 1 (never a bool, a float or a string) or None. ``local``: parallel processes
        (None: 1; never more than there are tasks). ``ray``: at most this many frames in flight
        on the cluster (None: as many as the cluster schedules, one CPU each).
    engine : {"local", "ray"}
    ray_address : str, optional
        Address of an existing Ray cluster (``host:port``, ``ray://host:port`` or ``auto``);
        default ``$RAY_ADDRESS``; with neither, a private one-node Ray is started (with a warning).
    input_roots : dict, optional
        ``{role: absolute path}`` of the inputs; with ``output_root`` they are checked on every Ray
        node before any frame runs (:func:`ray_preflight`).
    env : dict, optional
        Extra environment for Ray workers, added to the driver's ``FOGSIM_*`` settings.
    progress : bool
        Show a progress bar with frames per second and time left.
    on_result : callable, optional
        Called in this process with each record as it arrives (e.g. to append to a manifest).
    output_root : path, optional
        Where the frames write; when the run ends, or is interrupted (Ctrl-C, SIGTERM), the
        temporary files of dead workers (those it stopped, a lost node's) are removed from there.
    """
    if engine not in ENGINES:
        raise FogsimInputError(f"engine={engine!r}: expected one of {', '.join(ENGINES)}")
    if workers is not None:
        from fogsim.physics.checks import int_scalar

        workers = int_scalar(workers, "workers", lo=1)  # never a bool, a float or a string
    tasks = list(tasks)
    if not tasks:  # nothing to do (a finished run resumed): no pool, no Ray cluster to start
        return []
    if engine == "local":
        # more processes than frames would only idle (and a huge count cannot be a pool's size)
        it = _iter_local(fn, tasks, min(workers or 1, max(1, len(tasks))))
    else:
        paths = {f"{role}": (str(p), False) for role, p in (input_roots or {}).items()}
        if output_root is not None:  # created by iter_ray once connected: a refused address or
            paths["output root"] = (str(output_root), True)  # preflight leaves no empty folder
        from fogsim.datasets.ray_engine import iter_ray

        it = iter_ray(fn, tasks, workers, ray_address, paths=paths if tasks else None, env=env)
    bar = None
    if progress and tasks:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc=desc, unit="frame", dynamic_ncols=True)
    out = []
    n_failed = 0
    try:
        for rec in it:
            show_raised_warnings(rec)
            out.append(rec)
            if on_result is not None:
                on_result(rec)
            if rec.get("status") != "ok":
                n_failed += 1
            if bar is not None:
                bar.update(1)
                if rec.get("status") != "ok":
                    bar.set_postfix_str(f"failed: {n_failed} (last {rec.get('frame')})")
        if output_root is not None:  # a worker killed during the run (a lost node) died after the
            # run's first sweep: its half-written frame's temporary files go now
            from fogsim.io.atomic import remove_stale_temporaries

            with contextlib.suppress(Exception):
                remove_stale_temporaries(output_root)
    except BaseException:
        # stop the workers first (an interrupt that lands outside the iterator -- while a record
        # is written -- leaves it suspended with its workers alive), so that the temporary files of
        # a frame they were writing belong to dead processes and are removed here
        close = getattr(it, "close", None)
        if close is not None:
            with contextlib.suppress(BaseException):
                close()
        if output_root is not None:
            from fogsim.io.atomic import remove_stale_temporaries

            with contextlib.suppress(Exception):
                remove_stale_temporaries(output_root)
        raise
    finally:
        if bar is not None:
            bar.close()
    return out
