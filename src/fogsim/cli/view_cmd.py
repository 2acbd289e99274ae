"""``fogsim view``: a local web app to look at fog (frames, LiDAR scans, dataset runs)."""

from __future__ import annotations

import argparse

from fogsim.cli.common import nonnegative_int

EPILOG = """examples:
  fogsim view                      # the embedded demo street: frame and LiDAR views
  fogsim view out/ --open          # a folder: its images with depth, point clouds, runs
  fogsim view foggy_run/ --port 0  # any free port; the URL is printed
  fogsim view data/ --host 0.0.0.0 --port 8765   # other machines may connect (no auth!)

Only files under PATH are served (docs/viewer.md). Needs: pip install 'fogsim[view]'.
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="a local web app to look at fog (frames, LiDAR, dataset runs)",
                       description="Serve a single-page app on this machine: fog a frame live "
                       "with fogsim image's model (MOR, mode, airlight, height or field fog, "
                       "night lights), see a LiDAR scan before and after fog, browse a dataset "
                       "run's manifest.jsonl. Without PATH it shows the embedded demo street.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("path", metavar="PATH", nargs="?", default=None,
                   help="folder (or an image in it) to serve; only files under it are read")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=nonnegative_int("--port"), default=8765,
                   help="TCP port (default 8765; 0: a free port)")
    p.add_argument("--open", action="store_true", help="open the page in a web browser")
    p.set_defaults(func=run, long_running=True)  # no all-or-nothing transaction (cli/main.py)


def run(args: argparse.Namespace) -> int:
    from fogsim.errors import FogsimInputError
    from fogsim.view.server import serve

    if args.port > 65535:
        raise FogsimInputError(f"--port {args.port}: expected 0..65535")
    serve(args.path, host=args.host, port=args.port, open_browser=args.open,
          announce=lambda line: print(line, flush=True))
    return 0
