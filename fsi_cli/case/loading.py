"""Reading a case: TOML, the schema, the cross-checks, and errors that name their key.

Every error names its key path (``fluid.boundary.left.x``) and the reason; loading either
returns a fully validated Case or raises CaseError."""

from __future__ import annotations

import difflib
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from .. import formula as formula_mod
from ..errors import CaseError
from . import paths, schema3d
from .geometry3d import HOLE_SHAPES, STRUCTURE_SHAPES
from .checks import check_case
from .schema import BoundaryCondition, Case
from .types import HUGE, SIDES, UNION_TAGS

MAX_CASE_BYTES = 1_000_000
MAX_PROBLEMS = 20  # the problems of a case listed at most, the last line saying how many more


# ---------------------------------------------------------------------- errors
def _known_fields(loc: tuple, root: Any = Case) -> list[str]:
    model: Any = root
    for part in loc[:-1]:
        if isinstance(part, int):  # an entry of an array of tables (geometry.holes.0): its table's keys
            continue
        if isinstance(model, type) and issubclass(model, BaseModel):
            field = model.model_fields.get(part)
            if field is None:
                return []
            model = field.annotation
        elif isinstance(part, str) and part in SIDES:
            model = BoundaryCondition
        else:
            return []
        # unwrap Optional[...] / dict[..., Model]
        args = getattr(model, "__args__", ())
        for arg in args:
            if isinstance(arg, type) and issubclass(arg, BaseModel):
                model = arg
    if isinstance(model, type) and issubclass(model, BaseModel):
        return list(model.model_fields)
    return []


def _describe(error: dict, root: Any = Case) -> tuple[str, str]:
    loc = tuple(p for p in error["loc"] if p not in ("function-wrap[_to_formula()]", "[key]", *UNION_TAGS))
    # a 3D hole's or structure's shape tags its union branch (geometry.holes.0.cylinder.radius,
    # geometry.structure.box.size): the key has none
    loc = tuple(p for i, p in enumerate(loc) if not (i and ((p in HOLE_SHAPES and isinstance(loc[i - 1], int))
                                                            or (p in STRUCTURE_SHAPES and loc[i - 1] == "structure"))))
    key = ".".join(str(p) for p in loc)
    kind = error["type"]
    if kind == "extra_forbidden":
        known = _known_fields(loc, root)
        close = difflib.get_close_matches(str(loc[-1]), known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else (f" (known keys: {', '.join(known)})" if known else "")
        return key, f"unknown key{hint}"
    if kind == "missing":
        return key, "required key is missing"
    message = _bound_message(kind, error.get("ctx") or {}, error.get("input")) or error["msg"]
    message = message.removeprefix("Value error, ")
    # a model's own check that concerns one of its keys says so as "key: reason"
    sub = re.match(r"(mesh_file|file|points|clamped|origin|size|mesh_size): (.*)", message, flags=re.S)
    if sub:
        key, message = f"{key}.{sub.group(1)}" if key else sub.group(1), sub.group(2)
    if "input" in error and kind not in ("value_error",) and not isinstance(error["input"], dict):
        message += f" (got {_shown(error['input'])})"
    return key, message


def _shown(value) -> str:
    text = repr(value) if not isinstance(value, int) or abs(value) < 10**30 else f"an integer of {len(str(value))} digits"
    kind = "" if isinstance(value, (float, int)) and not isinstance(value, bool) else f" of type {type(value).__name__}"
    text = text if len(text) <= 60 else text[:57] + "..."
    return text + kind if kind and not isinstance(value, str) else text


def _bound_message(kind: str, ctx: dict, value) -> str | None:
    """pydantic's bound messages with numbers as a person writes them (1e-15, not 0.000000000000001)."""
    if kind == "greater_than_equal":
        low = ctx["ge"]
        if isinstance(value, (int, float)) and value <= 0 < low < 1:
            return f"Input should be greater than 0 (at least {low:g})"
        return f"Input should be greater than or equal to {low:g}"
    if kind == "less_than_equal":
        return f"Input should be less than or equal to {ctx['le']:g}"
    if kind in ("greater_than", "less_than"):
        return f"Input should be {kind.replace('_', ' ')} {ctx[kind.split('_')[0][0] + 't']:g}"
    return None


def validate(data: dict, source: str | None = None, base_dir: Path | None = None) -> Case:
    """Validate a parsed TOML document (a dict) into a Case, or a Case3D when its box has three
    components (case/schema3d.py)."""
    constants = data.get("constants", {}) if isinstance(data, dict) else {}
    if not isinstance(constants, dict):
        constants = {}
    # the schema reports bad constants; formulas only see the good ones
    constants = {k: v for k, v in constants.items()
                 if isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) <= HUGE and v == v}
    three_d = schema3d.is_3d(data)
    if three_d:
        schema3d.refuse_unbuilt(data, source)
    else:
        schema3d.refuse_3d_only(data, source)
    model = schema3d.Case3D if three_d else Case
    context = {"constants": constants, "base_dir": base_dir}
    if three_d:
        context["variables"] = formula_mod.VARIABLES_3D
    try:
        case = model.model_validate(data, context=context)
    except (RecursionError, OverflowError):
        raise CaseError("", "a value is nested too deeply or too large to be a case", source) from None
    except ValidationError as exc:
        raise _every_problem(exc.errors(), source, model) from None
    try:
        (schema3d.check if three_d else check_case)(case)
    except CaseError as exc:
        raise exc.with_source(source) from None
    return case


