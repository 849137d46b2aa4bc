"""The pipeline's stages: thin entry points (read config, call mmdelm, write artifacts).

Importing this package puts this checkout's ``src/`` first on ``sys.path``, so every stage runs
the library of the checkout it runs in. (An editable install points at the workspace it was
installed from; a DVC queued or temporary experiment runs in a copy of the repository at its own
commit and must not pick up the workspace's library.)
"""

from __future__ import annotations

import sys
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"

if str(SRC) not in sys.path[:1]:
    sys.path.insert(0, str(SRC))
_loaded = sys.modules.get("mmdelm")
if _loaded is not None and Path(_loaded.__file__).resolve().parent.parent != SRC:
    raise ImportError(f"mmdelm was already imported from {_loaded.__file__}, not from this checkout's {SRC}")

import mmdelm  # noqa: E402,F401  (first, before numpy loads OpenBLAS: see mmdelm.OPENBLAS_THREAD_TIMEOUT)
