"""Typed errors of the core. The CLI maps each to its exit code."""

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_NOT_CONVERGED = 3
EXIT_FREEFEM = 4
EXIT_IO = 5
EXIT_INVALID = 6  # converged, but a validity check failed: not the answer the case asks for (fsi_cli/validity.py)
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it; SIGTERM ends a run the same way
EXIT_INTERNAL = 1  # a bug of fsi's: the message says so


class FsiError(Exception):
    """Base class: every error the core raises on purpose."""

    exit_code = 1


def _one_line(text: str) -> str:
    text = str(text)
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in text)


class CaseError(FsiError):
    """The case file or a command-line argument is invalid (nothing was written)."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, key: str, reason: str, source: str | None = None):
        # a key or a reason may quote the input (a user's boundary name, a file name): escaped, so
        # the error stays one line and nothing in it can move a terminal's cursor
        self.key = _one_line(key)
        self.reason = _one_line(reason)
        self.source = None if source is None else _one_line(source)
        key, reason, source = self.key, self.reason, self.source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: {reason}" if key else f"{where}{reason}")


class FreeFemError(FsiError):
    """FreeFem++ is missing, its plugins are missing, or a step failed."""

    exit_code = EXIT_FREEFEM

    def __init__(self, message: str, log_file=None, log_tail: str = ""):
        self.log_file = log_file
        self.log_tail = log_tail
        text = message
        if log_file is not None:
            text += f" (log: {log_file})"
        if log_tail:
            text += "\n--- last lines of the log ---\n" + log_tail
        super().__init__(text)


class FieldFileError(FreeFemError):
    """A field file written by FreeFem++ is missing, truncated or malformed."""


class NonFiniteFieldError(FieldFileError):
    """A field computed by FreeFem++ holds NaN or infinity: the iteration diverged."""


class IOFailure(FsiError):
    """A file or folder fsi must write (or clear) cannot be: a read-only folder, a full disk
    (ENOSPC), a file over the size limit (EFBIG), a name the file system refuses.

    Exit code 5 (EXIT_IO): the case was fine, the machine refused. The message is
    ``cannot write PATH: reason``; what was written before stays, and a run's summary.json
    says ``io_failed`` when it could still be written.
    """

    exit_code = EXIT_IO

    def __init__(self, path, reason: str, action: str = "write"):
        self.path = path
        self.reason = reason
        super().__init__(f"cannot {action} {path}: {reason}")

    @classmethod
    def from_os(cls, exc: OSError, path, action: str = "write") -> "IOFailure":
        return cls(path, exc.strerror or str(exc), action)
