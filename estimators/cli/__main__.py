"""``python -m estimators.cli``: the ``delay-id`` command line."""

import sys

from .main import main

sys.exit(main())
