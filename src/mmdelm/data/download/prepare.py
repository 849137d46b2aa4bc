"""Build the normalised raw dataset and its ``manifest.json`` from any source, atomically.

Every source (the original Cornell release, a local archive or folder such as the Kaggle
re-release, or the synthetic generator) goes through one code path::

    files  ->  safe_extract  ->  locate_cornell_root  ->  normalise_layout  ->  build_manifest

:func:`prepare_raw` builds it in a temporary folder beside ``out`` that replaces ``out`` only
when complete, ``out/manifest.json`` written last. What the archives of one run may expand to
is bounded (:class:`mmdelm.data.download.archive.ExtractLimits`); no link is placed in ``out``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import logging
import os
import posixpath
import tempfile
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from mmdelm.data.download.archive import (
    ExtractBudget,
    ExtractLimits,
    is_archive_name,
    safe_extract,
)
from mmdelm.data.download.errors import DownloadError
from mmdelm.data.download.http import fetch
from mmdelm.data.download.layout import (
    BACKGROUND_RE,
    PCD_RE,
    locate_cornell_root,
    normalise_layout,
    refuse_links,
    resolve_inside,
    walk_files,
)
from mmdelm.io import atomic_dir, sha256_file, write_json

logger = logging.getLogger(__name__)

_SOURCES = ("cornell", "local", "synthetic")
_MAX_ARCHIVE_DEPTH = 3  # archives inside archives inside archives

_COUNT_KEYS = ("images", "depth_tiff", "point_clouds", "cpos", "cneg", "backgrounds")
_SUFFIX_COUNT = {
    "r.png": "images",
    "d.tiff": "depth_tiff",
    ".txt": "point_clouds",
    "cpos.txt": "cpos",
    "cneg.txt": "cneg",
}


def _count_key(name: str) -> str | None:
    """Which manifest count a file named ``name`` adds to, None for none."""
    m = PCD_RE.fullmatch(name)
    if m:
        return _SUFFIX_COUNT[m.group(2)]
    if BACKGROUND_RE.fullmatch(name):
        return "backgrounds"
    return None


def build_manifest(
    root: Path, source: str, archives: list[dict[str, Any]] | None = None
) -> dict[str, Any]:
    """Describe every file under ``root`` (except a top-level ``manifest.json``).

    Returns ``{"source": source, "counts": {"images": n pcdXXXXr.png, "depth_tiff": n
    pcdXXXXd.tiff, "point_clouds": n pcdXXXX.txt, "cpos": .., "cneg": .., "backgrounds": n
    pcdb_XXXXr.png}, "files": [{"path": relative posix path, "size": bytes, "sha256": hex}]}``
    with ``files`` sorted by path, plus ``"archives": archives`` (the provenance of the input
    archives, whose sha256 can be pinned in ``conf/data/cornell.yaml``) unless that is None.
    """
    root = Path(root)
    counts = dict.fromkeys(_COUNT_KEYS, 0)
    entries: list[dict[str, Any]] = []
    rels = sorted((p.relative_to(root).as_posix(), p) for p in walk_files(root))
    for rel, path in tqdm(rels, desc="manifest", unit="file", leave=False, mininterval=0.5):
        if rel == "manifest.json":
            continue
        key = _count_key(path.name)
        if key is not None:
            counts[key] += 1
        entries.append({"path": rel, "size": path.stat().st_size, "sha256": sha256_file(path)})
    manifest: dict[str, Any] = {"source": source, "counts": counts, "files": entries}
    if archives is not None:
        manifest["archives"] = archives
    return manifest


@dataclass
class _Inputs:
    """Where one source's dataset files are, once fetched and extracted."""

    copy_roots: list[Path]  # the user's own folders: copied, never hardlinked
    link_roots: dict[Path, str]  # folders inside staging (hardlinked) -> how messages name them
    what: str  # how error messages name the source
    archives: list[dict[str, Any]] | None  # the archives given directly, for the manifest


def _inside(roots: list[Path]) -> Callable[[Path], bool]:
    """Predicate: whether a path's real location (symlinks resolved) lies under one of ``roots``."""
    prefixes = tuple(os.path.realpath(r) + os.sep for r in roots)
    return lambda path: os.path.realpath(path).startswith(prefixes)


