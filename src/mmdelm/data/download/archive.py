"""Safe extraction of .zip and .tar(.gz, .bz2, .xz) archives: nothing lands outside the target.

Tar members go through the standard library's ``filter="data"``, which refuses ``..`` escapes,
device files, FIFOs and links to absolute paths, and drops setuid bits and ownership. Two checks
are done by hand, before anything is written, because the filter does not cover them:

- absolute member names: the filter strips the leading ``/`` and extracts the member inside
  the target, whereas an archive naming absolute paths is refused here;
- link targets, resolved in memory (:class:`_LinkTree`): the filter resolves them with
  ``os.path.realpath`` on the disk, which gives up past PATH_MAX, so crafted symlink chains
  point outside while seeming inside (CVE-2025-4517, fixed only in Python 3.11.13; the test
  ``test_safe_extract_refuses_symlink_chain_past_path_max`` builds such an archive).

Zip archives are checked by hand in full: ``zipfile`` has no filter (``ZipFile.extract``
rewrites absolute and ``..`` names instead of refusing them and knows no symlinks).
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import stat
import tarfile
import zipfile
from pathlib import Path
from typing import Literal

from mmdelm.data.download.errors import DownloadError, UnsafeArchiveError
from mmdelm.io import atomic_dir

logger = logging.getLogger(__name__)

_TAR_SUFFIXES = (".tar.gz", ".tgz", ".tar.bz2", ".tbz2", ".tar.xz", ".txz", ".tar")
_MAX_LINK_HOPS = 64  # symlinks followed while resolving one path; more is treated as a loop

_ZipKind = Literal["file", "dir", "symlink", "device", "other"]


def is_archive_name(path: Path) -> bool:
    """Whether ``path``'s name ends like a zip or tar archive (``.zip``, ``.tar.gz``, ...)."""
    return path.name.lower().endswith((".zip", *_TAR_SUFFIXES))


def _archive_kind(path: Path) -> Literal["zip", "tar"] | None:
    """``"zip"`` or ``"tar"``, from the name first, then from the content; None for neither."""
    name = path.name.lower()
    if name.endswith(".zip"):
        return "zip"
    if name.endswith(_TAR_SUFFIXES):
        return "tar"
    if zipfile.is_zipfile(path):
        return "zip"
    try:
        return "tar" if tarfile.is_tarfile(path) else None
    except OSError:
        return None


def _member(archive: Path, name: str) -> str:
    """How messages name a member: ``<archive>: member '<name>'``."""
    return f"{archive}: member {name!r}"


def _split_member(name: str) -> list[str]:
    """Components of an archive member name or link target (``\\`` counted as a separator)."""
    return [c for c in name.replace("\\", "/").split("/") if c not in ("", ".")]


def _is_absolute(name: str) -> bool:
    """Whether a member name or link target is absolute (``/x``, ``\\x`` or ``C:...``)."""
    n = name.replace("\\", "/")
    return n.startswith("/") or bool(re.match(r"[A-Za-z]:", n))


def _refuse_absolute(archive: Path, name: str) -> None:
    """Raise :class:`UnsafeArchiveError` when the member ``name`` is an absolute path."""
    if _is_absolute(name):
        raise UnsafeArchiveError(
            f"{_member(archive, name)} has an absolute path; refusing to extract"
        )


class _LinkTree:
    """The archive's symlinks replayed in memory, to resolve member and link paths exactly.

    Nothing touches the disk (see the module docstring for why). Symlinks are recorded under
    their real location (their folder resolved through the links seen so far), so chains such
    as ``a/b/s -> ../..`` then ``a/b/s/l -> ../x`` resolve as the file system would.
    """

    def __init__(self, archive: Path) -> None:
        self.archive = archive
        self._symlinks: dict[str, str] = {}  # real location "a/b/s" -> raw target

    def resolve(self, parts: list[str]) -> list[str] | None:
        """Components of where ``parts`` really leads, relative to the extraction root.

        None when the path (or a symlink along it) leaves the root, is absolute, or takes
        more than :data:`_MAX_LINK_HOPS` symlinks.
        """
        queue = list(parts)
        resolved: list[str] = []
        hops = 0
        while queue:
            comp = queue.pop(0)
            if comp == "..":
                if not resolved:
                    return None
                resolved.pop()
                continue
            resolved.append(comp)
            target = self._symlinks.get("/".join(resolved))
            if target is not None:
                hops += 1
                if hops > _MAX_LINK_HOPS or _is_absolute(target):
                    return None
                resolved.pop()
                queue = _split_member(target) + queue
        return resolved

    def real_folder(self, name: str) -> list[str]:
        """Real location of the folder holding member ``name``; refused when it leaves the root."""
        folder = self.resolve(_split_member(name)[:-1])
        if folder is None:
            raise UnsafeArchiveError(
                f"{_member(self.archive, name)} would be written through a symlink or '..' "
                "that leaves the target folder"
            )
        return folder

    def add_link(self, name: str, target: str, hard: bool) -> None:
        """Check the symlink (or hardlink, ``hard``) member ``name -> target``; record symlinks.

        Raises :class:`UnsafeArchiveError` when the target is absolute or leaves the root.
        """
        kind = "hardlink" if hard else "symlink"
        where = _member(self.archive, name)
        if _is_absolute(target):
            raise UnsafeArchiveError(
                f"{where} is a {kind} to the absolute path {target!r}; refusing to extract"
            )
        folder = self.real_folder(name)
        # a hardlink names another member (from the root), a symlink is relative to its folder
        start = [] if hard else folder
        if self.resolve(start + _split_member(target)) is None:
            raise UnsafeArchiveError(
                f"{where} is a {kind} to {target!r}, which leaves the target folder"
            )
        if not hard and _split_member(name):
            self._symlinks["/".join(folder + _split_member(name)[-1:])] = target


