"""A batch's records: each route's content key (:func:`route_key`), its result
(:class:`RouteResult`) kept as a sealed record, and the out-dir as the batch keeps it
(:class:`_BatchFolder`: the records folder, the manifest of the files it wrote, the digest cache)."""

from __future__ import annotations

import hashlib
import json
import os
import stat
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..dem import is_vsi
from ..errors import InputError, MavplanWarning
from ..fileio import MAX_FILE_BYTES, replace_file
from ..provenance import DigestCache, Identity, small_file_digest
from ..request import PlanSettings
from .routes import Route

RECORDS = ".mavplan-batch"
#: in the records folder (hidden names: no route id starts with '.'): the files the batch wrote,
#: and the digest cache of its DEM files (:class:`~mavplan.provenance.DigestCache`)
MANIFEST, DIGESTS = ".manifest.json", ".digests.json"
#: a record is a few kB; anything larger is not one
MAX_RECORD_BYTES = 1 << 20
#: the largest zones file read (as :func:`mavplan.zones.read_zones_geojson` reads it)
MAX_ZONES_BYTES = 16 * 2**20
#: what a record's status may be (an "error" is never trusted: it may be passing)
STATUSES = ("ok", "no path", "unsafe", "bad input", "error")


@dataclass
class RouteResult:
    """One route's outcome: ``status`` "ok" (mission written), "no path", "unsafe" (the best
    path failed the check), "bad input" or "error"; the mission file's text when ok."""

    id: str
    status: str
    key: str
    reason: str = ""
    terms: dict = field(default_factory=dict)
    length_km: float | None = None
    min_clearance_m: float | None = None
    seconds: float = 0.0
    #: start, waypoints and goal as [lon, lat, alt AMSL] (GeoJSON order)
    path: list = field(default_factory=list)
    text: str | None = None
    #: the kept mission passed the check against the DEM as it now reads (not planned again)
    rechecked: bool = False

    @property
    def written(self) -> bool:
        return self.status == "ok"


def route_key(route: Route, dem: Identity, settings: PlanSettings, fmt: str) -> tuple[str, bool]:
    """The content hash of everything a route's mission depends on, and whether all of it
    could be verified: the route, its zones file's bytes, the DEM's identity (``dem``, from
    :func:`~mavplan.provenance.dem_identity`: the bytes of every file GDAL reads for it, or
    a remote file's ETag or Last-Modified with its size), the settings, the format and
    mavplan's version. Equal verified keys give equal missions.

    Raises:
        InputError: a local zones file that is missing, not a regular file (a FIFO, ``/dev/zero``) or too large.
    """
    from .. import __version__

    zones, verified = route.zones, dem.verified
    if zones and not is_vsi(zones):
        # a local zones file by its bytes (the routes file may move), read within a bound
        zones = small_file_digest(zones, "zones file", MAX_ZONES_BYTES)
    elif zones:
        verified = False  # a URL says nothing of its content
    doc = {
        "route": {"id": route.id, "start": asdict(route.start), "goal": asdict(route.goal)},
        "zones": zones,
        "dems": dem.parts,
        "settings": asdict(settings),
        "format": fmt,
        "mavplan": __version__,
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:32], verified


