"""Finding and running FreeFem++. (About 300 lines: the runner, the child registry interrupts use
and the plugin search belong together; each is short.)

One function runs one script: an argv list, no shell, a timeout, one log
file per call, and on failure an exception carrying the log's last lines.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import os
import shutil
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from .errors import FreeFemError, IOFailure

PLUGINS = ("iovtk", "gmsh", "medit", "MUMPS_seq", "bfstream")
_PLUGIN_GLOBS = (
    "/usr/lib/freefem++",
    "/usr/lib/*/freefem++",
    "/usr/local/lib/ff++/*/lib",
    "/usr/lib/ff++/*/lib",
)
TAIL_LINES = 15
# threading.Timer cannot wait longer than the C clock allows (1e300 s raises OverflowError in the
# timer thread, leaving the step unguarded): a timeout beyond 1e7 s (four months) means none
MAX_TIMER_SECONDS = 1e7


GLIBC_TUNABLES = "glibc.malloc.hugetlb=1:glibc.malloc.top_pad=268435456"


@dataclass(frozen=True)
class FreeFem:
    executable: str
    plugin_dir: str | None

    def environment(self, threads: int | None = None) -> dict[str, str]:
        env = dict(os.environ)
        if self.plugin_dir:
            env["FF_LOADPATH"] = self.plugin_dir
        # A fluid step faults in hundreds of MB (assembly, MUMPS): glibc backing its heap with
        # transparent huge pages and growing it in large steps cuts the page faults tenfold and
        # takes 8% off the step (measured on the 34k-triangle mesh). A user's own setting stands.
        env.setdefault("GLIBC_TUNABLES", GLIBC_TUNABLES)
        if threads is not None:
            for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                env[var] = str(threads)
        return env


def find_executable() -> str:
    explicit = os.environ.get("FREEFEM")
    if explicit:
        path = shutil.which(explicit) or (explicit if os.access(explicit, os.X_OK) else None)
        if not path:
            raise FreeFemError(f"FREEFEM is set to {explicit!r}, which is not an executable file")
        return path
    for name in ("FreeFem++", "FreeFem++-nw"):
        path = shutil.which(name)
        if path:
            return path
    raise FreeFemError(
        "FreeFem++ not found: install it (as root: apt-get install -y freefem++ libfreefem++), "
        "or set FREEFEM to its path"
    )


def _has_plugins(folder: str) -> bool:
    return os.path.isfile(os.path.join(folder, "iovtk.so"))


def find_plugin_dir() -> str | None:
    """The folder holding iovtk.so (the non-MPI one), or None."""
    explicit = os.environ.get("FF_LOADPATH")
    if explicit:
        for part in explicit.split(":"):
            if part and _has_plugins(part):
                return part
    # the usual places first: asking dpkg costs a subprocess on every run
    for pattern in _PLUGIN_GLOBS:
        for folder in sorted(glob.glob(pattern)):
            if _has_plugins(folder):
                return folder
    if shutil.which("dpkg"):
        try:
            listing = subprocess.run(
                ["dpkg", "-L", "libfreefem++"], capture_output=True, text=True, timeout=20, check=False
            ).stdout
        except (OSError, subprocess.SubprocessError):
            listing = ""
        for line in listing.splitlines():
            if line.endswith("/iovtk.so") and "/mpi/" not in line:
                return os.path.dirname(line)
    return None


def locate() -> FreeFem:
    return FreeFem(find_executable(), find_plugin_dir())


def tail(path: Path, lines: int = TAIL_LINES) -> str:
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.rstrip().splitlines()[-lines:])


# ------------------------------------------------------------------ live children
# Every FreeFem++ child runs in its own session (a terminal's Ctrl-C must reach fsi, which then
# decides), so nothing ends them when fsi stops but fsi itself: an interrupt kills every group in
# this registry. While stopping, no new child starts: a point's thread between two steps would
# otherwise start the next one after the kill.
_children_lock = threading.Lock()
_children: dict[int, subprocess.Popen] = {}
_stopping = False


def stop_children() -> int:
    """SIGKILL every live FreeFem++ child (its whole process group) and refuse new ones until
    allow_children(); the steps so ended raise KeyboardInterrupt. Returns how many were killed."""
    global _stopping
    with _children_lock:
        _stopping = True
        # under the lock: a registered child is not yet unregistered, so its pid is not reused
        for proc in _children.values():
            _kill(proc, wait=False)
        return len(_children)


def allow_children() -> None:
    global _stopping
    with _children_lock:
        _stopping = False


def live_children() -> list[int]:
    with _children_lock:
        return list(_children)


def _register(proc: subprocess.Popen) -> None:
    # under the lock, so that stop_children either sees this child or it sees the stop
    with _children_lock:
        _children[proc.pid] = proc
        stopping = _stopping
    if stopping:
        _kill(proc, wait=False)


def _unregister(proc: subprocess.Popen) -> None:
    with _children_lock:
        _children.pop(proc.pid, None)


def _libc_prctl():
    # glibc's soname first: ctypes.util.find_library runs /sbin/ldconfig, a process per start
    for name in (lambda: "libc.so.6", lambda: ctypes.util.find_library("c")):
        try:
            prctl = ctypes.CDLL(name(), use_errno=True).prctl
            break
        except (OSError, AttributeError, TypeError):
            continue
    else:
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    return prctl


_PRCTL = _libc_prctl() if os.uname().sysname == "Linux" else None
PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int):
    """A preexec_fn: the child gets SIGKILL when fsi dies, even by SIGKILL, which no handler of
    ours sees. PDEATHSIG fires when the *thread* that forked the child ends, not the process: that
    thread is the one blocked in run_script's wait for this very child, so it outlives it unless
    fsi itself dies. The setting survives exec (FreeFem++ is not setuid)."""
    if _PRCTL is None:
        return None
    prctl = _PRCTL
    kill, getppid, exit_ = int(signal.SIGKILL), os.getppid, os._exit

    def child() -> None:
        # between fork and exec, in a copy of a threaded process: only calls resolved beforehand
        prctl(PR_SET_PDEATHSIG, kill, 0, 0, 0)
        if getppid() != parent:  # fsi died before the prctl took effect: nobody would kill us
            exit_(1)

    return child


class Started:
    """A FreeFem++ step that is running: wait() for its seconds (or its FreeFemError), kill() to
    end it. Between the two the caller may do other work: the child is registered, so an interrupt
    ends it, and its timeout runs."""

    def __init__(self, proc: subprocess.Popen, log_file: Path, label: str, timeout: float | None, start: float,
                 cwd: Path | None = None):
        self.proc, self.log_file, self.label, self.timeout, self.start = proc, log_file, label, timeout, start
        self.cwd = cwd
        self._timed_out = threading.Event()
        self._timer = None
        # a timer kills a hung child; the wait itself blocks in waitpid (Popen.wait(timeout) polls
        # with sleeps of up to 50 ms, which every one of the many short steps would pay)
        if timeout is not None and timeout <= MAX_TIMER_SECONDS:
            self._timer = threading.Timer(timeout, self._expire)
            self._timer.daemon = True
            self._timer.start()

    def _expire(self) -> None:
        self._timed_out.set()
        _kill(self.proc, wait=False)

    def _done(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        _unregister(self.proc)

    def kill(self) -> None:
        _kill(self.proc)
        self._done()

    def wait(self) -> float:
        try:
            code = self.proc.wait()
        except BaseException:
            _kill(self.proc)  # Ctrl-C or any error here must not leave a FreeFem++ child behind
            raise
        finally:
            self._done()
        if code != 0 and _stopping:
            raise KeyboardInterrupt
        if self._timed_out.is_set():
            raise FreeFemError(f"{self.label}: FreeFem++ still running after the step timeout of {self.timeout:g} s, "
                               "killed", self.log_file, tail(self.log_file))
        seconds = time.perf_counter() - self.start
        if code != 0:
            how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
            if self.cwd is not None and disk_full(self.cwd):
                raise full_disk_error(self.cwd, f"{self.label}: FreeFem++ failed ({how}) writing or reading there")
            raise FreeFemError(f"{self.label}: FreeFem++ failed ({how})", self.log_file, tail(self.log_file))
        return seconds


FULL_BYTES = 256 << 10  # free space below which a file system counts as full: a failed write leaves less than its buffer


def disk_full(folder: Path) -> bool:
    """Whether the file system holding `folder` is out of space or inodes: FreeFem++ does not
    check its writes, so a full disk shows only as an output that is empty or short, or as a
    step that fails reading one."""
    try:
        st = os.statvfs(folder)
    except (OSError, ValueError):
        return False
    return st.f_bavail * st.f_frsize < FULL_BYTES or (st.f_files > 0 and st.f_favail == 0)


def full_disk_error(path: Path, what: str) -> IOFailure:
    return IOFailure(path, f"No space left on device ({what}, and its file system is full)")


def start_script(
    ff: FreeFem,
    script: Path,
    cwd: Path,
    log_file: Path,
    args: list[str] = (),
    timeout: float | None = 600.0,
    step: str = "",
    threads: int | None = None,
) -> Started:
    """Start one FreeFEM script, its output into `log_file`; raise FreeFemError if it cannot start,
    KeyboardInterrupt if stop_children() refuses new children. A timeout of None, NaN or above
    MAX_TIMER_SECONDS is none."""
    argv = [ff.executable, "-nw", "-v", "0", str(Path(script).resolve()), *args]
    log_file = Path(log_file)
    log_file.parent.mkdir(parents=True, exist_ok=True)
    label = step or Path(script).name
    if _stopping:
        raise KeyboardInterrupt
    start = time.perf_counter()
    # never through a link planted in the run folder: its target is not ours to overwrite
    with open(os.open(log_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644), "wb") as log:
        log.write(("$ " + " ".join(argv) + "\n").encode())
        log.flush()
        try:
            proc = subprocess.Popen(
                argv, cwd=cwd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env=ff.environment(threads), start_new_session=True, preexec_fn=_die_with_parent(os.getpid()),
            )
        except OSError as exc:
            raise FreeFemError(f"{label}: cannot start {ff.executable}: {exc}", log_file) from None
    _register(proc)
    return Started(proc, log_file, label, timeout, start, Path(cwd))


def run_script(ff: FreeFem, script: Path, cwd: Path, log_file: Path, args: list[str] = (),
               timeout: float | None = 600.0, step: str = "", threads: int | None = None) -> float:
    """Run one FreeFEM script; return its wall time in seconds, or raise FreeFemError (and
    KeyboardInterrupt when stop_children() ended the step or refuses to start it: the run is
    interrupted, not failed)."""
    return start_script(ff, script, cwd, log_file, args, timeout, step, threads).wait()


def _kill(proc: subprocess.Popen, wait: bool = True) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    if wait:
        proc.wait()


def blas_library() -> str | None:
    """The BLAS that MUMPS (and so every fluid solve) runs on, as the dynamic linker resolves it."""
    for folder in sorted(Path("/usr/lib").glob("*-linux-gnu")) + [Path("/usr/lib64"), Path("/usr/lib")]:
        lib = folder / "libblas.so.3"
        if lib.exists():
            return str(lib.resolve())
    return None


def probe(ff: FreeFem, workdir: Path) -> dict:
    """Version and plugin availability, for `fsi doctor`."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    report = {"executable": ff.executable, "plugin_dir": ff.plugin_dir, "version": None, "plugins": {},
              "blas": blas_library()}
    script = workdir / "version.edp"
    script.write_text('cout << "FFVERSION " << version << endl;\n')
    try:
        run_script(ff, script, workdir, workdir / "version.log", timeout=60, step="version")
        for line in (workdir / "version.log").read_text(errors="replace").splitlines():
            if line.startswith("FFVERSION"):
                report["version"] = line.split()[1]
    except FreeFemError as exc:
        report["error"] = str(exc)
    for name in PLUGINS:
        script = workdir / f"load_{name}.edp"
        script.write_text(f'load "{name}"\ncout << "LOADED" << endl;\n')
        try:
            run_script(ff, script, workdir, workdir / f"load_{name}.log", timeout=60, step=f"load {name}")
            report["plugins"][name] = "LOADED" in (workdir / f"load_{name}.log").read_text(errors="replace")
        except FreeFemError:
            report["plugins"][name] = False
    return report