def _every_problem(errors: list[dict], source: str | None, root: Any = Case) -> CaseError:
    """One CaseError listing every problem pydantic found, unknown keys first: a misspelt key is
    usually also the cause of a 'required key is missing', and its did-you-mean is the fix."""
    unknown = [_describe(e, root) for e in errors if e["type"] == "extra_forbidden"]
    others = [_describe(e, root) for e in errors if e["type"] != "extra_forbidden"]
    (key, reason), *more = dict.fromkeys(unknown + others)
    if len(more) >= MAX_PROBLEMS:  # a generated file can hold thousands: the screen shows the first
        more = more[: MAX_PROBLEMS - 1] + [("", f"and {len(more) - MAX_PROBLEMS + 1} more problems")]
    return CaseError(key, reason, source, tuple(more))


def parse_toml(text: str, source: str | None = None) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError("", f"TOML syntax error: {exc}", source) from None
    except RecursionError:
        raise CaseError("", "TOML nested too deeply", source) from None


def load(path: str | Path) -> Case:
    """Read and validate a case file: a regular file of at most MAX_CASE_BYTES, checked before reading."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise CaseError("", f"case file not found: {path}") from None
    except OSError as exc:
        raise CaseError("", f"cannot read case file {path}: {exc.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise CaseError("", f"case file {path} is not a regular file")
    if info.st_size > MAX_CASE_BYTES:
        raise CaseError("", f"case file {path} is {info.st_size:,} bytes (limit {MAX_CASE_BYTES:,})")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_CASE_BYTES + 1)
        text = data.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError("", f"cannot read case file {path}: {exc}") from None
    if len(data) > MAX_CASE_BYTES:
        raise CaseError("", f"case file {path} is more than {MAX_CASE_BYTES:,} bytes")
    if "\x00" in text:
        raise CaseError("", f"case file {path} holds NUL characters: not a text file")
    # editors on Windows start UTF-8 files with a byte-order mark, which TOML does not allow
    # (tomllib says only "Invalid statement"); it carries no content, so it is dropped
    text = text.removeprefix("\ufeff")
    return validate(parse_toml(text, str(path)), str(path), base_dir=path.resolve().parent)


def with_overrides(case: Case, option: str = "--set", **changes: Any) -> Case:
    """A copy of the case with dotted-key changes, validated again (e.g. penalization.epsilon=1e-4,
    geometry.holes.cylinder.mesh_size=0.002: case/paths.py); `option` is what an error names as
    the source (--set, --vary). No case key is called option."""
    data = case.model_dump(mode="json")
    for dotted, value in changes.items():
        paths.assign(data, dotted, value, option)
    return validate(data, source=option if changes else None)


def revalidate(case: Case, source: str = "case") -> Case:
    """The case validated again as the file would be: a Case changed through the API
    (case.structure.poisson_ratio = 0.7) is checked with the schema and the cross-checks before
    it runs, and refused with a CaseError naming the key."""
    if not isinstance(case, (Case, schema3d.Case3D)):
        raise CaseError("", f"not a case but {type(case).__name__}: make one with fsi_cli.load_case", source)
    try:
        data = case.model_dump(mode="json", warnings=False)
    except (AttributeError, TypeError, ValueError):  # pydantic's serialization error is a ValueError
        key, value = _unwritable(case)
        raise CaseError(key, f"not a value a case file can hold (got {_shown(value)})", source) from None
    return validate(data, source=source)


def _unwritable(model: BaseModel, prefix: str = "") -> tuple[str, Any]:
    """The first key whose value the case cannot write back (an object, or a text where a formula
    goes, assigned through the API), found by writing one key at a time."""
    for name in type(model).model_fields:
        try:
            model.model_dump(mode="json", include={name}, warnings=False)
            continue
        except (AttributeError, TypeError, ValueError):  # pydantic's serialization error is a ValueError
            pass
        value = getattr(model, name)
        items = (value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, (list, tuple))
                 else [(None, value)])
        for sub, item in items:
            key = f"{prefix}{name}" + ("" if sub is None else f".{sub}")
            if isinstance(item, BaseModel):
                found = _unwritable(item, key + ".")
                if found[0]:
                    return found
        return f"{prefix}{name}", value
    return "", None


def to_toml(case: Case) -> str:
    """The resolved case as a case file: every default written out, formulas as their source,
    mesh files as absolute paths; `fsi run` reads it back to the same case."""
    import tomli_w

    def drop_none(node):
        if isinstance(node, dict):
            return {k: drop_none(v) for k, v in node.items() if v is not None}
        if isinstance(node, list):
            return [drop_none(v) for v in node]
        return node

    return tomli_w.dumps(drop_none(case.model_dump(mode="json")))
