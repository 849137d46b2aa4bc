"""Download stage: fetch, safely extract, locate and normalise the Cornell Grasping Dataset.

Every source (the original Cornell release, a local archive or folder such as the Kaggle
re-release, or the synthetic generator) goes through one code path::

    files  ->  locate_cornell_root  ->  normalise_layout  ->  build_manifest

and :func:`prepare_raw` does it atomically: the normalised layout is built in a temporary folder
beside ``out`` and only replaces ``out`` when it is complete, ``out/manifest.json`` written last.

Normalised layout (``XX`` = first two digits of the 4-digit image id, 0100 -> ``01``)::

    out/XX/pcdXXXXr.png  pcdXXXXd.tiff  pcdXXXX.txt  pcdXXXXcpos.txt  pcdXXXXcneg.txt
    out/z.txt  out/backgroundMapping.txt  out/backgrounds/pcdb_XXXXr.png  out/manifest.json

Only the standard library's ``urllib`` is used for HTTP.
"""

from __future__ import annotations

import contextlib
import filecmp
import hashlib
import http.client
import logging
import os
import posixpath
import re
import shutil
import stat
import tarfile
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
import zipfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from tqdm import tqdm

from mmdelm.io import atomic_dir, chmod_default, write_json

logger = logging.getLogger(__name__)

__all__ = [
    "CORNELL_URLS",
    "DownloadError",
    "UnsafeArchiveError",
    "build_manifest",
    "fetch",
    "locate_cornell_root",
    "normalise_layout",
    "prepare_raw",
    "safe_extract",
]

_CORNELL_BASE = "http://pr.cs.cornell.edu/grasping/rect_data"

#: The original release as best known: ten ``dataNN.tar.gz`` archives (folders ``01`` .. ``10``)
#: plus ``processedData.zip`` (z.txt, y.txt, backgroundMapping.txt). Checksums are unknown.
CORNELL_URLS: list[dict[str, str | None]] = [
    {"url": f"{_CORNELL_BASE}/temp/data{i:02d}.tar.gz", "sha256": None} for i in range(1, 11)
] + [{"url": f"{_CORNELL_BASE}/processedData.zip", "sha256": None}]

#: Seconds to wait before the first retry of a failed transfer; doubled for each further retry
#: that made no progress (capped at :data:`RETRY_BACKOFF_MAX_S`).
RETRY_BACKOFF_S: float = 1.0
RETRY_BACKOFF_MAX_S: float = 30.0

_USER_AGENT = "mmdelm-download/0.1 (+urllib)"
_HASH_CHUNK = 1 << 20  # bytes read at a time when hashing

# dataset file names
_PCD_RE = re.compile(r"pcd(\d{4})(r\.png|d\.tiff|\.txt|cpos\.txt|cneg\.txt)")
_BACKGROUND_RE = re.compile(r"pcdb_(\d{4})r\.png")
_TOP_LEVEL_FILES = ("z.txt", "backgroundMapping.txt")
_SKIP_DIRS = {"__MACOSX", ".git"}

_ARCHIVE_SUFFIXES = (".tar.gz", ".tgz", ".tar.bz2", ".tbz2", ".tar.xz", ".txz", ".tar", ".zip")


class DownloadError(RuntimeError):
    """A download, extraction or layout problem; the message names the URL or file and what."""


class UnsafeArchiveError(DownloadError):
    """An archive member would be written outside the extraction target (or is a device file)."""


# --------------------------------------------------------------------------------------------
# hashing helpers
# --------------------------------------------------------------------------------------------