class _BatchFolder:
    """The out-dir as a batch keeps it: the records folder (a real folder of its own: a link in
    its place is replaced by one; its files are read only as regular files, never through a
    link, within a size bound), the manifest of the files the batch wrote, the digest cache,
    and the inputs no output may replace. Writes never follow a link
    (:func:`~mavplan.fileio.replace_file`)."""

    def __init__(self, out: Path) -> None:
        """Read what the out-dir holds; nothing is created or changed before :meth:`claim`.

        Raises:
            InputError: a records folder that is not a folder.
        """
        self.out, self.records = out, out / RECORDS
        self.fd: int | None = None
        self.inputs: dict[tuple[int, int], str] = {}
        self.errors: list[str] = []
        self.link = False  # a link in the records folder's place, replaced at the claim
        try:
            st = os.lstat(self.records)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            raise InputError(f"cannot look at the records folder {self.records}: {exc.strerror or exc}") from None
        if st is not None and stat.S_ISLNK(st.st_mode):
            self.link, st = True, None  # (what it points to is not the batch's: not read, never written)
        if st is not None and not stat.S_ISDIR(st.st_mode):
            raise InputError(f"{self.records} exists and is not a folder; the batch keeps its records there "
                             "(move it away)")  # fmt: skip
        if st is not None:
            self._open()
        self.manifest = self._manifest()
        self.saved_manifest = dict(self.manifest)
        self.cache = DigestCache.from_bytes(self.read(DIGESTS, 64 * MAX_RECORD_BYTES))

    def _open(self) -> None:
        try:
            self.fd = os.open(self.records, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
        except OSError as exc:
            raise InputError(f"cannot open the records folder {self.records}: {exc.strerror or exc}") from None

    def _make(self) -> None:
        """The out-dir and its records folder, made now (a link in the folder's place goes, its target left alone)."""
        if self.fd is not None:
            return
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            if self.link:
                os.unlink(self.records)
                warnings.warn(f"{self.records} was a symbolic link; the batch keeps its records in a folder of its "
                              "own there now (the link's target is left as it was)", MavplanWarning,
                              stacklevel=4)  # fmt: skip
                self.link = False
            self.records.mkdir(exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create the records folder {self.records}: {exc.strerror or exc}") from None
        self._open()

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    # ---- reading, never through a link

    def read(self, name: str, max_bytes: int = MAX_RECORD_BYTES) -> bytes | None:
        """A file of the records folder, or None: missing, a link, not a regular file (a FIFO,
        a device), larger than ``max_bytes`` or unreadable."""
        return None if self.fd is None else _read_regular(name, max_bytes, self.fd)

    def mission_bytes(self, name: str) -> bytes | None:
        return _read_regular(str(self.out / name), MAX_FILE_BYTES)

    def _manifest(self) -> dict[str, str | None]:
        data = self.read(MANIFEST, 64 * MAX_RECORD_BYTES)
        try:
            doc = json.loads(data) if data else {}
        except (ValueError, RecursionError):
            doc = {}  # (then no file counts as the batch's: none is replaced or deleted)
        files = doc.get("files") if isinstance(doc, dict) else None
        if not isinstance(files, dict):
            return {}
        return {n: h for n, h in files.items() if _safe_name(n) and (h is None or isinstance(h, str))}

    # ---- what the batch may touch

    def add_input(self, path: str | Path, role: str) -> None:
        for follow in (False, True):
            try:
                st = os.stat(path, follow_symlinks=follow)
            except (OSError, ValueError):
                continue
            self.inputs.setdefault((st.st_dev, st.st_ino), role)

    def conflict(self, name: str) -> str | None:
        """Why the batch may not replace or delete ``out/name``: it is one of the batch's inputs,
        or it exists and the manifest does not list it; None: it may."""
        path = self.out / name
        found = []
        for follow in (False, True):
            try:
                st = os.stat(path, follow_symlinks=follow)
            except FileNotFoundError:
                continue
            except (OSError, ValueError) as exc:
                return f"cannot look at {path}: {getattr(exc, 'strerror', None) or exc}; it is left alone"
            found.append(st)
        if not found:
            return None
        role = next((self.inputs[(st.st_dev, st.st_ino)] for st in found if (st.st_dev, st.st_ino) in self.inputs),
                    None)  # fmt: skip
        if role is not None:
            return f"{path} is {role}, one of the batch's inputs; it is left alone (rename the route)"
        if name not in self.manifest:
            return (f"{path} exists and this batch did not write it (not in {RECORDS}/{MANIFEST}); it is left "
                    "alone: move it away, or rename the route")  # fmt: skip
        written = self.manifest[name]
        if written is None:  # claimed by a batch that stopped before it listed the file's digest
            record = self.read(f"{Path(name).stem}.json")
            try:
                written = json.loads(record).get("mission_sha256") if record else None
            except (ValueError, RecursionError, AttributeError):
                written = None
            if not isinstance(written, str):
                return (f"{path} exists and the batch has no digest of it (a batch stopped before writing it?); it "
                        "is left alone: move it away")  # fmt: skip
        if stat.S_ISREG(found[0].st_mode):
            now = _read_regular(str(path), MAX_FILE_BYTES)
            if now is None or hashlib.sha256(now).hexdigest() != written:  # (edited by hand: the user's now)
                return (f"{path} was changed since the batch wrote it; it is left alone: move it away to have the "
                        "route planned again")  # fmt: skip
        return None

    def claim(self, names: list[str]) -> None:
        """List ``names`` in the manifest before any of them is written (a batch killed
        between the two then finds its own file, never a stranger's).

        Raises:
            InputError: the manifest cannot be written: nothing else is.
        """
        self._make()
        new = [n for n in names if n not in self.manifest]
        if not new:
            return
        self.manifest.update(dict.fromkeys(new))
        self._write(MANIFEST, self._manifest_bytes(self.manifest), fatal=True)
        self.saved_manifest = dict(self.manifest)

    def forget(self, name: str, rid: str | None = None) -> None:
        """Remove a route's mission (only if the batch wrote it) and its record: it has none now."""
        if name in self.manifest and self.conflict(name) is None:
            try:
                os.unlink(self.out / name)  # (a link there is removed, never its target)
            except FileNotFoundError:
                pass
            except OSError as exc:
                self.errors.append(f"cannot remove {self.out / name}: {exc.strerror or exc}")
        rid = rid if rid is not None else Path(name).stem
        if self.fd is None:
            return
        try:
            os.unlink(f"{rid}.json", dir_fd=self.fd)
        except FileNotFoundError:
            pass
        except OSError as exc:
            self.errors.append(f"cannot remove the record of route {rid}: {exc.strerror or exc}")

    # ---- writing, never through a link

    def put(self, name: str, data: bytes) -> str:
        """Write ``out/name`` (listed by :meth:`claim`); returns its SHA-256.

        Raises:
            InputError: the write failed (nothing of it is left).
        """
        if (why := self.conflict(name)) is not None:  # (it may have appeared while the batch ran)
            raise InputError(why)
        replace_file(self.out / name, data)
        digest = hashlib.sha256(data).hexdigest()
        self.manifest[name] = digest
        return digest

    def put_record(self, result: RouteResult, mission_sha: str | None) -> None:
        d = _record(result)
        d["mission_sha256"] = mission_sha
        d["seal"] = _seal(d)
        try:  # an empty folder in a record's place (of the batch's own folder) goes; anything else is refused
            os.rmdir(f"{result.id}.json", dir_fd=self.fd)
        except OSError:
            pass
        if not self._write(f"{result.id}.json", json.dumps(d, sort_keys=True).encode()):
            try:  # a stale record must not outlive a failed write
                os.unlink(f"{result.id}.json", dir_fd=self.fd)
            except OSError:
                pass

    def _write(self, name: str, data: bytes, fatal: bool = False) -> bool:
        try:
            replace_file(self.records / name, data)
        except InputError as exc:
            if fatal:
                raise
            self.errors.append(str(exc))
            return False
        return True

    @staticmethod
    def _manifest_bytes(files: dict) -> bytes:
        return json.dumps({"files": files}, sort_keys=True, indent=0).encode()

    def save(self) -> None:
        """The manifest as the folder now is (the files the batch wrote that are there), and the digest cache."""
        files = {n: h for n, h in self.manifest.items() if os.path.lexists(self.out / n)}
        if files != self.saved_manifest:
            self._write(MANIFEST, self._manifest_bytes(files))
        if self.cache.changed:
            self._write(DIGESTS, self.cache.to_bytes())

    # ---- the earlier result

    def previous(self, rid: str, key: str, mission: str) -> tuple[RouteResult | None, str | None, str | None]:
        """The route's recorded result if it stands for ``key``: the record is a regular file
        whose seal matches, its status one the batch writes (not "error": it may be passing),
        and for "ok" the mission file the batch wrote is there with the recorded SHA-256.
        Returns it, the mission's SHA-256 and its text; ``(None, None, None)``: plan it again."""
        none = (None, None, None)
        data = self.read(f"{rid}.json")
        try:
            d = json.loads(data) if data else None
        except (ValueError, RecursionError):
            return none
        if not isinstance(d, dict) or d.pop("seal", None) != _seal(d):
            return none  # edited, forged or damaged
        sha = d.pop("mission_sha256", None)
        d.pop("rechecked", None)
        try:
            r = RouteResult(**d)
        except TypeError:
            return none
        if r.id != rid or r.key != key or r.status not in STATUSES or r.status == "error":
            return none
        if not r.written:
            return r, None, None
        kept = self.mission_bytes(mission) if mission in self.manifest else None
        if not isinstance(sha, str) or kept is None or hashlib.sha256(kept).hexdigest() != sha:
            return none  # the mission was replaced, removed, or never was the batch's
        try:
            return r, sha, kept.decode("utf-8")
        except UnicodeDecodeError:
            return none


def _safe_name(name) -> bool:
    """A name the manifest may hold: a plain file name of the out-dir (never a path)."""
    return isinstance(name, str) and bool(name) and "/" not in name and "\x00" not in name and name not in (".", "..")


def _read_regular(path: str, max_bytes: int, dir_fd: int | None = None) -> bytes | None:
    """A regular file's bytes, opened without following a link and without blocking (a FIFO),
    within ``max_bytes``; None for anything else."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, dir_fd=dir_fd)
    except (OSError, ValueError):
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_size > max_bytes:
            return None
        chunks, n = [], 0
        while n <= max_bytes and (chunk := os.read(fd, min(1 << 20, max_bytes + 1 - n))):
            chunks.append(chunk)
            n += len(chunk)
    except OSError:
        return None
    finally:
        os.close(fd)
    return b"".join(chunks) if n <= max_bytes else None


def _record(r: RouteResult) -> dict:
    d = asdict(r)
    d.pop("text")
    return d


def _seal(d: dict) -> str:
    """A record's seal: the hash of all else it holds. A record edited by hand or by another
    tool (a status turned "ok", a mission hash changed) no longer matches it."""
    body = {k: v for k, v in d.items() if k != "seal"}
    return hashlib.sha256(b"mavplan batch record 2\n" + json.dumps(body, sort_keys=True).encode()).hexdigest()
