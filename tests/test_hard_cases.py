"""The hard cases of cases/hard/, at a coarse size, and the stability diagnoses (real FreeFem++)."""

import json
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from fsi_cli import case as case_mod
from fsi_cli import fields, norms, pipeline, sweep
from fsi_cli.cli import main
from fsi_cli.errors import CaseError
from fsi_cli.resources import cases_dir
from conftest import relative_folder, PER_STEP

COARSE = {"geometry.fluid.mesh_size": 15.0, "geometry.structure.mesh_size": 15.0,
          "output.pictures": False, "output.vtk_every_iteration": False}


def hard(name: str, **changes):
    c = case_mod.load(cases_dir() / "hard" / f"{name}.toml")
    return case_mod.with_overrides(c, **{**COARSE, **changes})


def reached(s: dict) -> bool:
    """The fixed point converged, whether or not its answer passed the validity checks."""
    return s["status"] in ("converged", "converged_invalid")


def failed_checks(s: dict) -> set:
    return {c["name"] for c in s["validity"] if c["verdict"] == "fail"}


def final_u(result):
    work = result.folder / "work"
    return fields.read_array(work / f"u_{result.summary['iterations']}.txt"), fields.read_binary_matrix(work / "mass.bin")


def test_tiny_epsilon_converges_with_bounded_ratio(tmp_path):
    c = hard("tiny_epsilon")
    result = sweep.sweep_eps(c, [1e-6, 1e-7, 1e-8], tmp_path / "sweep", jobs=2)
    ratios = [r["v_over_epsilon"] for r in result.rows]
    assert all(r["converged"] for r in result.rows)
    assert all(np.isfinite(ratios)) and max(ratios) / min(ratios) < 1.1
    for r in result.rows:
        s = json.loads((tmp_path / "sweep" / r["folder"] / "summary.json").read_text())
        assert s["max_linear_residual"]["fluid"] < 1e-8  # direct solver still accurate at 1/eps = 1e8


def test_soft_building_converges_with_aitken(tmp_path):
    result = pipeline.run(hard("soft_building"), tmp_path / "run")
    s = result.summary
    assert reached(s) and s["coupling_method"] == "aitken"
    # 28 m of sway: the linear law is not the answer, and the run says so
    assert s["status"] == "converged_invalid" and "small_strain" in failed_checks(s)
    # the structure moves across fluid triangles: chi changes and the fluid is solved again
    assert any(not r["fluid_reused"] for r in result.history[1:])
    relax = [r["relaxation"] for r in result.history]
    assert relax[0] == 1.0 and any(w != 1.0 for w in relax[1:])  # the factor adapts
    u = fields.split_vector(final_u(result)[0])
    assert u[:, 0].max() > 1.0  # metres, downstream: the wind bends the soft building


def test_near_incompressible_p2_differs_from_locking_p1(tmp_path):
    p2 = pipeline.run(hard("near_incompressible"), tmp_path / "p2").summary
    p1 = pipeline.run(hard("near_incompressible", **{"structure.element": "P1"}), tmp_path / "p1").summary
    assert reached(p1) and reached(p2)
    assert p2["mesh"]["structure_unknowns"] > p1["mesh"]["structure_unknowns"]
    assert abs(p1["max_displacement"] - p2["max_displacement"]) / p2["max_displacement"] > 0.05


def test_thin_structure_warns_and_reports_the_area_ratio(tmp_path):
    c = hard("thin_structure", **{"geometry.structure.mesh_size": 2.0, "geometry.fluid.mesh_size": 30.0})
    s = pipeline.run(c, tmp_path / "run").summary
    assert reached(s)
    assert any("under-resolves" in w for w in s["warnings"])
    # 45 times longer than thick, in P1 triangles, and thinner than a fluid triangle: not the answer
    assert {"bending_locking", "resolution"} <= failed_checks(s)
    assert s["chi_area_ratio"] is not None and abs(s["chi_area_ratio"] - 1) > 0.05


def test_second_guess_reaches_the_same_answer(tmp_path):
    a = pipeline.run(hard("second_guess"), tmp_path / "guess")
    b = pipeline.run(hard("second_guess", **{"coupling.initial_displacement.x": "0"}), tmp_path / "zero")
    assert a.converged and b.converged
    ua, mass = final_u(a)
    ub, _ = final_u(b)
    assert norms.dof_norm(ua - ub, mass) <= a.summary["tolerance"]
    assert a.history[0]["displacement_change"] > b.history[0]["displacement_change"]  # it starts further away


