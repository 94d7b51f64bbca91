"""A structure in a 3D scene (issue #24, second slice): the case and its hostile inputs, the
structure's tetrahedra from gmsh, the structure step alone against beam theory, and Algorithm 1
in 3D (a coupled run that converges, and its resume) through FreeFem++ on coarse meshes."""

from __future__ import annotations

import copy

import pytest

from fsi_cli import case as case_mod
from fsi_cli.errors import CaseError

WALL = {"type": "no_slip"}


def channel_with_building() -> dict:
    """A channel 1 x 0.5 x 0.4 (x the wind, y up, z across), a soft box 0.1 x 0.2 x 0.1 standing on
    its floor, a linear shear inflow: a few thousand tetrahedra."""
    wind = {"type": "velocity", "x": "y/0.5", "y": 0, "z": 0}
    return {
        "case": {"name": "building3d"},
        "effects": {"inflow": True, "gravity": True},
        "geometry": {"fluid": {"origin": [0.0, 0.0, 0.0], "size": [1.0, 0.5, 0.4], "mesh_size": 0.1},
                     "structure": {"origin": [0.3, 0.0, 0.15], "size": [0.1, 0.2, 0.1], "mesh_size": 0.05,
                                   "clamped": ["bottom"]}},
        "fluid": {"viscosity": 1.0, "density": 1.0, "element": "P1b",
                  "boundary": {"left": wind, "top": wind, "right": {"type": "outflow"}, "bottom": WALL,
                               "front": WALL, "back": WALL}},
        "structure": {"young_modulus": 2e4, "poisson_ratio": 0.3, "density": 1.0, "element": "P1"},
        "coupling": {"tolerance": 1e-6, "max_iterations": 20, "method": "aitken"},
        "output": {"pictures": False},
    }


def _set(data: dict, dotted: str, value) -> dict:
    data = copy.deepcopy(data)
    node = data
    *parts, last = dotted.split(".")
    for part in parts:
        node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
    node[last] = value
    return data


def _error(data: dict) -> CaseError:
    with pytest.raises(CaseError) as info:
        case_mod.validate(data, source="case.toml")
    return info.value


# ---------------------------------------------------------------------- the case
def test_a_3d_case_with_a_structure_is_coupled_with_y_up():
    case = case_mod.validate(channel_with_building())
    assert case.dimension == 3 and case.has_structure and case.elastic
    assert case.gravity == (0.0, -9.81, 0.0)  # y is up, as in 2D
    # the 2D "auto" rule: 1e-3 h^2 / mu_F with h the fluid's size in the structure's box
    assert case.epsilon() == pytest.approx(1e-3 * 0.05**2 / 1.0)
    assert case.structure.lame() == pytest.approx((200 * 0.3 / (1.3 * 0.4), 200 / 2.6))
    # written back and read again (run.json, --resume): the same case
    again = case_mod.validate(case.model_dump(mode="json"))
    assert again.epsilon() == case.epsilon() and again.coupling == case.coupling


HOSTILE = [
    ("geometry.structure.origin", [1.2, 0.0, 0.15], "geometry.structure", "lies outside the fluid box"),
    ("geometry.structure.origin", [0.3, 0.0, 0.35], "geometry.structure", "cuts the box's wall"),
    ("geometry.structure.origin", [0.3, -0.05, 0.15], "geometry.structure", "cuts the box's wall"),
    ("geometry.structure.size", [0.1, 0.0, 0.1], "geometry.structure.size.1", "greater than 0"),
    ("geometry.structure.clamped", ["ground"], "geometry.structure.clamped", "'ground' is not a face"),
    ("geometry.structure.clamped", [], "geometry.structure.clamped", "at least one clamped face"),
    ("geometry.structure.shape", "cylinder", "geometry.structure.shape", "a 3D structure is a box"),
    ("geometry.structure.mesh_size", 0.2, "geometry.structure.mesh_size", "larger than the structure's smallest"),
    ("structure.model", "plane_strain", "structure.model", "2D models"),
    ("structure.law", "saint_venant_kirchhoff", "structure.law", "not built in 3D yet"),
    ("structure.element", "P3", "structure.element", "'P1' or 'P2'"),
    ("structure.poisson_ratio", 0.5, "structure.poisson_ratio", "less than 0.5"),
    ("structure.rigid", True, "structure.rigid", "not built in 3D yet"),
    ("penalization.alpha", 1.5, "penalization.alpha", "epsilon alone"),
    ("coupling.initial_displacement", {"x": "0"}, "coupling.initial_displacement", "u^0 = 0"),
    ("coupling.method", "newton", "coupling.method", "'aitken'"),
]


@pytest.mark.parametrize("key,value,named,reason", HOSTILE, ids=[f"{h[0]}={h[1]!r}"[:60] for h in HOSTILE])
def test_hostile_3d_structure_input_is_one_line_naming_the_key(key, value, named, reason):
    exc = _error(_set(channel_with_building(), key, value))
    assert exc.key == named, str(exc)
    assert reason in exc.reason, str(exc)
    assert len(str(exc).splitlines()) == 1


def test_a_structure_overlapping_a_hole_and_half_a_structure_are_refused():
    data = channel_with_building()
    data["geometry"]["holes"] = [{"name": "ball", "shape": "sphere", "center": [0.35, 0.25, 0.2], "radius": 0.08,
                                  "mesh_size": 0.04}]
    exc = _error(data)
    assert exc.key == "geometry.structure" and "overlaps hole 'ball'" in exc.reason
    data = channel_with_building()
    del data["structure"]
    assert _error(data).key == "structure"
    data = channel_with_building()
    del data["geometry"]["structure"]
    assert _error(data).key == "geometry.structure"


def test_a_structure_in_a_fluid_at_rest_needs_no_outflow():
    data = channel_with_building()
    data["effects"]["inflow"] = False
    data["fluid"]["boundary"] = {face: WALL for face in data["fluid"]["boundary"]}
    assert case_mod.validate(data).has_structure
