"""Exception types shared by every fogsim domain.

Every error about user input is a :class:`FogsimInputError` whose message is one line that names
the offending file or parameter and says what was expected. The CLI prints that line on stderr and
exits with code 2.
"""

from __future__ import annotations


class FogsimError(Exception):
    """Base class of all fogsim errors."""


class FogsimInputError(FogsimError, ValueError):
    """Bad user input: wrong shape, dtype, range, unit, a missing or corrupt file.

    Parameters
    ----------
    message : str
        One line naming the file or parameter and what was expected.
    """

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


class FogsimDependencyError(FogsimError, ImportError):
    """An optional dependency (extra) is missing; the message says what to install."""
