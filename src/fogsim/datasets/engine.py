"""Engines that run one per-frame function over many tasks: in-process, a local process pool,
or a Ray cluster (optional extra ``fogsim[ray]``).

The per-frame function takes one task (a picklable dict) and returns a record dict. Exceptions
are caught per task and turned into a ``failed`` record with the reason, so one bad frame never
stops a run.
"""

from __future__ import annotations

import contextlib
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from fogsim.errors import FogsimDependencyError, FogsimInputError

ENGINES = ("local", "ray")


def safe_call(fn: Callable[[dict], dict], task: dict) -> dict:
    """Run ``fn(task)``; on an exception return a ``failed`` record naming the reason.

    The frame runs inside :func:`fogsim.io.atomic.all_or_nothing`: its outputs appear together
    when it succeeds and none of them when it fails; an output resolving to one of the task's
    ``input_files`` is refused.
    """
    from fogsim.io.atomic import all_or_nothing

    t0 = time.perf_counter()
    try:
        inputs = [(p, f"input {role}") for role, p in (task.get("input_files") or {}).items() if p]
        with all_or_nothing(inputs):
            rec = fn(task)
        rec.setdefault("status", "ok")
        worker = _worker_identity()
        if worker:
            rec.setdefault("worker", worker)
        return rec
    except MemoryError:
        return {"frame": task.get("frame"), "status": "failed", "error": "out of memory",
                "params_hash": task.get("params_hash"), "params": task.get("params"),
                "timings_s": {"total": round(time.perf_counter() - t0, 4)}}
    except Exception as exc:  # noqa: BLE001 - one bad frame must not stop the run
        reason = str(exc) if isinstance(exc, FogsimInputError) else f"{type(exc).__name__}: {exc}"
        return {"frame": task.get("frame"), "status": "failed", "error": reason,
                "params_hash": task.get("params_hash"), "params": task.get("params"),
                "traceback": None if isinstance(exc, FogsimInputError) else traceback.format_exc(limit=4),
                "timings_s": {"total": round(time.perf_counter() - t0, 4)}}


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
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")  # safe with threads and numba in the parent
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    futs = [pool.submit(safe_call, fn, t) for t in tasks]
    try:
        for f in as_completed(futs):
            yield f.result()
    except BaseException:
        # Ctrl-C, SIGTERM (raised as an exception by the CLI) or a closed generator: stop the
        # workers now, so none keeps writing after the run is over. A frame interrupted this way
        # has no manifest record and leaves no output (only temporary files, removed on resume).
        _stop_pool(pool, futs)
        raise
    else:
        pool.shutdown(wait=True)


def _worker_init() -> None:
    """Worker processes leave SIGINT to the coordinator (which stops them) and die on SIGTERM."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _stop_pool(pool, futs) -> None:  # noqa: ARG001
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


def check_ray_address(address: str, timeout_s: float = 10.0) -> None:
    """Fail fast, with one line, when a Ray address cannot be reached (``ray.init`` would hang).

    ``auto`` and ``local`` are left to Ray; ``host:port`` and ``ray://host:port`` are tried with a
    TCP connection of at most ``timeout_s`` seconds.
    """
    import socket

    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1].split("/", 1)[0]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise FogsimInputError(f"--ray-address {address!r}: expected host:port, ray://host:port or auto")
    try:
        with socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise FogsimInputError(f"--ray-address {address}: cannot reach a Ray cluster there "
                               f"({exc.strerror or exc}; waited up to {timeout_s:g} s)") from None


#: Environment variables that reach Ray workers (through the task's runtime environment).
FORWARDED_ENV_PREFIXES = ("FOGSIM_",)
FORWARDED_ENV = ("DRJIT_LIBLLVM_PATH", "OMP_NUM_THREADS", "NUMBA_NUM_THREADS")

_PREFLIGHT_SRC = """
def preflight(paths, version):
    import os, socket, sys
    info = {"host": socket.gethostname(), "python": sys.version.split()[0], "problems": []}
    try:
        import fogsim
        info["version"] = fogsim.__version__
        if fogsim.__version__ != version:
            info["problems"].append("fogsim %s installed, the driver runs %s" % (fogsim.__version__, version))
    except Exception as exc:
        info["version"] = None
        info["problems"].append("fogsim is not importable (%s: %s); pip install fogsim==%s there"
                                % (type(exc).__name__, exc, version))
    for role, (path, need_write) in sorted(paths.items()):
        if not os.path.exists(path):
            info["problems"].append("%s %s is not visible" % (role, path))
        elif need_write and not os.access(path, os.W_OK | os.X_OK):
            info["problems"].append("%s %s is not writable" % (role, path))
    return info