def sha256_file(path: Path, chunk_size: int = _HASH_CHUNK) -> str:
    """Hex SHA-256 of the file at ``path``, read in chunks of ``chunk_size`` bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk_size):
            h.update(block)
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# fetch
# --------------------------------------------------------------------------------------------


class _Transient(Exception):
    """A failure worth retrying (connection dropped, short read, 5xx, timeout)."""


def _parse_content_range(value: str | None) -> tuple[int | None, int | None, int | None]:
    """Parse ``bytes START-END/TOTAL`` (or ``bytes */TOTAL``) into ints; unknown parts are None."""
    if not value:
        return None, None, None
    m = re.fullmatch(r"\s*bytes\s+(?:(\d+)-(\d+)|\*)/(\d+|\*)\s*", value)
    if not m:
        return None, None, None
    start = int(m.group(1)) if m.group(1) is not None else None
    end = int(m.group(2)) if m.group(2) is not None else None
    total = int(m.group(3)) if m.group(3) != "*" else None
    return start, end, total


def _int_header(value: str | None) -> int | None:
    try:
        return int(value) if value is not None else None
    except ValueError:
        return None


def _transfer_once(url: str, part: Path, chunk_size: int, timeout: float, desc: str) -> int | None:
    """One HTTP request writing into ``part`` (appending from its current size via Range).

    Returns the total size in bytes (None when the server did not say).
    Raises :class:`_Transient` for retryable failures and :class:`DownloadError` for final ones.
    """
    offset = part.stat().st_size if part.exists() else 0
    headers = {"User-Agent": _USER_AGENT, "Accept-Encoding": "identity"}
    if offset:
        headers["Range"] = f"bytes={offset}-"
    request = urllib.request.Request(url, headers=headers)
    try:
        response = urllib.request.urlopen(request, timeout=timeout)
    except urllib.error.HTTPError as exc:
        if exc.code == 416 and offset:
            # Range not satisfiable: either the part is already complete or the remote file
            # changed (is now shorter). Decide from the advertised total.
            _, _, total = _parse_content_range(exc.headers.get("Content-Range"))
            exc.close()
            if total is not None and total == offset:
                logger.info("%s: %s already complete (%d bytes)", url, part.name, offset)
                return total
            logger.warning("%s: server refused to resume at byte %d; restarting", url, offset)
            part.unlink()
            raise _Transient(f"HTTP 416 at offset {offset}") from exc
        exc.close()
        if exc.code in (408, 425, 429) or 500 <= exc.code < 600:
            raise _Transient(f"HTTP {exc.code} {exc.reason}") from exc
        raise DownloadError(f"{url}: HTTP {exc.code} {exc.reason}") from exc
    except ValueError as exc:  # "unknown url type" and the like
        raise DownloadError(f"{url}: invalid URL ({exc})") from exc
    except (urllib.error.URLError, OSError, http.client.HTTPException) as exc:
        raise _Transient(f"{type(exc).__name__}: {exc}") from exc

    with response:
        status = response.getcode() or 200  # file:// URLs report None
        length = _int_header(response.headers.get("Content-Length"))
        if offset and status == 206:
            start, _, total = _parse_content_range(response.headers.get("Content-Range"))
            if start is not None and start != offset:
                logger.warning(
                    "%s: asked to resume at byte %d, server sent from byte %s; restarting",
                    url, offset, start,
                )
                part.unlink()
                raise _Transient("Content-Range start does not match the resume offset")
            if total is None and length is not None:
                total = offset + length
            mode = "ab"
            logger.info("%s: resuming at byte %d", url, offset)
        else:
            if offset:
                logger.info(
                    "%s: server ignored the Range request (HTTP %s); restarting", url, status
                )
                offset = 0
            total = length
            mode = "wb"
        expected = None if total is None else total - offset
        received = 0
        with (
            open(part, mode) as fh,
            tqdm(
                total=total, initial=offset, unit="B", unit_scale=True, unit_divisor=1024,
                desc=desc, leave=False, mininterval=0.5,
            ) as bar,
        ):
            try:
                while block := response.read(chunk_size):
                    fh.write(block)
                    received += len(block)
                    bar.update(len(block))
                    if expected is not None and received > expected:
                        break
            except (OSError, http.client.HTTPException) as exc:
                # socket.timeout and ConnectionResetError are OSErrors; IncompleteRead is an
                # HTTPException. What arrived stays in the .part for the next attempt.
                raise _Transient(
                    f"{type(exc).__name__} after {offset + received} bytes: {exc}"
                ) from exc
    if expected is not None and received != expected:
        if received > expected:
            part.unlink()
            raise _Transient(f"server sent more than the {total} bytes it announced; restarting")
        raise _Transient(f"short read: got {offset + received} of {total} bytes")
    return total


def fetch(
    url: str,
    dest: Path,
    sha256: str | None = None,
    chunk_size: int = 1 << 20,
    timeout: float = 60.0,
    retries: int = 3,
) -> Path:
    """Download ``url`` to ``dest`` resumably and atomically; return ``dest``.

    Bytes go to ``dest + '.part'``. A ``.part`` left by an earlier run is resumed with an HTTP
    ``Range`` request (a 206 answer is appended; a 200 answer restarts from zero). Connection
    errors, timeouts, short reads and 5xx answers are retried ``retries`` times, each retry
    resuming from what has arrived; an attempt that made progress does not use up a retry.
    With ``sha256`` the finished file is verified (a mismatch deletes the ``.part`` and raises
    :class:`DownloadError` naming the URL, the expected and the actual hash). Finally the
    ``.part`` is renamed onto ``dest`` (same folder, so atomic).

    An existing ``dest`` counts as complete (it only appears by that rename) when ``sha256`` is
    None or matches; on a mismatch it is downloaded again.

    Args:
        url: http(s) (or file) URL.
        dest: final path of the file.
        sha256: expected hex SHA-256 or None to skip the check.
        chunk_size: bytes read per ``read`` call.
        timeout: socket timeout in seconds for connecting and for each read.
        retries: how often a failed attempt is retried; the count restarts whenever an
            attempt made progress, so only ``retries`` failures in a row end the download.
    """
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = dest.with_name(dest.name + ".part")
    expected_hash = sha256.strip().lower() if sha256 else None

    if dest.is_file():
        if expected_hash is None:
            logger.info("%s: %s already present, not downloading again", url, dest)
            return dest
        got = sha256_file(dest)
        if got == expected_hash:
            logger.info("%s: %s already present with the expected sha256", url, dest)
            return dest
        logger.warning(
            "%s: %s present but its sha256 is %s, expected %s; downloading again",
            url, dest, got, expected_hash,
        )
        dest.unlink()

    failures = 0
    have_at_last_failure = part.stat().st_size if part.exists() else 0
    while True:
        try:
            total = _transfer_once(url, part, chunk_size, timeout, desc=dest.name)
            break
        except _Transient as exc:
            have = part.stat().st_size if part.exists() else 0
            # progress since the previous failure resets the count: a flaky but working
            # connection finishes a large file instead of giving up after `retries` drops
            failures = 1 if have > have_at_last_failure else failures + 1
            have_at_last_failure = have
            if failures > retries:
                raise DownloadError(
                    f"{url}: download failed after {retries} retries ({exc}); "
                    f"{have} bytes kept in {part} for a later resume"
                ) from exc
            delay = min(RETRY_BACKOFF_S * 2 ** (failures - 1), RETRY_BACKOFF_MAX_S)
            logger.warning(
                "%s: %s; retry %d/%d in %.1f s from byte %d",
                url, exc, failures, retries, delay, have,
            )
            if delay > 0:
                time.sleep(delay)

    if not part.exists():
        raise DownloadError(f"{url}: nothing was downloaded to {part}")
    size = part.stat().st_size
    if total is not None and size != total:
        raise DownloadError(f"{url}: {part} holds {size} bytes, expected {total}")
    if expected_hash is not None:
        got = sha256_file(part)
        if got != expected_hash:
            part.unlink()
            raise DownloadError(
                f"{url}: sha256 mismatch: expected {expected_hash}, got {got} "
                f"({size} bytes); the download was deleted"
            )
    os.replace(part, dest)
    logger.info("%s: saved %s (%d bytes)", url, dest, size)
    return dest


# --------------------------------------------------------------------------------------------
# safe extraction
# --------------------------------------------------------------------------------------------


def _is_archive_name(path: Path) -> bool:
    name = path.name.lower()
    return name.endswith(_ARCHIVE_SUFFIXES)


def _archive_kind(archive: Path) -> str:
    """``"zip"`` or ``"tar"``, from the name first, then from the content."""
    name = archive.name.lower()
    if name.endswith(".zip"):
        return "zip"
    if name.endswith(_ARCHIVE_SUFFIXES):
        return "tar"
    if zipfile.is_zipfile(archive):
        return "zip"
    try:
        if tarfile.is_tarfile(archive):
            return "tar"
    except OSError:
        pass
    raise DownloadError(f"{archive}: not a .zip, .tar, .tar.gz or .tgz archive")


def _split_member(name: str) -> list[str]:
    """Components of an archive member name (``\\`` counted as a separator too)."""
    return [c for c in name.replace("\\", "/").split("/") if c not in ("", ".")]


def _is_absolute(name: str) -> bool:
    n = name.replace("\\", "/")
    return n.startswith("/") or bool(re.match(r"[A-Za-z]:", n))


def _resolve_virtual(parts: list[str], links: dict[str, str]) -> list[str] | None:
    """Resolve a member path inside the archive's own tree, following the archive's symlinks.

    ``links`` maps normalised member paths to their (raw) symlink targets. Returns the
    components of the real location relative to the extraction root, or None when the path
    (or any symlink along it) leaves the root, is absolute, or loops.
    """
    queue = list(parts)
    resolved: list[str] = []
    hops = 0
    while queue:
        comp = queue.pop(0)
        if comp in ("", "."):
            continue
        if comp == "..":
            if not resolved:
                return None
            resolved.pop()
            continue
        resolved.append(comp)
        link = links.get("/".join(resolved))
        if link is not None:
            hops += 1
            if hops > 64 or _is_absolute(link):
                return None
            resolved.pop()
            queue = link.replace("\\", "/").split("/") + queue
    return resolved


class _MemberChecker:
    """Check archive members in order against a virtual copy of the tree being extracted.

    Symlinks are recorded under their real location (their parent folder resolved through the
    symlinks seen so far) so chains such as ``a/b/s -> ../..`` followed by ``a/b/s/l -> ../x``
    are resolved exactly as the file system would resolve them.
    """

    def __init__(self, archive: Path) -> None:
        self.archive = archive
        self.links: dict[str, str] = {}

    def check(self, name: str, kind: str, linkname: str | None = None) -> None:
        """Raise :class:`UnsafeArchiveError` if this member would land outside the target.

        ``kind`` is one of ``file``, ``dir``, ``symlink``, ``hardlink``, ``device``, ``other``.
        """
        where = f"{self.archive}: member {name!r}"
        if kind == "device":
            raise UnsafeArchiveError(
                f"{where} is a device file, FIFO or socket; refusing to extract"
            )
        if kind == "other":
            raise UnsafeArchiveError(
                f"{where} has an unsupported member type; refusing to extract"
            )
        if _is_absolute(name):
            raise UnsafeArchiveError(f"{where} has an absolute path; refusing to extract")
        parts = _split_member(name)
        depth = 0
        for comp in parts:
            depth += -1 if comp == ".." else 1
            if depth < 0:
                raise UnsafeArchiveError(f"{where} escapes the target folder with '..'")
        if not parts:
            return  # the root itself ("./")
        parent = _resolve_virtual(parts[:-1], self.links)
        if parent is None:
            raise UnsafeArchiveError(
                f"{where} would be written through a symlink that leaves the target folder"
            )
        real = parent + [parts[-1]]
        if kind == "symlink":
            link = linkname or ""
            if _is_absolute(link):
                raise UnsafeArchiveError(
                    f"{where} is a symlink to the absolute path {link!r}; refusing to extract"
                )
            if _resolve_virtual(parent + link.replace("\\", "/").split("/"), self.links) is None:
                raise UnsafeArchiveError(
                    f"{where} is a symlink to {link!r}, which leaves the target folder"
                )
            self.links["/".join(real)] = link
        elif kind == "hardlink":
            link = linkname or ""
            if _is_absolute(link) or _resolve_virtual(_split_member(link), self.links) is None:
                raise UnsafeArchiveError(
                    f"{where} is a hardlink to {link!r}, which leaves the target folder"
                )
        elif _resolve_virtual(real, self.links) is None:
            raise UnsafeArchiveError(
                f"{where} would be written through a symlink that leaves the target folder"
            )


def _tar_kind(m: tarfile.TarInfo) -> str:
    if m.isreg():
        return "file"
    if m.isdir():
        return "dir"
    if m.issym():
        return "symlink"
    if m.islnk():
        return "hardlink"
    if m.isdev():
        return "device"
    return "other"


def _tar_members(archive: Path, tar: tarfile.TarFile) -> list[tarfile.TarInfo]:
    members = tar.getmembers()
    checker = _MemberChecker(archive)
    for m in members:
        checker.check(m.name, _tar_kind(m), m.linkname or None)
    return members


def _zip_kind(info: zipfile.ZipInfo) -> str:
    mode = info.external_attr >> 16  # unix st_mode when made on unix, else 0
    if info.is_dir():
        return "dir"
    if stat.S_IFMT(mode) == 0 or stat.S_ISREG(mode):  # often permission bits only
        return "file"
    if stat.S_ISLNK(mode):
        return "symlink"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) or stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
        return "device"
    if stat.S_ISDIR(mode):
        return "dir"
    return "other"


def _zip_members(
    archive: Path, zf: zipfile.ZipFile
) -> list[tuple[zipfile.ZipInfo, str, str | None]]:
    checker = _MemberChecker(archive)
    members: list[tuple[zipfile.ZipInfo, str, str | None]] = []
    for info in zf.infolist():
        kind = _zip_kind(info)
        target = None
        if kind == "symlink":  # the link target is the member's content
            target = zf.read(info).decode("utf-8", errors="surrogateescape")
        checker.check(info.filename, kind, target)
        members.append((info, kind, target))
    return members


def _extract_zip(archive: Path, zf: zipfile.ZipFile, dest: Path) -> None:
    members = _zip_members(archive, zf)
    for info, kind, target in members:
        parts = _split_member(info.filename)
        if not parts:
            continue
        out = dest.joinpath(*parts)
        if kind == "dir":
            out.mkdir(parents=True, exist_ok=True)
            continue
        out.parent.mkdir(parents=True, exist_ok=True)
        if kind == "symlink":
            assert target is not None
            if out.is_symlink() or out.exists():
                out.unlink()
            os.symlink(target.replace("\\", "/"), out)
            continue
        with zf.open(info) as src, open(out, "wb") as fh:
            shutil.copyfileobj(src, fh, _HASH_CHUNK)


def _extract_tar(archive: Path, tar: tarfile.TarFile, dest: Path) -> None:
    members = _tar_members(archive, tar)
    if hasattr(tarfile, "data_filter"):
        # the stdlib's own guard as a second line of defence (Python >= 3.11.4)
        try:
            tar.extractall(dest, members=members, filter="data")
        except tarfile.FilterError as exc:
            raise UnsafeArchiveError(f"{archive}: {exc}") from exc
    else:  # pragma: no cover - older Pythons
        tar.extractall(dest, members=members)


def _walk_files(root: Path) -> Iterator[Path]:
    """Files under ``root`` in sorted order, skipping ``__MACOSX``/``.git`` and hidden folders."""
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d not in _SKIP_DIRS and not d.startswith("."))
        for name in sorted(filenames):
            yield Path(dirpath, name)


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hardlink ``src`` to ``dst`` if the file system allows, else copy it."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _files_under(root: Path) -> list[Path]:
    """Regular files and symlinks under ``root`` (not following symlinked folders), sorted."""
    found: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            if os.path.islink(os.path.join(dirpath, d)):
                found.append(Path(dirpath, d))
        found.extend(Path(dirpath, f) for f in filenames)
    return sorted(found)


def _assert_contained(archive: Path, root: Path) -> None:
    """After extraction: every entry's real path must lie inside ``root`` (belt and braces)."""
    real_root = os.path.realpath(root)
    for path in _files_under(root):
        real = os.path.realpath(path)
        if os.path.commonpath([real_root, real]) != real_root:
            rel = path.relative_to(root).as_posix()
            raise UnsafeArchiveError(
                f"{archive}: member {rel!r} resolves outside the target folder"
            )


