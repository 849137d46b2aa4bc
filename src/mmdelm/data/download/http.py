"""Resumable HTTP download: Range requests, retries with backoff, sha256 verification, progress bar.

Only the standard library's ``urllib`` is used for HTTP.
"""

from __future__ import annotations

import http.client
import logging
import os
import re
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import IO

from tqdm import tqdm

from mmdelm.data.download.errors import DownloadError
from mmdelm.io import sha256_file

logger = logging.getLogger(__name__)

#: Seconds to wait before the first retry of a failed transfer; doubled for each further retry
#: that made no progress (capped at :data:`RETRY_BACKOFF_MAX_S`).
RETRY_BACKOFF_S: float = 1.0
RETRY_BACKOFF_MAX_S: float = 30.0

#: Bytes read at a time when downloading or hashing a file.
CHUNK_BYTES = 1 << 20

_USER_AGENT = "mmdelm-download/0.1 (+urllib)"


class _Transient(Exception):
    """A failure worth retrying (connection dropped, short read, 5xx, timeout)."""


def _size(path: Path) -> int:
    """Bytes in ``path``; 0 when it does not exist."""
    return path.stat().st_size if path.exists() else 0


def _parse_content_range(value: str | None) -> tuple[int | None, int | None]:
    """``(start, total)`` in bytes from ``bytes START-END/TOTAL`` or ``bytes */TOTAL``.

    Unknown parts (absent header, ``*``, unparsable value) are None.
    """
    m = re.fullmatch(r"\s*bytes\s+(?:(\d+)-\d+|\*)/(\d+|\*)\s*", value or "")
    if not m:
        return None, None
    start = int(m.group(1)) if m.group(1) is not None else None
    total = int(m.group(2)) if m.group(2) != "*" else None
    return start, total


def _content_length(response: http.client.HTTPResponse) -> int | None:
    """The ``Content-Length`` header in bytes, None when absent or not a number."""
    value = response.headers.get("Content-Length")
    return int(value) if value is not None and value.isdigit() else None


def _open(url: str, offset: int, timeout: float) -> http.client.HTTPResponse:
    """GET ``url``, from byte ``offset`` on (a ``Range`` request) when ``offset`` > 0.

    Raises :class:`_Transient` for retryable failures, :class:`DownloadError` for final ones.
    An HTTP 416 answer to a Range request is raised as the ``HTTPError`` itself: only the caller,
    holding the ``.part``, can tell "already complete" from "the remote file changed".
    """
    headers = {"User-Agent": _USER_AGENT, "Accept-Encoding": "identity"}
    if offset:
        headers["Range"] = f"bytes={offset}-"
    try:
        return urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=timeout)
    except urllib.error.HTTPError as exc:
        if exc.code == 416 and offset:
            raise
        exc.close()
        if exc.code in (408, 425, 429) or 500 <= exc.code < 600:
            raise _Transient(f"HTTP {exc.code} {exc.reason}") from exc
        raise DownloadError(f"{url}: HTTP {exc.code} {exc.reason}") from exc
    except ValueError as exc:  # "unknown url type" and the like
        raise DownloadError(f"{url}: invalid URL ({exc})") from exc
    except (urllib.error.URLError, OSError, http.client.HTTPException) as exc:
        raise _Transient(f"{type(exc).__name__}: {exc}") from exc


def _after_416(exc: urllib.error.HTTPError, url: str, part: Path, offset: int) -> int:
    """Handle "Range not satisfiable" for a ``.part`` of ``offset`` bytes; return the total size.

    The part is complete when the server's advertised total equals its size; otherwise the
    remote file changed (is now shorter), so the part is deleted and :class:`_Transient` raised.
    """
    _, total = _parse_content_range(exc.headers.get("Content-Range"))
    exc.close()
    if total == offset:
        logger.info("%s: %s already complete (%d bytes)", url, part.name, offset)
        return total
    logger.warning("%s: server refused to resume at byte %d; restarting", url, offset)
    part.unlink()
    raise _Transient(f"HTTP 416 at offset {offset}") from exc


