"""Find the Cornell dataset files under any nesting and lay them out the normalised way.

Handles the original release (``01`` .. ``10`` folders with ``pcdXXXXr.png``, ``pcdXXXX.txt``
point clouds, ``pcdXXXXcpos.txt``, ``pcdXXXXcneg.txt``, plus ``processedData/`` with ``z.txt``
and ``backgroundMapping.txt``), the Kaggle re-release (``pcdXXXXd.tiff`` depth, nested as
``archive/01/...``, a doubled top folder, or flat) and background images ``pcdb_XXXXr.png``.

Normalised layout (``XX`` = first two digits of the 4-digit image id, 0100 -> ``01``)::

    out/XX/pcdXXXXr.png  pcdXXXXd.tiff  pcdXXXX.txt  pcdXXXXcpos.txt  pcdXXXXcneg.txt
    out/z.txt  out/backgroundMapping.txt  out/backgrounds/pcdb_XXXXr.png

Every file placed is a regular file, never a link: a dataset file found as a symlink is read
through its resolved path, which must be a regular file inside the folder searched (an
extracted archive, or the user's own folder for ``data=local``); one that leads outside it,
does not resolve or is no regular file is refused by name (:func:`resolve_inside`).
"""

from __future__ import annotations

import filecmp
import logging
import os
import re
import shutil
import stat
from collections.abc import Callable, Iterator, Mapping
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

    Symlinked folders are not entered (so nothing is found twice); anything else that is no
    folder (a symlink, a FIFO, ...) is listed.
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


def resolve_inside(path: Path, root: Path, label: str | None = None) -> Path:
    """The regular file that ``path`` (found under ``root``) is: itself, or where its symlinks
    lead, which must lie inside ``root``.

    Raises :class:`DownloadError` naming ``label`` (how messages name ``root``, e.g. the
    archive it was extracted from; default ``root``) and ``path`` relative to it when ``path``
    leads outside ``root``, does not resolve (dangling, a loop, too long) or is no regular file.
    """
    where = f"{label or root}: {path.relative_to(root).as_posix()!r}"
    try:
        real = Path(os.path.realpath(path, strict=True))  # strict: no half-resolved path
    except OSError as exc:
        raise DownloadError(f"{where} does not resolve to a file ({exc.strerror})") from exc
    if not real.is_relative_to(os.path.realpath(root)):
        raise DownloadError(
            f"{where} is a symlink leading outside {label or root} (to {real}); refusing to read it"
        )
    if not stat.S_ISREG(os.lstat(real).st_mode):
        raise DownloadError(f"{where} is no regular file (a FIFO, socket or device)")
    return real


def locate_cornell_root(folder: Path, label: str | None = None) -> dict[Path, Path]:
    """The Cornell dataset files anywhere under ``folder``, whatever the nesting.

    Returns path found (its name decides its place in the layout) -> the regular file it is
    (:func:`resolve_inside`: itself, or its symlinks' target inside ``folder``), sorted by path.
    Archives are not opened here (see :func:`mmdelm.data.download.prepare.prepare_raw`).
    Raises :class:`DownloadError` when ``folder`` is not a folder, or naming ``label`` (how
    messages name ``folder``) and the file when a dataset file is refused.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DownloadError(f"{folder}: not a folder, cannot look for the Cornell dataset in it")
    found = {
        p: resolve_inside(p, folder, label)
        for p in sorted(walk_files(folder)) if _normalised_name(p.name) is not None
    }
    logger.info("%s: found %d Cornell dataset files", folder, len(found))
    return found


def _plan_layout(files: Mapping[Path, Path]) -> dict[str, Path]:
    """Map normalised relative path -> regular file to read (``files``: found -> real file);
    byte-identical duplicates are merged.

    Raises :class:`DownloadError` naming both files when two different files claim one name.
    """
    plan: dict[str, Path] = {}
    found_as: dict[str, Path] = {}
    for path, real in files.items():
        rel = _normalised_name(path.name)
        if rel is None:
            continue
        other = plan.setdefault(rel, real)
        first = found_as.setdefault(rel, path)
        if other != real and not filecmp.cmp(other, real, shallow=False):
            raise DownloadError(
                f"two different files claim {rel!r} in the normalised layout: {first} and {path}"
            )
    return plan


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hardlink the regular file ``src`` to ``dst`` if the file system allows, else copy it.

    ``src`` must not be a symlink: Linux's ``link()`` (which ``os.link`` calls) would link the
    symlink itself, whose relative target then resolves from ``dst``'s folder.
    """
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst)


def normalise_layout(
    files: Mapping[Path, Path], out: Path, link_ok: Callable[[Path], bool] = lambda _: False
) -> None:
    """Place the dataset ``files`` (path found -> regular file, as :func:`locate_cornell_root`
    returns them) under ``out``.

    Each file goes to its place in the normalised layout (module docstring), named by the path
    found and read from its regular file; other files are ignored. A regular file for which
    ``link_ok(file)`` is true is hardlinked where possible (same file system), every other one
    copied. Byte-identical duplicates are merged; two different files claiming one normalised
    name raise :class:`DownloadError` naming both, before anything is written. Files already in
    ``out`` under a planned name are replaced; this function is not atomic (see
    :func:`mmdelm.data.download.prepare.prepare_raw`).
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


def refuse_links(root: Path, label: str) -> None:
    """Raise :class:`DownloadError` naming ``label`` (how messages name ``root``) and the first
    symlink under ``root``, if there is one."""
    for dirpath, dirnames, filenames in os.walk(root):
        for name in sorted(dirnames + filenames):
            path = Path(dirpath, name)
            if path.is_symlink():
                raise DownloadError(
                    f"{label}: {path.relative_to(root).as_posix()!r} would be a symlink; "
                    "refusing to keep it"
                )
