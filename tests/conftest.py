"""Shared fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
#: Real Cornell files (see their SOURCES.md); MMDELM_CORNELL_REAL points elsewhere.
DEFAULT_REAL_DIR = REPO.parent / "shared" / "cornell-real"


@pytest.fixture(scope="session")
def real_dir() -> Path:
    """Folder of the real Cornell sample files; the test is skipped when it is absent."""
    override = os.environ.get("MMDELM_CORNELL_REAL")
    path = Path(override) if override else DEFAULT_REAL_DIR
    if not path.is_dir():
        source = "MMDELM_CORNELL_REAL" if override else "default location"
        pytest.skip(f"real Cornell files not found at {path} ({source}); set MMDELM_CORNELL_REAL to their folder")
    return path
