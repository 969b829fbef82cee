"""``python -m continuum``: the same as ``continuum-sim``."""

import sys

from .cli import main

sys.exit(main())
