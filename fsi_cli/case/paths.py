"""Key paths of --set and --vary: `geometry.fluid.mesh_size`, and through arrays of tables
`geometry.holes.cylinder.mesh_size` (the entry whose `name` is cylinder), `geometry.holes.0.mesh_size`
or `geometry.holes[0].mesh_size` (by index, from 0).

A part that is all digits, or a `[n]` after a name, is an index; hole names begin with a letter,
so a part is never both. A name part on an array selects the entry of that `name`."""

from __future__ import annotations

import re
from typing import Any

from ..errors import CaseError
from .types import is_name

_PART = re.compile(r"([A-Za-z][A-Za-z0-9_]{0,63})?((?:\[[0-9]{1,6}\])*)")
_INDEX = re.compile(r"[0-9]{1,6}")

MISSING = object()


def split_key(key: str) -> list[str | int] | None:
    """The parts of a key path (names as str, indices as int), or None when it is not one."""
    parts: list[str | int] = []
    for text in key.split("."):
        if _INDEX.fullmatch(text):
            parts.append(int(text))
            continue
        m = _PART.fullmatch(text)
        if not m or not m.group(1) or not is_name(m.group(1)):
            return None
        parts.append(m.group(1))
        parts.extend(int(i) for i in re.findall(r"\[([0-9]+)\]", m.group(2)))
    return parts if parts and isinstance(parts[0], str) else None


def _shown(parts: list[str | int]) -> str:
    return ".".join(str(p) for p in parts)


def _entry(array: list, part: str | int, where: list, key: str, option: str) -> int:
    """The index in an array of tables that a part selects: an index, or the entry's name."""
    names = [e["name"] for e in array if isinstance(e, dict) and isinstance(e.get("name"), str)]
    listed = f"names: {', '.join(names)}" if names else "its entries have no names"
    if not array:
        raise CaseError(key, f"{_shown(where)} is empty: there is no entry {part!r} to change", option)
    if isinstance(part, int):
        if part >= len(array):
            raise CaseError(key, f"{_shown(where)} has {len(array)} entr{'y' if len(array) == 1 else 'ies'}: "
                                 f"index {part} is out of range (0 to {len(array) - 1}; {listed})", option)
        return part
    for i, e in enumerate(array):
        if isinstance(e, dict) and e.get("name") == part:
            return i
    raise CaseError(key, f"{_shown(where)} has no entry named {part!r} ({listed}; or an index 0 to {len(array) - 1})",
                    option)


def assign(data: dict, key: str, value: Any, option: str) -> None:
    """Set the value at a key path in a case's plain data, making the missing tables on the way
    (as a file may leave out a table whose keys all have defaults); arrays are never grown."""
    parts = split_key(key)
    if parts is None:
        raise CaseError(option, f"{key[:60]!r} is not a key path")
    node: Any = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            part = _entry(node, part, parts[:i], key, option)
            if last:
                node[part] = value
            else:
                node = node[part]
            continue
        if not isinstance(node, dict) or isinstance(part, int):
            raise CaseError(key, f"{_shown(parts[:i]) or 'the case'} is not an array of tables: "
                                 f"{part!r} cannot index it", option)
        if last:
            node[part] = value
        else:
            node = node.setdefault(part, {})
            if not isinstance(node, (dict, list)):
                raise CaseError(key, f"{_shown(parts[: i + 1])} is not a table", option)


def lookup(data: Any, key: str) -> Any:
    """The value at a key path, or MISSING; an array's entries by index or by name."""
    parts = split_key(key)
    if parts is None:
        return MISSING
    for part in parts:
        if isinstance(data, dict) and isinstance(part, str) and part in data:
            data = data[part]
        elif isinstance(data, list) and isinstance(part, int) and part < len(data):
            data = data[part]
        elif isinstance(data, list) and isinstance(part, str):
            found = [e for e in data if isinstance(e, dict) and e.get("name") == part]
            if not found:
                return MISSING
            data = found[0]
        else:
            return MISSING
    return data