def _extract_tar(archive: Path, dest: Path) -> None:
    """Extract a tar archive into the empty folder ``dest`` (see the module docstring)."""
    with tarfile.open(archive, "r:*") as tar:
        members = tar.getmembers()
        links = _LinkTree(archive)
        for m in members:
            _refuse_absolute(archive, m.name)
            if m.issym() or m.islnk():
                links.add_link(m.name, m.linkname, hard=m.islnk())
        try:
            tar.extractall(dest, members=members, filter="data")
        except tarfile.FilterError as exc:  # its message names the member and the problem
            raise UnsafeArchiveError(f"{archive}: {exc}; refusing to extract") from exc


def _zip_kind(info: zipfile.ZipInfo) -> _ZipKind:
    """The member's type, from the unix ``st_mode`` in its external attributes."""
    mode = info.external_attr >> 16  # unix st_mode when made on unix, else 0
    if info.is_dir() or stat.S_ISDIR(mode):
        return "dir"
    if stat.S_IFMT(mode) == 0 or stat.S_ISREG(mode):  # often permission bits only
        return "file"
    if stat.S_ISLNK(mode):
        return "symlink"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) or stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
        return "device"
    return "other"


def _check_zip_member(links: _LinkTree, name: str, kind: _ZipKind, target: str | None) -> None:
    """Raise :class:`UnsafeArchiveError` when a zip member would land outside the target."""
    where = _member(links.archive, name)
    if kind == "device":
        raise UnsafeArchiveError(f"{where} is a device file, FIFO or socket; refusing to extract")
    if kind == "other":
        raise UnsafeArchiveError(f"{where} has an unsupported member type; refusing to extract")
    _refuse_absolute(links.archive, name)
    if kind == "symlink":
        links.add_link(name, target or "", hard=False)
    elif links.resolve(_split_member(name)) is None:
        raise UnsafeArchiveError(
            f"{where} leaves the target folder (through '..' or a symlink); refusing to extract"
        )


def _write_zip_member(
    zf: zipfile.ZipFile, info: zipfile.ZipInfo, kind: _ZipKind, target: str | None, dest: Path
) -> None:
    """Write one checked member (file, folder or symlink) under ``dest``."""
    parts = _split_member(info.filename)
    if not parts:
        return  # the root itself ("./")
    out = dest.joinpath(*parts)
    if kind == "dir":
        out.mkdir(parents=True, exist_ok=True)
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    if kind == "symlink":
        if os.path.lexists(out):
            out.unlink()
        os.symlink((target or "").replace("\\", "/"), out)
        return
    with zf.open(info) as src, open(out, "wb") as fh:
        shutil.copyfileobj(src, fh)


def _extract_zip(archive: Path, dest: Path) -> None:
    """Extract a zip archive into the empty folder ``dest``, every member checked first."""
    with zipfile.ZipFile(archive) as zf:
        links = _LinkTree(archive)
        members: list[tuple[zipfile.ZipInfo, _ZipKind, str | None]] = []
        for info in zf.infolist():
            kind = _zip_kind(info)
            target = None
            if kind == "symlink":  # a zip symlink's target is the member's content
                target = zf.read(info).decode("utf-8", errors="surrogateescape")
            _check_zip_member(links, info.filename, kind, target)
            members.append((info, kind, target))
        for info, kind, target in members:
            _write_zip_member(zf, info, kind, target, dest)


def _files_under(root: Path) -> list[Path]:
    """Regular files and symlinks under ``root`` (symlinked folders listed, not entered), sorted."""
    found: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(root):
        found.extend(Path(dirpath, d) for d in dirnames if os.path.islink(os.path.join(dirpath, d)))
        found.extend(Path(dirpath, f) for f in filenames)
    return sorted(found)


def safe_extract(archive: Path, target: Path) -> list[Path]:
    """Extract a .zip or .tar (.gz, .bz2, .xz) archive into the new folder ``target``.

    Absolute paths, ``..`` escapes, symlinks or hardlinks whose target leaves ``target``
    (symlink chains inside the archive are followed) and device files/FIFOs are refused with
    :class:`UnsafeArchiveError` naming the archive and the member. The archive is extracted
    into a temporary folder beside ``target`` that is renamed onto it only when complete, so
    a refused or broken archive leaves nothing behind. An existing ``target`` is refused with
    :class:`DownloadError`.

    Returns the paths (inside ``target``) of the extracted files and symlinks, sorted.
    """
    archive = Path(archive)
    target = Path(target)
    if not archive.is_file():
        raise DownloadError(f"{archive}: archive not found")
    kind = _archive_kind(archive)
    if kind is None:
        raise DownloadError(f"{archive}: not a .zip, .tar, .tar.gz or .tgz archive")
    if os.path.lexists(target):
        raise DownloadError(f"{archive}: cannot extract into {target}: it already exists")
    with atomic_dir(target) as tmp:
        try:
            (_extract_zip if kind == "zip" else _extract_tar)(archive, tmp)
        except DownloadError:
            raise
        except Exception as exc:
            # BadZipFile, TarError, EOFError (truncated gzip), zlib.error, OSError,
            # RuntimeError (encrypted zip member), ...
            raise DownloadError(f"{archive}: cannot extract ({type(exc).__name__}: {exc})") from exc
    files = _files_under(target)
    logger.info("%s: extracted %d files into %s", archive, len(files), target)
    return files
