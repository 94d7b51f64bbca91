"""A run's pictures drawn by a helper process, on the core FreeFem++ leaves idle.

The pictures are drawn at the end of a run, when every step is done: drawn one after the other in
fsi's own process they add their whole time to the run, and matplotlib's import and first text
(its font cache) add theirs before the first one. Here a helper process (picture_worker) starts
with the run, imports matplotlib and draws a first text while the steps work (FreeFem++ keeps one
core busy; this takes the other), and at the end draws the pictures side by side, each in a
copy of itself (a fork of a warm, single-threaded process: cheap and safe, which a fork of fsi's
threaded process is not).

It is a plain subprocess (argv list, no shell), not multiprocessing: multiprocessing's workers
import the caller's main script again, which runs again a user's script that calls fsi_cli.run
without a __main__ guard. Jobs and answers are pickles over its pipes, between fsi's own
processes. Where no helper can be had (it cannot start, or it died), a picture is drawn in this
process, as before: the same function, the same file.
"""

from __future__ import annotations

import atexit
import itertools
import pickle
import queue
import subprocess
import sys
import threading
from concurrent.futures import Future, TimeoutError
from pathlib import Path

from . import picture_worker as wire

# the longest a picture is waited for before it is drawn here instead: far above any picture's
# time, so that only a helper that hangs reaches it
PATIENCE = 300.0

_lock = threading.Lock()
_helper: _Helper | None = None
_unusable = False


class _Helper:
    def __init__(self) -> None:
        # in its own process group, so a terminal's Ctrl-C does not reach it (fsi decides what an
        # interrupt ends); it ends when its stdin closes, which fsi's end does however fsi ends,
        # SIGKILL included. (No parent-death signal: it fires when the thread that started the
        # helper ends, and a short-lived one starts it.)
        self.proc = subprocess.Popen([sys.executable, "-m", "fsi_cli.picture_worker"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     close_fds=True, process_group=0)
        self.futures: dict[int, Future] = {}
        self.ids = itertools.count(1)
        self.write_lock = threading.Lock()
        self.closed = False  # set when its pipes fail or its reader ends: no job is handed after that
        # Jobs are written by a thread of their own: a helper that stops reading (stopped, not
        # dead) fills the pipe, and only that thread then waits, not the run; the picture's
        # result() gives up after PATIENCE as for any silent helper.
        self.outbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self.writer = threading.Thread(target=self._write, name="fsi-pictures-out", daemon=True)
        self.reader = threading.Thread(target=self._read, name="fsi-pictures", daemon=True)
        self.writer.start()
        self.reader.start()

    def submit(self, name: str, kwargs: dict) -> Future:
        future: Future = Future()
        with self.write_lock:
            if self.closed:
                raise OSError("the picture helper's answers are no longer read")
            job = next(self.ids)
            data = wire.encode((job, name, kwargs))  # here: a job that cannot be pickled raises to the caller
            self.futures[job] = future
            self.outbox.put(data)
        return future

    def _write(self) -> None:
        try:
            while (data := self.outbox.get()) is not None:
                self.proc.stdin.write(data)
                self.proc.stdin.flush()
            self.proc.stdin.close()
        except (OSError, ValueError):
            self._fail_pending()

    def _fail_pending(self) -> None:
        """What the helper still had is drawn here, and nothing more is handed to it."""
        with self.write_lock:
            pending, self.futures = self.futures, {}
            self.closed = True
        for future in pending.values():
            if not future.done():
                future.set_exception(HelperGone())

    def _read(self) -> None:
        try:
            while True:
                message = wire.receive(self.proc.stdout)
                if message is None:
                    break
                job, ok, value = message
                with self.write_lock:
                    future = self.futures.pop(job, None)
                if future is not None and not future.done():
                    future.set_result(value) if ok else future.set_exception(value)
        except BaseException:  # noqa: BLE001, S110  (whatever ends the reader, no picture waits forever)
            pass
        finally:
            # the helper ended, or its answers cannot be read
            self._fail_pending()

    def close(self, wait: float = 10.0) -> None:
        """Its stdin closed once the jobs handed are written: it ends when its pictures are done;
        killed if it takes over `wait` s (which also ends a write it blocks)."""
        self.outbox.put(None)
        try:
            self.proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class HelperGone(Exception):
    """The picture helper ended before it answered."""


def start() -> None:
    """Start the helper (once per process), so that it is warm when the run ends; nothing waits
    for it here."""
    global _helper, _unusable
    with _lock:
        if _helper is not None or _unusable:
            return
        try:
            _helper = _Helper()
        except (OSError, ValueError, subprocess.SubprocessError):
            _unusable = True
            return
        atexit.register(_stop)


def _stop(wait: float = 10.0) -> None:
    global _helper
    with _lock:
        helper, _helper = _helper, None
    if helper is not None:
        helper.close(wait)


def _give_up() -> None:
    """No helper from now on in this process: the one there is ended at once."""
    global _unusable
    with _lock:
        _unusable = True
    _stop(wait=0.0)


class Picture:
    """A picture being drawn: result() waits for it and returns what the picture function
    returned (its layout), or raises what it raised."""

    def __init__(self, name: str, kwargs: dict, future: Future | None):
        self.name, self.kwargs, self._future = name, kwargs, future

    def result(self):
        if self._future is not None:
            try:
                return self._future.result(timeout=PATIENCE)
            except HelperGone:
                _give_up()
            except TimeoutError:  # a helper that neither answers nor ends: not waited for again
                _give_up()
            except wire.RedrawHere:
                pass
        return wire.draw(self.name, self.kwargs)


def draw(name: str, **kwargs) -> Picture:
    """pictures.<name>(**kwargs), handed to the helper when there is one, else drawn by result().
    Paths are made absolute here: the helper's working folder is where it started, not this
    process's now."""
    kwargs = {key: Path(value).absolute() if isinstance(value, Path) else value for key, value in kwargs.items()}
    start()
    with _lock:
        helper = _helper
    if helper is not None:
        try:
            return Picture(name, kwargs, helper.submit(name, kwargs))
        except (pickle.PicklingError, TypeError, AttributeError):  # a job that cannot travel: drawn here
            pass
        except (OSError, ValueError):  # its pipes failed: it died
            _give_up()
    return Picture(name, kwargs, None)


def drawn_by_helper() -> bool:
    """Whether pictures go to the helper process in this process (for tests)."""
    with _lock:
        return _helper is not None and _helper.proc.poll() is None
