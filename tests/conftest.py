"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

import mmdelm  # noqa: F401  (before any test module loads numpy: see mmdelm.OPENBLAS_THREAD_TIMEOUT)
from tests.helpers import REAL_DIR

#: Every file of REAL_DIR; a test needing one fails (never skips) when any is missing.
REAL_FILES = (
    "SOURCES.md", "README.txt", "backgroundMapping.txt", "y.txt", "z.txt",
    "pcd0100r.png", "pcd0100d.tiff", "pcd0100cpos.txt",
    "pcd0101r.png", "pcd0101d.tiff",
    "pcd0116cneg.txt", "pcd0140cneg.txt",
    "pcd0312r.png", "pcd0312cpos.txt", "pcd0312cneg.txt",
    "pcd0460r.png",
)


@pytest.fixture(scope="session")
def real_dir() -> Path:
    """Folder of the vendored real Cornell sample files; fails if any of them is missing."""
    missing = [name for name in REAL_FILES if not (REAL_DIR / name).is_file()]
    if missing:
        pytest.fail(f"vendored real Cornell files missing from {REAL_DIR}: {', '.join(missing)}", pytrace=False)
    return REAL_DIR
