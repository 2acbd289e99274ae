"""Numba kernels compiled on first use, so importing a module costs no JIT (one mechanism for
every module that needs it: :mod:`fogsim.physics.field`, :mod:`fogsim.physics._field_image`).

A module marks its kernels with ``@kernels.register(...)`` and calls ``kernels.compile()``
before running them; compile replaces each marked function in the module's globals by
``numba.njit(nogil=True, cache=True, **opts)`` of it (kernels call each other through the
module globals), once per process and thread-safe.

numba's on-disk cache checks only the source file of the function it compiles. A kernel that
calls (and inlines) kernels of *other* modules would load stale machine code after those modules
changed, silently. Such a module names them: ``LazyKernels(globals(), depends_on=(module, ...))``;
the cache entries are then keyed by a digest of those modules' source files too (the digest joins
each kernel's ``__qualname__``, which numba's cache file names use), so a change anywhere
recompiles.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class LazyKernels:
    """The lazily compiled kernels of one module (give it the module's ``globals()``)."""

    def __init__(self, namespace: dict, depends_on: tuple = ()) -> None:
        self._ns = namespace
        self._marked: list[tuple[str, dict]] = []
        self._lock = threading.Lock()
        self._depends_on = tuple(depends_on)
        self.ready = False

    def dependency_digest(self) -> str:
        """Short digest of the source files of the modules this one's kernels call ('' if none)."""
        if not self._depends_on:
            return ""
        import hashlib

        h = hashlib.blake2b(digest_size=6)
        for mod in self._depends_on:
            path = getattr(mod, "__file__", None)
            if path:
                with open(path, "rb") as f:
                    h.update(f.read())
        return h.hexdigest()

    def register(self, **opts: Any) -> Callable:
        """Mark a module-level function as a kernel (compiled with ``opts`` by :meth:`compile`)."""
        def deco(fn: Callable) -> Callable:
            self._marked.append((fn.__name__, opts))
            return fn
        return deco

    def compile(self) -> None:
        """Compile (or load from numba's cache) every marked kernel, once."""
        if self.ready:
            return
        with self._lock:
            if self.ready:
                return
            import numba

            dep = self.dependency_digest()
            for name, opts in self._marked:
                fn = self._ns[name]
                if dep:
                    fn.__qualname__ = f"{fn.__qualname__}__dep{dep}"
                self._ns[name] = numba.njit(nogil=True, cache=True, **opts)(fn)
            self.ready = True
