"""``python -m fogsim``: the same as the ``fogsim`` command."""

import sys

from fogsim.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
