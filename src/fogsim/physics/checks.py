"""The validators of numeric parameters shared by :mod:`fogsim.physics` and :mod:`fogsim.image`.

One place says what a number parameter accepts and how a refusal reads: a
:class:`~fogsim.errors.FogsimInputError` whose one-line message names the parameter, shows the
value and says what was expected.

* :func:`real_scalar` -- one real number: a Python ``int``/``float``, a numpy integer or floating
  scalar, or a numeric array holding exactly one element; never ``bool``, ``None``, a string,
  a complex number, NaN, or (unless ``allow_inf``) an infinity. Returns a Python ``float``.
* :func:`int_scalar` -- one integer (Python or numpy; never ``bool`` or a float). Returns ``int``.
* :func:`as_generator` -- an ``rng`` argument: a ``numpy.random.Generator`` or an int seed >= 0
  (None only where the caller documents a fixed default seed, or draws nothing).
* :func:`real_array` -- an array of real numbers (no ``bool``, strings, objects, complex), no NaN
  (unless ``allow_nan``), optionally within a range. Returns a float array.

>>> real_scalar(2, "scale_height_m", lo=0, lo_open=True)
2.0
>>> real_scalar(True, "mor_m", lo=0, lo_open=True)
Traceback (most recent call last):
    ...
fogsim.errors.FogsimInputError: mor_m=True: expected a finite number > 0
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError

__all__ = ["as_generator", "describe", "int_scalar", "real_array", "real_scalar", "show"]

_REAL_KINDS = "iuf"


def native(a: np.ndarray) -> np.ndarray:
    """``a`` in the machine's byte order (a copy only when it is not): a big-endian ``'>u2'`` is
    then ``uint16`` for every dtype check (``np.dtype('>u2') == np.uint16`` is False), as 16-bit
    PNG data and files from other machines often are."""
    return a if a.dtype.isnative else a.astype(a.dtype.newbyteorder("="))


def show(value: Any) -> str:
    """A short one-line rendering of a value for an error message (arrays by shape)."""
    if isinstance(value, np.ndarray) and value.size > 1:
        return f"<{value.dtype} array of shape {value.shape}>"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _g(x: float) -> str:
    return f"{x:g}"


def describe(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
             hi_open: bool = False, allow_inf: bool = False, noun: str = "number") -> str:
    """``'a finite number > 0'``, ``'a finite number in [0, 1]'``, ``'a number >= 0 (inf
    allowed)'``: the expectation of :func:`real_scalar` in words."""
    base = f"a {noun}" if allow_inf else f"a finite {noun}"
    if lo is not None and hi is not None:
        text = f"{base} in {'(' if lo_open else '['}{_g(lo)}, {_g(hi)}{')' if hi_open else ']'}"
    elif lo is not None:
        text = f"{base} {'>' if lo_open else '>='} {_g(lo)}"
    elif hi is not None:
        text = f"{base} {'<' if hi_open else '<='} {_g(hi)}"
    else:
        text = base
    return text + (" (inf allowed)" if allow_inf else "")


