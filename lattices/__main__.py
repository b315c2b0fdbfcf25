"""``python -m lattices``: the command line (see `lattices.cli`)."""

import sys

from .cli import main

sys.exit(main())
