"""The picture helper's process (`python -m fsi_cli.picture_worker`), and the wire both ends share.

Run as a program, it imports matplotlib and draws a first text (its fonts load once, here), then
reads jobs (job id, picture function, its arguments) on stdin and draws each in a fork of itself,
so that a run's pictures are drawn side by side; each fork writes its answer (job id, ok, the
function's result or exception) on stdout in one write no larger than a pipe's atomic size, so
answers never interleave. It ignores Ctrl-C and ends when its stdin closes. picture_pool is the
fsi side.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import struct
import sys

_LENGTH = struct.Struct("<Q")
ATOMIC = 4096  # PIPE_BUF on Linux: a write to a pipe of at most this many bytes is never split


class RedrawHere(Exception):
    """The helper could not send this picture's answer: fsi draws it itself."""


def encode(message) -> bytes:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return _LENGTH.pack(len(data)) + data


def _read_exactly(stream, n: int) -> bytes | None:
    chunks, left = [], n
    while left:
        chunk = stream.read(left)
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def receive(stream):
    """The next message, or None at the end of the stream."""
    head = _read_exactly(stream, _LENGTH.size)
    if head is None:
        return None
    body = _read_exactly(stream, _LENGTH.unpack(head)[0])
    return None if body is None else pickle.loads(body)


def draw(name: str, kwargs: dict):
    from . import pictures

    return getattr(pictures, name)(**kwargs)


def _answer(job: int, name: str, kwargs: dict) -> bytes:
    try:
        message = (job, True, draw(name, kwargs))
    except BaseException as exc:  # noqa: BLE001  (raised again by fsi's result())
        message = (job, False, exc)
    try:
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        pickle.loads(data)  # an exception that pickles but cannot be rebuilt would break fsi's reader
    except Exception:  # noqa: BLE001
        data = b""
    if not data or _LENGTH.size + len(data) > ATOMIC:
        data = pickle.dumps((job, False, RedrawHere()), protocol=pickle.HIGHEST_PROTOCOL)
    return _LENGTH.pack(len(data)) + data


def _warm_up() -> None:
    from .output import _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(1, 1), layout="constrained")
    ax.set_title("fsi")
    ax.set_xlabel("x (m)")
    fig.canvas.draw()
    plt.close(fig)
    from . import pictures  # noqa: F401


def _reap(children: dict[int, int], out: int, block: bool) -> None:
    """Wait for the forks that ended; one that ended without its answer (it failed to write it)
    gets a RedrawHere answer from here, so fsi never waits for it."""
    for pid, job in list(children.items()):
        done, status = os.waitpid(pid, 0 if block else os.WNOHANG)
        if done:
            del children[pid]
            if status != 0:
                data = pickle.dumps((job, False, RedrawHere()), protocol=pickle.HIGHEST_PROTOCOL)
                os.write(out, _LENGTH.pack(len(data)) + data)


def main() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # unbuffered: a buffered reader would read ahead, and select would not see a job it holds
    stdin, out = sys.stdin.buffer.raw, sys.stdout.fileno()
    try:
        _warm_up()
    except Exception:  # noqa: BLE001  (each picture then reports its own failure)
        pass
    children: dict[int, int] = {}
    while True:
        ready, _, _ = select.select([stdin], [], [], 0.5 if children else None)
        _reap(children, out, block=False)
        if not ready:
            continue
        job = receive(stdin)
        if job is None:
            break
        pid = os.fork()
        if pid == 0:
            code = 0
            try:
                os.write(out, _answer(*job))
            except BaseException:  # noqa: BLE001  (answered by _reap instead)
                code = 1
            os._exit(code)
        children[pid] = job[0]
    _reap(children, out, block=True)


if __name__ == "__main__":
    main()
