"""End-to-end runs of coarse versions of the tall building with the real FreeFem++."""

import json

import meshio
import numpy as np
import pytest
from click.testing import CliRunner

from conftest import make_case, run_probe, PER_STEP
from fsi_cli import case as case_mod
from fsi_cli import fields, freefem, pipeline
from fsi_cli.cli import main


@pytest.fixture(scope="module")
def coarse_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("coarse")
    c = case_mod.load(make_case(folder))
    events = []
    result = pipeline.run(c, folder / "run", progress=events.append)
    return result, events


def test_fixed_point_converges_to_a_physical_answer(coarse_run):
    result, _ = coarse_run
    s = result.summary
    assert s["status"] == "converged" and s["converged"] is True
    assert 2 <= s["iterations"] <= 4
    assert s["displacement_change"] <= s["tolerance"]
    # self-weight dominates: about 0.1 m down at the top (paper: 0.12 m; a uniform mesh: 0.103 m, docs/validation.md)
    assert 0.05 < s["max_displacement"] < 0.2
    # the penalized velocity inside the structure is O(epsilon)
    assert 0 < s["v_structure_l2"] < 50 * s["epsilon"]
    assert 0.7 < s["chi_area_ratio"] < 1.3
    assert s["case"]["penalization"]["epsilon"] == s["epsilon"]


def test_progress_and_history_have_one_row_per_iteration(coarse_run):
    result, events = coarse_run
    its = [e for e in events if e["event"] == "iteration"]
    assert len(its) == result.summary["iterations"] == len(result.history)
    lines = (result.folder / "history.csv").read_text().splitlines()
    assert {"iteration", "displacement_change", "max_displacement", "relaxation"} <= set(lines[0].split(","))
    assert len(lines) == 1 + result.summary["iterations"]
    changes = [r["displacement_change"] for r in result.history]
    assert changes[-1] < changes[0]


def test_vtk_files_hold_the_fields_with_the_right_sizes(coarse_run):
    result, _ = coarse_run
    m = result.summary["mesh"]
    fluid = meshio.read(result.folder / "vtk" / "fluid_final.vtu")
    assert len(fluid.points) == m["fluid_vertices"]
    assert fluid.cells_dict["triangle"].shape == (m["fluid_triangles"], 3)
    assert fluid.point_data["velocity"].shape == (m["fluid_vertices"], 3)
    assert fluid.point_data["pressure"].shape == (m["fluid_vertices"],)
    chi = fluid.cell_data["chi"][0]
    assert chi.shape == (m["fluid_triangles"],) and set(np.unique(chi)) <= {0.0, 1.0} and chi.sum() > 0
    # inflow profile on the left side: 100 (y/180)^0.19
    left = np.isclose(fluid.points[:, 0], 0.0) & (fluid.points[:, 1] > 1)
    y = fluid.points[left, 1]
    assert np.allclose(fluid.point_data["velocity"][left, 0], 100 * (y / 180) ** 0.19, rtol=1e-9)

    structure = meshio.read(result.folder / "vtk" / "structure_final.vtu")
    assert len(structure.points) == m["structure_vertices"]
    u = structure.point_data["displacement"]
    assert np.max(np.hypot(u[:, 0], u[:, 1])) == pytest.approx(result.summary["max_displacement"])
    # clamped side: no displacement at y = 0; the self-weight pulls the top down
    assert np.allclose(u[np.isclose(structure.points[:, 1], 0.0)], 0.0)
    top = np.isclose(structure.points[:, 1], 180.0)
    assert np.all(u[top, 1] < -0.05)
    last = fields.split_vector(fields.read_array(result.folder / "work" / f"u_{result.summary['iterations']}.txt"))
    assert np.allclose(u[:, :2], last)