def _archive_record(path: Path, url: str | None = None) -> dict[str, Any]:
    """Provenance of an input archive: ``{"url"?, "file", "size" (bytes), "sha256"}``."""
    record: dict[str, Any] = {} if url is None else {"url": url}
    record.update(file=path.name, size=path.stat().st_size, sha256=sha256_file(path))
    return record


def _expand_archives(roots: list[Path], staging: Path, budget: ExtractBudget) -> dict[Path, str]:
    """Safely extract the archives ``roots`` and those found in them into ``staging``.

    A root is an archive or a folder searched for archives (by name; a symlinked one must lead
    inside the folder, :func:`resolve_inside`); archives found in what was extracted are
    extracted too, up to :data:`_MAX_ARCHIVE_DEPTH` levels, all of them within ``budget``.
    Returns the folders the archives were extracted into -> the archive (for messages).
    """
    extracted: dict[Path, str] = {}
    pending = [(r, 0) for r in roots]
    while pending:
        root, depth = pending.pop(0)
        found = [root] if root.is_file() else [
            resolve_inside(p, root) for p in walk_files(root) if is_archive_name(p)
        ]
        for archive in found:
            if depth >= _MAX_ARCHIVE_DEPTH:
                raise DownloadError(
                    f"{archive}: archives nested more than {_MAX_ARCHIVE_DEPTH} deep"
                )
            dest = staging / f"{len(extracted) + 1:03d}_{archive.name}"
            safe_extract(archive, dest, budget)
            extracted[dest] = str(archive)
            pending.append((dest, depth + 1))
    return extracted


def _cache_name(url: str, taken: set[str]) -> str:
    """File name for ``url`` in the download cache: its last path part, made unique in ``taken``."""
    name = posixpath.basename(urllib.parse.urlparse(url).path) or "download"
    if name in taken:
        name = f"{hashlib.sha1(url.encode()).hexdigest()[:8]}_{name}"
    taken.add(name)
    return name


def _cornell_inputs(
    urls: list[dict[str, Any]], cache: Path, staging: Path, budget: ExtractBudget
) -> _Inputs:
    """Fetch each ``{"url", "sha256"}`` archive into ``cache`` and extract it into ``staging``.

    The cache is kept across runs, so a re-run resumes or skips the downloads.
    """
    cache.mkdir(parents=True, exist_ok=True)
    taken: set[str] = set()
    paths = [
        fetch(str(e["url"]), cache / _cache_name(str(e["url"]), taken), sha256=e.get("sha256"))
        for e in urls
    ]
    records = [_archive_record(p, str(e["url"])) for p, e in zip(paths, urls, strict=True)]
    what = f"{len(urls)} download(s) ({', '.join(str(e['url']) for e in urls)})"
    return _Inputs([], _expand_archives(paths, staging, budget), what, records)


def _local_inputs(local: Path, staging: Path, budget: ExtractBudget) -> _Inputs:
    """A local archive, or a folder with dataset files and/or archives (extracted into staging)."""
    if local.is_dir():
        return _Inputs([local], _expand_archives([local], staging, budget), str(local), None)
    if local.is_file():
        expanded = _expand_archives([local], staging, budget)
        return _Inputs([], expanded, str(local), [_archive_record(local)])
    raise DownloadError(f"source 'local': {local} does not exist")


def _synthetic_inputs(
    populate: Callable[[Path], None], staging: Path, budget: ExtractBudget
) -> _Inputs:
    """The files ``populate(folder)`` writes into an empty folder inside ``staging``."""
    src = staging / "src"
    src.mkdir()
    populate(src)
    what = "the folder written by the synthetic generator"
    return _Inputs([], {src: what, **_expand_archives([src], staging, budget)}, what, None)


