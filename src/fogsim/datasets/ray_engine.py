"""The Ray engine of :func:`fogsim.datasets.engine.run_tasks` (optional extra ``fogsim[ray]``).

On a cluster the driver (this process) resolves the address (``--ray-address``, ``$RAY_ADDRESS``,
``auto``; a private one-node Ray otherwise, with a warning), fails fast on an unreachable one,
runs a preflight task on every alive node (fogsim importable, same version, input roots visible,
output root writable), forwards fogsim's settings to the workers through Ray's runtime
environment, keeps at most ``workers`` frames in flight, turns a dead worker or node into a
``failed`` record of that frame, and keeps stdout for the command's JSON summary (Ray's own
output goes to stderr). See docs/scaling.md.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from fogsim.errors import FogsimDependencyError, FogsimInputError


def check_ray_address(address: str, timeout_s: float = 10.0, source: str = "--ray-address") -> None:
    """Fail fast, with one line, when a Ray address cannot be reached (``ray.init`` would hang).

    ``auto`` and ``local`` are left to Ray; ``host:port`` and ``ray://host:port`` are tried with a
    TCP connection of at most ``timeout_s`` seconds. ``source`` names where the address came from
    in the message (``--ray-address`` or ``RAY_ADDRESS``).
    """
    import socket

    if address in ("auto", "local"):
        return
    where = _address_name(address, source)
    hostport = address.split("://", 1)[-1].split("/", 1)[0]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise FogsimInputError(f"{_address_name(repr(address), source)}: expected host:port, "
                               "ray://host:port or auto")
    try:
        with socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise FogsimInputError(f"{where}: cannot reach a Ray cluster there "
                               f"({exc.strerror or exc}; waited up to {timeout_s:g} s)") from None


def _address_name(address: str, source: str) -> str:
    """``--ray-address X`` or ``RAY_ADDRESS=X`` (the environment variable), for messages."""
    return f"{source}={address}" if source == "RAY_ADDRESS" else f"{source} {address}"


#: The signals whose handlers ``ray.init`` replaces (Ray's driver handler exits with the signal
#: number as status, its C++ core's dumps a stack trace and aborts): restored right after it.
_KEPT_SIGNALS = ("SIGTERM", "SIGINT", "SIGHUP")


@contextlib.contextmanager
def keep_signal_handlers() -> Iterator[None]:
    """Restore this process's SIGTERM, SIGINT and SIGHUP handlers after the block (``ray.init``),
    so that the caller's handling applies (the CLI: SIGTERM ends a run as Ctrl-C does, rc 143,
    one line). Outside the main thread nothing can be (or was) changed, and nothing is done."""
    import signal
    import threading

    saved = {}
    if threading.current_thread() is threading.main_thread():
        for name in _KEPT_SIGNALS:
            sig = getattr(signal, name, None)
            if sig is not None:
                with contextlib.suppress(ValueError, OSError):
                    h = signal.getsignal(sig)
                    if h is not None:  # None: installed outside Python, cannot be restored
                        saved[sig] = h
    try:
        yield
    finally:
        for sig, h in saved.items():
            # always set again, even where Python still believes it is in place: Ray's C++
            # core replaced it below Python (sigaction), so only a new signal.signal() restores it
            with contextlib.suppress(ValueError, OSError, TypeError):
                signal.signal(sig, h)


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


def iter_ray(fn, tasks: list[dict], workers: int | None, address: str | None,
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
            source = "--ray-address" if address else "RAY_ADDRESS"
            address = resolve_ray_address(address)
            kw: dict[str, Any] = {"ignore_reinit_error": True, "include_dashboard": False,
                                  "log_to_driver": False, "logging_level": "WARNING"}
            if address:
                check_ray_address(address, source=source)
                kw["address"] = address  # an existing cluster: its own CPUs, no num_cpus
            else:
                kw["num_cpus"] = max(1, workers or os.cpu_count() or 1)
                warnings.warn("--engine ray without --ray-address or RAY_ADDRESS: starting a private "
                              f"one-node Ray with {kw['num_cpus']} CPUs on this machine",
                              stacklevel=2)
            try:
                with keep_signal_handlers():  # ray.init installs its own SIGTERM handlers
                    ray.init(**kw)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = _address_name(address, source) if address else "--engine ray"
                what = "cannot connect to a Ray cluster" if address else "cannot start a local Ray"
                raise FogsimInputError(f"{where}: {what} "
                                       f"({' '.join(str(exc).split())[:200]})") from None
            except BaseException:  # interrupted while Ray started: stop what was started
                with contextlib.suppress(BaseException):
                    ray.shutdown()
                raise
            started = True
    created: list = []
    try:
        for _role, (path, need_write) in (paths or {}).items():
            if need_write:  # the output root, created only now that the cluster answered
                created += _make_folder(path)
        if paths:
            with stdout_to_stderr():
                ray_preflight(ray, paths)
    except BaseException:
        _remove_empty(created)  # a refused preflight leaves no empty output folder behind
        if started:
            with stdout_to_stderr(), contextlib.suppress(BaseException):
                ray.shutdown()
        raise
    yield from _run(ray, fn, tasks, workers, env, started)


def _make_folder(path: str) -> list:
    """Create ``path`` and its missing parents; return those it created (deepest last)."""
    from pathlib import Path

    p = Path(path)
    missing = []
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    try:
        Path(path).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FogsimInputError(f"{path}: cannot create the output folder ({exc.strerror})") from None
    return list(reversed(missing))


def _remove_empty(folders: list) -> None:
    for d in reversed(folders):
        with contextlib.suppress(OSError):
            d.rmdir()


@contextlib.contextmanager
def _signals_seen_through_ray(notes: list) -> Iterator[None]:
    """While Ray's blocking calls run: a Python handler of SIGTERM / SIGHUP (the CLI's, which
    raises its own ``KeyboardInterrupt`` subclass) still runs, but Ray turns whatever it raises
    into a plain ``KeyboardInterrupt`` (rc 130, "interrupted", for a SIGTERM). The exception the
    handler raised is noted here, so that the caller raises that one instead."""
    import signal
    import threading

    wrapped = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            sig = getattr(signal, name, None)
            prev = signal.getsignal(sig) if sig is not None else None
            if not callable(prev):
                continue

            def handler(signum, frame, _prev=prev):
                try:
                    _prev(signum, frame)
                except BaseException as exc:
                    notes.append(exc)
                    raise

            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, handler)
                wrapped[sig] = (prev, handler)
    try:
        yield
    finally:
        for sig, (prev, handler) in wrapped.items():
            with contextlib.suppress(ValueError, OSError, TypeError):
                if signal.getsignal(sig) is handler:
                    signal.signal(sig, prev)


def _run(ray, fn, tasks: list[dict], workers: int | None, env: dict[str, str] | None,
         started: bool) -> Iterator[dict]:
    notes: list[BaseException] = []
    try:
        with _signals_seen_through_ray(notes):
            yield from _loop(ray, fn, tasks, workers, env)
    except KeyboardInterrupt as exc:
        if notes and notes[-1] is not exc:  # a SIGTERM that Ray reported as Ctrl-C
            raise notes[-1] from None
        raise
    finally:
        if started:
            with stdout_to_stderr():
                ray.shutdown()


def _loop(ray, fn, tasks: list[dict], workers: int | None, env: dict[str, str] | None) -> Iterator[dict]:
    opts: dict[str, Any] = {}
    wenv = forwarded_env(env)
    if wenv:
        opts["runtime_env"] = {"env_vars": wenv}
    from fogsim.datasets.engine import failed_record, safe_call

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
                yield failed_record(task, f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}")
