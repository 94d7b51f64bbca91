"""Shared fixtures: the default case, coarse versions of it written as TOML."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest
import tomli_w

from fsi_cli.resources import default_case_path

# Coarse tall building: ~1 000 fluid triangles, 2 x 12 structure squares; a run takes ~1 s.
COARSE = {
    ("geometry", "fluid", "mesh_size"): 30.0,
    ("geometry", "structure", "mesh_size"): 15.0,
}


def default_case_dict() -> dict:
    return tomllib.loads(default_case_path().read_text())


def set_key(data: dict, dotted: str | tuple, value) -> dict:
    parts = dotted.split(".") if isinstance(dotted, str) else list(dotted)
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return data


def make_case(folder: Path, coarse: bool = True, name: str = "case.toml", **overrides) -> Path:
    """Write a case file: the default case, coarse, with dotted-key overrides (a__b for a.b)."""
    data = copy.deepcopy(default_case_dict())
    if coarse:
        for key, value in COARSE.items():
            set_key(data, key, value)
    set_key(data, "output.folder", str(folder / "run"))
    for key, value in overrides.items():
        set_key(data, key.replace("__", "."), value)
    path = folder / name
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.fixture
def coarse_case(tmp_path) -> Path:
    return make_case(tmp_path)
