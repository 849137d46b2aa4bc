"""Tests of the download stage (mmdelm.data.download) against a local HTTP server on 127.0.0.1."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import posixpath
import stat
import struct
import subprocess
import sys
import tarfile
import threading
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from mmdelm.data.download import (
    DownloadError,
    ExtractBudget,
    ExtractLimits,
    UnsafeArchiveError,
    build_manifest,
    fetch,
    locate_cornell_root,
    normalise_layout,
    prepare_raw,
    safe_extract,
)
from mmdelm.data.download import http as dl_http
from mmdelm.data.download import prepare as dl_prepare
from tests.helpers import compose_conf

# --------------------------------------------------------------------------------------------
# tiny fake Cornell files
# --------------------------------------------------------------------------------------------


def png_1x1(rgb: tuple[int, int, int] = (10, 20, 30)) -> bytes:
    """A valid 1x1 RGB PNG built by hand (no image library needed)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + data))
        return struct.pack(">I", len(data)) + kind + data + crc

    ihdr = struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\x00" + bytes(rgb))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


CPOS = b"253.0 319.7 \n309.0 324.0 \n307.0 350.0 \n251.0 345.0 \n"
CNEG = b"100 100\r\n120 100\r\n120 130\r\n100 130\r\n"
PCD = (
    b"# .PCD v.7 - Point Cloud Data file format\n"
    b"FIELDS x y z rgb index\nPOINTS 1\nDATA ascii\n1 2 3 4 0\n"
)
Z_TXT = b"0100 0 mug 3\n0101 0 mug 3\n1034 281 shoe 7\n"
BG_MAP = b"pcd0100r.png pcdb_0003r.png\n"
TIFF = b"II*\x00fake-tiff-bytes"  # content is never decoded here


def original_release() -> dict[str, bytes]:
    """The original release's nesting: folders 01..10 plus processedData/."""
    return {
        "01/pcd0100r.png": png_1x1((1, 2, 3)),
        "01/pcd0100.txt": PCD,
        "01/pcd0100cpos.txt": CPOS,
        "01/pcd0100cneg.txt": CNEG,
        "01/pcd0101r.png": png_1x1((4, 5, 6)),
        "01/pcd0101cpos.txt": CPOS,
        "10/pcd1034r.png": png_1x1((7, 8, 9)),
        "10/pcd1034cpos.txt": CPOS,
        "10/README": b"not a dataset file\n",
        "processedData/z.txt": Z_TXT,
        "processedData/backgroundMapping.txt": BG_MAP,
        "backgrounds/pcdb_0003r.png": png_1x1((0, 0, 0)),
    }


ORIGINAL_NORMALISED = {
    "01/pcd0100r.png", "01/pcd0100.txt", "01/pcd0100cpos.txt", "01/pcd0100cneg.txt",
    "01/pcd0101r.png", "01/pcd0101cpos.txt", "10/pcd1034r.png", "10/pcd1034cpos.txt",
    "z.txt", "backgroundMapping.txt", "backgrounds/pcdb_0003r.png",
}


def kaggle_nested() -> dict[str, bytes]:
    """Kaggle-like: d.tiff instead of point clouds, under a doubled top folder."""
    return {
        "archive/archive/01/pcd0100r.png": png_1x1((1, 2, 3)),
        "archive/archive/01/pcd0100d.tiff": TIFF,
        "archive/archive/01/pcd0100cpos.txt": CPOS,
        "archive/archive/01/pcd0100cneg.txt": CNEG,
        "archive/archive/03/pcd0312r.png": png_1x1((3, 1, 2)),
        "archive/archive/03/pcd0312d.tiff": TIFF + b"2",
        "archive/archive/03/pcd0312cpos.txt": CPOS,
        "archive/archive/z.txt": Z_TXT,
        "__MACOSX/archive/01/._pcd0100r.png": b"apple double junk",
    }


KAGGLE_NORMALISED = {
    "01/pcd0100r.png", "01/pcd0100d.tiff", "01/pcd0100cpos.txt", "01/pcd0100cneg.txt",
    "03/pcd0312r.png", "03/pcd0312d.tiff", "03/pcd0312cpos.txt", "z.txt",
}


def flat() -> dict[str, bytes]:
    """Everything in one folder."""
    return {
        "pcd0100r.png": png_1x1((1, 2, 3)),
        "pcd0100d.tiff": TIFF,
        "pcd0100cpos.txt": CPOS,
        "pcd1034r.png": png_1x1((7, 8, 9)),
        "pcd1034cneg.txt": CNEG,
        "z.txt": Z_TXT,
        "notes.txt": b"ignored\n",
    }


FLAT_NORMALISED = {
    "01/pcd0100r.png", "01/pcd0100d.tiff", "01/pcd0100cpos.txt",
    "10/pcd1034r.png", "10/pcd1034cneg.txt", "z.txt",
}


def write_tree(root: Path, files: dict[str, bytes]) -> Path:
    for rel, data in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
    return root


def make_targz(path: Path, files: dict[str, bytes]) -> Path:
    with tarfile.open(path, "w:gz") as tar:
        for rel, data in files.items():
            info = tarfile.TarInfo(rel)
            info.size = len(data)
            info.mode = 0o644
            tar.addfile(info, io.BytesIO(data))
    return path


def make_zip(path: Path, files: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for rel, data in files.items():
            zf.writestr(rel, data)
    return path


def tree(root: Path) -> set[str]:
    """Relative posix paths of all files under root."""
    return {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()}


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# --------------------------------------------------------------------------------------------
# local HTTP server with Range support and injectable connection drops
# --------------------------------------------------------------------------------------------


@dataclass
class Served:
    """State shared between the test and the handler threads."""

    base: str = ""
    files: dict[str, bytes] = field(default_factory=dict)
    # path -> list of byte counts: request n of that path sends only drops[path][n] body bytes
    drops: dict[str, list[int]] = field(default_factory=dict)
    # path -> list of HTTP statuses answered (without a body) before serving normally
    fail_with: dict[str, list[int]] = field(default_factory=dict)
    ignore_range: bool = False
    requests: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def url(self, path: str) -> str:
        return f"{self.base}/{path.lstrip('/')}"

    def requests_for(self, path: str) -> list[dict[str, str]]:
        with self.lock:
            return [h for p, h in self.requests if p == "/" + path.lstrip("/")]


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    served: Served  # set on a per-server subclass

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - silence
        pass

    def do_GET(self) -> None:  # noqa: N802 - http.server API
        st = self.served
        with st.lock:
            st.requests.append((self.path, dict(self.headers.items())))
            data = st.files.get(self.path)
            plan = st.drops.get(self.path)
            cut = plan.pop(0) if plan else None
            fails = st.fail_with.get(self.path)
            fail = fails.pop(0) if fails else None
        if fail is not None:
            self.send_response(fail)
            self.send_header("Content-Length", "0")
            self.end_headers()
            return
        if data is None:
            self.send_response(404)
            self.send_header("Content-Length", "0")
            self.end_headers()
            return
        start = 0
        rng = self.headers.get("Range")
        if rng and not st.ignore_range:
            start = int(rng.removeprefix("bytes=").split("-")[0])
            if start >= len(data):
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(data)}")
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        else:
            self.send_response(200)
        body = data[start:]
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Accept-Ranges", "bytes")
        self.end_headers()
        if cut is not None and cut < len(body):
            self.wfile.write(body[:cut])  # then drop the connection mid-body
            self.wfile.flush()
            self.close_connection = True
            return
        self.wfile.write(body)


