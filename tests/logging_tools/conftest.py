"""Test setup for ``logging_tools``: the repository root on ``sys.path`` (the package may not be
installed). The toy envs and episode helpers are in ``logging_toy_envs``."""

from __future__ import annotations

import sys
from pathlib import Path

REPOSITORY_ROOT = Path(__file__).resolve().parents[2]
if str(REPOSITORY_ROOT) not in sys.path:
    sys.path.insert(0, str(REPOSITORY_ROOT))
