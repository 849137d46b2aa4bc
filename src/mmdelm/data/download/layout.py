"""Find the Cornell dataset files under any nesting and lay them out the normalised way.

Handles the original release (``01`` .. ``10`` folders with ``pcdXXXXr.png``, ``pcdXXXX.txt``
point clouds, ``pcdXXXXcpos.txt``, ``pcdXXXXcneg.txt``, plus ``processedData/`` with ``z.txt``
and ``backgroundMapping.txt``), the Kaggle re-release (``pcdXXXXd.tiff`` depth, nested as
``archive/01/...``, a doubled top folder, or flat) and background images ``pcdb_XXXXr.png``.

Normalised layout (``XX`` = first two digits of the 4-digit image id, 0100 -> ``01``)::

    out/XX/pcdXXXXr.png  pcdXXXXd.tiff  pcdXXXX.txt  pcdXXXXcpos.txt  pcdXXXXcneg.txt
    out/z.txt  out/backgroundMapping.txt  out/backgrounds/pcdb_XXXXr.png
"""

from __future__ import annotations

import filecmp
import logging
import os
import re
import shutil
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from tqdm import tqdm

from mmdelm.data.download.errors import DownloadError

logger = logging.getLogger(__name__)

#: A per-image file; group 1 the 4-digit id, group 2 the kind (``r.png``, ``d.tiff``, ...).
PCD_RE = re.compile(r"pcd(\d{4})(r\.png|d\.tiff|\.txt|cpos\.txt|cneg\.txt)")
#: A background image; group 1 its 4-digit id.
BACKGROUND_RE = re.compile(r"pcdb_(\d{4})r\.png")
#: A synthetic image's scene geometry (:mod:`mmdelm.synthetic.oracle`); group 1 the 4-digit id.
SCENE_RE = re.compile(r"pcd(\d{4})scene\.npz")
_TOP_LEVEL_FILES = ("z.txt", "backgroundMapping.txt")
_SKIP_DIRS = {"__MACOSX", ".git"}


def walk_files(root: Path) -> Iterator[Path]:
    """Files under ``root`` in sorted order, skipping ``__MACOSX`` and hidden folders.

    Symlinked folders are not entered (so nothing is found twice); symlinked files are listed.
    """
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d not in _SKIP_DIRS and not d.startswith("."))
        for name in sorted(filenames):
            yield Path(dirpath, name)


def _normalised_name(name: str) -> str | None:
    """Relative posix path of a dataset file in the normalised layout, None if not one."""
    m = PCD_RE.fullmatch(name)
    if m:
        return f"{m.group(1)[:2]}/{name}"
    if BACKGROUND_RE.fullmatch(name):
        return f"backgrounds/{name}"
    if SCENE_RE.fullmatch(name):
        return f"scenes/{name}"
    if name in _TOP_LEVEL_FILES:
        return name
    return None


def locate_cornell_root(folder: Path) -> list[Path]:
    """The Cornell dataset files anywhere under ``folder``, whatever the nesting, sorted by path.

    Archives are not opened here (see :func:`mmdelm.data.download.prepare.prepare_raw`).
    Raises :class:`DownloadError` when ``folder`` is not a folder.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DownloadError(f"{folder}: not a folder, cannot look for the Cornell dataset in it")
    found = sorted(
        p for p in walk_files(folder) if _normalised_name(p.name) is not None and p.is_file()
    )
    logger.info("%s: found %d Cornell dataset files", folder, len(found))
    return found


def _plan_layout(files: Iterable[Path]) -> dict[str, Path]:
    """Map normalised relative path -> source file; byte-identical duplicates are merged.

    Raises :class:`DownloadError` naming both files when two different files claim one name.
    """
    plan: dict[str, Path] = {}
    for path in files:
        rel = _normalised_name(path.name)
        if rel is None:
            continue
        other = plan.setdefault(rel, path)
        if other != path and not filecmp.cmp(other, path, shallow=False):
            raise DownloadError(
                f"two different files claim {rel!r} in the normalised layout: {other} and {path}"
            )
    return plan


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hardlink ``src`` to ``dst`` if the file system allows (a symlinked ``src`` is followed to
    the real file), else copy it."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def normalise_layout(
    files: Iterable[Path], out: Path, link_ok: Callable[[Path], bool] = lambda _: False
) -> None:
    """Place the dataset ``files`` (e.g. from :func:`locate_cornell_root`) under ``out``.

    Each file goes to its place in the normalised layout (module docstring); other files are
    ignored. A file for which ``link_ok(file)`` is true is hardlinked where possible (same file
    system), every other one copied. Byte-identical duplicates are merged; two different files
    claiming one normalised name raise :class:`DownloadError` naming both, before anything is
    written. Files already in ``out`` under a planned name are replaced; this function is not
    atomic (see :func:`mmdelm.data.download.prepare.prepare_raw`).
    """
    plan = _plan_layout(files)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for rel, src in tqdm(sorted(plan.items()), desc="normalise", unit="file", leave=False,
                         mininterval=0.5):
        dst = out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        if os.path.lexists(dst):
            dst.unlink()
        if link_ok(src):
            _link_or_copy(src, dst)
        else:
            shutil.copy2(src, dst)
