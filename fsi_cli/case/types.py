"""The plain names and strict scalar types every table of the schema is built from."""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal, Union

from pydantic import AfterValidator, BaseModel, ConfigDict, Discriminator, Field, PlainSerializer, Tag, ValidationInfo, WrapValidator

from .. import formula as formula_mod


# A plain name: the only user text that may reach a script or a file name. fullmatch, never match
# with "$", which lets a trailing newline through.
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")


SIDES = ("bottom", "right", "top", "left")


# FreeFEM labels of square()/our box borders, side name -> label
SIDE_LABELS = {"bottom": 1, "right": 2, "top": 3, "left": 4}


MAX_TEXT = 200


# Physical values live in [TINY, HUGE] in magnitude: beyond, products such as (1/eps) * E or
# rho * g * L overflow or vanish in FreeFEM's doubles (1e308 moduli, eps = 1e-320 broke runs).
TINY, HUGE = 1e-15, 1e12


def is_name(value) -> bool:
    return isinstance(value, str) and NAME.fullmatch(value) is not None


def _to_formula(value: Any, handler, info: ValidationInfo) -> formula_mod.Formula:
    if isinstance(value, formula_mod.Formula):
        return value
    constants = (info.context or {}).get("constants", {})
    variables = (info.context or {}).get("variables", formula_mod.VARIABLES)  # a 3D case adds z
    try:
        return formula_mod.parse(value, constants, variables)
    except formula_mod.FormulaError as exc:
        shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
        raise ValueError(f"invalid formula {shown}: {exc}") from None


FormulaField = Annotated[
    formula_mod.Formula,
    WrapValidator(_to_formula),
    # a text (assigned through the API) is written as it is, so that validating the case again
    # parses it as the file's formulas are parsed
    PlainSerializer(lambda f: f if isinstance(f, str) else f.source, return_type=str),
]


Side = Literal["bottom", "right", "top", "left"]


def _safe_name(value: str) -> str:
    if not is_name(value):
        raise ValueError("must start with a letter and hold only letters, digits and _ (at most 64)")
    return value


def _plain_text(value: str) -> str:
    if len(value) > MAX_TEXT:
        raise ValueError(f"longer than {MAX_TEXT} characters")
    if any(not ch.isprintable() for ch in value):
        raise ValueError("holds control characters")
    return value


def folder_text(value: str) -> str:
    if any(not ch.isprintable() for ch in value):
        raise ValueError("holds control characters (NUL, newline, ...)")
    if any(len(part.encode()) > 255 for part in value.split("/")):
        raise ValueError("a path component is longer than 255 bytes")
    # a case file names a folder under the one fsi runs in, never another: with --force fsi clears
    # the run it finds there (the command line's --out may name any folder, it is the user's own)
    if value.startswith("/"):
        raise ValueError("must be a relative path (a case file writes under the folder fsi runs in; "
                         "give another folder with --out)")
    if ".." in value.split("/"):
        raise ValueError("must not hold a '..' component (a case file writes under the folder fsi runs in; "
                         "give another folder with --out)")
    return value


# Strict scalars: TOML's true is never 1, "1e-3" is never a number, 5.0 is never an iteration count.
SafeName = Annotated[str, Field(strict=True), AfterValidator(_safe_name)]


Text = Annotated[str, Field(strict=True), AfterValidator(_plain_text)]


Flag = Annotated[bool, Field(strict=True)]


Positive = Annotated[float, Field(strict=True, ge=TINY, le=HUGE, allow_inf_nan=False)]


Finite = Annotated[float, Field(strict=True, ge=-HUGE, le=HUGE, allow_inf_nan=False)]


def _number_or_word(value) -> str:
    return "(word)" if isinstance(value, str) else "(number)"


# a positive number or the word "auto": one error naming the key whichever was meant (a plain
# union reports both branches). loading._describe drops the tags from the error's key.
def _auto(value: str) -> str:
    if value != "auto":
        raise ValueError(f'Input should be a valid number or "auto" (got {value!r})')
    return value


PositiveOrAuto = Annotated[Union[Annotated[Positive, Tag("(number)")],
                                 Annotated[str, Field(strict=True), AfterValidator(_auto), Tag("(word)")]],
                           Discriminator(_number_or_word)]
UNION_TAGS = ("(number)", "(word)")


class Strict(BaseModel):
    # defer_build: a model's validator is built when first used. Built at import, each of the ~20
    # tables would build its own, then the case's would build them all again inside it (a tenth of
    # a second of every command's start).
    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True, defer_build=True)
