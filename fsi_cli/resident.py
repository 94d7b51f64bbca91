"""One FreeFem++ process for all the steps of a run (run.resident): the mesh step, then every
fluid and structure step.

The process runs scripts/resident.edp in the run's work/ folder. fsi hands it one step at a
time as a line on its standard input ("mesh 0", "fluid K", "structure K", K as the per-step
scripts' -k K) and waits for the line "fsi-done NAME K" on its standard output; what it prints
before that goes to the step's own log. The step reads and writes the same files of work/ as the
per-step scripts, and fsi reads them as untrusted input as it does after a per-step run.

A step keeps the guarantees freefem.start_script gives: an argv list without a shell, the checked
plugin folder (resident.edp loads plugins by absolute path, FF_LOADPATH from FreeFem.environment),
its own session registered with the children an interrupt kills, a parent-death signal, a timeout,
one log per step, and a FreeFemError naming the step with the log's last lines when the process
dies, hangs past the step timeout, or answers anything but the expected line (it is then killed,
and the next step, or a --resume, starts a new process).
"""

from __future__ import annotations

import os
import queue
import subprocess
import threading
import time
from pathlib import Path

from . import freefem, protocol
from .errors import FreeFemError

STEPS = protocol.RESIDENT_STEPS
MAX_LINE = 1 << 16  # a line without an end is read in pieces: a process printing garbage cannot fill memory
QUIT_SECONDS = 30.0  # how long a process that was asked to quit may take before it is killed


def _reader(stream, lines: queue.Queue) -> None:
    # the only user of the stream: closing it from another thread would wait on its lock for a read
    # that ends only at the process's end of output
    try:
        for raw in iter(lambda: stream.readline(MAX_LINE), b""):
            lines.put(raw)
    finally:
        lines.put(None)
        stream.close()


