"""CSV text to bytes that keep file names as the file system has them."""

from __future__ import annotations

import re

#: lone surrogates that ``surrogateescape`` (PEP 383) did not make from a byte of a file name
_OTHER_SURROGATES = re.compile("[\ud800-\udc7f\udd00-\udfff]")


def csv_bytes(text: str) -> bytes:
    """The CSV text as UTF-8. A file name that is not valid UTF-8 reaches Python as lone
    surrogates (``surrogateescape``, PEP 383): they are written back as the name's own bytes,
    so the column holds the name exactly as the file system has it; any other lone surrogate
    (from a json string) is written as a ``\\uXXXX`` escape."""
    text = _OTHER_SURROGATES.sub(lambda m: f"\\u{ord(m.group()):04x}", text)
    return text.encode("utf-8", "surrogateescape")
