"""Where the report's numbers come from: the dataset, its size and the code's git revision."""

from __future__ import annotations

import json
import os
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path


def git_revision() -> str:
    """Short git revision of the working tree ('+dirty' when its sources have uncommitted
    changes), or 'unknown' (no git, or not a checkout)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             check=True).stdout.strip()
        # The pipeline's own outputs (dvc.lock, metrics/, reports/) change during a run.
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
             ":!dvc.lock", ":!metrics", ":!reports"], capture_output=True, text=True,
        ).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


@dataclass(frozen=True)
class Provenance:
    """source: the dataset's source (``synthetic``, ``cornell``, ...); counts: its file counts
    from the download manifest; rectangles: the labelled rectangles evaluated; revision: the git
    revision of the code."""

    source: str
    counts: Mapping[str, int]
    rectangles: int
    revision: str

    @classmethod
    def collect(cls, manifest: str | os.PathLike[str], rectangles: int) -> "Provenance":
        """From the download stage's manifest (``metrics/download.json``: ``source``,
        ``counts``), the number of rectangles and the current git revision."""
        record = json.loads(Path(manifest).read_text(encoding="utf-8"))
        return cls(source=str(record["source"]), counts=dict(record["counts"]), rectangles=int(rectangles),
                   revision=git_revision())
