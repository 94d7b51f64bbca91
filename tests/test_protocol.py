"""protocol.py is the one spelling of the names Python and the scripts share: renaming one there
renames it in the scripts too, and a run through FreeFem++ still reads what they wrote."""

import json

import pytest

from fsi_cli import case as case_mod
from fsi_cli import pipeline, protocol, templates
from conftest import make_case


def _renamed(monkeypatch):
    monkeypatch.setattr(protocol, "V_STRUCTURE_L2", "speed_in_structure")
    monkeypatch.setattr(protocol, "LOAD_X", "net_load_x")
    monkeypatch.setattr(protocol, "MASS", "structure_mass.bin")
    monkeypatch.setattr(protocol, "SUMMARY", "results.json")
    monkeypatch.setitem(protocol.ITERATE_FILES, "load", ("fluid_load_", ".txt"))
    monkeypatch.setitem(protocol.ITERATE_FILES, "flow", ("solution_", ".bin"))


def test_a_renamed_protocol_name_reaches_the_scripts(monkeypatch, tmp_path):
    case = case_mod.load(make_case(tmp_path))
    before = templates.render(case)
    _renamed(monkeypatch)
    after = templates.render(case)
    for old, new in (('"v_structure_l2 "', '"speed_in_structure "'), ('"load_x "', '"net_load_x "'),
                     ('"mass.bin"', '"structure_mass.bin"'), ('"load_"', '"fluid_load_"'), ('"flow_"', '"solution_"')):
        assert old in "".join(before.values()) and old not in "".join(after.values()), old
        assert new in "".join(after.values()), new


@pytest.mark.freefem
def test_a_run_reads_what_the_scripts_write_under_renamed_names(monkeypatch, tmp_path):
    _renamed(monkeypatch)
    case = case_mod.load(make_case(tmp_path))
    result = pipeline.run(case, tmp_path / "run")
    work = tmp_path / "run" / "work"
    assert (work / "structure_mass.bin").is_file() and not (work / "mass.bin").exists()
    assert (work / "fluid_load_0.txt").is_file() and (work / "solution_0.bin").is_file()
    summary = json.loads((tmp_path / "run" / "results.json").read_text())
    assert not (tmp_path / "run" / "summary.json").exists()
    assert summary["status"] == "converged" == result.summary["status"]
    assert summary["v_structure_l2"] > 0
    fluid = work / protocol.fluid_scalars(0)
    assert "speed_in_structure " in fluid.read_text() and "net_load_x " in fluid.read_text()