def safe_extract(archive: Path, target: Path) -> list[Path]:
    """Extract a .zip, .tar or .tar.gz/.tgz archive into ``target``; return the extracted files.

    Every member is checked before anything is written: absolute paths, ``..`` escapes,
    symlinks or hardlinks whose target leaves ``target`` (symlink chains inside the archive are
    followed), and device files/FIFOs are refused with :class:`UnsafeArchiveError` naming the
    archive and the member. The archive is extracted into a temporary folder beside
    ``target`` and then moved into place, so a refused or failed archive leaves nothing behind.
    ``target`` may already exist; an extracted top-level entry that already exists there is a
    :class:`DownloadError` (checked before anything is moved).

    Returns the paths (inside ``target``) of the extracted files and symlinks, sorted.
    """
    archive = Path(archive)
    target = Path(target)
    if not archive.is_file():
        raise DownloadError(f"{archive}: archive not found")
    kind = _archive_kind(archive)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".extract", dir=target.parent))
    try:
        try:
            if kind == "zip":
                with zipfile.ZipFile(archive) as zf:
                    _extract_zip(archive, zf, tmp)
            else:
                with tarfile.open(archive, "r:*") as tar:
                    _extract_tar(archive, tar, tmp)
        except DownloadError:
            raise
        except Exception as exc:
            # BadZipFile, TarError, EOFError (truncated gzip), zlib.error, OSError,
            # RuntimeError (encrypted zip member), ...
            raise DownloadError(
                f"{archive}: cannot extract ({type(exc).__name__}: {exc})"
            ) from exc
        _assert_contained(archive, tmp)
        rels = [p.relative_to(tmp) for p in _files_under(tmp)]
        entries = sorted(tmp.iterdir())
        if not target.exists():
            chmod_default(tmp)  # mkdtemp made it 0700
            os.replace(tmp, target)
        else:
            clashes = [e.name for e in entries if os.path.lexists(target / e.name)]
            if clashes:
                raise DownloadError(
                    f"{archive}: cannot extract into {target}: "
                    f"{', '.join(clashes)} already exist there"
                )
            for e in entries:
                os.replace(e, target / e.name)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    files = [target / r for r in rels]
    logger.info("%s: extracted %d files into %s", archive, len(files), target)
    return files