"""


def _preflight_function():
    """The per-node check, built outside any importable module so that Ray ships it by value:
    it must run on a node where fogsim itself is missing, to say so."""
    ns: dict[str, Any] = {"__name__": "fogsim_preflight"}
    exec(compile(_PREFLIGHT_SRC, "<fogsim preflight>", "exec"), ns)  # noqa: S102 - our own source
    return ns["preflight"]


def forwarded_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The driver's fogsim settings that Ray workers get as their environment."""
    import os

    env = {k: v for k, v in os.environ.items()
           if k.startswith(FORWARDED_ENV_PREFIXES) or k in FORWARDED_ENV}
    env.update(extra or {})
    return env


def ray_preflight(ray, paths: dict[str, tuple[str, bool]], timeout_s: float = 120.0) -> list[dict]:
    """Run the preflight check once on every alive node; raise one line naming what is wrong.

    ``paths`` maps a role (``input root``, ``output root``) to ``(absolute path, must be writable)``.
    The input and output roots must be on a filesystem shared by every node, at the same path.
    """
    from fogsim import __version__

    try:
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    except ImportError:  # pragma: no cover - very old Ray
        NodeAffinitySchedulingStrategy = None  # noqa: N806
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    check = ray.remote(num_cpus=0, max_retries=0)(_preflight_function())
    refs = []
    for n in nodes:
        opts: dict[str, Any] = {}
        if NodeAffinitySchedulingStrategy is not None:
            opts["scheduling_strategy"] = NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
        refs.append((n, check.options(**opts).remote(paths, __version__)))
    infos, problems = [], []
    for n, ref in refs:
        where = f"node {n.get('NodeManagerAddress', '?')} ({n['NodeID'][:8]})"
        try:
            info = ray.get(ref, timeout=timeout_s)
        except Exception as exc:  # noqa: BLE001 - any failure of the probe is a problem of that node
            problems.append(f"{where}: preflight failed ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})")
            continue
        info["node"] = where
        infos.append(info)
        problems += [f"{where}: {p}" for p in info["problems"]]
    if problems:
        raise FogsimInputError("Ray preflight: " + "; ".join(problems) + " (every node needs the same "
                               "fogsim version, and the input and output roots on a shared filesystem "
                               "at the same absolute path)")
    return infos


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send everything written to file descriptor 1 (Ray's own log lines included) to stderr,
    so that a command's JSON summary is the only thing on stdout."""
    import os
    import sys

    try:
        sys.stdout.flush()
        saved = os.dup(1)
        os.dup2(2, 1)
    except (OSError, ValueError, AttributeError):  # no real stdout (embedded, captured)
        yield
        return
    try:
        yield
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def resolve_ray_address(address: str | None) -> str | None:
    """``--ray-address``, else ``$RAY_ADDRESS``; ``None`` means start a private local Ray."""
    import os

    return address or os.environ.get("RAY_ADDRESS") or None


def _iter_ray(fn, tasks: list[dict], workers: int | None, address: str | None,
              paths: dict[str, tuple[str, bool]] | None = None,
              env: dict[str, str] | None = None) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise FogsimDependencyError("--engine ray needs Ray: pip install 'fogsim[ray]'") from None
    import os
    import warnings

    started = False
    with stdout_to_stderr():
        if not ray.is_initialized():
            address = resolve_ray_address(address)
            kw: dict[str, Any] = {"ignore_reinit_error": True, "include_dashboard": False,
                                  "log_to_driver": False, "logging_level": "WARNING"}
            if address:
                check_ray_address(address)
                kw["address"] = address  # an existing cluster: its own CPUs, no num_cpus
            else:
                warnings.warn("--engine ray without --ray-address or RAY_ADDRESS: starting a private "
                              f"one-node Ray with {max(1, workers or 1)} CPUs on this machine",
                              stacklevel=2)
                kw["num_cpus"] = max(1, workers or os.cpu_count() or 1)
            try:
                ray.init(**kw)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = f"--ray-address {address}" if address else "--engine ray"
                raise FogsimInputError(f"{where}: cannot connect to a Ray cluster "
                                       f"({' '.join(str(exc).split())[:200]})") from None
            started = True
    try:
        if paths:
            with stdout_to_stderr():
                ray_preflight(ray, paths)
        opts: dict[str, Any] = {}
        wenv = forwarded_env(env)
        if wenv:
            opts["runtime_env"] = {"env_vars": wenv}
        remote = ray.remote(num_cpus=1, max_retries=3, retry_exceptions=False)(safe_call).options(**opts)
        fn_ref = ray.put(fn)
        cap = len(tasks) if not workers else max(1, int(workers))
        queue = list(reversed(tasks))
        pending: dict[Any, dict] = {}
        while queue or pending:
            while queue and len(pending) < cap:
                t = queue.pop()
                pending[remote.remote(fn_ref, t)] = t
            done, _ = ray.wait(list(pending), num_returns=1)
            for d in done:
                task = pending.pop(d)
                try:
                    yield ray.get(d)
                except ray.exceptions.RayError as exc:  # a worker or node died: that frame failed
                    yield {"frame": task.get("frame"), "status": "failed",
                           "error": f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}",
                           "params_hash": task.get("params_hash"), "params": task.get("params")}
    finally:
        if started:
            with stdout_to_stderr():
                ray.shutdown()


