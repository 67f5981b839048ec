"""What a batch's inputs are, by content: the identity a rerun may trust.

A local DEM is identified by the bytes (SHA-256) of every file GDAL reads for it
(:func:`mavplan.dem.source_files`: the raster, its ``.aux.xml``, world files, overviews and
masks, a VRT's sources followed recursively, the archive of a ``/vsizip/`` path). A remote
one (``/vsicurl/https://...``) by what its server says of the file, its ETag or Last-Modified
with its size (an HTTP HEAD with GDAL's timeout). What cannot be verified that way (an object
store path such as ``/vsis3/``, memory, a server that says neither) is marked unverified; a
batch then re-checks or replans, it never trusts a record made with it.

Hashing costs time, so a file's digest is cached (:class:`DigestCache`, kept in the batch's
records folder) under its path, size, mtime, ctime, inode and device: any change of them
re-reads the file. A user cannot set ctime, so a rewrite that restores the size and mtime is
still caught; a file whose last change is less than :data:`RACY_S` old is not cached at all
(a second change within the clock's tick could leave every stamp alike).
"""

from __future__ import annotations

import hashlib
import http.client
import json
import math
import os
import re
import stat
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field

from .dem import NETWORK_DEFAULTS, is_remote, is_vrt, source_files
from .errors import InputError
from .fileio import MAX_FILE_BYTES, regular_file

#: seconds a file's last change must lie in the past before its digest is cached
RACY_S = 2.0
#: HTTP timeout of a remote DEM's HEAD when GDAL_HTTP_TIMEOUT says nothing usable, seconds
_HEAD_TIMEOUT_S = float(NETWORK_DEFAULTS.get("GDAL_HTTP_TIMEOUT", "20"))


@dataclass
class Identity:
    """The content identity of some inputs: JSON-able ``parts`` for a key, and whether every
    part was verified (a hash of the bytes, or a server's ETag/Last-Modified with the size)."""

    parts: list = field(default_factory=list)
    verified: bool = True
    #: the local files it covers (absolute)
    files: list[str] = field(default_factory=list)


def _stamp(st: os.stat_result) -> list[int]:
    """What must stay equal for a cached digest to stand for a file's bytes."""
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev]


class DigestCache:
    """SHA-256 digests of files by path, each valid only while the file's stamp is unchanged.

    A speed-up, never an authority: an entry is used only when size, mtime, ctime, inode and
    device all match the file as it is now.
    """

    def __init__(self, entries: dict | None = None) -> None:
        self.entries: dict[str, list] = {}
        self.changed = False
        for path, e in (entries or {}).items():
            if (isinstance(path, str) and isinstance(e, list) and len(e) == 6
                    and all(isinstance(v, int) and not isinstance(v, bool) for v in e[:5])
                    and isinstance(e[5], str) and len(e[5]) == 64):  # fmt: skip
                self.entries[path] = e

    @classmethod
    def from_bytes(cls, data: bytes | None) -> DigestCache:
        """A cache from its file's bytes; anything unreadable is an empty cache."""
        try:
            doc = json.loads(data) if data else {}
        except (ValueError, RecursionError):
            doc = {}
        return cls(doc.get("files") if isinstance(doc, dict) and isinstance(doc.get("files"), dict) else None)

    def to_bytes(self) -> bytes:
        return json.dumps({"files": self.entries}, sort_keys=True).encode()

    def get(self, path: str, st: os.stat_result) -> str | None:
        e = self.entries.get(path)
        return e[5] if e is not None and e[:5] == _stamp(st) else None

    def put(self, path: str, st: os.stat_result, digest: str) -> None:
        now_ns = time.time_ns()
        if min(now_ns - st.st_mtime_ns, now_ns - st.st_ctime_ns) < RACY_S * 1e9:
            self.entries.pop(path, None)  # too fresh to vouch for (see the module docstring)
        else:
            self.entries[path] = [*_stamp(st), digest]
        self.changed = True


def file_digest(path: str, cache: DigestCache | None = None, what: str = "DEM file") -> str | None:
    """The SHA-256 of a regular file's bytes; None when it changed while it was read.

    Raises:
        InputError: a file that is missing or not a regular file (a FIFO would block the read
            for ever, ``/dev/zero`` never ends): refused before it is opened.
    """
    st = regular_file(path, what)
    if cache is not None and (hit := cache.get(path, st)) is not None:
        return hit
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # (a FIFO swapped in since: no block)
    except OSError as exc:
        raise InputError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    try:
        before = os.fstat(fd)
        if not stat.S_ISREG(before.st_mode):
            raise InputError(f"{what} {path} is not a regular file")
        with os.fdopen(os.dup(fd), "rb") as f:
            digest = hashlib.file_digest(f, "sha256").hexdigest()
        after = os.fstat(fd)
    except OSError as exc:
        raise InputError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if not (_stamp(st) == _stamp(before) == _stamp(after)):
        return None  # written to while we read it: these bytes stand for nothing
    if cache is not None:
        cache.put(path, after, digest)
    return digest