# --------------------------------------------------------------------------------------------
# locate and normalise
# --------------------------------------------------------------------------------------------


def _normalised_name(name: str) -> str | None:
    """Relative posix path of a dataset file in the normalised layout, None if not one."""
    m = _PCD_RE.fullmatch(name)
    if m:
        return f"{m.group(1)[:2]}/{name}"
    if _BACKGROUND_RE.fullmatch(name):
        return f"backgrounds/{name}"
    if name in _TOP_LEVEL_FILES:
        return name
    return None


def locate_cornell_root(folder: Path) -> list[Path]:
    """Find the Cornell dataset files anywhere under ``folder``, whatever the nesting.

    Handles the original release (``01`` .. ``10`` folders with ``pcdXXXXr.png``,
    ``pcdXXXX.txt`` point clouds, ``pcdXXXXcpos.txt``, ``pcdXXXXcneg.txt``, plus
    ``processedData/`` with ``z.txt`` and ``backgroundMapping.txt``), the Kaggle re-release
    (``pcdXXXXd.tiff`` depth, nested as ``archive/01/...``, a doubled top folder, or flat) and
    background images ``pcdb_XXXXr.png``. Archives are not opened here (see
    :func:`prepare_raw`); ``__MACOSX`` and hidden folders are skipped, symlinked folders are not
    followed (symlinked files are).

    Returns the matching files, sorted by path.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DownloadError(f"{folder}: not a folder, cannot look for the Cornell dataset in it")
    found = sorted(
        p for p in _walk_files(folder) if _normalised_name(p.name) is not None and p.is_file()
    )
    logger.info("%s: found %d Cornell dataset files", folder, len(found))
    return found


def _same_content(a: Path, b: Path) -> bool:
    return os.path.getsize(a) == os.path.getsize(b) and filecmp.cmp(a, b, shallow=False)


def _plan_layout(files: Iterable[Path]) -> dict[str, Path]:
    """Map normalised relative path -> source file; identical duplicates are merged.

    Raises :class:`DownloadError` naming both files when two different files claim one name.
    """
    plan: dict[str, Path] = {}
    for path in files:
        rel = _normalised_name(path.name)
        if rel is None:
            continue
        other = plan.get(rel)
        if other is None:
            plan[rel] = path
        elif other != path and not _same_content(other, path):
            raise DownloadError(
                f"two different files claim {rel!r} in the normalised layout: {other} and {path}"
            )
        else:
            logger.debug("%s: identical duplicate of %s, skipped", path, other)
    return plan


def _place_files(plan: dict[str, Path], out: Path, link_ok: Callable[[Path], bool]) -> None:
    """Copy (or hardlink where ``link_ok(src)``) each planned file to ``out/<rel>``."""
    out.mkdir(parents=True, exist_ok=True)
    made: set[Path] = set()
    for rel, src in tqdm(sorted(plan.items()), desc="normalise", unit="file", leave=False,
                         mininterval=0.5):
        dst = out / rel
        if dst.parent not in made:
            dst.parent.mkdir(parents=True, exist_ok=True)
            made.add(dst.parent)
        if os.path.lexists(dst):
            dst.unlink()
        if link_ok(src):
            _link_or_copy(src, dst)  # os.link follows a symlinked source to the real file
        else:
            shutil.copy2(src, dst)


def normalise_layout(src: Path, out: Path, link: bool = False) -> None:
    """Copy the dataset files found under ``src`` into the normalised layout under ``out``.

    Layout: ``out/XX/pcdXXXX{r.png,d.tiff,.txt,cpos.txt,cneg.txt}`` with ``XX`` the first two
    digits of the 4-digit id (0100 -> ``01``, 1034 -> ``10``); ``out/z.txt``,
    ``out/backgroundMapping.txt`` and ``out/backgrounds/pcdb_XXXXr.png`` when found.
    With ``link=True`` files are hardlinked where possible (same file system), else copied.
    Byte-identical duplicates are merged; two different files claiming one normalised name
    raise :class:`DownloadError` naming both (before anything is written). Files already in
    ``out`` under a planned name are replaced; this function is not atomic (see
    :func:`prepare_raw`).
    """
    plan = _plan_layout(locate_cornell_root(Path(src)))
    _place_files(plan, Path(out), lambda _: link)


# --------------------------------------------------------------------------------------------
# manifest
# --------------------------------------------------------------------------------------------

_COUNT_KEYS = ("images", "depth_tiff", "point_clouds", "cpos", "cneg", "backgrounds")
_SUFFIX_COUNT = {
    "r.png": "images",
    "d.tiff": "depth_tiff",
    ".txt": "point_clouds",
    "cpos.txt": "cpos",
    "cneg.txt": "cneg",
}


def _count_key(name: str) -> str | None:
    m = _PCD_RE.fullmatch(name)
    if m:
        return _SUFFIX_COUNT[m.group(2)]
    if _BACKGROUND_RE.fullmatch(name):
        return "backgrounds"
    return None


def build_manifest(root: Path, source: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Describe every file under ``root`` (except a top-level ``manifest.json``).

    Returns ``{"source": source, "counts": {"images": n pcdXXXXr.png, "depth_tiff": n
    pcdXXXXd.tiff, "point_clouds": n pcdXXXX.txt, "cpos": .., "cneg": .., "backgrounds": n
    pcdb_XXXXr.png}, "files": [{"path": relative posix path, "size": bytes, "sha256": hex}],
    **extra}`` with ``files`` sorted by path; hashes are streamed in 1 MiB chunks.
    """
    root = Path(root)
    counts = dict.fromkeys(_COUNT_KEYS, 0)
    entries: list[dict[str, Any]] = []
    paths = [p for p in _files_under(root) if p.is_file()]
    rels = sorted((p.relative_to(root).as_posix(), p) for p in paths)
    for rel, path in tqdm(rels, desc="manifest", unit="file", leave=False, mininterval=0.5):
        if rel == "manifest.json":
            continue
        key = _count_key(path.name)
        if key is not None:
            counts[key] += 1
        entries.append({"path": rel, "size": path.stat().st_size, "sha256": sha256_file(path)})
    manifest: dict[str, Any] = {"source": source, "counts": counts, "files": entries}
    manifest.update(extra or {})
    return manifest


