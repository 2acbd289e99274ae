"""The one assertion of the input-validation tests: a call is refused with a one-line
:class:`fogsim.FogsimInputError` whose message names the parameter (or file)."""

from __future__ import annotations

import pytest

from fogsim.errors import FogsimInputError


def refused(fn, *args, match: str, **kw) -> str:
    """Call ``fn(*args, **kw)``; assert a FogsimInputError whose message is one line containing
    ``match`` (a plain substring, not a regex); return the message."""
    with pytest.raises(FogsimInputError) as ei:
        fn(*args, **kw)
    msg = str(ei.value)
    assert "\n" not in msg and match in msg, msg
    return msg


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """``fogsim ARGV`` in-process: its exit code (argparse's SystemExit included), stdout and
    stderr (captured by ``capsys``)."""
    from fogsim.cli.main import main

    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    out = capsys.readouterr()
    return rc, out.out, out.err
