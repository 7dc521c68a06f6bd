"""``python -m symquad``: the same as the ``symquad`` command."""

import sys

from .cli import main

sys.exit(main())