def _in_range(x: float, lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> bool:
    if lo is not None and not (x > lo if lo_open else x >= lo):
        return False
    return not (hi is not None and not (x < hi if hi_open else x <= hi))


def real_scalar(value: Any, name: str, *, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False, hi_open: bool = False, allow_inf: bool = False,
                expected: str | None = None) -> float:
    """``value`` as a Python float, or a :class:`FogsimInputError` naming ``name``.

    Parameters
    ----------
    value :
        A Python ``int`` or ``float``, a numpy integer or floating scalar, or a numeric array with
        exactly one element. ``bool`` (``True`` would read as 1), ``None``, strings and complex
        numbers are refused, as are NaN and (unless ``allow_inf``) infinities.
    name : str
        The parameter's name, as the caller spells it.
    lo, hi : float, optional
        Bounds of the accepted range, closed unless ``lo_open`` / ``hi_open``.
    allow_inf : bool
        Accept ``inf`` / ``-inf`` (still subject to the range).
    expected : str, optional
        What was expected, in words (default: from the range, e.g. "a finite number > 0").
    """
    want = expected or describe(lo, hi, lo_open=lo_open, hi_open=hi_open, allow_inf=allow_inf)
    v = value
    if isinstance(v, np.ndarray):
        if v.dtype.kind not in _REAL_KINDS or v.size != 1:
            raise FogsimInputError(f"{name}={show(value)}: expected {want} (a single real number)")
        v = v.reshape(()).item()
    elif isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise FogsimInputError(f"{name}={show(value)}: expected {want}")
    try:
        x = float(v)
    except OverflowError:  # a Python int beyond float64
        raise FogsimInputError(f"{name}={show(value)}: expected {want}") from None
    if math.isnan(x) or (math.isinf(x) and not allow_inf) or not _in_range(x, lo, hi, lo_open, hi_open):
        raise FogsimInputError(f"{name}={show(value)}: expected {want}")
    return x


def int_scalar(value: Any, name: str, *, lo: int | None = None, hi: int | None = None,
               expected: str | None = None) -> int:
    """``value`` as a Python int (a Python or numpy integer, or an integer array with one
    element; never ``bool`` or a float), within ``[lo, hi]``; else a :class:`FogsimInputError`."""
    want = expected or describe(lo, hi, noun="integer").replace("a finite integer", "an integer")
    v = value
    if isinstance(v, np.ndarray):
        if v.dtype.kind not in "iu" or v.size != 1:
            raise FogsimInputError(f"{name}={show(value)}: expected {want}")
        v = v.reshape(()).item()
    elif isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise FogsimInputError(f"{name}={show(value)}: expected {want}")
    i = int(v)
    if not _in_range(i, lo, hi, False, False):
        raise FogsimInputError(f"{name}={show(value)}: expected {want}")
    return i


def real_array(value: Any, name: str, *, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, hi_open: bool = False, allow_inf: bool = False,
               allow_nan: bool = False, max_ndim: int | None = None, keep_float: bool = False,
               expected: str | None = None) -> np.ndarray:
    """``value`` as a float64 array (``keep_float``: float16/32 arrays keep their dtype) of real
    numbers within the range (NaN refused unless ``allow_nan``, where it passes the range check);
    else a :class:`FogsimInputError` naming ``name`` and the first problem found."""
    one = expected or describe(lo, hi, lo_open=lo_open, hi_open=hi_open, allow_inf=allow_inf)
    want = expected or describe(lo, hi, lo_open=lo_open, hi_open=hi_open, allow_inf=allow_inf,
                                noun="values")[2:]
    if isinstance(value, (bool, np.bool_)) or value is None or isinstance(value, (str, bytes)):
        raise FogsimInputError(f"{name}={show(value)}: expected {one}")
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):  # ragged sequences
        raise FogsimInputError(f"{name}={show(value)}: expected {want} (an array of numbers)") from None
    if a.dtype.kind not in _REAL_KINDS:
        raise FogsimInputError(f"{name}: expected {want}, got an array of {a.dtype}")
    if max_ndim is not None and a.ndim > max_ndim:
        raise FogsimInputError(f"{name}: expected a scalar{' or a 1-D array' if max_ndim >= 1 else ''}"
                               f" of {want}, got shape {a.shape}")
    if not (keep_float and a.dtype.kind == "f"):
        a = a.astype(np.float64, copy=False)
    if a.size:
        # min and max propagate NaN: two reductions, no boolean temporary on the common path
        mn, mx = float(a.min()), float(a.max())
        if math.isnan(mn) and not allow_nan:
            if a.size == 1:
                raise FogsimInputError(f"{name}={show(value)}: expected {one}")
            raise FogsimInputError(f"{name}: contains {int(np.isnan(a).sum())} NaN; expected {want}")
        if math.isnan(mn):
            nan = np.isnan(a)
            if nan.all():
                return a
            mn, mx = float(np.nanmin(a)), float(np.nanmax(a))
        ok = (allow_inf or not (math.isinf(mn) or math.isinf(mx))) and \
            _in_range(mn, lo, hi, lo_open, hi_open) and _in_range(mx, lo, hi, lo_open, hi_open)
        if not ok:
            if a.size == 1:
                raise FogsimInputError(f"{name}={show(value)}: expected {one}")
            if not allow_inf and (math.isinf(mn) or math.isinf(mx)):
                raise FogsimInputError(f"{name}: contains infinite values; expected {want}")
            raise FogsimInputError(f"{name}: values from {mn:g} to {mx:g}; expected {want}")
    return a


def as_generator(rng: Any, name: str = "rng", *, default_seed: int | None = None,
                 allow_none: bool = False) -> np.random.Generator | None:
    """``rng`` as a ``numpy.random.Generator``: itself, or ``default_rng(seed)`` for an int seed
    >= 0 (Python or numpy integer), the one source of randomness.

    None is refused (randomness only from an explicit generator or seed) unless the caller
    documents a default seed, ``default_seed`` (then ``default_rng(default_seed)``:
    reproducible), or ``allow_none`` (None is returned: the caller draws nothing then). A bool,
    a negative or float seed, a string, a legacy ``RandomState`` are refused with a one-line
    :class:`FogsimInputError` naming ``name``. (:func:`fogsim.physics.medium.check_rng` is the
    stricter check of the physics' samplers, which take a Generator only.)

    >>> bool(as_generator(3).integers(10) == as_generator(np.random.default_rng(3)).integers(10))
    True
    >>> as_generator(None, default_seed=0) is not None, as_generator(None, allow_none=True)
    (True, None)
    """
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None and default_seed is not None:
        return np.random.default_rng(default_seed)
    if rng is None and allow_none:
        return None
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, (bool, np.bool_)) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise FogsimInputError(f"{name}={show(rng)}: expected a numpy.random.Generator or an int seed "
                           ">= 0 (numpy.random.default_rng(seed); randomness only from an explicit "
                           "generator or seed)")
