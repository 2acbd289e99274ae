"""Reading a ``.npy`` header before its data: the one place fogsim parses it.

A hostile ``.npy`` can declare a huge shape in a few bytes, or hold objects, strings or
structured records; readers check the header (:func:`read_npy_header`, :func:`check_real_dtype`)
before anything is allocated or unpickled. Float data read from any file then goes through
:func:`quiet_nans`, so a signalling NaN in the file cannot raise numpy's "invalid value" warning in
later arithmetic.
"""

from __future__ import annotations

import warnings

import numpy as np

from fogsim.errors import FogsimInputError

_KINDS = {"b": "boolean", "c": "complex", "O": "object", "V": "structured", "M": "datetime",
          "m": "timedelta", "U": "string", "S": "bytes"}


def read_npy_header(fp, where: str) -> tuple[tuple[int, ...], np.dtype, int]:
    """``(shape, dtype, data offset)`` from the header of an open ``.npy`` stream (nothing else is
    read); any malformed header is a one-line :class:`FogsimInputError` naming ``where``."""
    npf = np.lib.format
    try:
        with warnings.catch_warnings():  # numpy warns about odd (e.g. Python 2) headers
            warnings.simplefilter("ignore")
            version = npf.read_magic(fp)
            if version == (1, 0):
                shape, _fortran, dtype = npf.read_array_header_1_0(fp)
            else:  # 2.0, and 3.0 (utf-8 field names: structured arrays, refused by the callers)
                shape, _fortran, dtype = npf.read_array_header_2_0(fp)
            offset = fp.tell()
    except Exception as exc:  # noqa: BLE001 - numpy raises ValueError, EOFError, SyntaxError, ...
        raise FogsimInputError(f"{where}: not a readable .npy array ({' '.join(str(exc).split())})") from None
    return tuple(int(n) for n in shape), np.dtype(dtype), offset


def check_real_dtype(where: str, what: str, dtype: np.dtype) -> None:
    """Refuse anything but a plain real numeric dtype (float or integer)."""
    if dtype.kind not in "fiu" or dtype.fields is not None or dtype.subdtype is not None:
        kind = _KINDS.get(dtype.kind, str(dtype))
        raise FogsimInputError(f"{where}: expected a real numeric {what} array (float or integer), "
                               f"got a {kind} array (dtype {dtype})")


def quiet_nans(a: np.ndarray) -> np.ndarray:
    """``a`` with every NaN made a quiet NaN (a copy only where a read-only array holds one).

    A file can store signalling NaNs (an IEEE 754 NaN whose top mantissa bit is clear, e.g. float32
    ``0x7f800001``). They compare and read as NaN, but a cast or any arithmetic on them raises the
    floating-point "invalid" flag: numpy's ``RuntimeWarning: invalid value encountered``, far from
    the file that caused it. Readers call this on the float data they return; ``np.isnan`` itself
    raises no flag. Arrays without NaN (and non-float arrays) are returned as they are.
    """
    if a.dtype.kind != "f":
        return a
    nan = np.isnan(a)
    if not nan.any():
        return a
    if not a.flags.writeable:
        a = a.copy()
    a[nan] = np.nan
    return a
