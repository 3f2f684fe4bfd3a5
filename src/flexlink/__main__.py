"""``python -m flexlink``: the ``flexlink`` command (what a child process of flexlink runs)."""

import sys

from flexlink.cli import main

sys.exit(main())