def test_pvd_series_and_pictures(coarse_run):
    result, _ = coarse_run
    n = result.summary["iterations"]
    pvd = (result.folder / "vtk" / "fluid.pvd").read_text()
    assert pvd.count("<DataSet") == n and f"fluid_{n:04d}.vtu" in pvd
    for it in range(1, n + 1):
        assert len(meshio.read(result.folder / "vtk" / f"structure_{it:04d}.vtu").points) > 0
    for name in ("deformed_structure.png", "velocity.png"):
        png = (result.folder / "figures" / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    assert set(result.summary["files"]) >= {"fluid_vtk", "structure_vtk", "fluid_series", "velocity_png"}


def test_cli_run_exit_0_and_json_summary(tmp_path):
    path = make_case(tmp_path, output__pictures=False)
    res = CliRunner().invoke(main, ["run", str(path), "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["converged"] and (tmp_path / "run" / "summary.json").is_file()
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["iterations"] == s["iterations"]


def test_cli_not_converged_is_exit_3_with_results_written(tmp_path):
    path = make_case(tmp_path, coupling__max_iterations=1, output__pictures=False)
    res = CliRunner().invoke(main, ["run", str(path), "--quiet"])
    assert res.exit_code == 3, res.output
    assert res.stdout.count("\n") == 1 and "NOT converged after 1 iterations" in res.stdout
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["converged"] is False and s["status"] == "not_converged" and s["iterations"] == 1
    assert (tmp_path / "run" / "vtk" / "structure_final.vtu").is_file()


def test_cli_bad_case_is_exit_2_and_writes_nothing(tmp_path):
    path = make_case(tmp_path, fluid__viscosity=-1.0)
    res = CliRunner().invoke(main, ["run", str(path)])
    assert res.exit_code == 2
    assert "fluid.viscosity" in res.stderr and "greater than 0" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_cli_formula_with_exec_is_refused_before_any_script(tmp_path):
    path = make_case(tmp_path, fluid__boundary__left__x='exec("touch /tmp/fsi-pwned")')
    res = CliRunner().invoke(main, ["run", str(path)])
    assert res.exit_code == 2 and "fluid.boundary.left.x" in res.stderr
    assert not (tmp_path / "run").exists()


def test_cli_missing_freefem_is_exit_4_with_the_reason(tmp_path, monkeypatch):
    monkeypatch.setenv("FREEFEM", str(tmp_path / "no-such-FreeFem++"))
    path = make_case(tmp_path)
    res = CliRunner().invoke(main, ["run", str(path)])
    assert res.exit_code == 4
    assert "FREEFEM" in res.stderr and "not an executable" in res.stderr
    assert not (tmp_path / "run").exists()


def test_cli_refuses_to_overwrite_a_run_unless_forced(tmp_path):
    path = make_case(tmp_path, coupling__max_iterations=1, output__pictures=False)
    runner = CliRunner()
    assert runner.invoke(main, ["run", str(path), "--quiet"]).exit_code == 3
    again = runner.invoke(main, ["run", str(path), "--quiet"])
    assert again.exit_code == 2 and "holds another run" in again.stderr
    assert runner.invoke(main, ["run", str(path), "--quiet", "--force"]).exit_code == 3


def test_a_failing_step_is_exit_4_and_keeps_a_summary(tmp_path, monkeypatch):
    # a FreeFem++ stand-in that fails on the fluid step: the message names the step and the log
    fake = tmp_path / "fake-freefem"
    real = pipeline.freefem.find_executable()
    fake.write_text(f'#!/bin/sh\ncase "$*" in *fluid.edp*) echo "boom: singular matrix" >&2; exit 7;; esac\nexec {real} "$@"\n')
    fake.chmod(0o755)
    monkeypatch.setenv("FREEFEM", str(fake))
    path = make_case(tmp_path, output__pictures=False, **PER_STEP)
    res = CliRunner().invoke(main, ["run", str(path)])
    assert res.exit_code == 4
    assert "fluid step, iteration 1" in res.stderr and "fluid_0001.log" in res.stderr
    assert "boom: singular matrix" in res.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == "freefem_failed" and s["converged"] is False


def test_render_writes_scripts_a_freefem_user_can_run(tmp_path):
    path = make_case(tmp_path)
    res = CliRunner().invoke(main, ["render", str(path), "--out", str(tmp_path / "scripts")])
    assert res.exit_code == 0, res.output
    fluid = (tmp_path / "scripts" / "fluid.edp").read_text()
    assert "pow((y / 180.0), 0.19)" in fluid and "100*(y/180)^0.19" not in fluid
    assert "macro penalize(ind) (1. / epsilon) * ind" in fluid and "penalize(IND)" in fluid
    # run them by hand, as the README says
    from fsi_cli import freefem

    ff = freefem.locate()
    work = tmp_path / "work"
    work.mkdir()
    for name, args in (("mesh", []), ("fluid", ["-k", "0"]), ("structure", ["-k", "0"])):
        freefem.run_script(ff, tmp_path / "scripts" / f"{name}.edp", work, work / f"{name}.log", args=args)
    u1 = fields.split_vector(fields.read_array(work / "utilde_1.txt"))
    assert np.all(np.isfinite(u1)) and -0.2 < u1[:, 1].min() < -0.05  # downwards, about 0.1 m


def test_body_weight_mode_runs_and_warns(tmp_path):
    path = make_case(tmp_path, effects__fluid_weight="body", output__pictures=False, coupling__max_iterations=3)
    res = CliRunner().invoke(main, ["run", str(path), "--quiet"])
    assert "gravity current" in res.stderr
    assert res.exit_code in (0, 3, 6)
    assert "fFy" in (tmp_path / "run" / "scripts" / "fluid.edp").read_text()


def test_sweep_eps_writes_the_table(tmp_path):
    path = make_case(tmp_path, output__pictures=False, output__vtk_every_iteration=False)
    out = tmp_path / "sweep"
    res = CliRunner().invoke(main, ["sweep-eps", str(path), "--eps", "1e-3,1e-4", "--out", str(out), "--jobs", "2"])
    assert res.exit_code == 0, res.output
    lines = (out / "sweep.csv").read_text().splitlines()
    # the layout every table has: the varied key, then the result columns (results.RESULT_COLUMNS)
    header = lines[0].split(",")
    assert header[:10] == ["penalization.epsilon", "status", "converged", "iterations", "max_displacement",
                           "v_structure_l2", "drag", "lift", "fluid_triangles", "seconds"]
    rows = [dict(zip(header, line.split(","))) for line in lines[1:]]
    assert [float(r["penalization.epsilon"]) for r in rows] == [1e-3, 1e-4]
    assert {r["converged"] for r in rows} == {"true"}
    assert float(rows[0]["v_over_epsilon"]) == pytest.approx(float(rows[0]["v_structure_l2"]) / 1e-3)
    assert float(rows[0]["drag"]) > 0
    assert "paper ||v||" in res.stdout and "9.44397" in res.stdout
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "eps_1.000e-03" / "summary.json").is_file()


def test_sweep_eps_rejects_bad_lists(tmp_path):
    path = make_case(tmp_path)
    res = CliRunner().invoke(main, ["sweep-eps", str(path), "--eps", "1e-3,-1", "--out", str(tmp_path / "s")])
    assert res.exit_code == 2 and "--eps" in res.stderr
    assert not (tmp_path / "s").exists()


def test_check_prints_the_resolved_case_and_the_estimate(tmp_path):
    path = make_case(tmp_path)
    res = CliRunner().invoke(main, ["check", str(path), "--set", "penalization.epsilon=1e-4", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["status"] == "valid" and out["schema_version"] == 1
    assert out["case"]["penalization"]["epsilon"] == 1e-4
    assert out["estimate"]["fluid_triangles"] > 0 and out["estimate"]["memory_mb"] > 0
    human = CliRunner().invoke(main, ["check", str(path)])
    assert human.exit_code == 0 and ": valid" in human.stdout and "memory: about" in human.stdout
    assert not (tmp_path / "run").exists()


def test_check_toml_is_a_case_file_run_accepts_back(tmp_path):
    path = make_case(tmp_path, coupling__initial_displacement__x="0.0003*y^2")
    first = CliRunner().invoke(main, ["check", str(path), "--toml"])
    assert first.exit_code == 0, first.output
    resolved = tmp_path / "resolved.toml"
    resolved.write_text(first.stdout)
    again = CliRunner().invoke(main, ["check", str(resolved), "--toml"])
    assert again.exit_code == 0 and again.stdout == first.stdout
    assert 'x = "0.0003*y^2"' in first.stdout  # formulas as the user wrote them


def test_a_bad_case_with_json_is_one_error_object_on_stdout(tmp_path):
    path = make_case(tmp_path, penalization__epsilon=-1.0)
    for argv in (["check", str(path), "--json"], ["run", str(path), "--json"]):
        res = CliRunner().invoke(main, argv)
        assert res.exit_code == 2
        err = json.loads(res.stdout)
        assert err["status"] == "error" and err["key"] == "penalization.epsilon" and "greater than 0" in err["reason"]
    assert not (tmp_path / "run").exists()


def test_set_rejects_bad_assignments(tmp_path):
    path = make_case(tmp_path)
    for bad, message in (("penalization.epsilon", "not key.path=value"), ("fluid.visc=1", "did you mean 'viscosity'"),
                         ("../x=1", "not a dotted key path")):
        res = CliRunner().invoke(main, ["run", str(path), "--set", bad])
        assert res.exit_code == 2 and message in res.stderr, (bad, res.stderr)
    assert not (tmp_path / "run").exists()


def test_timings_account_for_the_wall_time(coarse_run):
    result, _ = coarse_run
    t = result.summary["timings"]
    parts = [t["render"], t["freefem"]["total"], t["read_fields"], t["write_fields"], t["write_outputs"],
             t["pictures"], t["python_coupling"]]
    assert all(p >= 0 for p in parts)
    assert sum(parts) + t["unaccounted"] == pytest.approx(t["wall"], abs=1e-3)
    assert abs(t["unaccounted"]) <= 0.05 * t["wall"] + 0.05
    inside = t["freefem"]["inside"]
    assert inside["fluid_solve"] > 0 and inside["fluid_assembly"] > 0
    # what FreeFEM measured inside its fluid processes is part of their wall time
    fluid_inside = sum(v for k, v in inside.items() if k.startswith("fluid_") and k != "fluid_startup_and_io")
    assert fluid_inside <= t["freefem"]["fluid"] * 1.05 + 0.02
    rows = result.history
    assert all(r["iteration_seconds"] >= r["fluid_seconds"] + r["structure_seconds"] for r in rows)


def test_an_unchanged_indicator_reuses_the_fluid_solution(coarse_run):
    # the tall building barely moves: from iteration 2 on chi is the same, so (35) is not solved again
    result, _ = coarse_run
    rows = result.history
    assert rows[0]["fluid_reused"] is False and rows[0]["fluid_residual"] is not None
    assert all(r["fluid_reused"] for r in rows[1:]) and all(r["fluid_solve_seconds"] == 0 for r in rows[1:])
    flows = [fields.read_binary_array(result.folder / "work" / f"flow_{k}.bin") for k in range(len(rows))]
    assert all(np.array_equal(flows[0], f) for f in flows[1:])
    # what depends on the flow and chi alone is carried over, completing the reusing step's file
    scalars = [fields.read_scalars(result.folder / "work" / f"fluid_{k}.scalars") for k in range(len(rows))]
    for s in scalars[1:]:
        assert s["reused"] == 1 and "residual" not in s
        for name in ("v_structure_l2", "chi_area", "force_x", "force_y"):
            assert s[name] == scalars[0][name]
    assert scalars[-1]["deformed_area"] != scalars[0]["deformed_area"]  # the step's own, computed again


def test_vertex_fields_are_read_from_the_solution_vector(coarse_run):
    # fsi takes the vertex fields from flow_k.bin through the mesh step's dof map: the boundary
    # conditions and the hydrostatic pressure must come out where they belong
    import meshio

    result, _ = coarse_run
    m = meshio.read(result.folder / "vtk" / "fluid_final.vtu")
    x, y = m.points[:, 0], m.points[:, 1]
    v, p, pd = m.point_data["velocity"], m.point_data["pressure"], m.point_data["pressure_dynamic"]
    left, bottom = np.isclose(x, 0.0), np.isclose(y, 0.0)
    assert left.sum() > 3 and bottom.sum() > 3
    assert np.allclose(v[left, 0], 100 * (y[left] / 180) ** 0.19, rtol=1e-9, atol=1e-9)
    assert np.allclose(v[left | bottom, 1], 0.0, atol=1e-9)
    assert np.allclose(v[bottom, 0], 0.0, atol=1e-9)
    slope = np.polyfit(y, p - pd, 1)[0]
    assert slope == pytest.approx(-1.25 * 9.81, rel=1e-9)  # p_total - p = rho_F g . x
    chi = m.cell_data["chi"][0]
    assert set(np.unique(chi)) == {0.0, 1.0}


def test_freefem_mass_matrix_is_the_p1_mass_matrix(coarse_run):
    from conftest import p1_mass_matrix

    result, _ = coarse_run
    work = result.folder / "work"
    smesh = fields.read_mesh(work / "structure.msh")
    exported = fields.read_binary_matrix(work / "mass.bin").toarray()
    scalar = p1_mass_matrix(smesh.points, smesh.triangles).toarray()
    assert np.allclose(exported[0::2, 0::2], scalar, rtol=1e-12, atol=1e-12)
    assert np.allclose(exported[1::2, 1::2], scalar, rtol=1e-12, atol=1e-12)
    assert np.allclose(exported[0::2, 1::2], 0.0)


def test_the_mesh_step_starts_before_the_numerical_modules_load(tmp_path):
    """pipeline.run starts FreeFem++ on the mesh script, then imports numpy and the run's modules
    while it meshes: in a fresh interpreter, numpy is not loaded when the mesh step starts."""
    case_file = make_case(tmp_path, **PER_STEP)
    probe = f"""
import sys
from fsi_cli import case, freefem, pipeline
started = []
original = freefem.start_script
def start_script(ff, script, *args, **kw):
    started.append((script.name, "numpy" in sys.modules))
    return original(ff, script, *args, **kw)
freefem.start_script = start_script
result = pipeline.run(case.load({str(case_file)!r}), {str(tmp_path / "run")!r})
print(result.summary["status"], started[:2])
"""
    proc = run_probe(probe, tmp_path)
    assert proc.stdout.split()[0] == "converged"
    assert "[('mesh.edp', False), ('fluid.edp', True)]" in proc.stdout


def test_a_freefem_that_cannot_start_is_recorded_in_the_summary(tmp_path):
    """The mesh step is started before the run's modules load; a FreeFem++ that cannot start
    still ends the run as a failed step with its summary, not with a traceback."""
    from fsi_cli.errors import FreeFemError

    missing = freefem.FreeFem(str(tmp_path / "no-freefem"), freefem.find_plugin_dir())
    with pytest.raises(FreeFemError, match="cannot start"):
        pipeline.run(case_mod.load(make_case(tmp_path)), tmp_path / "run", ff=missing)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "freefem_failed" and "cannot start" in summary["error"]
