"""Writing files so that a killed run never leaves half of one: every file is written under a
new temporary name beside it and renamed into place. No numpy here: the start of a run (the
folder, the scripts) writes through these before the numerical modules are imported."""

from __future__ import annotations

import errno
import json
import os
import secrets
import shutil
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


def write_json(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, default=_jsonable) + "\n")


def _jsonable(value):
    # numpy's scalars and arrays, recognised without importing numpy
    if hasattr(value, "tolist") and hasattr(value, "dtype"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