class Resident:
    """The resident FreeFem++ process of one run, started at its first step (the mesh step; the
    first fluid step of a resumed run, whose meshes are in work/ already)."""

    def __init__(self, ff: freefem.FreeFem, script: Path, cwd: Path, timeout: float | None = 600.0,
                 threads: int | None = None):
        self.ff, self.script, self.cwd, self.timeout, self.threads = ff, Path(script), Path(cwd), timeout, threads
        self.proc: subprocess.Popen | None = None
        self.lines: queue.Queue = queue.Queue()

    # -------------------------------------------------------------- the process
    def argv(self) -> list[str]:
        return [self.ff.executable, "-nw", "-v", "0", str(self.script.resolve())]

    def _start(self, label: str, log_file: Path) -> None:
        if freefem.stopping():
            raise KeyboardInterrupt
        try:
            proc = subprocess.Popen(
                self.argv(), cwd=self.cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                env=self.ff.environment(self.threads), start_new_session=True,
                preexec_fn=freefem.die_with_parent(os.getpid()),
            )
        except OSError as exc:
            raise FreeFemError(f"{label}: cannot start {self.ff.executable}: {exc}", log_file) from None
        freefem.register_child(proc)
        self.proc, self.lines = proc, queue.Queue()
        threading.Thread(target=_reader, args=(proc.stdout, self.lines), daemon=True).start()

    def kill(self) -> None:
        """End the process now (a fault, an interrupt): the next step starts a new one."""
        proc, self.proc = self.proc, None
        if proc is not None:
            freefem.kill_child(proc)
            freefem.unregister_child(proc)
            try:
                proc.stdin.close()
            except OSError:
                pass

    def close(self) -> None:
        """Ask the process to quit; kill it if it does not within QUIT_SECONDS."""
        proc = self.proc
        if proc is None:
            return
        try:
            proc.stdin.write(f"{protocol.RESIDENT_QUIT}\n".encode())
            proc.stdin.close()
            proc.wait(timeout=QUIT_SECONDS)
        except (OSError, subprocess.TimeoutExpired):
            pass
        finally:
            self.kill()

    # -------------------------------------------------------------- one step
    def step(self, name: str, k: int, log_file: Path, label: str) -> float:
        """Run step `name` with index k in the process (started first if there is none); its
        seconds, or FreeFemError naming `label` (KeyboardInterrupt when an interrupt ended it)."""
        return self.begin(name, k, log_file, label).wait()

    def begin(self, name: str, k: int, log_file: Path, label: str) -> "Pending":
        """Hand the process step `name` (started first if there is none) and return at once: the
        mesh step runs so while the run's modules load. Pending.wait() waits for its answer."""
        log_file = Path(log_file)
        log_file.parent.mkdir(parents=True, exist_ok=True)
        try:
            log_file.unlink()  # a new file, never one linked from outside the run
        except FileNotFoundError:
            pass
        start = time.perf_counter()
        log = open(os.open(log_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644), "wb")
        try:
            if self.proc is None:
                self._start(label, log_file)
                log.write(("$ " + " ".join(self.argv()) + "\n").encode())
            log.write(f"> {name} {k}\n".encode())
            log.flush()
            try:
                self.proc.stdin.write(f"{name} {k}\n".encode())
                self.proc.stdin.flush()
            except OSError:
                pass  # the process is gone: its end of output, read by wait(), says how
        except BaseException:
            log.close()
            self.kill()
            raise
        return Pending(self, protocol.resident_answer(name, k), log, log_file, label, start)

    def _answer(self, expected: str, log, log_file: Path, label: str, start: float) -> None:
        timeout = self.timeout if self.timeout is not None and self.timeout <= freefem.MAX_TIMER_SECONDS else None
        while True:
            wait = None if timeout is None else max(0.0, start + timeout - time.perf_counter())
            try:
                raw = self.lines.get(timeout=wait)
            except queue.Empty:
                log.flush()
                self.kill()
                raise FreeFemError(f"{label}: FreeFem++ still running after the step timeout of {timeout:g} s, "
                                   "killed", log_file, freefem.tail(log_file)) from None
            if raw is None:
                log.flush()
                self._ended(label, log_file)
            line = raw.decode(errors="replace").rstrip("\r\n")
            if line.startswith(protocol.RESIDENT_PREFIX):
                if line == expected:
                    return
                log.write(raw)
                log.flush()
                self.kill()
                raise FreeFemError(f"{label}: the resident FreeFem++ answered {line[:80]!r} instead of {expected!r}, "
                                   "killed", log_file, freefem.tail(log_file))
            log.write(raw)

    def _ended(self, label: str, log_file: Path) -> None:
        """The process closed its output before answering: raise what its end means."""
        proc = self.proc
        try:
            code = proc.wait(timeout=QUIT_SECONDS)
        except subprocess.TimeoutExpired:  # its output closed, the process alive: end it
            self.kill()
            code = proc.wait()
        self.kill()
        if code != 0 and freefem.stopping():
            raise KeyboardInterrupt
        how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
        if code == 0:
            how = "it ended without answering"
        if freefem.disk_full(self.cwd):
            raise freefem.full_disk_error(self.cwd, f"{label}: FreeFem++ failed ({how}) writing or reading there")
        raise FreeFemError(f"{label}: FreeFem++ failed ({how})", log_file, freefem.tail(log_file))


class Pending:
    """A step handed to the resident process and not yet answered; waited for as freefem.Started is."""

    def __init__(self, owner: Resident, expected: str, log, log_file: Path, label: str, start: float):
        self.owner, self.expected, self.log, self.log_file, self.label, self.start = (
            owner, expected, log, log_file, label, start)

    def wait(self) -> float:
        """The step's seconds once the process answered; FreeFemError naming it otherwise."""
        with self.log:
            try:
                self.owner._answer(self.expected, self.log, self.log_file, self.label, self.start)
            except BaseException:
                self.owner.kill()  # a fault, Ctrl-C or any error: no process is left in an unknown state
                raise
        return time.perf_counter() - self.start

    def kill(self) -> None:
        """The run will not wait for the step: end the process."""
        self.log.close()
        self.owner.kill()
