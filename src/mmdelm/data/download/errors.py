"""The download stage's errors; every message names the URL or file and what went wrong."""

from __future__ import annotations


class DownloadError(RuntimeError):
    """A download, extraction or layout problem."""


class UnsafeArchiveError(DownloadError):
    """An archive member would be written outside the extraction target, or is a device file."""
