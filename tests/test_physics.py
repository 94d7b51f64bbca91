"""Effects are plug-ins: a toy effect (a constant body force on the fluid) registered in a few
lines, one module's worth of Python and one fragment, runs through the real FreeFem++."""

from pathlib import Path

import pytest

from fsi_cli import case as case_mod
from fsi_cli import physics, pipeline, scene
from fsi_cli.case import schema
from fsi_cli.errors import CaseError
from fsi_cli.formula import number
from conftest import relative_folder

FRAGMENT = """
{% macro fluid_declarations() %}{% if toy_force %}real toyFx = {{ toy_force.x }}, toyFy = {{ toy_force.y }};{% endif %}{% endmacro %}
{% macro fluid_load() %}{% if toy_force %}toyFx * wx + toyFy * wy{% endif %}{% endmacro %}
"""
FORCE = (0.0, -2.0)  # N/m^3


@pytest.fixture
def toy_effect(tmp_path):
    fragment = tmp_path / "toy.edp.j2"
    fragment.write_text(FRAGMENT)
    physics.register(physics.Effect(
        name="toy_force", annotation=bool, default=False, doc="a constant body force on the fluid",
        label=lambda on: "toy force" if on else None,
        context=lambda case: {"toy_force": {"x": number(FORCE[0]), "y": number(FORCE[1])} if case.effects.toy_force else None},
        forces_fluid=lambda case: case.effects.toy_force,
        fragment=fragment,
    ))
    schema.rebuild_effects()
    yield
    physics.unregister("toy_force")
    schema.rebuild_effects()


def cavity(on: bool, folder: Path) -> case_mod.Case:
    """Fluid at rest in a 2 x 1 box, open at the top: a body force f gives p = f_y (y - 1)."""
    return case_mod.validate({
        "case": {"name": "cavity"},
        "effects": {"toy_force": on},
        "geometry": {"fluid": {"origin": [0.0, 0.0], "size": [2.0, 1.0], "mesh_size": 0.1}},
        "fluid": {"viscosity": 1.0, "density": 1.0, "boundary": {
            "bottom": {"type": "no_slip"}, "left": {"type": "no_slip"}, "right": {"type": "no_slip"},
            "top": {"type": "outflow"}}},
        "probes": {"floor": {"point": [1.0, 0.0], "field": "pressure"},
                   "middle": {"point": [1.0, 0.5], "field": "pressure"}},
        "output": {"folder": relative_folder(folder), "pictures": False},
    })


def test_an_unknown_effect_is_a_typo_until_registered():
    with pytest.raises(CaseError, match="effects.toy_force: unknown key"):
        cavity(True, Path("unused"))


def test_a_registered_effect_is_in_the_schema_the_plan_and_the_scripts(toy_effect, tmp_path):
    assert not scene.plan(cavity(False, tmp_path)).fluid_solve  # nothing moves the fluid
    case = cavity(True, tmp_path)
    assert scene.plan(case).fluid_solve and "toy force" in scene.plan(case).effects
    result = pipeline.run(case, tmp_path / "run")
    probes = result.summary["probes"]
    assert probes["floor"]["value"] == pytest.approx(FORCE[1] * (0.0 - 1.0), rel=1e-6)
    assert probes["middle"]["value"] == pytest.approx(FORCE[1] * (0.5 - 1.0), rel=1e-6)
