"""The ``fogsim`` command: one sub-command per module in :mod:`fogsim.cli`.

Each command module defines ``add_parser(subparsers)`` which registers itself and sets
``func`` (a callable taking the parsed args and returning an exit code). Library errors about
input (:class:`fogsim.errors.FogsimInputError`) become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from fogsim import __version__
from fogsim.errors import FogsimDependencyError, FogsimInputError

#: Command modules, in the order shown by ``fogsim --help``. Add new commands here.
COMMAND_MODULES: tuple[str, ...] = (
    "fogsim.cli.image_cmd",
    "fogsim.cli.compose_cmd",
    "fogsim.cli.demo_cmd",
    "fogsim.cli.lidar_cmd",
    "fogsim.cli.cityscapes_cmd",
    "fogsim.cli.render_cmd",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line on stderr, exit 2 (argparse's exit code)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fogsim", description="Physically based synthetic fog for camera "
                     "images and LiDAR point clouds.")
    parser.add_argument("--version", action="version", version=f"fogsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for mod_name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc:
            if exc.name == mod_name:  # command not built yet
                continue
            raise
        mod.add_parser(sub)
    return parser


def _one_line_warnings(command: str) -> None:
    """Show library warnings as one line each, ``fogsim CMD: warning: ...`` (no source lines)."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ARG001
        print(f"fogsim {command}: warning: {message}", file=sys.stderr)

    warnings.showwarning = show


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _one_line_warnings(args.command or "")
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (FogsimInputError, FogsimDependencyError) as exc:
        print(f"fogsim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fogsim {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
