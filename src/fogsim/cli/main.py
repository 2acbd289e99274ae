"""The ``fogsim`` command: one sub-command per module in :mod:`fogsim.cli`.

Each command module defines ``add_parser(subparsers)`` which registers itself and sets
``func`` (a callable taking the parsed args and returning an exit code).

Exit codes (docs/reliability.md):

* 0 success; 1 a dataset run with failed frames (``estimate --folder``: any failed image), or an
  internal error (one line; the traceback
  with ``--debug``); 2 bad input or an unusable environment (missing/corrupt file, unwritable
  output, full disk), always one line on stderr that names the file or parameter;
* 130 interrupted (SIGINT), 143 terminated (SIGTERM), 129 hung up (SIGHUP: the terminal closed),
  141 stdout closed (broken pipe).

A single-call command (image, compose, lidar, ...) runs inside
:func:`fogsim.io.atomic.all_or_nothing`: all its outputs appear at the end, or none does; the lines
that report them (``wrote X``, ``--json`` records; :func:`fogsim.cli.common.report_after_commit`)
are printed after that, so a reader that closes stdout early gets exit status 141 with the
outputs in place. Dataset
commands (cityscapes, folders, render) get the same guarantee per frame (``per_frame_outputs``).
A long-running server (view, ``long_running``) runs outside any transaction: what it writes while
serving must appear at once, not when it stops.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
import traceback
from collections.abc import Sequence

from fogsim.errors import FogsimDependencyError, FogsimInputError

#: Command modules, in the order shown by ``fogsim --help``. Add new commands here.
COMMAND_MODULES: tuple[str, ...] = (
    "fogsim.cli.image_cmd",
    "fogsim.cli.compose_cmd",
    "fogsim.cli.demo_cmd",
    "fogsim.cli.lidar_cmd",
    "fogsim.cli.cityscapes_cmd",
    "fogsim.cli.render_cmd",
    "fogsim.cli.capture_cmd",
    "fogsim.cli.estimate_cmd",
    "fogsim.cli.evaluate_cmd",
    "fogsim.cli.defog_cmd",
    "fogsim.cli.translate_cmd",
    "fogsim.cli.completion_cmd",
    "fogsim.cli.view_cmd",
    "fogsim.cli.splat_cmd",
)


#: The arguments being parsed (for the hint of :meth:`_Parser.error`).
_ARGV: list[str] = []


def _negative_value_after(flag: str) -> bool:
    """Whether ``flag`` is followed on the command line by a token such as ``-60,60`` (a value
    argparse read as an option), rather than by nothing or another option."""
    import re

    for i, tok in enumerate(_ARGV[:-1]):
        if tok == flag or (tok.startswith("--") and len(tok) > 3 and flag.startswith(tok)):  # abbreviated
            return bool(re.match(r"-[\d.]", _ARGV[i + 1]))
    return False


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line on stderr, exit 2 (argparse's exit code)
        import re

        m = re.match(r"argument (--[\w-]+)(?:/-\w)?: expected one argument$", message)
        if m and _negative_value_after(m.group(1)):  # argparse took -60,60,32,16 for an option
            message += f" (a value starting with '-' needs '=': {m.group(1)}=-1,2,3)"
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _VersionAction(argparse.Action):
    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from fogsim.cli.version_info import version_text

        print(version_text())
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fogsim", description="Physically based synthetic fog for camera "
                     "images and LiDAR point clouds.")
    parser.add_argument("--version", action=_VersionAction,
                        help="show fogsim's version, its key dependencies and the extras found")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of internal errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for mod_name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc:
            if exc.name == mod_name:  # command not built yet
                continue
            raise
        mod.add_parser(sub)
    for sp in sub.choices.values():  # `fogsim CMD ... --debug` works as well as `fogsim --debug CMD`
        sp.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the Python traceback of internal errors")
    return parser


def _one_line_warnings(command: str) -> None:
    """Show library warnings as one line each, ``fogsim CMD: warning: ...`` (no source lines)."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ARG001
        print(f"fogsim {command}: warning: {message}", file=sys.stderr)

    warnings.showwarning = show


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM, so runs end as on Ctrl-C (workers stopped,
    manifest consistent, no partial outputs) and the process exits with 143."""


class HungUp(Terminated):
    """Raised in the main thread on SIGHUP (the terminal closed): as SIGTERM, exit 129."""


def _on_sigterm(signum, frame):  # noqa: ARG001
    if signum == getattr(signal, "SIGHUP", None):
        raise HungUp()
    raise Terminated()


def _install_sigterm() -> dict | None:
    """SIGTERM and SIGHUP end a run as Ctrl-C does; returns the previous handlers (None: not
    the main thread, embedded use)."""
    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is None:
            continue
        try:
            previous[sig] = signal.signal(sig, _on_sigterm)
        except (ValueError, OSError):  # not the main thread (embedded use)
            return None
    return previous


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _run(args: argparse.Namespace) -> int:
    from fogsim.cli.common import warn_deprecations

    warn_deprecations(args)  # one line per old spelling, whatever the command
    args.deprecations = []
    if getattr(args, "per_frame_outputs", False) or getattr(args, "long_running", False):
        rc = int(args.func(args) or 0)  # dataset runs: all-or-nothing per frame; a server: none
    else:
        from fogsim.io.atomic import all_or_nothing

        # lines a command reports about its outputs ("wrote X", --json records): printed only
        # once the outputs are committed, so a reader that closes stdout early
        # (`fogsim image ... --json | head -1`) cannot roll back files reported as written
        args.after_commit = []
        with all_or_nothing():
            rc = int(args.func(args) or 0)
        for line in args.after_commit:
            print(line)
    sys.stdout.flush()  # a closed stdout shows here, inside the error handling
    return rc


_UNSET = object()


def _given_options(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> set[str]:
    """The ``dest`` of every option the command line gave (even at its default value): the same
    arguments parsed again with every option's default replaced by a sentinel. Commands warn
    about options that have no effect in the combination given (:func:`common.warn_no_effect`)."""
    actions = []
    for a in parser._actions:
        actions.append(a)
        if isinstance(a, argparse._SubParsersAction):
            for sp in a.choices.values():
                actions.extend(sp._actions)
    saved = [(a, a.default) for a in actions if a.option_strings and a.default is not argparse.SUPPRESS]
    # actions that build on the current value (append, extend, count) start from None instead
    accumulate = (argparse._AppendAction, argparse._AppendConstAction, argparse._CountAction)
    try:
        for a, _ in saved:
            a.default = None if isinstance(a, accumulate) else _UNSET
        again = parser.parse_args(argv)
    finally:
        for a, default in saved:
            a.default = default
    unset = {a.dest for a, _ in saved if isinstance(a, accumulate) and getattr(again, a.dest, None) is None}
    return {k for k, v in vars(again).items() if v is not _UNSET and k not in unset}


#: ``param:`` or ``param=value:`` at the start of a library message
_LIB_PARAM = re.compile(r"^(?P<name>[A-Za-z_]\w*)(?:=(?P<value>[^:]*))?:")


def _option_names(msg: str, parser: argparse.ArgumentParser, cmd: str) -> str:
    """A library message that starts with a parameter the command has as an option
    (``iso=1e+308: ...``) names the option instead (``--iso 1e+308: ...``)."""
    m = _LIB_PARAM.match(msg)
    if m is None:
        return msg
    sub = None
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            sub = a.choices.get(cmd)
    if sub is None:
        return msg
    flags = {a.dest: max(a.option_strings, key=len) for a in sub._actions
             if a.option_strings and a.dest not in ("help", "version")}
    flag = flags.get(m["name"])
    if flag is None:
        return msg
    value = m["value"]
    if value is not None and len(value) > 1 and value[0] == value[-1] and value[0] in "'\"":
        value = value[1:-1]  # the library's repr of a string
    return (flag if value is None else f"{flag} {value}") + msg[m.end() - 1:]


def _stdout_closed() -> int:
    """Exit status 141 for a reader that closed stdout early (``fogsim --version | head -c 5``):
    stdout is pointed at /dev/null so the interpreter's final flush stays quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass
    return 141


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    _ARGV[:] = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv)  # --version and --help print while parsing
    except BrokenPipeError:
        return _stdout_closed()
    try:
        args.given = _given_options(parser, argv)
    except (Exception, SystemExit):  # noqa: BLE001 - only the no-effect warnings depend on it
        args.given = set()
    cmd = args.command or ""
    _one_line_warnings(cmd)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    previous = _install_sigterm()
    try:
        return _run(args)
    except (FogsimInputError, FogsimDependencyError) as exc:
        print(f"fogsim {cmd}: error: {_option_names(str(exc), parser, cmd)}", file=sys.stderr)
        return 2
    except HungUp:
        print(f"fogsim {cmd}: hung up", file=sys.stderr)
        return 129
    except Terminated:
        print(f"fogsim {cmd}: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"fogsim {cmd}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `fogsim ... --json | head -1`
        return _stdout_closed()
    except MemoryError:
        print(f"fogsim {cmd}: error: out of memory (input too large for this machine?)", file=sys.stderr)
        return 2
    except OSError as exc:  # unreadable/unwritable file, read-only or full disk
        from fogsim.io.atomic import describe_os_error

        print(f"fogsim {cmd}: error: {describe_os_error(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - a real bug: one line, traceback behind --debug
        if args.debug:
            traceback.print_exc()
        print(f"fogsim {cmd}: internal error: {type(exc).__name__}: {_one_line(exc)}"
              + ("" if args.debug else " (rerun with --debug for the traceback; please report it)"),
              file=sys.stderr)
        return 1
    finally:
        for sig, handler in (previous or {}).items():
            signal.signal(sig, handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
