"""``python -m occluders``: the ``occluders`` command."""

import sys

from .cli.main import main

sys.exit(main())
