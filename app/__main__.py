"""``python -m app``: the same as ``continuum-app``."""

import sys

from .main import main

sys.exit(main())
