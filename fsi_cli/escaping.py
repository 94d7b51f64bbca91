"""Text that came from a user or from a file read back, made safe for where fsi puts it: a
terminal or log line (control characters escaped, as in errors), a CSV cell (no formula a
spreadsheet would run), a Markdown table cell (no `|` or newline that would split it)."""

from __future__ import annotations

from .errors import _one_line

# what makes a spreadsheet read a cell as a formula (OWASP's list for CSV injection)
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def printable(text) -> str:
    """`text` on one line, every control or unprintable character written as its escape."""
    return _one_line(text)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def csv_cell(value) -> str:
    """A CSV cell: numbers as numbers (every digit, a negative one unquoted), booleans true/false,
    text starting with a formula character behind a single quote."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if value is None:
        return ""
    text = str(value)
    if text.startswith(_FORMULA_START) and not (isinstance(value, int) or _is_number(text.strip())):
        return "'" + text
    return text


def markdown_cell(value) -> str:
    """A cell of a Markdown table: one line, its pipes escaped."""
    return printable(value).replace("|", "\\|")
