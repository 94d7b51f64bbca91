"""Typed errors of the core. The CLI maps each to its exit code."""

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_NOT_CONVERGED = 3
EXIT_FREEFEM = 4
EXIT_IO = 5
EXIT_INVALID = 6  # converged, but a validity check failed: not the answer the case asks for (fsi_cli/validity.py)
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it; SIGTERM ends a run the same way
EXIT_INTERNAL = 1  # a bug of fsi's: the message says so


# what each exit code means, the one source of every command's "Exit codes:" help (cli.py): a
# command that does not iterate lists the ones it can give, with its own words where they differ
EXIT_MEANINGS = {
    EXIT_OK: "converged (every run or point of the command)",
    EXIT_INTERNAL: "internal error: a bug of fsi's (rerun with --debug for the traceback)",
    EXIT_BAD_INPUT: "bad case file or arguments; nothing was written",
    EXIT_NOT_CONVERGED: 'not converged within the maximum iterations, or diverged; results are still written, with '
                        '"converged": false in summary.json',
    EXIT_FREEFEM: "FreeFem++ missing or failed; the message names the log file and shows its last lines",
    EXIT_IO: "a file or folder could not be written (read-only, full disk); the message names it",
    EXIT_INVALID: 'converged, but a validity check failed (status "converged_invalid"): not the answer the case asks '
                  "for; the check names the key to change (--accept-invalid exits 0 for such runs)",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C, SIGTERM, SIGHUP): children ended, finished results kept; continue a run "
                      "with fsi run --resume DIR",
}


def exit_codes(only=None, **own: str) -> list[tuple[int, str]]:
    """(code, meaning) for a command's help: `only` the codes it can give (default: all), `own`
    its words for some of them, keyed by the constant's name without EXIT_ (ok="...")."""
    names = {value: name.removeprefix("EXIT_").lower() for name, value in globals().items()
             if name.startswith("EXIT_") and isinstance(value, int)}
    codes = sorted(EXIT_MEANINGS, key=lambda c: (c == EXIT_INTERNAL, c)) if only is None else only
    return [(c, own.get(names[c], EXIT_MEANINGS[c])) for c in codes]


class FsiError(Exception):
    """Base class: every error the core raises on purpose."""

    exit_code = 1


# fsi's own messages use this one symbol beyond ASCII; any other non-ASCII character comes from
# the input and is shown escaped, so that a Cyrillic "\u0435" cannot pass for the "e" of "left"
_OWN_SYMBOLS = frozenset("\u00b1")
KEY_LIMIT, SOURCE_LIMIT, REASON_LIMIT = 120, 240, 480
ELLIPSIS = "..."


def _one_line(text, limit: int = REASON_LIMIT, middle: bool = False) -> str:
    """Foreign text made safe for one terminal line: control characters, invisible and non-ASCII
    characters escaped, and at most `limit` characters (a key as long as the case file would
    otherwise be a line as long). `middle` keeps both ends of a key path, whose tail names the
    failing part."""
    text = str(text)
    if not (text.isascii() and text.isprintable()):
        text = "".join(ch if (ch.isascii() and ch.isprintable()) or ch in _OWN_SYMBOLS else ascii(ch)[1:-1]
                       for ch in text)
    if len(text) <= limit:
        return text
    if middle:
        head = (limit - len(ELLIPSIS)) * 2 // 3
        return text[:head] + ELLIPSIS + text[len(text) - (limit - len(ELLIPSIS) - head):]
    return text[: limit - len(ELLIPSIS)] + ELLIPSIS


def one_line(text, limit: int = REASON_LIMIT) -> str:
    """_one_line for the other modules (the CLI's internal-error line, meshfiles' quotes)."""
    return _one_line(text, limit)


class CaseError(FsiError):
    """The case file or a command-line argument is invalid (nothing was written)."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, key: str, reason: str, source: str | None = None, more: tuple = ()):
        # a key or a reason may quote the input (a user's boundary name, a file name): escaped, so
        # the error stays one line and nothing in it can move a terminal's cursor
        self.key = _one_line(key, KEY_LIMIT, middle=True)
        self.reason = _one_line(reason)
        self.source = None if source is None else _one_line(source, SOURCE_LIMIT, middle=True)
        # every problem found, this one first, as (key, reason): a file with three mistakes is
        # fixed in one round, not three; each is a line of its own after the first
        self.problems = [(self.key, self.reason)] + [(_one_line(k, KEY_LIMIT, middle=True), _one_line(r))
                                                     for k, r in more]
        super().__init__("\n".join(self.line(k, r) for k, r in self.problems))

    def line(self, key: str, reason: str) -> str:
        where = f"{self.source}: " if self.source else ""
        return f"{where}{key}: {reason}" if key else f"{where}{reason}"

    def with_source(self, source: str | None) -> "CaseError":
        """The same problems, said of `source` (the file or option they came from)."""
        return CaseError(self.key, self.reason, source, tuple(self.problems[1:]))


class FreeFemError(FsiError):
    """FreeFem++ is missing, its plugins are missing, or a step failed."""

    exit_code = EXIT_FREEFEM

    def __init__(self, message: str, log_file=None, log_tail: str = ""):
        self.log_file = log_file
        # the log is FreeFem++'s output, which a script can fill with anything: each line escaped
        # and bounded like the first
        self.log_tail = "\n".join(_one_line(line, 200) for line in str(log_tail).splitlines())
        text = _one_line(message) + (f" (log: {_one_line(log_file, SOURCE_LIMIT, middle=True)})"
                                     if log_file is not None else "")
        if self.log_tail:
            text += "\n--- last lines of the log ---\n" + self.log_tail
        super().__init__(text)


class MesherError(FreeFemError):
    """gmsh, which meshes a 3D scene in a child process, is missing or failed (exit code 4 like
    FreeFem++: a tool fsi drives)."""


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
        self.reason = _one_line(reason)
        super().__init__(f"cannot {action} {_one_line(path, SOURCE_LIMIT, middle=True)}: {self.reason}")

    @classmethod
    def from_os(cls, exc: OSError, path, action: str = "write") -> "IOFailure":
        return cls(path, exc.strerror or str(exc), action)
