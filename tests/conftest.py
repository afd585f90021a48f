"""Make the repository root importable, so tests share helpers as ``tests.<folder>.<module>``."""

import sys
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parents[1])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)