# --------------------------------------------------------------------------------------------
# prepare_raw
# --------------------------------------------------------------------------------------------

_SOURCES = ("cornell", "local", "synthetic")
_MAX_ARCHIVE_DEPTH = 3  # archives inside archives inside archives


def _cache_name(url: str, taken: set[str]) -> str:
    name = posixpath.basename(urllib.parse.urlparse(url).path) or "download"
    if name in taken:
        name = f"{hashlib.sha1(url.encode()).hexdigest()[:8]}_{name}"
    taken.add(name)
    return name


def _expand_archives(roots: list[Path], staging: Path) -> list[Path]:
    """Safely extract every archive found under ``roots`` (recursively) into ``staging``.

    Returns the folders the archives were extracted into.
    """
    extracted: list[Path] = []
    pending = [(r, 0) for r in roots]
    counter = 0
    while pending:
        root, depth = pending.pop(0)
        candidates = [root] if root.is_file() else [
            p for p in _walk_files(root) if _is_archive_name(p) and p.is_file()
        ]
        for archive in candidates:
            if depth >= _MAX_ARCHIVE_DEPTH:
                raise DownloadError(
                    f"{archive}: archives nested more than {_MAX_ARCHIVE_DEPTH} deep"
                )
            counter += 1
            dest = staging / f"{counter:03d}_{archive.name}"
            safe_extract(archive, dest)
            extracted.append(dest)
            pending.append((dest, depth + 1))
    return extracted


