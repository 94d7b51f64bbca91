"""What the shell completes for --set and --vary: the key paths a case really has, walked from
the schema (case/schema.py), and the choices of a key that has a fixed set of values.

A table of named entries (fluid.boundary, probes, constants) completes by the names the case
file gives it (the sides of the box for fluid.boundary), never by the entry's own keys; an array
of tables (geometry.holes) by index and by name, as case/paths.py reads them. No click here: the
command line hands in what was typed and the case file's parsed data."""

from __future__ import annotations

import types
import typing
from typing import Any, Iterator, Literal

from pydantic import BaseModel

from .case.types import SIDES


def _parts(annotation) -> list:
    """The alternatives of an annotation, Annotated and Optional unwrapped."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _parts(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return [p for a in typing.get_args(annotation) if a is not type(None) for p in _parts(a)]
    return [annotation]


def _model(annotation):
    return next((a for a in _parts(annotation) if isinstance(a, type) and issubclass(a, BaseModel)), None)


def choices(annotation) -> list[str]:
    """The values a key may take when they are a fixed set (a Literal, a flag), as a file writes them."""
    out: list[str] = []
    for part in _parts(annotation):
        if typing.get_origin(part) is Literal:
            out += [str(v) for v in typing.get_args(part)]
        elif part is bool:
            out += ["true", "false"]
    return out


def _names(data: Any, path: str) -> list[str]:
    """The entries the case file gives the table or array at `path`: names (and indices of an array)."""
    node = data
    for part in path.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    if isinstance(node, dict):
        return [k for k in node if isinstance(k, str)]
    if isinstance(node, list):
        return [str(i) for i in range(len(node))] + [e["name"] for e in node
                                                     if isinstance(e, dict) and isinstance(e.get("name"), str)]
    return []


def leaves(model: type[BaseModel], data: dict, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(key path, annotation) of every value a case can be given, entries of tables and arrays
    by the names `data` (the parsed case file) gives them."""
    for name, field in model.model_fields.items():
        path = f"{prefix}{name}"
        annotation = field.annotation
        inner = _model(annotation)
        array = next((typing.get_args(p)[0] for p in _parts(annotation) if typing.get_origin(p) is list), None)
        table = next((typing.get_args(p)[1] for p in _parts(annotation) if typing.get_origin(p) is dict), None)
        if array is not None and _model(array) is not None:  # an array of tables: the file's entries only
            for entry in dict.fromkeys(_names(data, path)):
                yield from leaves(_model(array), data, f"{path}.{entry}.")
        elif table is not None:  # a table of named entries
            entries = _names(data, path) + (list(SIDES) if path == "fluid.boundary" else [])
            for entry in dict.fromkeys(entries):
                if _model(table) is not None:
                    yield from leaves(_model(table), data, f"{path}.{entry}.")
                else:
                    yield f"{path}.{entry}", table
        elif inner is not None:
            yield from leaves(inner, data, f"{path}.")
        else:
            yield path, annotation


def complete(model: type[BaseModel], data: dict, incomplete: str, many: bool = False) -> list[str]:
    """Completions of `incomplete`: `key=` for the keys it begins, and once a key is typed with
    its `=`, `key=value` for each of its fixed choices (`many`: after the last comma, as --vary's
    V1,V2,... lists them)."""
    found = dict(leaves(model, data))
    key, equals, typed = incomplete.partition("=")
    if not equals:
        return [f"{k}=" for k in found if k.startswith(incomplete)]
    if key not in found:
        return []
    done, _, current = typed.rpartition(",") if many else ("", "", typed)
    head = f"{key}={done}{',' if done else ''}"
    return [head + value for value in choices(found[key]) if value.startswith(current)]