def _body_start(
    response: http.client.HTTPResponse, url: str, part: Path, offset: int
) -> tuple[int, int | None]:
    """Where the answer's body goes in the file: ``(start byte, total size or None)``.

    A 206 answer continues the ``.part`` at ``offset``; any other answer is the whole file, so
    the part restarts at 0. A 206 from the wrong byte deletes the part and raises
    :class:`_Transient`.
    """
    length = _content_length(response)
    if offset and (response.getcode() or 200) == 206:  # file:// URLs report no status
        start, total = _parse_content_range(response.headers.get("Content-Range"))
        if start is not None and start != offset:
            logger.warning(
                "%s: asked to resume at byte %d, server sent from byte %s; restarting",
                url, offset, start,
            )
            part.unlink()
            raise _Transient("Content-Range start does not match the resume offset")
        logger.info("%s: resuming at byte %d", url, offset)
        return offset, total if total is not None or length is None else offset + length
    if offset:
        logger.info("%s: server ignored the Range request; restarting", url)
    return 0, length


def _copy_body(
    response: IO[bytes], fh: IO[bytes], expected: int | None, chunk_size: int, bar: tqdm
) -> int:
    """Stream the body into ``fh`` in ``chunk_size``-byte reads; return the bytes written.

    Stops one read after passing ``expected`` bytes (a server sending too much). Connection
    drops and timeouts (OSError, IncompleteRead) raise :class:`_Transient`; what arrived stays.
    """
    received = 0
    try:
        while block := response.read(chunk_size):
            fh.write(block)
            received += len(block)
            bar.update(len(block))
            if expected is not None and received > expected:
                break
    except (OSError, http.client.HTTPException) as exc:
        raise _Transient(f"{type(exc).__name__} after {received} new bytes: {exc}") from exc
    return received


def _transfer_once(url: str, part: Path, chunk_size: int, timeout: float, desc: str) -> int | None:
    """One HTTP request writing into ``part``, appending from its current size via Range.

    Returns the total size in bytes (None when the server did not say).
    Raises :class:`_Transient` for retryable failures and :class:`DownloadError` for final ones.
    """
    offset = _size(part)
    try:
        response = _open(url, offset, timeout)
    except urllib.error.HTTPError as exc:  # only a 416 gets here
        return _after_416(exc, url, part, offset)
    with response:
        start, total = _body_start(response, url, part, offset)
        expected = None if total is None else total - start
        with (
            open(part, "ab" if start else "wb") as fh,
            tqdm(
                total=total, initial=start, unit="B", unit_scale=True, unit_divisor=1024,
                desc=desc, leave=False, mininterval=0.5,
            ) as bar,
        ):
            received = _copy_body(response, fh, expected, chunk_size, bar)
    if expected is not None and received > expected:
        part.unlink()
        raise _Transient(f"server sent more than the {total} bytes it announced; restarting")
    if expected is not None and received < expected:
        raise _Transient(f"short read: got {start + received} of {total} bytes")
    return total


def _transfer_with_retries(
    url: str, part: Path, chunk_size: int, timeout: float, retries: int
) -> int | None:
    """:func:`_transfer_once` until it succeeds; return the total size in bytes (or None).

    Gives up with :class:`DownloadError` after ``retries`` failures in a row without progress,
    keeping the ``.part`` for a later resume.
    """
    failures = 0
    have_at_last_failure = _size(part)
    while True:
        try:
            return _transfer_once(
                url, part, chunk_size, timeout, desc=part.name.removesuffix(".part")
            )
        except _Transient as exc:
            have = _size(part)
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
            time.sleep(delay)


def _already_fetched(url: str, dest: Path, expected_hash: str | None) -> bool:
    """Whether ``dest`` exists with the expected hash (any content when None).

    A ``dest`` with another hash is deleted so that it is downloaded again.
    """
    if not dest.is_file():
        return False
    if expected_hash is None:
        logger.info("%s: %s already present, not downloading again", url, dest)
        return True
    got = sha256_file(dest)
    if got == expected_hash:
        logger.info("%s: %s already present with the expected sha256", url, dest)
        return True
    logger.warning(
        "%s: %s present but its sha256 is %s, expected %s; downloading again",
        url, dest, got, expected_hash,
    )
    dest.unlink()
    return False


def fetch(
    url: str,
    dest: Path,
    sha256: str | None = None,
    chunk_size: int = CHUNK_BYTES,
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
        sha256: expected hex SHA-256 (any case) or None to skip the check.
        chunk_size: bytes read per ``read`` call.
        timeout: socket timeout in seconds for connecting and for each read.
        retries: how often a failed attempt is retried; the count restarts whenever an
            attempt made progress, so only ``retries`` failures in a row end the download.
    """
    dest = Path(dest)
    expected_hash = sha256.strip().lower() if sha256 else None
    if _already_fetched(url, dest, expected_hash):
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = dest.with_name(dest.name + ".part")
    total = _transfer_with_retries(url, part, chunk_size, timeout, retries)
    size = _size(part)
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
