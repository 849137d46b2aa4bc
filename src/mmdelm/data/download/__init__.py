"""Download stage: fetch, safely extract, locate and normalise the Cornell Grasping Dataset.

- :mod:`.http`: resumable HTTP download with retries and sha256 verification (:func:`fetch`);
- :mod:`.archive`: safe extraction of zip and tar archives (:func:`safe_extract`), within
  limits (:class:`ExtractLimits`, ``data.limits``);
- :mod:`.layout`: any nesting of the original or Kaggle release -> the normalised layout
  (:func:`locate_cornell_root`, :func:`normalise_layout`);
- :mod:`.prepare`: :func:`prepare_raw`, every source -> ``data/raw`` + ``manifest.json``,
  atomically (:func:`build_manifest`).
"""

from mmdelm.data.download.archive import ExtractBudget, ExtractLimits, safe_extract
from mmdelm.data.download.errors import DownloadError, UnsafeArchiveError
from mmdelm.data.download.http import fetch
from mmdelm.data.download.layout import locate_cornell_root, normalise_layout
from mmdelm.data.download.prepare import build_manifest, prepare_raw

__all__ = [
    "DownloadError",
    "ExtractBudget",
    "ExtractLimits",
    "UnsafeArchiveError",
    "build_manifest",
    "fetch",
    "locate_cornell_root",
    "normalise_layout",
    "prepare_raw",
    "safe_extract",
]
