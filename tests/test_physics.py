"""Effects are plug-ins: a toy effect (a constant body force on the fluid) registered in a few
lines, one module's worth of Python and one fragment, runs through the real FreeFem++."""

import csv
from pathlib import Path

import pytest
from pydantic import BaseModel, ConfigDict, Field

from fsi_cli import case as case_mod
from fsi_cli import fields, physics, pipeline, protocol, scene, templates
from fsi_cli.case import schema
from fsi_cli.errors import CaseError
from fsi_cli.formula import number
from conftest import make_case, relative_folder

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


# A whole effect: its own [toy_load] table, a fragment in the fluid and the structure step, the
# scalar names it writes (through the context), a check after the fluid step and a history column.
WHOLE_FRAGMENT = """
{% macro fluid_declarations() %}{% if toy_load %}real toyFx = {{ toy_load.fx }}, toyFy = {{ toy_load.fy }};{% endif %}{% endmacro %}
{% macro fluid_load() %}{% if toy_load %}toyFx * wx + toyFy * wy{% endif %}{% endmacro %}
{% macro fluid_scalars() %}{% if toy_load %}
  f << "{{ toy_load.power }} " << int2d(Th)(toyFx * vx + toyFy * vy) << endl;
{% endif %}{% endmacro %}
{% macro structure_declarations() %}{% if toy_load %}real toyFx = {{ toy_load.fx }}, toyFy = {{ toy_load.fy }};{% endif %}{% endmacro %}
{% macro structure_load() %}{% if toy_load %}  + int2d(Ts)(toyFx * wx + toyFy * wy){% endif %}{% endmacro %}
{% macro structure_scalars() %}{% if toy_load %}
  f << "{{ toy_load.weight }} " << int2d(Ts)(toyFy) << endl;
{% endif %}{% endmacro %}
"""


class ToyLoad(BaseModel):
    model_config = ConfigDict(extra="forbid")
    fx: float = 0.0
    fy: float = Field(-2.0, le=0.0)  # N/m^3, downwards
    max_power: float = 1e300


@pytest.fixture
def whole_effect(tmp_path):
    fragment = tmp_path / "toy_load.edp.j2"
    fragment.write_text(WHOLE_FRAGMENT)
    names = {"power": "toy_power", "weight": "toy_weight"}

    def context(case):
        t = case.toy_load
        return {"toy_load": {"fx": number(t.fx), "fy": number(t.fy), **names} if case.effects.toy_load else None}

    def after_step(case, step, scalars, iteration):
        if step == "fluid" and case.effects.toy_load and scalars[names["power"]] > case.toy_load.max_power:
            return [physics.Finding(f"toy_load.max_power: the load's power {scalars[names['power']]:.3g} W is above it",
                                    stop="toy_power_exceeded")]
        return []

    physics.register(physics.Effect(
        name="toy_load", annotation=bool, default=False, doc="a constant body force on the fluid and the structure",
        label=lambda on: "toy load" if on else None, context=context, forces_fluid=lambda case: case.effects.toy_load,
        fragment=fragment, parameters=ToyLoad, after_step=after_step,
        columns=("toy_power", "toy_weight"),
        history=lambda fluid, structure: {"toy_power": fluid.get(names["power"]), "toy_weight": structure.get(names["weight"])},
        summary_fields=("toy_largest_power",),
        summary=lambda case, scalars, rows: {"toy_largest_power": max((r["toy_power"] for r in rows if r.get("toy_power") is not None),
                                                             default=None)},
    ))
    schema.rebuild_effects()
    yield
    physics.unregister("toy_load")
    schema.rebuild_effects()


def test_an_effects_own_table_is_checked_naming_its_key(whole_effect, tmp_path):
    with pytest.raises(CaseError, match=r"toy_load\.bogus"):
        case_mod.load(make_case(tmp_path, effects__toy_load=True, toy_load__bogus=1.0))
    with pytest.raises(CaseError, match=r"toy_load\.fy"):
        case_mod.load(make_case(tmp_path, effects__toy_load=True, toy_load__fy=1.0))


def test_a_whole_effect_is_one_module_and_its_fragments(whole_effect, tmp_path):
    case = case_mod.load(make_case(tmp_path, effects__toy_load=True, toy_load__fy=-0.25))
    scripts = templates.render(case)
    assert "toyFy" in scripts["fluid"] and "toyFy" in scripts["structure"]
    result = pipeline.run(case, tmp_path / "run")
    s = result.summary
    assert s["status"] == "converged"
    with open(tmp_path / "run" / protocol.HISTORY) as f:
        rows = list(csv.DictReader(f))
    work = tmp_path / "run" / "work"
    last = len(rows)
    fluid = fields.read_scalars(work / protocol.fluid_scalars(last - 1))
    structure = fields.read_scalars(work / protocol.structure_scalars(last))
    assert float(rows[-1]["toy_power"]) == pytest.approx(fluid["toy_power"], rel=1e-12)
    sb = case.geometry.structure
    assert float(rows[-1]["toy_weight"]) == pytest.approx(-0.25 * sb.size[0] * sb.size[1], rel=1e-9)
    assert s["toy_largest_power"] == pytest.approx(max(float(r["toy_power"]) for r in rows), rel=1e-12)


def test_a_whole_effects_check_after_a_step_stops_the_run(whole_effect, tmp_path):
    case = case_mod.load(make_case(tmp_path, effects__toy_load=True, toy_load__max_power=-1e300))
    result = pipeline.run(case, tmp_path / "run")
    assert result.summary["status"] == "toy_power_exceeded"
    assert "toy_load.max_power" in result.summary["diagnosis"] and result.summary["stopped_at_iteration"] == 1
