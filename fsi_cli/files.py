"""Writing files so that a killed run never leaves half of one: every file is written under a
new temporary name beside it and renamed into place. Reading back what fsi (or FreeFEM) wrote,
bounded: a results file may have been replaced since by a FIFO, a link to /dev/zero or a huge
file. No numpy here: the start of a run (the folder, the scripts) writes through these before
the numerical modules are imported."""

from __future__ import annotations

import errno
import json
import os
import secrets
import shutil
import stat
from contextlib import contextmanager
from pathlib import Path

from .errors import IOFailure


# created by fsi alone: never an existing file, never through a link someone planted at the name
_TEMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC


def _create_temp(path: Path) -> tuple[int, Path]:
    """A new, empty file beside `path` (same suffix, so writers can infer the format), open."""
    for _ in range(100):
        tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}-{secrets.token_hex(4)}{path.suffix}")
        try:
            return os.open(tmp, _TEMP_FLAGS, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(path))


@contextmanager
def _temp_beside(path: Path):
    """(open descriptor, name) of a new temporary file beside `path`, renamed onto `path` when
    the block ends without error and removed otherwise. OS errors become IOFailure naming
    `path`, except those about other files (what a writer read, say), which pass unchanged."""
    try:
        fd, tmp = _create_temp(path)
    except OSError as exc:
        raise IOFailure.from_os(exc, path) from None
    try:
        try:
            yield fd, tmp
            fd, written = -1, fd
            os.close(written)
            os.replace(tmp, path)  # replaces a link at `path` itself, never its target
        except OSError as exc:
            if exc.filename is not None and os.fspath(exc.filename) != os.fspath(tmp):
                raise
            raise IOFailure.from_os(exc, path) from None
    finally:
        if fd >= 0:
            os.close(fd)
        try:
            os.unlink(tmp)
        except OSError:
            pass  # renamed into place, or a leftover nobody reads


@contextmanager
def replacing(path: Path):
    """Yield a temporary name beside `path` (same suffix, so writers can infer the format) and
    rename it into place once written, so a killed run never leaves half a file. The name is
    created here, exclusively and without following links, before the writer opens it; a
    failure to write (read-only folder, full disk, file too large) is an IOFailure naming `path`."""
    with _temp_beside(Path(path)) as (_, tmp):
        yield tmp


def atomic_write_text(path: Path, text: str) -> None:
    view = memoryview(text.encode("utf-8"))
    with _temp_beside(Path(path)) as (fd, _):
        while view:
            view = view[os.write(fd, view):]


def link_or_copy(source: Path, target: Path) -> None:
    """`target` becomes the same file as `source` (a hard link where the file system allows)."""
    target = Path(target)
    try:
        target.unlink(missing_ok=True)
        try:
            os.link(source, target)
        except OSError:
            with replacing(target) as tmp:
                shutil.copyfile(source, tmp)
    except OSError as exc:
        raise IOFailure.from_os(exc, target) from None


# what a results file read back may weigh: JSON and CSV files fsi writes stay far below the first;
# field files FreeFEM writes scale with the mesh (the size limit of case/estimates.py allows meshes
# whose files stay below the second)
JSON_LIMIT = 64 * 2**20
FIELD_LIMIT = 2 * 2**30
_READ_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"),
          (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket"))


class NotAResultsFile(OSError):
    """A file read back is a link, not a regular file, or larger than its limit. An OSError, so
    that every reader's handling of an unreadable file covers it; strerror says which."""

    def __init__(self, path, reason: str):
        super().__init__(errno.EINVAL, reason, str(path))


def _open_regular(path: Path) -> int:
    """A descriptor of the regular file at `path` itself (no link followed), opened for reading."""
    try:
        fd = os.open(path, _READ_FLAGS)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise NotAResultsFile(path, "is a symbolic link (fsi reads back only real files)") from None
        raise
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = next((what for test, what in _KINDS if test(mode)), "not a regular file")
        raise NotAResultsFile(path, f"is {kind}, not a regular file")
    os.set_blocking(fd, True)
    return fd


def read_bytes(path: Path, limit: int = JSON_LIMIT) -> bytes:
    """The bytes of a regular file of at most `limit` bytes, never through a link at its name.
    Opened without blocking (a FIFO answers at once) and checked on the open descriptor, so the
    file cannot be swapped between the check and the read; read at most limit + 1 bytes, so a
    file that grows meanwhile is refused too."""
    fd = _open_regular(path)
    try:
        info = os.fstat(fd)
        if info.st_size > limit:
            raise NotAResultsFile(path, f"is {info.st_size:,} bytes (limit {limit:,})")
        chunks, left = [], limit + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        if left <= 0:
            raise NotAResultsFile(path, f"grew beyond {limit:,} bytes while read")
        return b"".join(chunks)
    finally:
        os.close(fd)


def read_tail(path: Path, size: int = 1 << 16) -> bytes:
    """The last `size` bytes of a regular file (a log's end), with the checks of read_bytes."""
    fd = _open_regular(path)
    try:
        os.lseek(fd, max(0, os.fstat(fd).st_size - size), os.SEEK_SET)
        return os.read(fd, size)
    finally:
        os.close(fd)


def read_text(path: Path, limit: int = JSON_LIMIT, encoding: str = "utf-8") -> str:
    """read_bytes, decoded (UnicodeDecodeError, a ValueError, for bytes that are not `encoding`)."""
    return read_bytes(path, limit).decode(encoding)


def read_json(path: Path, limit: int = JSON_LIMIT):
    """A JSON file read back, bounded: OSError (NotAResultsFile among them) or ValueError
    (not UTF-8, not JSON), RecursionError when nested too deeply."""
    return json.loads(read_text(path, limit))


def write_json(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, default=jsonable) + "\n")


def jsonable(value):
    # numpy's scalars and arrays, recognised without importing numpy
    if hasattr(value, "tolist") and hasattr(value, "dtype"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