def test_inverted_elements_stop_with_the_last_good_iterate(tmp_path):
    # a building 23 000 times softer than the paper's collapses under its own weight in one step
    c = hard("second_guess", **{"structure.young_modulus": 1e4, "coupling.initial_displacement.x": "0"})
    result = pipeline.run(c, tmp_path / "run")
    s = result.summary
    assert s["status"] == "inverted_elements" and s["diverged"] and not s["converged"]
    assert s["stopped_at_iteration"] == 1 and s["iterations"] == 0 and "inverts" in s["diagnosis"]
    work = tmp_path / "run" / "work"
    assert (work / "rejected_u_1.txt").is_file() and not (work / "u_1.txt").exists()
    assert s["max_displacement"] == 0.0  # the last good iterate is u0 = 0
    assert result.history[-1]["note"] == "rejected: inverted_elements"


def test_leaving_the_fluid_box_is_diagnosed_before_any_solve(tmp_path):
    c = hard("second_guess", **{"coupling.initial_displacement.x": "600"})
    result = pipeline.run(c, tmp_path / "run")
    assert result.status == "left_domain" and result.summary["stopped_at_iteration"] == 0
    assert not list((tmp_path / "run" / "logs").glob("fluid_*.log"))


def test_cycling_plain_iteration_is_diagnosed(tmp_path):
    # on the coarser fluid mesh, where the plain iteration cycles between two chi
    c = hard("soft_building", **{"structure.young_modulus": 2000.0, "coupling.method": "none",
                                 "geometry.fluid.mesh_size": 30.0})
    result = pipeline.run(c, tmp_path / "run")
    assert result.status == "cycling" and "cycles among" in result.summary["diagnosis"]
    assert result.summary["stopped_at_iteration"] < c.coupling.max_iterations


def _fake_freefem(tmp_path, python_fix: str) -> str:
    """A FreeFem++ stand-in: runs the real one, then edits the structure step's output."""
    real = pipeline.freefem.find_executable()
    fix = tmp_path / "fix.py"
    fix.write_text("import sys, pathlib\nk = int(sys.argv[1])\np = pathlib.Path(f'utilde_{k + 1}.txt')\n" + python_fix)
    fake = tmp_path / "FreeFem++"
    fake.write_text(
        "#!/bin/sh\n"
        f'"{real}" "$@" || exit $?\n'
        'case "$*" in *structure.edp*) k=$(echo "$*" | sed "s/.*-k //"); '
        f'"{sys.executable}" "{fix}" "$k";; esac\n'
    )
    fake.chmod(0o755)
    return str(fake)


def test_nan_in_a_field_stops_the_run_and_keeps_the_last_good_iterate(tmp_path, monkeypatch):
    fake = _fake_freefem(tmp_path, "if k == 1:\n    t = p.read_text().split()\n    t[5] = 'nan'\n    p.write_text(' '.join(t))\n")
    monkeypatch.setenv("FREEFEM", fake)
    path = tmp_path / "case.toml"
    import tomli_w

    path.write_text(tomli_w.dumps(hard("second_guess", **{"coupling.initial_displacement.x": "0",
                                                           "output.folder": relative_folder(tmp_path / "run"), **PER_STEP}).model_dump(mode="json", exclude_none=True)))
    res = CliRunner().invoke(main, ["run", str(path), "--quiet"])
    assert res.exit_code == 3, res.output
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == "diverged_nan" and s["stopped_at_iteration"] == 2 and s["iterations"] == 1
    assert "NaN" in s["diagnosis"]
    assert not (tmp_path / "run" / "work" / "u_2.txt").exists()
    # nothing written after the last good iterate holds NaN
    import meshio

    vtus = list((tmp_path / "run" / "vtk").glob("*.vtu"))
    assert vtus
    for vtu in vtus:
        m = meshio.read(vtu)
        for data in list(m.point_data.values()) + [a for arrays in m.cell_data.values() for a in arrays]:
            assert np.all(np.isfinite(data)), vtu.name