def _archive_record(path: Path, url: str | None = None) -> dict[str, Any]:
    """Provenance of an input archive: ``{"url"?, "file", "size" (bytes), "sha256"}``."""
    rec: dict[str, Any] = {} if url is None else {"url": url}
    rec.update(file=path.name, size=path.stat().st_size, sha256=sha256_file(path))
    return rec


def prepare_raw(
    out: Path,
    source: str,
    *,
    urls: list[dict[str, Any]] | None = None,
    cache_dir: Path | None = None,
    local_path: Path | None = None,
    populate: Callable[[Path], None] | None = None,
) -> dict[str, Any]:
    """Build ``out`` (normalised raw dataset + ``manifest.json``) atomically; return the manifest.

    Sources:

    - ``"cornell"``: each ``urls`` entry is ``{"url": str, "sha256": str | None}`` (default
      :data:`CORNELL_URLS`). Archives are fetched into ``cache_dir`` (default
      ``out.parent / ".download_cache"``; kept across runs, so a re-run resumes or skips) and
      their url, size and sha256 go into the manifest under ``"archives"``.
    - ``"local"``: ``local_path`` is an archive (zip/tar/tar.gz) or a folder (possibly holding
      the release's archives, which are extracted too). No network.
    - ``"synthetic"``: ``populate(folder)`` writes the files into an empty temporary folder.

    All sources then go through the same path: archives safely extracted (nested ones too) into
    a staging folder beside ``out``, :func:`locate_cornell_root`, normalisation into a
    temporary folder beside ``out`` (:func:`mmdelm.io.atomic_dir`), :func:`build_manifest`,
    ``manifest.json`` written last. ``out`` is replaced only when all of that succeeded; any
    failure leaves it as it was and removes the temporary folders.

    Raises :class:`DownloadError` when no ``pcdXXXXr.png`` image is found, and ``ValueError``
    for an unknown source or missing arguments.
    """
    out = Path(out)
    if source not in _SOURCES:
        raise ValueError(f"unknown source {source!r}; expected one of {', '.join(_SOURCES)}")
    if source == "local" and local_path is None:
        raise ValueError("source='local' needs local_path (an archive or a folder)")
    if source == "synthetic" and populate is None:
        raise ValueError("source='synthetic' needs populate(folder)")

    out.parent.mkdir(parents=True, exist_ok=True)
    extra: dict[str, Any] = {}
    with contextlib.ExitStack() as stack:
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".staging", dir=out.parent))
        stack.callback(shutil.rmtree, staging, ignore_errors=True)

        copy_roots: list[Path] = []  # folders whose files are copied (not ours to hardlink)
        link_roots: list[Path] = []  # folders inside staging: hardlinked into place
        what: str
        if source == "cornell":
            entries = CORNELL_URLS if urls is None else urls
            if not entries:
                raise DownloadError("source 'cornell': no URLs given")
            cache = Path(cache_dir) if cache_dir is not None else out.parent / ".download_cache"
            cache.mkdir(parents=True, exist_ok=True)
            taken: set[str] = set()
            records = []
            archives: list[Path] = []
            plain = staging / "plain"
            for entry in entries:
                if isinstance(entry, str):
                    url, sha = entry, None
                else:
                    url, sha = str(entry["url"]), entry.get("sha256")
                path = fetch(url, cache / _cache_name(url, taken), sha256=sha)
                records.append(_archive_record(path, url))
                if _is_archive_name(path) or zipfile.is_zipfile(path) or _is_tar(path):
                    archives.append(path)
                else:  # a dataset file served directly, not in an archive
                    plain.mkdir(exist_ok=True)
                    shutil.copy2(path, plain / path.name)  # never share inodes with the cache
            extra["archives"] = records
            link_roots += _expand_archives(archives, staging / "x")
            if plain.exists():
                link_roots.append(plain)
            what = f"{len(entries)} download(s) ({', '.join(str(r['url']) for r in records)})"
        elif source == "local":
            assert local_path is not None
            local = Path(local_path)
            extra["local_path_name"] = local.name
            if local.is_dir():
                copy_roots.append(local)
                link_roots += _expand_archives([local], staging / "x")
            elif local.is_file():
                extra["archives"] = [_archive_record(local)]
                link_roots += _expand_archives([local], staging / "x")
            else:
                raise DownloadError(f"source 'local': {local} does not exist")
            what = str(local)
        else:
            assert populate is not None
            src = staging / "src"
            src.mkdir()
            populate(src)
            link_roots.append(src)
            link_roots += _expand_archives([src], staging / "x")
            what = "the folder written by the synthetic generator"

        files: list[Path] = []
        real_out = os.path.realpath(out) + os.sep
        for root in copy_roots + link_roots:
            # a previous `out` inside a local folder is not a source of itself
            files += [
                f for f in locate_cornell_root(root)
                if not os.path.realpath(f).startswith(real_out)
            ]
        plan = _plan_layout(files)
        n_images = sum(1 for rel in plan if _count_key(Path(rel).name) == "images")
        if n_images == 0:
            raise DownloadError(
                f"source {source!r}: no Cornell images (pcdXXXXr.png) found in {what} "
                f"({len(plan)} other dataset files found)"
            )
        staged = [os.path.realpath(r) + os.sep for r in link_roots]

        def link_ok(path: Path) -> bool:
            real = os.path.realpath(path)
            return any(real.startswith(r) for r in staged)

        tmp = stack.enter_context(atomic_dir(out))
        _place_files(plan, tmp, link_ok)
        manifest = build_manifest(tmp, source, extra)
        write_json(tmp / "manifest.json", manifest)
    logger.info(
        "prepared %s from source %r: %s", out, source,
        ", ".join(f"{k}={v}" for k, v in manifest["counts"].items()),
    )
    return manifest


def _is_tar(path: Path) -> bool:
    try:
        return tarfile.is_tarfile(path)
    except OSError:
        return False