@pytest.fixture
def no_backoff(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(dl_http, "RETRY_BACKOFF_S", 0.0)


@pytest.fixture
def server(monkeypatch: pytest.MonkeyPatch, no_backoff: None) -> Iterator[Served]:
    """A threaded HTTP server on 127.0.0.1:<free port>, shut down at teardown (or after 60 s)."""
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("no_proxy", "127.0.0.1,localhost")
    served = Served()
    handler = type("Handler", (_Handler,), {"served": served})
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    httpd.daemon_threads = True
    served.base = f"http://127.0.0.1:{httpd.server_address[1]}"
    thread = threading.Thread(
        target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
    )
    thread.start()
    watchdog = threading.Timer(60.0, httpd.shutdown)  # bounded even if teardown never runs
    watchdog.daemon = True
    watchdog.start()
    try:
        yield served
    finally:
        watchdog.cancel()
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)


@pytest.fixture
def release_targz(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """Bytes of a small data01-style tar.gz (big enough to be cut into several chunks)."""
    files = original_release()
    files["01/pcd0100.txt"] = PCD + os.urandom(50_000).hex().encode()  # ~100 kB, incompressible-ish
    built = tmp_path_factory.mktemp("built")
    return make_targz(built / "data01.tar.gz", files).read_bytes()


# --------------------------------------------------------------------------------------------
# fetch
# --------------------------------------------------------------------------------------------


def test_fetch_full_download_verified(server: Served, release_targz: bytes, tmp_path: Path) -> None:
    server.files["/data01.tar.gz"] = release_targz
    dest = tmp_path / "cache" / "data01.tar.gz"
    url = server.url("data01.tar.gz")
    got = fetch(url, dest, sha256=sha(release_targz).upper(), chunk_size=4096)
    assert got == dest
    assert dest.read_bytes() == release_targz
    assert not dest.with_name(dest.name + ".part").exists()
    assert len(server.requests_for("data01.tar.gz")) == 1
    assert "Range" not in server.requests_for("data01.tar.gz")[0]
    # complete with a matching hash: not downloaded again (also without a hash)
    fetch(server.url("data01.tar.gz"), dest, sha256=sha(release_targz))
    fetch(server.url("data01.tar.gz"), dest)
    assert len(server.requests_for("data01.tar.gz")) == 1


def test_fetch_resumes_interrupted_transfer(
    server: Served, release_targz: bytes, tmp_path: Path
) -> None:
    cut = 30_000
    server.files["/data01.tar.gz"] = release_targz
    server.drops["/data01.tar.gz"] = [cut]  # first request drops after `cut` body bytes
    dest = tmp_path / "data01.tar.gz"
    fetch(server.url("data01.tar.gz"), dest, sha256=sha(release_targz), chunk_size=4096, retries=2)
    reqs = server.requests_for("data01.tar.gz")
    assert len(reqs) == 2
    assert "Range" not in reqs[0]
    assert reqs[1]["Range"] == f"bytes={cut}-"
    assert dest.read_bytes() == release_targz


def test_fetch_resumes_part_left_by_earlier_run(
    server: Served, release_targz: bytes, tmp_path: Path
) -> None:
    server.files["/data01.tar.gz"] = release_targz
    dest = tmp_path / "data01.tar.gz"
    dest.with_name("data01.tar.gz.part").write_bytes(release_targz[:12_345])
    fetch(server.url("data01.tar.gz"), dest, sha256=sha(release_targz))
    assert server.requests_for("data01.tar.gz")[0]["Range"] == "bytes=12345-"
    assert dest.read_bytes() == release_targz


def test_fetch_restarts_when_server_ignores_range(
    server: Served, release_targz: bytes, tmp_path: Path
) -> None:
    server.files["/data01.tar.gz"] = release_targz
    server.ignore_range = True  # answers 200 with the whole file
    dest = tmp_path / "data01.tar.gz"
    dest.with_name("data01.tar.gz.part").write_bytes(b"garbage from another file")
    fetch(server.url("data01.tar.gz"), dest, sha256=sha(release_targz))
    assert "Range" in server.requests_for("data01.tar.gz")[0]
    assert dest.read_bytes() == release_targz


def test_fetch_complete_part_gets_416_and_finishes(
    server: Served, release_targz: bytes, tmp_path: Path
) -> None:
    server.files["/data01.tar.gz"] = release_targz
    dest = tmp_path / "data01.tar.gz"
    dest.with_name("data01.tar.gz.part").write_bytes(release_targz)
    fetch(server.url("data01.tar.gz"), dest, sha256=sha(release_targz))
    assert dest.read_bytes() == release_targz
    assert len(server.requests_for("data01.tar.gz")) == 1


def test_fetch_checksum_mismatch(server: Served, release_targz: bytes, tmp_path: Path) -> None:
    server.files["/data01.tar.gz"] = release_targz
    dest = tmp_path / "data01.tar.gz"
    wrong = "0" * 64
    url = server.url("data01.tar.gz")
    with pytest.raises(DownloadError) as err:
        fetch(url, dest, sha256=wrong)
    msg = str(err.value)
    assert url in msg and wrong in msg and sha(release_targz) in msg
    assert not dest.exists()
    assert not dest.with_name("data01.tar.gz.part").exists()
    assert list(tmp_path.iterdir()) == []


def test_fetch_gives_up_after_retries_and_keeps_part(
    server: Served, release_targz: bytes, tmp_path: Path
) -> None:
    server.files["/data01.tar.gz"] = release_targz
    server.drops["/data01.tar.gz"] = [1000, 0, 0]  # progress once, then nothing
    dest = tmp_path / "data01.tar.gz"
    url = server.url("data01.tar.gz")
    with pytest.raises(DownloadError, match="short read") as err:
        fetch(url, dest, retries=2)
    assert url in str(err.value)
    # the first failure made progress (streak starts at 1), then 2 retries without progress
    assert len(server.requests_for("data01.tar.gz")) == 3
    assert not dest.exists()
    part = dest.with_name("data01.tar.gz.part")
    assert part.read_bytes() == release_targz[:1000]
    fetch(url, dest)  # a later run resumes from the kept bytes
    assert server.requests_for("data01.tar.gz")[-1]["Range"] == "bytes=1000-"
    assert dest.read_bytes() == release_targz


def test_fetch_retries_server_errors(
    server: Served, release_targz: bytes, tmp_path: Path
) -> None:
    server.files["/data01.tar.gz"] = release_targz
    server.fail_with["/data01.tar.gz"] = [503, 500]
    dest = tmp_path / "data01.tar.gz"
    fetch(server.url("data01.tar.gz"), dest, sha256=sha(release_targz), retries=2)
    assert len(server.requests_for("data01.tar.gz")) == 3
    assert dest.read_bytes() == release_targz


def test_fetch_404_is_not_retried(server: Served, tmp_path: Path) -> None:
    url = server.url("missing.tar.gz")
    with pytest.raises(DownloadError, match="404") as err:
        fetch(url, tmp_path / "missing.tar.gz")
    assert url in str(err.value)
    assert len(server.requests_for("missing.tar.gz")) == 1
    assert list(tmp_path.iterdir()) == []


def test_fetch_connection_refused(tmp_path: Path, no_backoff: None) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/data01.tar.gz"
    with pytest.raises(DownloadError, match="retries") as err:
        fetch(url, tmp_path / "x.tar.gz", retries=1, timeout=2.0)
    assert url in str(err.value)


# --------------------------------------------------------------------------------------------
# safe_extract
# --------------------------------------------------------------------------------------------


def _tar_with(path: Path, members: list[tarfile.TarInfo]) -> Path:
    """A tar.gz whose first member is a harmless file, then ``members``."""
    with tarfile.open(path, "w:gz") as tar:
        ok = tarfile.TarInfo("01/pcd0100cpos.txt")
        ok.size = len(CPOS)
        tar.addfile(ok, io.BytesIO(CPOS))
        for m in members:
            tar.addfile(m, io.BytesIO(b"evil") if m.isreg() else None)
    return path


def _reg(name: str) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.size = 4
    return info


def _link(name: str, target: str, kind: bytes) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type = kind
    info.linkname = target
    return info


def _dev(name: str) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type = tarfile.CHRTYPE
    info.devmajor, info.devminor = 1, 3
    return info


def _zip_symlink(path: Path, name: str, target: str) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("01/pcd0100cpos.txt", CPOS)
        info = zipfile.ZipInfo(name)
        info.create_system = 3
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        zf.writestr(info, target)
    return path


def _zip_names(path: Path, names: list[str]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("01/pcd0100cpos.txt", CPOS)
        for n in names:
            zf.writestr(zipfile.ZipInfo(n), b"evil")
    return path


UNSAFE_TARS = {
    "absolute": ([_reg("/tmp/mmdelm-evil.txt")], "/tmp/mmdelm-evil.txt"),
    "dotdot": ([_reg("01/../../evil.txt")], "01/../../evil.txt"),
    "symlink_out": ([_link("01/link", "../../outside", tarfile.SYMTYPE)], "01/link"),
    "symlink_abs": ([_link("link", "/etc", tarfile.SYMTYPE)], "link"),
    "hardlink_out": ([_link("hl", "../outside.txt", tarfile.LNKTYPE)], "hl"),
    "hardlink_abs": ([_link("hl", "/etc/passwd", tarfile.LNKTYPE)], "hl"),
    # each link lexically inside, but s resolves to the root, so s/l -> ../z leaves it
    "symlink_chain": (
        [_link("a/b/s", "../..", tarfile.SYMTYPE), _link("a/b/s/l", "../z", tarfile.SYMTYPE)],
        "a/b/s/l",
    ),
    "device": ([_dev("dev/null")], "dev/null"),
    # Linux's link() would hardlink the symlink itself: at the root, ../../x leaves the target
    "hardlink_to_symlink": (
        [_link("a/b/s", "../../01/pcd0100cpos.txt", tarfile.SYMTYPE),
         _link("h", "a/b/s", tarfile.LNKTYPE)],
        "h",
    ),
}


@pytest.mark.parametrize("case", sorted(UNSAFE_TARS))
def test_safe_extract_refuses_unsafe_tar(tmp_path: Path, case: str) -> None:
    members, bad = UNSAFE_TARS[case]
    work = tmp_path / "work"
    work.mkdir()
    archive = _tar_with(tmp_path / f"{case}.tar.gz", members)
    target = work / "out"
    with pytest.raises(UnsafeArchiveError) as err:
        safe_extract(archive, target)
    assert str(archive) in str(err.value) and bad in str(err.value)
    assert list(work.iterdir()) == []  # not even the harmless first member, no temp folder
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([f"{case}.tar.gz", "work"])


@pytest.mark.parametrize(
    "kind,bad",
    [("dotdot", "../evil.txt"), ("absolute", "/evil.txt"), ("symlink_out", "01/link")],
)
def test_safe_extract_refuses_unsafe_zip(tmp_path: Path, kind: str, bad: str) -> None:
    work = tmp_path / "work"
    work.mkdir()
    if kind == "symlink_out":
        archive = _zip_symlink(tmp_path / "a.zip", bad, "../../outside")
    else:
        archive = _zip_names(tmp_path / "a.zip", [bad])
    with pytest.raises(UnsafeArchiveError) as err:
        safe_extract(archive, work / "out")
    assert str(archive) in str(err.value) and bad in str(err.value)
    assert list(work.iterdir()) == []


def test_safe_extract_refuses_zip_symlink_target_past_path_max(tmp_path: Path) -> None:
    """A zip symlink's target is its content: read no further than PATH_MAX (not a bomb)."""
    archive = _zip_symlink(tmp_path / "a.zip", "01/link", "x/" * 4000)
    with pytest.raises(UnsafeArchiveError) as err:
        safe_extract(archive, tmp_path / "out")
    assert str(err.value) == (
        f"{archive}: member '01/link' is a symlink whose target is longer than 4096 bytes; "
        "refusing to extract"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.zip"]


def test_safe_extract_refuses_symlink_chain_past_path_max(tmp_path: Path) -> None:
    """Symlinks chained past PATH_MAX, where os.path.realpath stops resolving: tarfile's data
    filter (before Python 3.11.13, CVE-2025-4517) would let ``escape`` point outside."""
    comp, steps = "d" * 247, "abcdefghijklmnop"
    members: list[tarfile.TarInfo] = []
    path = ""
    for step in steps:  # a -> d..d, d..d/b -> d..d, ...: 16 folders of 247 characters
        folder = tarfile.TarInfo(posixpath.join(path, comp))
        folder.type = tarfile.DIRTYPE
        members += [folder, _link(posixpath.join(path, step), comp, tarfile.SYMTYPE)]
        path = posixpath.join(path, comp)
    deep = "/".join(steps) + "/" + "l" * 254
    members += [
        _link(deep, "../" * len(steps), tarfile.SYMTYPE),  # back to the root: inside
        _link("escape", deep + "/../outside", tarfile.SYMTYPE),  # the root's parent
        _reg("escape/pwned.txt"),
    ]
    work = tmp_path / "work"
    (work / "outside").mkdir(parents=True)
    archive = _tar_with(tmp_path / "chain.tar.gz", members)
    with pytest.raises(UnsafeArchiveError, match="member 'escape' is a symlink"):
        safe_extract(archive, work / "out")
    assert [p.name for p in work.iterdir()] == ["outside"]
    assert list((work / "outside").iterdir()) == []


def test_safe_extract_ok_tar_zip_and_inside_symlink(tmp_path: Path) -> None:
    files = original_release()
    archive = make_targz(tmp_path / "data01.tar.gz", files)
    out = safe_extract(archive, tmp_path / "x")
    assert {p.relative_to(tmp_path / "x").as_posix() for p in out} == set(files)
    assert (tmp_path / "x/01/pcd0100cpos.txt").read_bytes() == CPOS
    umask = os.umask(0o022)
    os.umask(umask)
    assert stat.S_IMODE((tmp_path / "x").stat().st_mode) == 0o777 & ~umask  # not mkdtemp's 0700

    zarchive = _zip_symlink(tmp_path / "l.zip", "01/alias.txt", "pcd0100cpos.txt")
    zout = safe_extract(zarchive, tmp_path / "z")
    assert len(zout) == 2
    alias = tmp_path / "z/01/alias.txt"
    assert alias.is_symlink() and alias.read_bytes() == CPOS

    # an existing target is refused, and nothing is left beside it
    with pytest.raises(DownloadError, match="x: it already exists"):
        safe_extract(archive, tmp_path / "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data01.tar.gz", "l.zip", "x", "z"]


def test_safe_extract_tar_links_inside_are_kept(tmp_path: Path) -> None:
    archive = _tar_with(tmp_path / "links.tar.gz", [
        _link("01/alias.txt", "pcd0100cpos.txt", tarfile.SYMTYPE),
        _link("up", "01", tarfile.SYMTYPE),
        _link("01/hard.txt", "01/pcd0100cpos.txt", tarfile.LNKTYPE),
        _link("a/b/s", "../..", tarfile.SYMTYPE),  # back to the root: still inside
    ])
    files = safe_extract(archive, tmp_path / "x")
    root = tmp_path / "x"
    assert {p.relative_to(root).as_posix() for p in files} == {
        "01/pcd0100cpos.txt", "01/alias.txt", "01/hard.txt", "up", "a/b/s",
    }
    assert (root / "01/alias.txt").is_symlink() and (root / "01/alias.txt").read_bytes() == CPOS
    assert (root / "01/hard.txt").read_bytes() == CPOS
    assert (root / "up/pcd0100cpos.txt").read_bytes() == CPOS
    # locate does not follow the symlinked folder "up", so nothing is found twice
    assert list(locate_cornell_root(root)) == [root / "01/pcd0100cpos.txt"]


def test_atomic_dir_restores_previous_version_when_swap_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """mmdelm.io.atomic_dir (used by prepare_raw): a failed final rename keeps the old out."""
    out = tmp_path / "raw"
    prepare_raw(out, "synthetic", populate=lambda d: write_tree(d, flat()))
    real_replace = os.replace
    calls = {"n": 0}

    def flaky_replace(a, b):  # fails the rename of the new folder onto out
        calls["n"] += 1
        if Path(a).name.endswith(".tmp") and Path(b) == out and Path(a).is_dir():
            raise OSError("simulated rename failure")
        return real_replace(a, b)

    monkeypatch.setattr(os, "replace", flaky_replace)
    with pytest.raises(OSError, match="simulated"):
        prepare_raw(out, "synthetic", populate=lambda d: write_tree(d, original_release()))
    monkeypatch.undo()
    assert tree(out) == FLAT_NORMALISED | {"manifest.json"}
    assert [p.name for p in tmp_path.iterdir()] == ["raw"]


def test_safe_extract_corrupt_archive(tmp_path: Path) -> None:
    archive = make_targz(tmp_path / "data01.tar.gz", original_release())
    truncated = tmp_path / "cut.tar.gz"
    truncated.write_bytes(archive.read_bytes()[:200])
    with pytest.raises(DownloadError, match="cut.tar.gz"):
        safe_extract(truncated, tmp_path / "x")
    assert not (tmp_path / "x").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.tar.gz", "data01.tar.gz"]


# --------------------------------------------------------------------------------------------
# locate / normalise
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "layout,expected",
    [
        (original_release, ORIGINAL_NORMALISED),
        (kaggle_nested, KAGGLE_NORMALISED),
        (flat, FLAT_NORMALISED),
    ],
    ids=["original", "kaggle_nested", "flat"],
)
def test_locate_and_normalise(tmp_path: Path, layout, expected: set[str]) -> None:
    files = layout()
    src = write_tree(tmp_path / "src", files)
    located = locate_cornell_root(src)
    assert len(located) == len(expected)
    assert all(p.is_file() for p in located)
    out = tmp_path / "out"
    normalise_layout(located, out)
    assert tree(out) == expected
    by_name = {Path(k).name: v for k, v in files.items() if not k.startswith("__MACOSX")}
    for rel in expected:
        assert (out / rel).read_bytes() == by_name[Path(rel).name]


def test_normalise_link_and_duplicates(tmp_path: Path) -> None:
    files = original_release()
    files["copy/pcd0100r.png"] = files["01/pcd0100r.png"]  # identical duplicate: merged
    src = write_tree(tmp_path / "src", files)
    out = tmp_path / "out"
    normalise_layout(locate_cornell_root(src), out, link_ok=lambda _: True)
    assert tree(out) == ORIGINAL_NORMALISED
    assert (out / "01/pcd0101r.png").stat().st_ino == (src / "01/pcd0101r.png").stat().st_ino


def test_normalise_conflict_names_both(tmp_path: Path) -> None:
    files = original_release()
    files["other/pcd0100r.png"] = png_1x1((99, 99, 99))  # different content, same name
    src = write_tree(tmp_path / "src", files)
    with pytest.raises(DownloadError) as err:
        normalise_layout(locate_cornell_root(src), tmp_path / "out")
    assert str(src / "01/pcd0100r.png") in str(err.value)
    assert str(src / "other/pcd0100r.png") in str(err.value)
    assert not (tmp_path / "out").exists()


def test_locate_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(DownloadError, match="nope"):
        locate_cornell_root(tmp_path / "nope")


# --------------------------------------------------------------------------------------------
# manifest
# --------------------------------------------------------------------------------------------


def test_build_manifest_counts_and_hashes(tmp_path: Path) -> None:
    files = {**original_release(), "01/pcd0100d.tiff": TIFF}
    del files["10/README"]
    src = write_tree(tmp_path / "src", files)
    root = tmp_path / "root"
    normalise_layout(locate_cornell_root(src), root)
    (root / "manifest.json").write_text("{}")  # an old manifest is not listed
    archives = [{"file": "cornell.zip", "size": 1, "sha256": "ab" * 32}]
    m = build_manifest(root, "local", archives)
    assert m["source"] == "local" and m["archives"] == archives
    assert "archives" not in build_manifest(root, "local")
    assert m["counts"] == {
        "images": 3, "depth_tiff": 1, "point_clouds": 1, "cpos": 3, "cneg": 1, "backgrounds": 1,
    }
    paths = [f["path"] for f in m["files"]]
    assert paths == sorted(paths) and "manifest.json" not in paths
    assert set(paths) == ORIGINAL_NORMALISED | {"01/pcd0100d.tiff"}
    entry = next(f for f in m["files"] if f["path"] == "01/pcd0100r.png")
    assert entry["sha256"] == hashlib.sha256(files["01/pcd0100r.png"]).hexdigest()
    assert entry["size"] == len(files["01/pcd0100r.png"])


# --------------------------------------------------------------------------------------------
# prepare_raw
# --------------------------------------------------------------------------------------------


def _check_prepared(out: Path, manifest: dict, expected: set[str], source: str) -> None:
    assert tree(out) == expected | {"manifest.json"}
    on_disk = json.loads((out / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(manifest))
    assert manifest["source"] == source
    assert {f["path"] for f in manifest["files"]} == expected
    for f in manifest["files"]:
        assert f["sha256"] == sha((out / f["path"]).read_bytes())
    # no temporary folders left beside out
    assert [p.name for p in out.parent.iterdir() if p.name.startswith(".")] == []


def test_prepare_raw_local_zip(tmp_path: Path) -> None:
    (tmp_path / "inputs").mkdir()
    archive = make_zip(tmp_path / "inputs" / "cornell.zip", kaggle_nested())
    out = tmp_path / "data" / "raw"
    manifest = prepare_raw(out, "local", local_path=archive)
    _check_prepared(out, manifest, KAGGLE_NORMALISED, "local")
    assert manifest["counts"]["images"] == 2 and manifest["counts"]["depth_tiff"] == 2
    assert manifest["archives"][0]["sha256"] == sha(archive.read_bytes())
    assert sorted(p.name for p in (tmp_path / "inputs").iterdir()) == ["cornell.zip"]


def test_prepare_raw_local_folder_with_archives(tmp_path: Path) -> None:
    """A local folder holding extracted files and the release's archives (data01.tar.gz ...)."""
    src = write_tree(tmp_path / "download", flat())
    release = original_release()
    make_targz(src / "data01.tar.gz", {k: v for k, v in release.items() if k.startswith("01/")})
    make_zip(src / "processedData.zip", {"z.txt": Z_TXT, "backgroundMapping.txt": BG_MAP})
    out = tmp_path / "data" / "raw"
    manifest = prepare_raw(out, "local", local_path=src)
    expected = FLAT_NORMALISED | {
        "01/pcd0100.txt", "01/pcd0100cneg.txt", "01/pcd0101r.png", "01/pcd0101cpos.txt",
        "backgroundMapping.txt",
    }
    _check_prepared(out, manifest, expected, "local")
    assert manifest["counts"]["images"] == 3
    assert "pcd0100r.png" in {p.name for p in src.iterdir()}  # the source folder is untouched


def test_prepare_raw_local_folder_inside_out_parent(tmp_path: Path) -> None:
    """Re-running with the source folder being out's parent does not read the old out."""
    data = write_tree(tmp_path / "data", flat())
    out = data / "raw"
    m1 = prepare_raw(out, "local", local_path=data)
    m2 = prepare_raw(out, "local", local_path=data)
    assert m1["files"] == m2["files"]
    assert tree(out) == FLAT_NORMALISED | {"manifest.json"}


def test_prepare_raw_cornell_from_server(
    server: Served, release_targz: bytes, tmp_path: Path
) -> None:
    processed = make_zip(tmp_path / "processedData.zip", {
        "processedData/z.txt": Z_TXT, "processedData/backgroundMapping.txt": BG_MAP,
    }).read_bytes()
    server.files["/temp/data01.tar.gz"] = release_targz
    server.files["/processedData.zip"] = processed
    server.drops["/temp/data01.tar.gz"] = [20_000]  # interrupted once, resumed
    urls = [
        {"url": server.url("temp/data01.tar.gz"), "sha256": sha(release_targz)},
        {"url": server.url("processedData.zip"), "sha256": None},
    ]
    out = tmp_path / "data" / "raw"
    cache = tmp_path / "cache"
    manifest = prepare_raw(out, "cornell", urls=urls, cache_dir=cache)
    _check_prepared(out, manifest, ORIGINAL_NORMALISED, "cornell")
    assert manifest["counts"] == {
        "images": 3, "depth_tiff": 0, "point_clouds": 1, "cpos": 3, "cneg": 1, "backgrounds": 1,
    }
    assert [a["url"] for a in manifest["archives"]] == [u["url"] for u in urls]
    assert manifest["archives"][1]["sha256"] == sha(processed)
    assert sorted(p.name for p in cache.iterdir()) == ["data01.tar.gz", "processedData.zip"]
    n_requests = len(server.requests)
    assert server.requests_for("temp/data01.tar.gz")[1]["Range"] == "bytes=20000-"

    # a re-run uses the cache: no request, same result
    again = prepare_raw(out, "cornell", urls=urls, cache_dir=cache)
    assert len(server.requests) == n_requests
    assert again == manifest


def test_prepare_raw_cornell_failure_keeps_previous_out(
    server: Served, release_targz: bytes, tmp_path: Path
) -> None:
    out = tmp_path / "data" / "raw"
    before = prepare_raw(out, "local", local_path=write_tree(tmp_path / "src", flat()))
    server.files["/data01.tar.gz"] = release_targz
    with pytest.raises(DownloadError, match="sha256 mismatch"):
        prepare_raw(
            out, "cornell",
            urls=[{"url": server.url("data01.tar.gz"), "sha256": "ab" * 32}],
            cache_dir=tmp_path / "cache",
        )
    assert json.loads((out / "manifest.json").read_text()) == json.loads(json.dumps(before))
    assert tree(out) == FLAT_NORMALISED | {"manifest.json"}
    assert [p.name for p in out.parent.iterdir()] == ["raw"]


def test_prepare_raw_synthetic_populate(tmp_path: Path) -> None:
    out = tmp_path / "raw"
    manifest = prepare_raw(out, "synthetic", populate=lambda d: write_tree(d, original_release()))
    _check_prepared(out, manifest, ORIGINAL_NORMALISED, "synthetic")


def test_prepare_raw_populate_raising_leaves_nothing(tmp_path: Path) -> None:
    def populate(folder: Path) -> None:
        write_tree(folder, {"01/pcd0100r.png": png_1x1()})
        raise RuntimeError("generator crashed midway")

    out = tmp_path / "data" / "raw"
    with pytest.raises(RuntimeError, match="midway"):
        prepare_raw(out, "synthetic", populate=populate)
    assert not out.exists()
    assert list((tmp_path / "data").iterdir()) == []

    # with a previous complete version: it stays as it was
    before = prepare_raw(out, "synthetic", populate=lambda d: write_tree(d, flat()))
    with pytest.raises(RuntimeError, match="midway"):
        prepare_raw(out, "synthetic", populate=populate)
    assert json.loads((out / "manifest.json").read_text()) == json.loads(json.dumps(before))
    assert [p.name for p in (tmp_path / "data").iterdir()] == ["raw"]


def test_prepare_raw_no_images(tmp_path: Path) -> None:
    out = tmp_path / "raw"
    with pytest.raises(DownloadError) as err:
        prepare_raw(out, "synthetic", populate=lambda d: write_tree(d, {"z.txt": Z_TXT}))
    assert "synthetic" in str(err.value) and "pcdXXXXr.png" in str(err.value)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_prepare_raw_argument_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown source"):
        prepare_raw(tmp_path / "raw", "kaggle")
    with pytest.raises(ValueError, match="local_path"):
        prepare_raw(tmp_path / "raw", "local")
    with pytest.raises(ValueError, match="populate"):
        prepare_raw(tmp_path / "raw", "synthetic")
    with pytest.raises(ValueError, match="urls"):
        prepare_raw(tmp_path / "raw", "cornell", cache_dir=tmp_path / "cache")
    with pytest.raises(ValueError, match="cache_dir"):
        prepare_raw(tmp_path / "raw", "cornell", urls=[{"url": "http://x/a.zip", "sha256": None}])
    with pytest.raises(DownloadError, match="does not exist"):
        prepare_raw(tmp_path / "raw", "local", local_path=tmp_path / "missing.zip")
    assert list(tmp_path.iterdir()) == []


def test_prepare_raw_on_the_real_sample_files(real_dir: Path, tmp_path: Path) -> None:
    """The real Cornell files (flat, Kaggle-style d.tiff, CRLF/LF rectangle files) normalise."""
    out = tmp_path / "raw"
    manifest = prepare_raw(out, "local", local_path=real_dir)
    assert manifest["counts"] == {
        "images": 4, "depth_tiff": 2, "point_clouds": 0, "cpos": 2, "cneg": 3, "backgrounds": 0,
    }
    assert {"01/pcd0100r.png", "01/pcd0100d.tiff", "03/pcd0312cneg.txt", "04/pcd0460r.png",
            "z.txt", "backgroundMapping.txt"} <= tree(out)
    assert "y.txt" not in tree(out) and "README.txt" not in tree(out)
    entry = next(f for f in manifest["files"] if f["path"] == "01/pcd0100d.tiff")
    assert entry["sha256"] == hashlib.sha256((real_dir / "pcd0100d.tiff").read_bytes()).hexdigest()
    assert (out / "03/pcd0312cpos.txt").read_bytes() == (real_dir / "pcd0312cpos.txt").read_bytes()


# --------------------------------------------------------------------------------------------
# hostile archives: links, malformed tar headers, limits
# --------------------------------------------------------------------------------------------


def make_linked(path: Path, members: dict[str, bytes | str]) -> Path:
    """A .tar.gz or .zip (by ``path``'s name) of ``members``: bytes a file, str a symlink to it."""
    if path.name.endswith(".zip"):
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, value in members.items():
                info = zipfile.ZipInfo(name)
                info.create_system = 3
                is_link = isinstance(value, str)
                info.external_attr = ((stat.S_IFLNK | 0o777) if is_link else 0o100644) << 16
                zf.writestr(info, value)
        return path
    with tarfile.open(path, "w:gz") as tar:
        for name, value in members.items():
            if isinstance(value, str):
                tar.addfile(_link(name, value, tarfile.SYMTYPE))
            else:
                info = tarfile.TarInfo(name)
                info.size = len(value)
                tar.addfile(info, io.BytesIO(value))
    return path


def links_under(root: Path) -> list[str]:
    """Every symlink under ``root`` (files and folders), relative posix paths."""
    return [p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_symlink()]


IMAGE = {"01/pcd0100r.png": png_1x1()}

# Symlinks that stay inside the archive: each resolved to a regular file with pcd0100cpos.txt's
# bytes, whatever the depth of the link and of its target.
LINKED = {
    "root_into_subfolder": {"pcd0100cpos.txt": "sub/real.txt", "sub/real.txt": CPOS},
    # the escape: inside the archive root, but two folders up from where it lands
    # (raw/01/), so linked as it was it would read data/secret.txt beside data/raw
    "nested_up_other_depth": {"a/b/pcd0100cpos.txt": "../../secret.txt", "secret.txt": CPOS},
    # beside its target, named no dataset file: linked as it was, it dangled (FileNotFoundError)
    "same_folder": {"01/pcd0100cpos.txt": "cpos.orig", "01/cpos.orig": CPOS},
    "chain": {"x/y/pcd0100cpos.txt": "l1", "x/y/l1": "../l2", "x/l2": "../r/c", "r/c": CPOS},
    "through_folder_link": {
        "01/pcd0100cpos.txt": "../alias/c.txt", "alias": "deep/er", "deep/er/c.txt": CPOS,
    },
    "folder_link_to_dataset": {"02": "d/01", "d/01/pcd0100cpos.txt": CPOS},
}


@pytest.mark.parametrize("suffix", [".tar.gz", ".zip"])
@pytest.mark.parametrize("case", sorted(LINKED))
def test_prepare_raw_resolves_links_inside_archives(tmp_path: Path, case: str, suffix: str) -> None:
    archive = make_linked(tmp_path / f"links{suffix}", {**IMAGE, **LINKED[case]})
    (tmp_path / "data").mkdir()
    (tmp_path / "data/secret.txt").write_bytes(b"outside the tree")
    out = tmp_path / "data/raw"
    manifest = prepare_raw(out, "local", local_path=archive)
    assert links_under(out) == []
    assert tree(out) == {"01/pcd0100r.png", "01/pcd0100cpos.txt", "manifest.json"}
    assert (out / "01/pcd0100cpos.txt").read_bytes() == CPOS
    entry = next(f for f in manifest["files"] if f["path"] == "01/pcd0100cpos.txt")
    assert entry["sha256"] == sha(CPOS) and entry["size"] == len(CPOS)
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["raw", "secret.txt"]


@pytest.mark.parametrize("suffix", [".tar.gz", ".zip"])
def test_prepare_raw_refuses_dangling_link_by_name(tmp_path: Path, suffix: str) -> None:
    archive = make_linked(tmp_path / f"d{suffix}", {**IMAGE, "a/01/pcd0100cpos.txt": "gone.txt"})
    out = tmp_path / "data/raw"
    with pytest.raises(DownloadError) as err:
        prepare_raw(out, "local", local_path=archive)
    msg = str(err.value)
    assert str(archive) in msg and "'a/01/pcd0100cpos.txt' does not resolve" in msg
    assert "\n" not in msg
    assert list((tmp_path / "data").iterdir()) == []  # no out, no staging, no temporary out


def test_prepare_raw_local_folder_links(tmp_path: Path) -> None:
    """data=local with a folder: a symlink is read only when it leads inside the folder."""
    (tmp_path / "outside.txt").write_bytes(b"root:x:0:0:root:/root:/bin/bash\n")
    src = write_tree(tmp_path / "mine", {**IMAGE, "keep/c.txt": CPOS})
    (src / "01/pcd0100cpos.txt").symlink_to("../keep/c.txt")  # inside: read, copied
    out = tmp_path / "data/raw"
    prepare_raw(out, "local", local_path=src)
    assert links_under(out) == [] and (out / "01/pcd0100cpos.txt").read_bytes() == CPOS

    for name in ("01/pcd0101cpos.txt", "data01.tar.gz"):  # a dataset file, an archive
        link = src / name
        link.symlink_to(tmp_path / "outside.txt")
        with pytest.raises(DownloadError) as err:
            prepare_raw(out, "local", local_path=src)
        assert str(err.value) == (
            f"{src}: {name!r} is a symlink leading outside {src} (to {tmp_path / 'outside.txt'}); "
            "refusing to read it"
        )
        assert [p.name for p in (tmp_path / "data").iterdir()] == ["raw"]  # as it was
        link.unlink()
    os.mkfifo(src / "01/pcd0102cpos.txt")  # would block a reader forever
    with pytest.raises(DownloadError, match=r"'01/pcd0102cpos.txt' is no regular file"):
        prepare_raw(out, "local", local_path=src)
    assert [p.name for p in (tmp_path / "data").iterdir()] == ["raw"]


def test_prepare_raw_refuses_a_link_placed_in_out(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The last check before the manifest: no symlink under out, whatever placed it."""
    real_normalise = dl_prepare.normalise_layout

    def normalise_and_link(files, out, link_ok):
        real_normalise(files, out, link_ok)
        (out / "01/pcd0100cneg.txt").symlink_to("/etc/passwd")

    monkeypatch.setattr(dl_prepare, "normalise_layout", normalise_and_link)
    out = tmp_path / "data/raw"
    with pytest.raises(DownloadError) as err:
        prepare_raw(out, "local", local_path=write_tree(tmp_path / "src", flat()))
    assert f"{out}: '01/pcd0100cneg.txt' would be a symlink" in str(err.value)
    assert list((tmp_path / "data").iterdir()) == []


def _gnu_negative_size(path: Path) -> Path:
    """A tar whose second header has the size -512 (base-256): its data 'ends' at its header."""
    with tarfile.open(path, "w", format=tarfile.GNU_FORMAT) as tar:
        ok = tarfile.TarInfo("01/pcd0100r.png")
        ok.size = len(IMAGE["01/pcd0100r.png"])
        tar.addfile(ok, io.BytesIO(IMAGE["01/pcd0100r.png"]))
        bad = tarfile.TarInfo("01/loop.txt")
        bad.size = -512
        tar.fileobj.write(bad.tobuf(tarfile.GNU_FORMAT, "utf-8", "surrogateescape"))
        tar.offset += tarfile.BLOCKSIZE
    return path


def _pax_negative_size(path: Path) -> Path:
    """A tar whose pax record sets the size -1536: the next header is the pax header again."""
    with tarfile.open(path, "w", format=tarfile.PAX_FORMAT) as tar:
        ok = tarfile.TarInfo("01/pcd0100cpos.txt")
        ok.size = len(CPOS)
        tar.addfile(ok, io.BytesIO(CPOS))
        bad = tarfile.TarInfo("01/loop.txt")
        bad.pax_headers = {"size": "-1536"}
        buf = bad.tobuf(tarfile.PAX_FORMAT, "utf-8", "surrogateescape")
        tar.fileobj.write(buf)
        tar.offset += len(buf)
    return path


def _long_name_header(path: Path) -> Path:
    """A tar.gz whose GNU long-name header claims 2 GiB, to be read into memory whole."""
    with tarfile.open(path, "w:gz") as tar:
        head = tarfile.TarInfo("././@LongLink")
        head.type = tarfile.GNUTYPE_LONGNAME
        head.size = 2 << 30
        tar.fileobj.write(head.tobuf(tarfile.GNU_FORMAT, "utf-8", "surrogateescape"))
    return path


MALFORMED_TARS = {  # Python 3.11.7's tarfile reads the first two forever
    "negative_size": (_gnu_negative_size, "member '01/loop.txt' has a negative size (-512)"),
    "pax_negative_size": (_pax_negative_size, "member '01/loop.txt' has a negative size (-1536)"),
    "long_name_header": (
        _long_name_header,
        "member '././@LongLink' has an extended header of 2147483648 bytes (more than 1048576)",
    ),
}


@pytest.mark.parametrize("case", sorted(MALFORMED_TARS))
def test_prepare_raw_refuses_malformed_tar_headers(tmp_path: Path, case: str) -> None:
    """Run in a child process with a timeout, so that a tar read forever fails, not hangs."""
    build, problem = MALFORMED_TARS[case]
    archive = build(tmp_path / "data01.tar.gz")
    out = tmp_path / "data/raw"
    code = (
        "import sys\n"
        "from mmdelm.data.download import UnsafeArchiveError, prepare_raw\n"
        "try:\n"
        f"    prepare_raw({str(out)!r}, 'local', local_path={str(archive)!r})\n"
        "except UnsafeArchiveError as exc:\n"
        "    sys.exit(str(exc))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, done.stderr
    assert done.stderr == f"{archive}: {problem}; refusing to extract\n"
    assert list((tmp_path / "data").iterdir()) == []


def _zeros_zip(path: Path, sizes: dict[str, int]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, size in sizes.items():
            zf.writestr(name, bytes(size))
    return path


def _check_refused(tmp_path: Path, archive: Path, message: str, limits=None) -> None:
    """prepare_raw of ``archive`` fails with ``message`` (one line) and leaves nothing."""
    with pytest.raises(UnsafeArchiveError) as err:
        prepare_raw(tmp_path / "data/raw", "local", local_path=archive, limits=limits)
    assert str(err.value) == message
    assert list((tmp_path / "data").iterdir()) == []


def test_zip_member_expanding_past_max_ratio(tmp_path: Path) -> None:
    """A zip bomb in miniature: 8 MiB of zeros deflate to 8 kB (ratio ~1000)."""
    archive = _zeros_zip(tmp_path / "bomb.zip", {"01/pcd0100r.png": 0, "01/pcd0100.txt": 8 << 20})
    packed = zipfile.ZipFile(archive).getinfo("01/pcd0100.txt").compress_size
    # refused at the first chunk of 1 MiB past 200 x its compressed size
    written = -(-200 * packed // (1 << 20)) * (1 << 20)
    _check_refused(tmp_path, archive, (
        f"{archive}: member '01/pcd0100.txt' expands from {packed} to {written} bytes and more, "
        "over the limit data.limits.max_ratio = 200 times; refusing to extract"
    ))


def test_zip_archive_expanding_past_max_ratio(tmp_path: Path) -> None:
    """Each member within the free first MiB, the archive as a whole far past the ratio."""
    archive = _zeros_zip(tmp_path / "many.zip", {f"0{i}/pcd0{i}00.txt": 1 << 20 for i in range(4)})
    size = archive.stat().st_size
    _check_refused(tmp_path, archive, (
        f"{archive} (up to member '01/pcd0100.txt') expands from {size} to {2 << 20} bytes and "
        "more, over the limit data.limits.max_ratio = 200 times; refusing to extract"
    ))


def test_tar_gz_expanding_past_max_ratio_is_refused_before_writing(tmp_path: Path) -> None:
    archive = make_targz(tmp_path / "bomb.tar.gz", {"01/pcd0100.txt": bytes(8 << 20)})
    size = archive.stat().st_size
    _check_refused(tmp_path, archive, (
        f"{archive} (up to member '01/pcd0100.txt') expands from {size} to {8 << 20} bytes and "
        "more, over the limit data.limits.max_ratio = 200 times; refusing to extract"
    ))


@pytest.mark.parametrize("suffix", [".tar.gz", ".zip"])
def test_archives_past_max_bytes_all_together(tmp_path: Path, suffix: str) -> None:
    """The limit holds for all the archives of a run: here two nested in a third."""
    make = make_zip if suffix == ".zip" else make_targz
    (tmp_path / "src").mkdir()
    inner = {
        f"data0{i}{suffix}": make(tmp_path / "src" / f"data0{i}{suffix}", {
            f"0{i}/pcd0{i}00r.png": os.urandom(600),
        }).read_bytes()
        for i in (1, 2)
    }
    outer = make(tmp_path / f"outer{suffix}", inner)
    # the outer archive and data01 fit, data02's member does not
    limit = sum(len(b) for b in inner.values()) + 600 + 599
    with pytest.raises(UnsafeArchiveError) as err:
        prepare_raw(tmp_path / "data/raw", "local", local_path=outer,
                    limits=ExtractLimits(max_bytes=limit))
    assert str(err.value).endswith(
        f"data02{suffix}: member '02/pcd0200r.png' takes what the archives write past the limit "
        f"data.limits.max_bytes = {limit} bytes; refusing to extract"
    )
    assert list((tmp_path / "data").iterdir()) == []


@pytest.mark.parametrize("suffix", [".tar.gz", ".zip"])
def test_archive_past_max_members(tmp_path: Path, suffix: str) -> None:
    members = {f"01/pcd01{i:02d}cpos.txt": CPOS for i in range(6)}
    archive = (make_zip if suffix == ".zip" else make_targz)(tmp_path / f"m{suffix}", members)
    _check_refused(tmp_path, archive, (
        f"{archive}: member '01/pcd0105cpos.txt' is archive member number 6, past the limit "
        "data.limits.max_members = 5; refusing to extract"
    ), limits=ExtractLimits(max_members=5))


def test_extract_limits_defaults_are_the_configs() -> None:
    """One definition: every conf/data option composes data.limits to ExtractLimits' defaults,
    which refuse the issue's 100,000 members and leave the real release (about 4,200 members,
    at most 16 GB, z.txt deflated 43x) a margin of 4x or more."""
    defaults = dataclasses.asdict(ExtractLimits())
    for option in ("synthetic", "synthetic_small", "cornell", "local"):
        assert compose_conf([f"data={option}"])["data"]["limits"] == defaults, option
    limits = ExtractLimits()
    assert 4 * 4_200 <= limits.max_members < 100_000
    assert limits.max_bytes >= 4 * 16e9 and limits.max_ratio >= 4 * 43
    with pytest.raises(ValueError, match="data.limits.max_ratio must be > 0, got 0"):
        ExtractLimits(max_ratio=0)


def test_interrupted_extraction_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A KeyboardInterrupt while a member is written: staging and temporary out removed."""
    archive = make_zip(tmp_path / "a.zip", original_release())

    def interrupt(self, name, n):
        raise KeyboardInterrupt

    monkeypatch.setattr(ExtractBudget, "add_bytes", interrupt)
    with pytest.raises(KeyboardInterrupt):
        prepare_raw(tmp_path / "data/raw", "local", local_path=archive)
    assert list((tmp_path / "data").iterdir()) == []