def test_a_growing_change_is_diagnosed(tmp_path, monkeypatch):
    # each structure step moves the whole structure 0.2 k^2 m further: the change grows
    fake = _fake_freefem(tmp_path, "t = p.read_text().split()\n"
                                   "v = [float(a) for a in t[1:]]\n"
                                   "v = [a + (0.2 * k * k if i % 2 == 0 else 0.0) for i, a in enumerate(v)]\n"
                                   "p.write_text(t[0] + '\\n' + '\\n'.join(repr(a) for a in v) + '\\n')\n")
    monkeypatch.setenv("FREEFEM", fake)
    c = hard("second_guess", **{"coupling.initial_displacement.x": "0", "coupling.divergence_window": 3,
                                "coupling.tolerance": 1e-12, **PER_STEP})
    result = pipeline.run(c, tmp_path / "run")
    assert result.status == "diverged_growing", result.summary["diagnosis"]
    assert "grew at each of the last 3 iterations" in result.summary["diagnosis"]


def test_power_law_penalization_is_solved_by_picard(tmp_path):
    linear = pipeline.run(hard("second_guess", **{"coupling.initial_displacement.x": "0"}), tmp_path / "lin").summary
    power = pipeline.run(hard("second_guess", **{"coupling.initial_displacement.x": "0", "effects.penalty_law": "power",
                                                 "penalization.alpha": 1.5}), tmp_path / "pow").summary
    assert reached(power) and power["picard_iterations"] >= 2
    assert "power-law penalization" in power["scene"]["effects"]
    # |v|^(alpha-1) > |v| for small v: the power law holds the fluid inside the structure far more still
    assert power["v_structure_l2"] < 0.1 * linear["v_structure_l2"]
    # the self-weight dominates the displacement either way
    assert power["max_displacement"] == pytest.approx(linear["max_displacement"], rel=1e-2)
    scripts = (tmp_path / "pow" / "scripts" / "fluid.edp").read_text()
    assert "picardStep" in scripts and "picardStep" not in (tmp_path / "lin" / "scripts" / "fluid.edp").read_text()


@pytest.mark.parametrize("indicator", ["quadrature", "regularized"])
def test_other_indicators_run_and_render_only_their_terms(tmp_path, indicator):
    result = pipeline.run(hard("second_guess", **{"coupling.initial_displacement.x": "0", "effects.indicator": indicator}),
                          tmp_path / "run")
    s = result.summary
    assert reached(s) and f"{indicator} indicator" in s["scene"]["effects"]
    fluid = (tmp_path / "run" / "scripts" / "fluid.edp").read_text()
    structure = (tmp_path / "run" / "scripts" / "structure.edp").read_text()
    assert "qft = qf9pT" in fluid and "chi(Td) * " in fluid.replace("(chi(Td)", "chi(Td)")
    assert ("jD / muReg" in fluid) == (indicator == "regularized")
    assert "chiS(x + ux, y + uy)" not in structure
    # the quadrature and regularized indicators see displacements below the P0 resolution: no reuse
    assert not any(r["fluid_reused"] for r in result.history)
    assert 0.05 < s["max_displacement"] < 0.2


def test_full_transport_terms_of_22(tmp_path):
    small = pipeline.run(hard("soft_building"), tmp_path / "small").summary
    full = pipeline.run(hard("soft_building", **{"effects.transport": "full"}), tmp_path / "full").summary
    assert reached(small) and reached(full)
    assert "full transport terms (22)" in full["scene"]["effects"]
    # metres of displacement but small strains: J and F change the answer by a little, not nothing
    rel = abs(full["max_displacement"] - small["max_displacement"]) / small["max_displacement"]
    assert 1e-6 < rel < 0.05
    # the fluid step assembles the fluid's load on the structure, (22) included
    script = (tmp_path / "full" / "scripts" / "fluid.edp").read_text()
    assert "cof(F) = J F^-T" in script and "sxx(x + ux, y + uy)" in script
    assert "sxx" not in (tmp_path / "small" / "scripts" / "fluid.edp").read_text()


@pytest.mark.parametrize("element", ["P1", "P2"])
def test_at_the_poisson_bound_the_structure_solve_keeps_its_digits(tmp_path, element):
    # structure.poisson_ratio is refused above lambda/mu = MAX_LAME_RATIO because the structure
    # solve's residual grows with lambda/mu; at the bound it stays below run.residual_warning
    from fsi_cli.case.checks import MAX_LAME_RATIO

    nu = MAX_LAME_RATIO / (2 * (MAX_LAME_RATIO + 1))
    c = hard("near_incompressible", **{"structure.poisson_ratio": nu, "structure.element": element})
    s = pipeline.run(c, tmp_path / "run").summary
    assert reached(s) and s["max_linear_residual"]["structure"] < c.run.residual_warning
    with pytest.raises(CaseError, match="structure.poisson_ratio"):
        case_mod.with_overrides(c, **{"structure.poisson_ratio": 0.4999999999999})
