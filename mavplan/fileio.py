"""User files in and out: bounded, strict reading and atomic writing with one commit point.

Reading never trusts a file: it must be a regular file below a size limit (``/dev/zero`` or
a 10 GB file is refused before it is read), UTF-8 (a byte-order mark is dropped), and JSON
may not nest deeper than :data:`MAX_NESTING` or use the non-standard ``NaN``/``Infinity``.
Numbers are parsed strictly: no ``5_00``, no booleans taken for numbers, no overflow.

Writing goes through an :class:`OutputSet`: every file is first written in full to an
anonymous temporary file (Linux ``O_TMPFILE``: it has no name, so even a SIGKILL leaves
nothing behind), then all of them are renamed over their targets at
:meth:`OutputSet.commit`. Until then no target is touched; on an error or a signal nothing
remains. A reader sees the old file or the whole new one.

Replacing a file keeps its permission bits but never its setuid, setgid or sticky bits; a
file we may not write (e.g. mode 0444) is refused, not replaced.
"""

from __future__ import annotations

import json
import math
import os
import re
import secrets
import stat
import tempfile
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

from .errors import InputError

#: Largest user file read (a 65535-item mission is about 10 MB).
MAX_FILE_BYTES = 32 * 1024 * 1024
#: Deepest JSON nesting accepted (a .plan needs 5).
MAX_NESTING = 64

# ----------------------------------------------------------------------------- reading


