"""Numba kernels compiled on first use, so importing a module costs no JIT (one mechanism for
every module that needs it: :mod:`fogsim.physics.field`, :mod:`fogsim.physics._field_image`).

A module marks its kernels with ``@kernels.register(...)`` and calls ``kernels.compile()``
before running them; compile replaces each marked function in the module's globals by
``numba.njit(nogil=True, cache=True, **opts)`` of it (kernels call each other through the
module globals), once per process and thread-safe.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class LazyKernels:
    """The lazily compiled kernels of one module (give it the module's ``globals()``)."""

    def __init__(self, namespace: dict) -> None:
        self._ns = namespace
        self._marked: list[tuple[str, dict]] = []
        self._lock = threading.Lock()
        self.ready = False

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

            for name, opts in self._marked:
                self._ns[name] = numba.njit(nogil=True, cache=True, **opts)(self._ns[name])
            self.ready = True