def run_tasks(fn: Callable[[dict], dict], tasks: Iterable[dict], *, workers: int | None = 1,
              engine: str = "local", ray_address: str | None = None, progress: bool = True,
              desc: str = "frames", on_result: Callable[[dict], None] | None = None,
              output_root: str | None = None, input_roots: dict[str, str] | None = None,
              env: dict[str, str] | None = None) -> list[dict]:
    """Run ``fn`` over ``tasks`` and return the records (in completion order).

    Parameters
    ----------
    fn : callable
        A top-level (picklable) function ``task -> record``.
    workers : int or None
        ``local``: parallel processes (None: 1). ``ray``: at most this many frames in flight on
        the cluster (None: as many as the cluster schedules, one CPU each).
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
        Where the frames write; when the run is interrupted (Ctrl-C, SIGTERM) the temporary files
        of the workers it stopped are removed from there.
    """
    if engine not in ENGINES:
        raise FogsimInputError(f"engine={engine!r}: expected one of {', '.join(ENGINES)}")
    if workers is not None and workers < 1:
        raise FogsimInputError(f"workers={workers}: expected >= 1")
    tasks = list(tasks)
    if engine == "local":
        it = _iter_local(fn, tasks, workers or 1)
    else:
        paths = {f"{role}": (str(p), False) for role, p in (input_roots or {}).items()}
        if output_root is not None:
            from pathlib import Path

            Path(output_root).mkdir(parents=True, exist_ok=True)
            paths["output root"] = (str(output_root), True)
        it = _iter_ray(fn, tasks, workers, ray_address, paths=paths if tasks else None, env=env)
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
    except BaseException:
        if output_root is not None:
            from fogsim.io.atomic import remove_stale_temporaries

            with contextlib.suppress(Exception):
                remove_stale_temporaries(output_root)
        raise
    finally:
        if bar is not None:
            bar.close()
    return out
