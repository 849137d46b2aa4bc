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

Links that stay inside are extracted as links; the layout step
(:func:`~mmdelm.data.download.layout.locate_cornell_root`) resolves them to regular files, so
``data/raw`` never holds a link. A tar hardlink to a symlink is refused: Linux's ``link()``
links the symlink itself, which at another depth points elsewhere.

What an archive may expand to is bounded (:class:`ExtractLimits`, ``data.limits`` in the config):

- tar: the reader is driven member by member (:func:`_scan_tar`) with every header size checked
  before ``tarfile`` uses it, because Python 3.11.7's ``tarfile`` loops forever, its member list
  growing without bound, on a header whose size is negative (the next header offset does not
  advance). Members and bytes are counted from the checked headers before anything is written:
  ``tarfile`` copies exactly a member's header size.
- zip: members are counted from the central directory, bytes as they are written (the
  declared sizes are not trusted), each member's against its compressed size.
"""

from __future__ import annotations

import logging
import os
import re
import stat
import tarfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from mmdelm.data.download.errors import DownloadError, UnsafeArchiveError
from mmdelm.io import atomic_dir

logger = logging.getLogger(__name__)

_TAR_SUFFIXES = (".tar.gz", ".tgz", ".tar.bz2", ".tbz2", ".tar.xz", ".txz", ".tar")
_MAX_LINK_HOPS = 64  # symlinks followed while resolving one path; more is treated as a loop
# Every member and archive may write this much whatever its compression ratio: small files of
# repeated text (z.txt: 198 kB, deflated 43x) are no bomb.
_RATIO_FREE_BYTES = 1 << 20
# Extended headers (GNU long names, pax records) are read into memory whole: a name or a pax
# record set past this is refused (real ones are a few hundred bytes).
_MAX_EXTENDED_HEADER_BYTES = 1 << 20
_EXTENDED_HEADER_TYPES = (
    tarfile.GNUTYPE_LONGNAME, tarfile.GNUTYPE_LONGLINK, tarfile.XHDTYPE, tarfile.XGLTYPE,
    tarfile.SOLARIS_XHDTYPE,
)
_MAX_LINK_TARGET_BYTES = 4096  # PATH_MAX: no longer symlink target can be created
_CHUNK_BYTES = 1 << 20

_ZipKind = Literal["file", "dir", "symlink", "device", "other"]


@dataclass(frozen=True)
class ExtractLimits:
    """What the archives of one run (all of them, nested ones included) may expand to.

    ``conf/data/limits/default.yaml`` (``data.limits``) mirrors these defaults. The real release
    (ten archives of about 1,035 images: a 640x480 PNG of ~0.4 MB and a point cloud of ~300,000
    lines, 10-15 MB, each) unpacks to 11-16 GB in about 4,200 members, its largest ratio is
    z.txt's 43x; see the README's Data section.
    """

    max_bytes: int = 64 << 30
    """Bytes of member content written, all archives together (64 GiB: 4-6x the real release)."""
    max_members: int = 50_000
    """Archive members (files, folders, links), all archives together (12x the real release)."""
    max_ratio: float = 200.0
    """Bytes written per byte of archive: for each zip member (uncompressed / compressed) and
    for each archive (written / archive size); the first MiB of each is free."""

    def __post_init__(self) -> None:
        for name in ("max_bytes", "max_members", "max_ratio"):
            if not getattr(self, name) > 0:
                raise ValueError(f"data.limits.{name} must be > 0, got {getattr(self, name)!r}")


class ExtractBudget:
    """What is left of :class:`ExtractLimits` while the archives of one run are extracted."""

    def __init__(self, limits: ExtractLimits | None = None) -> None:
        self.limits = limits or ExtractLimits()
        self.members = 0  # seen, all archives
        self.bytes = 0  # written, all archives
        self.archive = Path()  # the archive being extracted
        self.archive_size = 0  # bytes of the archive being extracted
        self.archive_bytes = 0  # bytes it wrote so far

    def start(self, archive: Path) -> None:
        """Count what follows against ``archive`` (for its ratio)."""
        self.archive, self.archive_size, self.archive_bytes = archive, archive.stat().st_size, 0

    def add_member(self, name: str) -> None:
        """Count the member ``name``; refused past ``max_members``."""
        self.members += 1
        if self.members > self.limits.max_members:
            raise UnsafeArchiveError(
                f"{_member(self.archive, name)} is archive member number {self.members}, past "
                f"the limit data.limits.max_members = {self.limits.max_members}; refusing to "
                "extract"
            )

    def add_bytes(self, name: str, n: int) -> None:
        """Count ``n`` bytes written for member ``name``; refused past ``max_bytes`` or when the
        archive expands more than ``max_ratio`` times its size."""
        self.bytes += n
        self.archive_bytes += n
        if self.bytes > self.limits.max_bytes:
            raise UnsafeArchiveError(
                f"{_member(self.archive, name)} takes what the archives write past the limit "
                f"data.limits.max_bytes = {self.limits.max_bytes} bytes; refusing to extract"
            )
        _check_ratio(f"{self.archive} (up to member {name!r})", self.archive_bytes,
                     self.archive_size, self.limits.max_ratio)


def _check_ratio(what: str, written: int, packed: int, max_ratio: float) -> None:
    """Refuse (:class:`UnsafeArchiveError`) when ``what``, ``packed`` bytes, wrote ``written``
    bytes: more than ``max_ratio`` times its size and more than the free first MiB."""
    if written > max(max_ratio * packed, _RATIO_FREE_BYTES):
        raise UnsafeArchiveError(
            f"{what} expands from {packed} to {written} bytes and more, over the limit "
            f"data.limits.max_ratio = {max_ratio:g} times; refusing to extract"
        )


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

    def _symlink_at(self, parts: list[str]) -> bool:
        """Whether the member path ``parts`` names a symlink itself (its folder resolved)."""
        folder = self.resolve(parts[:-1])
        return folder is not None and "/".join(folder + parts[-1:]) in self._symlinks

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
        if hard and self._symlink_at(_split_member(target)):
            raise UnsafeArchiveError(
                f"{where} is a hardlink to the symlink {target!r} (it would be linked as a "
                "symlink, at another depth); refusing to extract"
            )
        # a hardlink names another member (from the root), a symlink is relative to its folder
        start = [] if hard else folder
        if self.resolve(start + _split_member(target)) is None:
            raise UnsafeArchiveError(
                f"{where} is a {kind} to {target!r}, which leaves the target folder"
            )
        if not hard and _split_member(name):
            self._symlinks["/".join(folder + _split_member(name)[-1:])] = target


class _HeaderError(Exception):
    """A tar header whose size ``tarfile`` must not use (the message names the member)."""


class _CheckedTarInfo(tarfile.TarInfo):
    """A :class:`tarfile.TarInfo` whose size is checked as soon as its header is parsed.

    This runs before ``tarfile`` seeks or reads by the size, extended headers included (a GNU
    long name or pax record set is read into memory whole).
    """

    @classmethod
    def frombuf(cls, buf: bytes, encoding: str, errors: str) -> _CheckedTarInfo:
        info = super().frombuf(buf, encoding, errors)
        if info.size < 0:
            raise _HeaderError(f"member {info.name!r} has a negative size ({info.size})")
        if info.type in _EXTENDED_HEADER_TYPES and info.size > _MAX_EXTENDED_HEADER_BYTES:
            raise _HeaderError(
                f"member {info.name!r} has an extended header of {info.size} bytes (more than "
                f"{_MAX_EXTENDED_HEADER_BYTES})"
            )
        return info


def _scan_tar(tar: tarfile.TarFile, archive: Path, budget: ExtractBudget) -> list[tarfile.TarInfo]:
    """The members of ``tar``, read one by one, each checked before the next is read.

    Each must start past the previous one (so the loop ends), have a size >= 0 (a pax record
    can set it) and fit the ``budget``, which counts it: the data ``tarfile`` will skip to reach
    the next header (and write, for a file) is checked before it is decompressed.
    """
    members: list[tarfile.TarInfo] = []
    last_offset = -1
    while (m := tar.next()) is not None:
        if m.offset <= last_offset:
            raise UnsafeArchiveError(
                f"{_member(archive, m.name)} does not start past the member before it (a "
                "malformed archive that would be read forever); refusing to extract"
            )
        if m.size < 0:
            raise UnsafeArchiveError(
                f"{_member(archive, m.name)} has a negative size ({m.size}); refusing to extract"
            )
        last_offset = m.offset
        budget.add_member(m.name)
        if m.isreg() or m.type not in tarfile.SUPPORTED_TYPES:  # the ones with data
            budget.add_bytes(m.name, m.size)
        members.append(m)
    return members


def _extract_tar(archive: Path, dest: Path, budget: ExtractBudget) -> None:
    """Extract a tar archive into the empty folder ``dest`` (see the module docstring)."""
    try:
        with tarfile.open(archive, "r:*", tarinfo=_CheckedTarInfo) as tar:
            members = _scan_tar(tar, archive, budget)
            links = _LinkTree(archive)
            for m in members:
                _refuse_absolute(archive, m.name)
                if m.issym() or m.islnk():
                    links.add_link(m.name, m.linkname, hard=m.islnk())
            try:
                tar.extractall(dest, members=members, filter="data")
            except tarfile.FilterError as exc:  # its message names the member and the problem
                raise UnsafeArchiveError(f"{archive}: {exc}; refusing to extract") from exc
    except _HeaderError as exc:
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
    zf: zipfile.ZipFile, info: zipfile.ZipInfo, kind: _ZipKind, target: str | None, dest: Path,
    budget: ExtractBudget,
) -> None:
    """Write one checked member (file, folder or symlink) under ``dest``, its bytes counted in
    ``budget`` as they are written and its ratio checked against its compressed size."""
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
    where = _member(budget.archive, info.filename)
    written = 0
    with zf.open(info) as src, open(out, "wb") as fh:
        while chunk := src.read(_CHUNK_BYTES):
            written += len(chunk)
            _check_ratio(where, written, info.compress_size, budget.limits.max_ratio)
            budget.add_bytes(info.filename, len(chunk))
            fh.write(chunk)


def _zip_link_target(zf: zipfile.ZipFile, info: zipfile.ZipInfo, archive: Path) -> str:
    """The target of the zip symlink ``info`` (its content), refused past PATH_MAX bytes."""
    with zf.open(info) as src:
        raw = src.read(_MAX_LINK_TARGET_BYTES + 1)
    if len(raw) > _MAX_LINK_TARGET_BYTES:
        raise UnsafeArchiveError(
            f"{_member(archive, info.filename)} is a symlink whose target is longer than "
            f"{_MAX_LINK_TARGET_BYTES} bytes; refusing to extract"
        )
    return raw.decode("utf-8", errors="surrogateescape")


def _extract_zip(archive: Path, dest: Path, budget: ExtractBudget) -> None:
    """Extract a zip archive into the empty folder ``dest``, every member checked first."""
    with zipfile.ZipFile(archive) as zf:
        links = _LinkTree(archive)
        members: list[tuple[zipfile.ZipInfo, _ZipKind, str | None]] = []
        for info in zf.infolist():
            budget.add_member(info.filename)
            kind = _zip_kind(info)
            target = None
            if kind == "symlink":  # a zip symlink's target is the member's content
                target = _zip_link_target(zf, info, archive)
            _check_zip_member(links, info.filename, kind, target)
            members.append((info, kind, target))
        for info, kind, target in members:
            _write_zip_member(zf, info, kind, target, dest, budget)


def _files_under(root: Path) -> list[Path]:
    """Regular files and symlinks under ``root`` (symlinked folders listed, not entered), sorted."""
    found: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(root):
        found.extend(Path(dirpath, d) for d in dirnames if os.path.islink(os.path.join(dirpath, d)))
        found.extend(Path(dirpath, f) for f in filenames)
    return sorted(found)


def safe_extract(archive: Path, target: Path, budget: ExtractBudget | None = None) -> list[Path]:
    """Extract a .zip or .tar (.gz, .bz2, .xz) archive into the new folder ``target``.

    Absolute paths, ``..`` escapes, symlinks or hardlinks whose target leaves ``target``
    (symlink chains inside the archive are followed), hardlinks to symlinks, device
    files/FIFOs, malformed tar headers and archives past the limits of ``budget`` (what is
    left for this run, counted here; default: a fresh one of the default
    :class:`ExtractLimits`) are refused with :class:`UnsafeArchiveError` naming the archive
    and the member. The archive is extracted into a temporary folder beside ``target`` that is
    renamed onto it only when complete, so a refused or broken archive leaves nothing behind.
    An existing ``target`` is refused with :class:`DownloadError`.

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
    budget = budget or ExtractBudget()
    budget.start(archive)
    with atomic_dir(target) as tmp:
        try:
            (_extract_zip if kind == "zip" else _extract_tar)(archive, tmp, budget)
        except DownloadError:
            raise
        except Exception as exc:
            # BadZipFile, TarError, EOFError (truncated gzip), zlib.error, OSError,
            # RuntimeError (encrypted zip member), ...
            raise DownloadError(f"{archive}: cannot extract ({type(exc).__name__}: {exc})") from exc
    files = _files_under(target)
    logger.info("%s: extracted %d files into %s", archive, len(files), target)
    return files
