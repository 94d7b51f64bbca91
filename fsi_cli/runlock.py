"""One fsi process at a time in a folder: an exclusive flock on a lock file in it.

The kernel drops the lock when its holder exits, however it exits (SIGKILL too), so
a stale lock file never blocks anyone; what the file holds (the holder's pid and
start time) only serves the message of whoever finds the lock taken. The file is
never deleted: a process that deleted it while another waited would let a third
lock a new file of the same name, and two runs would share the folder again.
"""

from __future__ import annotations

import datetime
import errno
import fcntl
import os
import re
import stat
from contextlib import contextmanager
from pathlib import Path

from . import files
from .errors import CaseError, IOFailure

_FLAGS = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
_HOLDER = re.compile(r"pid (\d{1,10}) since ([0-9T:.+\-]{10,40})")


def holder(lock_file: Path) -> str:
    """Who holds the lock, as its holder wrote it ('pid N since TIME'), or a vaguer phrase."""
    try:
        found = _HOLDER.match(files.read_bytes(lock_file, 200).decode("ascii", errors="replace"))
    except OSError:
        found = None
    # the holder may be between taking the lock and writing its name
    return f"pid {found[1]} since {found[2]}" if found else "another process"


def is_held(lock_file: Path) -> bool:
    """Whether an fsi process holds the lock, asked without taking it: a reader that took the lock
    even for an instant could make a run starting then refuse its folder. The kernel lists every
    flock in /proc/locks by device and inode; where it cannot be read, the lock is tried after all."""
    try:
        fd = os.open(lock_file, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return False  # no lock file (or not one fsi made): nobody holds it
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            return False
        key = f"{os.major(info.st_dev):02x}:{os.minor(info.st_dev):02x}:{info.st_ino}"
        try:
            with open("/proc/locks", encoding="ascii", errors="replace") as f:
                table = f.read(1 << 22)
        except OSError:
            table = None
        if table is not None:
            return any(len(fields) > 5 and fields[1] == "FLOCK" and fields[5] == key
                       for fields in (line.split() for line in table.splitlines()))
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        return False
    finally:
        os.close(fd)


@contextmanager
def hold(lock_file: Path, key: str, wait: bool = False):
    """Hold the lock on `lock_file` for the block. Taken: CaseError under `key` naming the
    holder (or, with `wait`, wait for it). The file cannot be created: IOFailure."""
    lock_file = Path(lock_file)
    try:
        fd = os.open(lock_file, _FLAGS, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # a link planted at the lock's name
            raise CaseError(key, f"{lock_file} is a symbolic link; fsi writes only real files there: remove it") from None
        raise IOFailure.from_os(exc, lock_file) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink > 1:
            # the holder's name is written into it: through a hard link, into a file outside the folder
            raise CaseError(key, f"{lock_file} is not a plain file of its own (a hard link or a device); "
                                 "fsi writes only its own files there: remove it")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            raise CaseError(key, f"{lock_file.parent} is in use by another fsi process (lock {lock_file.name} "
                                 f"held by {holder(lock_file)}); wait for it to end") from None
        since = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid {os.getpid()} since {since}\n".encode(), 0)
        except OSError:
            pass  # the lock holds without its label: only the message of a second process is vaguer
        yield
    finally:
        os.close(fd)
