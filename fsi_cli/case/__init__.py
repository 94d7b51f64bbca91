"""The case file: what a scene is made of, checked before anything runs.

    types.py      plain names and strict scalars (a boolean is never a number)
    shapes.py     simple polygons and what meets what
    geometry.py   the [geometry] tables: fluid box, structure, holes
    schema.py     the other tables and the Case holding them
    checks.py     cross-checks between tables, formulas checked where they apply
    estimates.py  triangles, unknowns, memory, and the size limits
    grading.py    the triangles where the mesh grades from a fine border to the box
    loading.py    reading a file, error messages naming their key
    paths.py      key paths of --set and --vary, through arrays of tables by name or index
    assign.py     `key=value` and `key=v1,v2` from the command line

Loading either returns a fully validated Case or raises CaseError naming the key.
"""

from .assign import parse_assignment, parse_value, parse_values
from .checks import probe_columns
from .estimates import MAX_TRIANGLES, check_size, estimate
from .loading import MAX_CASE_BYTES, load, parse_toml, revalidate, to_toml, validate, with_overrides
from .schema import Case, Effects
from .types import NAME, SIDE_LABELS, SIDES, is_name

__all__ = [
    "Case", "Effects", "load", "revalidate", "to_toml", "validate", "with_overrides", "parse_toml", "parse_assignment", "parse_value",
    "parse_values", "check_size", "estimate", "probe_columns", "is_name", "NAME", "SIDES", "SIDE_LABELS",
    "MAX_TRIANGLES", "MAX_CASE_BYTES",
]
