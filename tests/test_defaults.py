"""Right by default: the numerics a case leaves out are chosen from its scene, and a run whose
answer a validity check refuses does not exit 0 as plainly converged."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fsi_cli import case as case_mod
from fsi_cli import validity, verdicts
from fsi_cli.errors import EXIT_BAD_INPUT, EXIT_INVALID, CaseError

CASES = Path(__file__).resolve().parents[1] / "cases" / "validation"


def plain(name: str) -> dict:
    return tomllib.loads((CASES / f"{name}.toml").read_text())


def fsi(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "fsi_cli", *map(str, args)], capture_output=True, text=True, cwd=cwd)


def summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def tip(s: dict) -> list[float]:
    return s["probes"]["tip"]["value"]


# ------------------------------------------------------------------ the choices (pure)
def test_a_plain_case_gets_the_accurate_numerics_each_with_its_reason():
    case = case_mod.validate(plain("fsi1_plain"))
    chosen = {c.key: c for c in case.choices}
    assert set(chosen) == {"fluid.element", "effects.indicator", "structure.element", "structure.law", "coupling"}
    assert case.fluid.element == "P2" and case.effects.indicator == "conforming"
    assert case.structure.element == "P2" and case.structure.law == "saint_venant_kirchhoff"
    assert case.coupling.measure == "relative" and case.coupling.method == "aitken"
    assert case.penalization.auto  # epsilon from the mesh
    assert "length / thickness 20" in chosen["structure.element"].reason
    assert chosen["structure.law"].line().startswith("structure.law: saint_venant_kirchhoff, chosen: ")


def test_a_key_the_user_gives_is_obeyed_and_not_listed_as_chosen():
    data = plain("fsi1_plain")
    data["effects"]["indicator"] = "quadrature"
    data["structure"]["law"] = "linear"
    data["geometry"]["structure"]["origin"] = [0.26, 0.19]  # out of the cylinder: allowed under quadrature
    data["geometry"]["structure"]["size"] = [0.34, 0.02]
    case = case_mod.validate(data)
    assert case.effects.indicator == "quadrature" and case.structure.law == "linear"
    assert {c.key for c in case.choices} == {"fluid.element", "structure.element", "coupling"}


def test_chosen_keys_are_written_back_as_left_out_so_a_changed_scene_is_chosen_for_again():
    case = case_mod.validate(plain("cantilever"))
    dump = case.model_dump(mode="json")
    assert dump["effects"]["indicator"] is None and dump["structure"]["law"] is None and dump["structure"]["element"] is None
    # the cantilever's fluid is at rest: no fluid element is chosen (nor listed), and none is written
    assert "fluid.element" not in {c.key for c in case.choices} and dump["fluid"]["element"] is None
    again = case_mod.with_overrides(case, **{"effects.transport": "full"})
    # full transport rules the conforming mesh out: the indicator is chosen again, with that reason
    reason = next(c.reason for c in again.choices if c.key == "effects.indicator")
    assert again.effects.indicator == "p0" and "transport" in reason


def test_the_paper_s_cases_keep_their_settings():
    case = case_mod.load(CASES.parent / "tall_building.toml")
    assert case.choices == []
    assert (case.effects.indicator, case.structure.element, case.structure.law) == ("p0", "P1", "linear")


def test_a_structure_overlapping_a_hole_is_refused_under_an_indicator_that_would_keep_it_elastic():
    data = plain("csm1")
    data["effects"]["indicator"] = "p0"
    with pytest.raises(CaseError) as err:
        case_mod.validate(data)
    assert "cylinder" in str(err.value) and "geometry.structure" in str(err.value)
    assert "\n" not in str(err.value)


# ------------------------------------------------------------------ validity (pure)
def test_judge_reads_the_thresholds_in_the_direction_they_are_bad():
    assert verdicts.judge("a", 0.5, 1, 2, "").verdict == "pass"
    assert verdicts.judge("a", 1.5, 1, 2, "").verdict == "warn"
    assert verdicts.judge("a", 2.5, 1, 2, "").verdict == "fail"
    assert verdicts.judge("r", 3.0, 4, 2, "", below=True).verdict == "warn"
    assert verdicts.judge("r", 1.0, 4, 2, "", below=True).verdict == "fail"


def test_strain_measures_of_a_rotation_and_of_a_stretch():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    angle = 0.3
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    ratio, rotation, _ = validity.strain_measures(pts, tris, pts @ rot.T - pts)
    assert rotation == pytest.approx(angle)
    assert ratio > 0.1  # a rigid rotation is all what the linear strain gets wrong
    ratio, rotation, strain = validity.strain_measures(pts, tris, pts * [1e-3, 0.0])
    assert rotation == pytest.approx(0.0, abs=1e-15) and strain == pytest.approx(1e-3)
    assert ratio == pytest.approx(0.5e-3)  # (grad u)^T grad u / 2 against grad u


def test_the_linear_law_error_leaves_out_components_that_are_noise():
    disp = np.array([[1e-9, -0.1], [0.0, -0.05]])
    assert validity.linear_law_error((1e-9, 1e-4), disp) == (pytest.approx(1e-3), "y")
    assert validity.linear_law_error((1e-5, 1e-4), np.array([[1e-3, -0.1]]))[1] == "x"


# ------------------------------------------------------------------ through FreeFem++
CSM1_COARSE = ["--set", "geometry.structure.mesh_size=0.004", "--set", "geometry.fluid.mesh_size=0.04",
               "--set", "geometry.holes.cylinder.mesh_size=0.004"]
BEAM_COARSE = ["--set", "geometry.structure.mesh_size=0.01", "--set", "geometry.fluid.mesh_size=0.1"]


def _within(value: float, reference: float, percent: float) -> bool:
    return abs(value - reference) <= percent / 100 * abs(reference)


@pytest.mark.freefem
def test_the_plain_csm1_flap_gets_its_reference_with_no_numerics_keys(tmp_path):
    r = fsi("run", CASES / "csm1.toml", "--out", tmp_path / "run", *CSM1_COARSE)
    assert r.returncode == 0, r.stderr
    s = summary(tmp_path / "run")
    assert s["status"] == "converged" and s["valid"] is True and s["warnings"] == []
    ux, uy = tip(s)
    assert _within(ux, -7.187e-3, 1.0) and _within(uy, -6.610e-2, 1.0), (ux, uy)
    assert {c["key"] for c in s["choices"]} == {"effects.indicator", "structure.element", "structure.law"}
    assert "chosen: structure.law: saint_venant_kirchhoff" in r.stderr


@pytest.mark.freefem
def test_the_linear_law_on_the_large_rotation_flap_is_not_valid(tmp_path):
    r = fsi("run", CASES / "csm1.toml", "--out", tmp_path / "run", *CSM1_COARSE, "--set", "structure.law=linear")
    assert r.returncode == EXIT_INVALID, r.stderr
    s = summary(tmp_path / "run")
    assert s["status"] == "converged_invalid" and s["converged"] is False and s["valid"] is False
    failed = {c["name"] for c in s["validity"] if c["verdict"] == "fail"}
    assert failed == {"small_strain"}
    assert "NOT VALID" in r.stdout and "structure.law" in r.stderr
    # a study that wants such runs accepts them
    accepted = fsi("run", CASES / "csm1.toml", "--out", tmp_path / "run2", *CSM1_COARSE, "--set", "structure.law=linear",
                   "--accept-invalid")
    assert accepted.returncode == 0 and summary(tmp_path / "run2")["status"] == "converged_invalid"


@pytest.mark.freefem
def test_the_plain_cantilever_gets_euler_bernoulli_and_p1_is_not_valid(tmp_path):
    r = fsi("run", CASES / "cantilever.toml", "--out", tmp_path / "p2", *BEAM_COARSE)
    assert r.returncode == 0, r.stderr
    s = summary(tmp_path / "p2")
    assert s["status"] == "converged" and s["warnings"] == []
    assert _within(tip(s)[1], -0.0367875, 1.0), tip(s)
    r = fsi("run", CASES / "cantilever.toml", "--out", tmp_path / "p1", *BEAM_COARSE, "--set", "structure.element=P1")
    assert r.returncode == EXIT_INVALID, r.stderr
    s = summary(tmp_path / "p1")
    assert [c["name"] for c in s["validity"] if c["verdict"] == "fail"] == ["bending_locking"]
    assert not _within(tip(s)[1], -0.0367875, 5.0)  # what the check is for: P1 locks


@pytest.mark.freefem
def test_a_weak_penalization_and_an_unresolved_structure_are_not_valid(tmp_path):
    """The tall building with epsilon far above h^2/mu and a fluid mesh coarser than the building."""
    from conftest import make_case

    # epsilon 0.2 h^2 / mu at h = 40 m (mu = 7.03e-2): the penalization no longer dominates viscosity
    path = make_case(tmp_path, **{"penalization.epsilon": 0.2 * 40.0**2 / 7.03e-2, "geometry.fluid.mesh_size": 40.0})
    r = fsi("run", path, "--out", tmp_path / "weak")
    assert r.returncode == EXIT_INVALID, r.stderr
    s = summary(tmp_path / "weak")
    failed = {c["name"] for c in s["validity"] if c["verdict"] == "fail"}
    assert failed == {"penalization", "resolution"}
    # judged before the run too
    r = fsi("check", path)
    assert r.returncode == 0 and "penalization FAIL" in r.stderr and "resolution FAIL" in r.stderr


@pytest.mark.freefem
def test_the_tall_building_passes_every_check_that_applies(tmp_path, coarse_case):
    r = fsi("run", coarse_case, "--out", tmp_path / "tb")
    assert r.returncode == 0, r.stderr
    s = summary(tmp_path / "tb")
    assert s["status"] == "converged" and s["valid"] is True
    names = {c["name"] for c in s["validity"]}
    assert names == {"small_strain", "bending_locking", "force_balance", "penalization", "coupling", "resolution"}
    assert not [c for c in s["validity"] if c["verdict"] == "fail"]


@pytest.mark.freefem
def test_checks_that_do_not_apply_stay_silent(tmp_path):
    """A structure-only scene solves no fluid: no penalization, resolution, balance or coupling check."""
    r = fsi("run", CASES / "cantilever.toml", "--out", tmp_path / "run", *BEAM_COARSE)
    assert r.returncode == 0, r.stderr
    assert summary(tmp_path / "run")["validity"] == []


@pytest.mark.freefem
def test_the_overlap_refusal_is_one_line_and_writes_nothing(tmp_path):
    r = fsi("run", CASES / "csm1.toml", "--out", tmp_path / "run", "--set", "effects.indicator=p0")
    assert r.returncode == EXIT_BAD_INPUT
    assert len(r.stderr.strip().splitlines()) == 1 and "cylinder" in r.stderr
    assert not (tmp_path / "run").exists()
