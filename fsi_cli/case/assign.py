"""`key.path=value` and `key.path=v1,v2,...` from the command line: one parser for --set and --vary."""

from __future__ import annotations

import tomllib
from typing import Any

from ..errors import CaseError
from .loading import MAX_CASE_BYTES
from .paths import split_key


def parse_assignment(text: str, option: str = "--set") -> tuple[str, Any]:
    """`key.path=value` from the command line (the path as case/paths.py reads it); the value is read as a TOML value
    (numbers, booleans, arrays, quoted strings) or else taken as a bare string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise CaseError(option, f"{text[:60]!r} is not key.path=value")
    if split_key(key) is None:
        raise CaseError(option, f"{key[:60]!r} is not a dotted key path (names, and an array's entries "
                                "by name, by index or as [index])")
    return key, parse_value(raw, option)


def parse_value(raw: str, option: str = "--set") -> Any:
    """A command-line value as TOML (1e-3, true, [1, 2], "text"), or else the bare string."""
    if len(raw) > MAX_CASE_BYTES:
        raise CaseError(option, "value too long")
    try:
        return tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return raw.strip()
    except RecursionError:
        raise CaseError(option, "value nested too deeply") from None


def parse_values(text: str, option: str = "--vary") -> tuple[str, list]:
    """`key.path=v1,v2,...`: each value read as parse_value reads one (so arrays and quoted
    strings may hold commas); at least one value."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise CaseError(option, f"{text[:60]!r} is not key.path=v1,v2,...")
    parse_assignment(f"{key}=0", option)  # the key's grammar, checked once
    values = [parse_value(v, option) for v in split_values(raw)]
    if not values:
        raise CaseError(option, f"{key}: give at least one value")
    return key, values


def split_values(raw: str) -> list[str]:
    """Split v1,v2,... at the commas outside brackets and quotes."""
    parts, depth, quote, current = [], 0, None, ""
    for ch in raw:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0 and quote is None:
            parts.append(current)
            current = ""
        else:
            current += ch
    parts.append(current)
    return [p.strip() for p in parts if p.strip()]