def _gatherer(
    source: str,
    urls: list[dict[str, Any]] | None,
    cache_dir: Path | None,
    local_path: Path | None,
    populate: Callable[[Path], None] | None,
) -> Callable[[Path, ExtractBudget], _Inputs]:
    """The function gathering ``source``'s files into a staging folder, within a budget.

    Raises ``ValueError`` (before anything is written) for an unknown source or an argument
    the source needs that is missing.
    """
    if source == "cornell":
        if not urls or cache_dir is None:
            raise ValueError("source='cornell' needs urls ([{url, sha256}, ...]) and cache_dir")
        return functools.partial(_cornell_inputs, urls, Path(cache_dir))
    if source == "local":
        if local_path is None:
            raise ValueError("source='local' needs local_path (an archive or a folder)")
        return functools.partial(_local_inputs, Path(local_path))
    if source == "synthetic":
        if populate is None:
            raise ValueError("source='synthetic' needs populate(folder)")
        return functools.partial(_synthetic_inputs, populate)
    raise ValueError(f"unknown source {source!r}; expected one of {', '.join(_SOURCES)}")


def prepare_raw(
    out: Path,
    source: str,
    *,
    urls: list[dict[str, Any]] | None = None,
    cache_dir: Path | None = None,
    local_path: Path | None = None,
    populate: Callable[[Path], None] | None = None,
    limits: ExtractLimits | None = None,
) -> dict[str, Any]:
    """Build ``out`` (normalised raw dataset + ``manifest.json``) atomically; return the manifest.

    Sources:

    - ``"cornell"``: each ``urls`` entry is ``{"url": str, "sha256": str | None}`` (the list
      is ``conf/data/cornell.yaml``). Archives are fetched into ``cache_dir`` (kept across
      runs, so a re-run resumes or skips) and their url, size and sha256 go into the manifest
      under ``"archives"``.
    - ``"local"``: ``local_path`` is an archive (zip/tar/tar.gz; recorded under
      ``"archives"``) or a folder, possibly holding the release's archives, which are
      extracted too. No network.
    - ``"synthetic"``: ``populate(folder)`` writes the files into an empty temporary folder.

    All sources then go through the same path: archives safely extracted (nested ones too,
    all of them within ``limits``, default :class:`ExtractLimits`) into a staging folder beside
    ``out``, :func:`locate_cornell_root` (symlinks resolved to regular files inside the folder
    they were found in, else refused), :func:`normalise_layout` into
    a temporary folder beside ``out`` (:func:`mmdelm.io.atomic_dir`), :func:`build_manifest`,
    ``manifest.json`` written last. ``out`` is replaced only when all of that succeeded; any
    failure (interrupts included) leaves it as it was and removes the temporary folders.

    Raises :class:`DownloadError` when no ``pcdXXXXr.png`` image is found, and ``ValueError``
    for an unknown source or missing arguments.
    """
    out = Path(out)
    gather = _gatherer(source, urls, cache_dir, local_path, populate)
    out.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        staging = Path(stack.enter_context(tempfile.TemporaryDirectory(
            prefix=f".{out.name}.", suffix=".staging", dir=out.parent
        )))
        inputs = gather(staging, ExtractBudget(limits))
        in_old_out = _inside([out])  # a previous `out` inside a local folder is no source
        roots = {root: str(root) for root in inputs.copy_roots} | inputs.link_roots
        files = {
            found: real for root, label in roots.items()
            for found, real in locate_cornell_root(root, label).items() if not in_old_out(real)
        }
        tmp = stack.enter_context(atomic_dir(out))
        # files extracted into staging are ours: hardlinked, the user's own are copied
        normalise_layout(files, tmp, link_ok=_inside(list(inputs.link_roots)))
        refuse_links(tmp, str(out))  # normalise_layout places none: checked all the same
        manifest = build_manifest(tmp, source, inputs.archives)
        if manifest["counts"]["images"] == 0:
            raise DownloadError(
                f"source {source!r}: no Cornell images (pcdXXXXr.png) found in {inputs.what} "
                f"({len(manifest['files'])} other dataset files found)"
            )
        write_json(tmp / "manifest.json", manifest)
    logger.info(
        "prepared %s from source %r: %s", out, source,
        ", ".join(f"{k}={v}" for k, v in manifest["counts"].items()),
    )
    return manifest
