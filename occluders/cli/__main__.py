"""``python -m occluders.cli``: the ``occluders`` command."""

import sys

from .main import main

sys.exit(main())