def regular_file(path: str | Path, what: str, error: type[InputError] = InputError) -> os.stat_result:
    """The ``stat`` of a user's file, which must exist and be a regular file (a FIFO would block a
    read for ever, a device has no end); else ``error`` with one line (``what`` names its role)."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise error(f"{what} not found: {p}") from None
    except (OSError, ValueError) as exc:
        raise error(f"cannot read {what} {p}: {_reason(exc)}") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{what} {p} is a directory")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what} {p} is not a regular file")
    return st


def read_text(
    path: str | Path, what: str, error: type[InputError] = InputError, max_bytes: int = MAX_FILE_BYTES
) -> str:
    """The text of a user's file, or ``error`` with a one-line message (``what`` names the file's role)."""
    p = Path(path)
    st = regular_file(p, what, error)
    if st.st_size > max_bytes:
        raise error(f"{what} {p} is {_mb(st.st_size)}; at most {_mb(max_bytes)} is read")
    try:
        with open(p, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {_reason(exc)}") from None
    if len(data) > max_bytes:
        raise error(f"{what} {p} is larger than {_mb(max_bytes)}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {p} is not UTF-8 text (byte {exc.start})") from None


def _mb(n: int) -> str:
    return f"{n / 2**20:.1f} MB"


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or str(exc) or type(exc).__name__


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def json_depth(text: str) -> int:
    """How deeply ``[`` and ``{`` nest in JSON text, strings ignored; linear time for any input.

    Escapes go first (``\\.``, left to right), so that no quote inside a string is left; then
    strings (``"[^"]*"``: each quote is scanned once); the brackets left are counted at once.
    """
    bare = re.sub(r'"[^"]*"?', "", re.sub(r"\\.", "", text, flags=re.DOTALL))
    codes = np.frombuffer(bare.encode("utf-8", "surrogatepass"), dtype=np.uint8)
    step = (np.isin(codes, (91, 123)).astype(np.int64)) - np.isin(codes, (93, 125))
    return int(np.cumsum(step).max(initial=0))


def load_json(text: str, name: str, error: type[InputError] = InputError):
    """Parse JSON strictly: one-line ``error`` for bad syntax, NaN/Infinity, or nesting beyond :data:`MAX_NESTING`."""
    if json_depth(text) > MAX_NESTING:
        raise error(f"{name}: JSON nested more than {MAX_NESTING} levels deep")
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise error(f"{name}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except (ValueError, RecursionError) as exc:  # NaN/Infinity, or a huge integer literal
        raise error(f"{name}: not valid JSON ({str(exc).splitlines()[0][:80]})") from None


def json_ready(value):
    """``value`` with numpy scalars made Python ones and every float that is not finite made None
    (JSON has no inf or NaN)."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def load_toml(text: str, name: str, error: type[InputError] = InputError) -> dict:
    """Parse TOML; bad syntax or absurd nesting gives one line."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{name}: not valid TOML ({exc})") from None
    except RecursionError:
        raise error(f"{name}: TOML nested too deeply") from None


# ----------------------------------------------------------------------------- strict values

#: a decimal number as people and ground stations write it: no underscores, no hex, no words
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_INTEGER = re.compile(r"[+-]?[0-9]+")


def parse_float(token: str, *, allow_nan: bool = False) -> float | None:
    """``token`` as a finite float (or NaN if ``allow_nan`` and it says nan), else None."""
    t = token.strip(" \t")
    if allow_nan and t.lower() == "nan":
        return math.nan
    if not _NUMBER.fullmatch(t):
        return None
    v = float(t)
    return v if math.isfinite(v) else None


def parse_int(token: str) -> int | None:
    """``token`` as an integer written in decimal digits, else None."""
    t = token.strip(" \t")
    return int(t) if _INTEGER.fullmatch(t) and len(t) < 40 else None


def as_number(value, what: str, error: type[InputError] = InputError) -> float:
    """A JSON/TOML value as a finite float; booleans, strings, huge integers and non-finite values refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{what} must be a number, got {shown(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise error(f"{what} is too large: {shown(value)}") from None
    if not math.isfinite(v):
        raise error(f"{what} must be a finite number, got {shown(value)}")
    return v


def as_integer(value, what: str, least: int, most: int, error: type[InputError] = InputError) -> int:
    """A JSON/TOML value as an integer in ``[least, most]`` (3.0 is 3; 3.7, true and "3" are refused)."""
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise error(f"{what} must be an integer, got {shown(value)}")
    if not least <= value <= most:
        raise error(f"{what} must be from {least} to {most}, got {shown(value)}")
    return value


def shown(value, limit: int = 40) -> str:
    """A value for an error message: its repr, cut to ``limit`` characters (a hostile file can hold anything)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ----------------------------------------------------------------------------- writing


def check_writable(path: str | Path) -> Path:
    """Fail early, before any work, if ``path`` cannot be written; returns the file to replace.

    A symbolic link is followed (its target is replaced). Refused: anything that exists and
    is not a regular file (a directory, a device such as /dev/null), a file we may not
    write (read-only), a missing or read-only folder, a symlink loop, a name too long.
    """
    p = Path(path)
    try:
        if p.is_symlink():
            p = p.resolve(strict=False)
        folder = p.parent
        if not folder.is_dir():
            raise InputError(f"cannot write {path}: folder {folder} does not exist")
        if p.exists() and not p.is_file():
            raise InputError(f"cannot write {path}: it exists and is not a regular file")
        if p.exists() and (not os.access(p, os.W_OK) or not p.stat().st_mode & 0o222):  # 0444 even for root
            raise InputError(f"cannot write {path}: it is read-only (mavplan does not replace read-only files)")
        if not os.access(folder, os.W_OK):
            raise InputError(f"cannot write {path}: folder {folder} is not writable")
        name_max = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, RuntimeError, ValueError) as exc:  # RuntimeError: a symlink loop (Python 3.11)
        raise InputError(f"cannot write {path}: {_reason(exc)}") from None
    if len(os.fsencode(p.name)) > name_max:
        raise InputError(f"cannot write {path}: the file name is longer than {name_max} bytes")
    return p


def check_folder(path: str | Path, what: str = "output folder") -> Path:
    """Fail early if ``path`` cannot be (or become) a folder to write into (:class:`OutputSet` makes it)."""
    p = Path(path)
    try:
        if p.exists():
            if not p.is_dir():
                raise InputError(f"{what} {p} exists and is not a folder")
            if not os.access(p, os.W_OK):
                raise InputError(f"{what} {p} is not writable")
            return p
        parent = p.parent
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir() or not os.access(parent, os.W_OK):
            raise InputError(f"cannot create {what} {p}: {parent} is not a writable folder")
    except (OSError, RuntimeError, ValueError) as exc:
        raise InputError(f"cannot use {what} {p}: {_reason(exc)}") from None
    return p


class _Staged:
    """One file written in full but not yet in place.

    It is an anonymous ``O_TMPFILE`` in the nearest existing folder of its target (a hidden
    named file where that is not supported), given its name only at :meth:`commit`.
    """

    def __init__(self, target: Path, mode: int):
        self.target, self.mode = target, mode
        self.fd: int | None = None
        self.named: Path | None = None
        folder = target.parent
        while not folder.exists():
            folder = folder.parent
        try:
            self.fd = os.open(folder, os.O_TMPFILE | os.O_RDWR, 0o600)
        except (AttributeError, OSError):  # no O_TMPFILE here: a hidden named file, removed on failure
            fd, name = tempfile.mkstemp(prefix=".mavplan-", suffix=".tmp", dir=folder)
            self.fd, self.named = fd, Path(name)

    def write(self, write: Callable[[BinaryIO], None]) -> None:
        with os.fdopen(os.dup(self.fd), "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.fchmod(self.fd, self.mode)

    def commit(self) -> None:
        folder = self.target.parent
        folder.mkdir(parents=True, exist_ok=True)  # a new folder appears with its files, not before
        if self.named is None or self.named.parent != folder:
            self.named = self._name_in(folder)
        os.replace(self.named, self.target)
        self.named = None
        self.close()

    def _name_in(self, folder: Path) -> Path:
        """Give the staged content a hidden name in ``folder`` (a hard link, or a copy)."""
        dir_fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            while True:
                name = f".mavplan-{secrets.token_hex(6)}.tmp"
                try:
                    if self.named is None:
                        # a dir fd makes Python call linkat(..., AT_SYMLINK_FOLLOW), which links the
                        # file /proc's magic link points to (plain link() would try the link itself)
                        os.link(f"/proc/self/fd/{self.fd}", name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
                    else:
                        os.rename(self.named, name, dst_dir_fd=dir_fd)
                    return folder / name
                except FileExistsError:
                    continue
                except OSError:  # no /proc, or another file system: copy the bytes instead
                    return self._copy_into(folder)
        finally:
            os.close(dir_fd)

    def _copy_into(self, folder: Path) -> Path:
        fd, name = tempfile.mkstemp(prefix=".mavplan-", suffix=".tmp", dir=folder)
        try:
            os.lseek(self.fd, 0, os.SEEK_SET)
            while chunk := os.read(self.fd, 1 << 20):
                os.write(fd, chunk)
            os.fchmod(fd, self.mode)
            os.fsync(fd)
        finally:
            os.close(fd)
        if self.named is not None:
            self.named.unlink(missing_ok=True)
        return Path(name)

    def discard(self) -> None:
        if self.named is not None:
            self.named.unlink(missing_ok=True)
            self.named = None
        self.close()

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def _mode_for(target: Path) -> int:
    """The new file's mode: the old file's permission bits without setuid/setgid/sticky, or 0666 & ~umask."""
    if target.exists():
        return target.stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


class OutputSet:
    """Files written together: staged one by one, renamed into place at :meth:`commit`.

    Use as a context manager; leaving it without a commit (an error, Ctrl-C, SIGTERM)
    discards every staged file, so no output and no temporary file remains (with
    ``O_TMPFILE`` not even after SIGKILL). Folders that do not exist yet are made at the
    commit. Each file is replaced atomically; the set is renamed file after file in one
    pass at the end, so only a failure of a rename itself can leave part of it in place.
    """

    def __init__(self) -> None:
        self._staged: list[_Staged] = []

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, *exc) -> None:
        self.discard()

    def add(self, path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
        """Write a file's whole content now (``write`` gets a binary file); it appears at commit."""
        p = Path(path)
        if p.parent.is_dir():
            target = check_writable(p)
        else:
            check_folder(p.parent)
            target = p
        try:
            staged = _Staged(target, _mode_for(target))
        except OSError as exc:
            raise InputError(f"cannot write {path}: {_reason(exc)}") from None
        self._staged.append(staged)
        try:
            staged.write(write)
        except OSError as exc:
            raise InputError(f"cannot write {path}: {_reason(exc)}") from None
        return p

    def add_text(self, path: str | Path, text: str) -> Path:
        """Stage a UTF-8 text file (``\\n`` line ends)."""
        data = text.encode("utf-8")
        return self.add(path, lambda f: f.write(data))

    def commit(self) -> list[Path]:
        """Put every staged file in place; returns their paths."""
        done = []
        try:
            for staged in self._staged:
                staged.commit()
                done.append(staged.target)
        except OSError as exc:
            raise InputError(f"cannot write {staged.target}: {_reason(exc)}") from None
        finally:
            self._staged = [s for s in self._staged if s.fd is not None or s.named is not None]
        return done

    def discard(self) -> None:
        """Drop every staged file."""
        for staged in self._staged:
            staged.discard()
        self._staged = []


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (an :class:`OutputSet` of one file)."""
    with OutputSet() as out:
        out.add_text(path, text)
        out.commit()


def replace_file(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically, never through a symbolic link: a link in its place
    is itself replaced, its target left alone (:func:`write_text_atomic` follows links on
    purpose, for the outputs a user names; this is for the files a program keeps in its own
    folder). A folder or a read-only file in the way is refused; so is a failed write (a full
    disk, a read-only file system), with nothing left behind.

    Raises:
        InputError: one line naming ``path``.
    """
    p = Path(path)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(f"cannot write {p}: {_reason(exc)}") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise InputError(f"cannot write {p}: it is a folder")
    if st is not None and stat.S_ISREG(st.st_mode) and not st.st_mode & 0o222:
        raise InputError(f"cannot write {p}: it is read-only (mavplan does not replace read-only files)")
    if st is not None and stat.S_ISREG(st.st_mode):
        mode = st.st_mode & 0o777
    else:  # new, or a link or special file in the way: a plain file's mode
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    try:
        staged = _Staged(p, mode)
        try:
            staged.write(lambda f: f.write(data))
            staged.commit()
        finally:
            staged.discard()  # (nothing to do once committed)
    except OSError as exc:
        raise InputError(f"cannot write {p}: {_reason(exc)}") from None
