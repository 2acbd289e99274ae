"""Per-call state of a transform, kept per thread.

The torchvision and kornia wrappers receive the depth in ``forward`` but use it in hooks their
framework calls later (``make_params``, ``apply_transform``). Kept on the instance, one instance
shared by threads (a thread-pool loader, a serving process) could use another thread's depth: 135
of 1200 concurrent calls returned the image fogged with another call's depth, silently. The state
now lives in a thread-local table keyed by the instance (module-level, so the transforms still
pickle for spawned DataLoader workers), and nested calls restore the outer call's state.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from typing import Any

_LOCAL = threading.local()


def _calls() -> dict[int, Any]:
    calls = getattr(_LOCAL, "calls", None)
    if calls is None:
        calls = _LOCAL.calls = {}
    return calls


@contextlib.contextmanager
def call_state(owner: object, value: Any) -> Iterator[None]:
    """``value`` is :func:`current` for ``owner`` in this thread while the block runs."""
    calls, key = _calls(), id(owner)
    had, prev = key in calls, calls.get(key)
    calls[key] = value
    try:
        yield
    finally:
        if had:
            calls[key] = prev
        else:
            del calls[key]


def current(owner: object, default: Any = None) -> Any:
    """The state :func:`call_state` set for ``owner`` in this thread (``default`` outside it)."""
    return _calls().get(id(owner), default)