def small_file_digest(path: str, what: str, max_bytes: int) -> str:
    """The SHA-256 of a small user file (a zones file), read within ``max_bytes``.

    Raises:
        InputError: missing, not a regular file (FIFO, device), too large, or unreadable.
    """
    st = regular_file(path, what)
    if st.st_size > max_bytes:
        raise InputError(f"{what} {path} is {st.st_size / 2**20:.1f} MB; at most {max_bytes / 2**20:.1f} MB is read")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise InputError(f"{what} {path} is not a regular file")
            with os.fdopen(os.dup(fd), "rb") as f:
                data = f.read(max_bytes + 1)
        finally:
            os.close(fd)
    except OSError as exc:
        raise InputError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise InputError(f"{what} {path} is larger than {max_bytes / 2**20:.1f} MB")
    return hashlib.sha256(data).hexdigest()


def _head_timeout_s() -> float:
    try:
        t = float(os.environ.get("GDAL_HTTP_TIMEOUT", _HEAD_TIMEOUT_S))
    except ValueError:
        t = _HEAD_TIMEOUT_S
    return min(t, 600.0) if math.isfinite(t) and t > 0 else _HEAD_TIMEOUT_S


def remote_identity(path: str, timeout_s: float | None = None) -> list | None:
    """``[etag, last_modified, size]`` of a ``/vsicurl/http(s)://`` file as its server states
    them now (one HEAD request, ``timeout_s`` per socket operation: GDAL_HTTP_TIMEOUT); None
    when it cannot be verified: another virtual file system, no answer, an error status, or
    a server that gives neither ETag nor Last-Modified, or no size."""
    url = path[len("/vsicurl/") :] if path.startswith("/vsicurl/") else ""
    if not url.lower().startswith(("http://", "https://")):
        return None
    request = urllib.request.Request(url, method="HEAD", headers={"User-Agent": "mavplan"})
    try:
        with urllib.request.urlopen(request, timeout=timeout_s or _head_timeout_s()) as response:
            headers = response.headers
    except (OSError, ValueError, http.client.HTTPException, urllib.error.URLError):
        return None
    etag, modified, size = headers.get("ETag"), headers.get("Last-Modified"), headers.get("Content-Length")
    if not (etag or modified) or not (size or "").strip().isdigit():
        return None
    return [etag, modified, int(size)]


def dem_identity(paths: list[str], cache: DigestCache | None = None) -> Identity:
    """The identity of a DEM mosaic: per path, each local file GDAL reads for it with its
    digest, or a remote file's server identity (see the module docstring).

    Raises:
        InputError: a DEM (or one of its files) that is missing, not a regular file, or unreadable.
    """
    ident = Identity()
    for p in paths:
        files = [] if is_remote(p) else source_files(p)  # (a remote DEM is not opened here)
        if not files:  # the network, or memory: what a server says of the file, if it says enough
            server = remote_identity(p)
            ident.parts.append([p, server])
            # a remote VRT's server speaks for the VRT alone, not for the tiles it names
            ident.verified &= server is not None and not _remote_vrt(p)
            continue
        entry: list = [p]
        for f in files:
            digest = file_digest(f, cache, f"file {f} of DEM {p}" if f != p else "DEM file")
            entry.append([f, digest])
            ident.files.append(f)
            ident.verified &= digest is not None
            ident.verified &= not (is_vrt(f) and _names_remote(f))  # (its remote tiles are not keyed)
        ident.parts.append(entry)
    return ident


#: what names a file on the network inside a VRT's XML
_REMOTE_MARKS = re.compile(rb"/vsi(?:curl|s3|gs|az|adls|oss|swift|webhdfs|http)|https?://|ftp://", re.IGNORECASE)


def _remote_vrt(path: str) -> bool:
    """A remote DEM GDAL will take as a VRT, by its name (its bytes are not read here)."""
    return path.lower().split("?")[0].endswith(".vrt")


def _names_remote(vrt: str) -> bool:
    """True when a local VRT names a remote source (its bytes are not among the files keyed)."""
    try:
        with open(vrt, "rb") as f:
            return bool(_REMOTE_MARKS.search(f.read(MAX_FILE_BYTES)))
    except OSError:
        return True
