"""Solvers that report (issue #23): the Navier-Stokes and St. Venant-Kirchhoff Newton iterations,
their residuals in the step log, history.csv and the progress line; a failed Newton diagnosed
with its figures and what to try, and its last iterate's VTK and pictures. Through the real
FreeFem++, on the FSI1 flap at four times its mesh sizes."""

import csv
import json

import pytest
from click.testing import CliRunner

from fsi_cli.cli import main
from fsi_cli.resources import cases_dir

FLAP = cases_dir() / "validation" / "fsi1.toml"
COARSE = ["--set", "geometry.fluid.mesh_size=0.08", "--set", "geometry.holes.cylinder.mesh_size=0.0072",
          "--set", "geometry.structure.mesh_size=0.0072"]


def run(tmp_path, *extra):
    return CliRunner().invoke(main, ["run", str(FLAP), "--out", str(tmp_path / "run"), *COARSE, *extra])


def history(tmp_path) -> list[dict]:
    with open(tmp_path / "run" / "history.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_without_a_continuation_a_failed_newton_says_which_key_asks_for_one(tmp_path):
    res = run(tmp_path, "--set", "fluid.viscosity=1e-3", "--set", "fluid.newton_max_iterations=6")
    assert res.exit_code == 3, res.output
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == "newton_not_converged" and "fluid.newton_continuation = true" in s["diagnosis"]
    assert "continuation: Newton under" not in (tmp_path / "run" / "logs" / "fluid_0001.log").read_text()


def test_a_failed_navier_stokes_newton_names_its_figures_what_to_try_and_leaves_its_last_iterate(tmp_path):
    res = run(tmp_path, "--set", "fluid.viscosity=1e-3", "--set", "fluid.newton_continuation=true")
    assert res.exit_code == 3, res.output
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == "newton_not_converged" and s["stopped_at_iteration"] == 1
    # rho U L / mu with the mean inflow speed FreeFEM measured (0.192 m/s on this mesh) and L = 0.1 m
    assert s["reynolds"]["value"] == pytest.approx(1000 * s["reynolds"]["speed"] * 0.1 / 1e-3)
    assert 1.5e4 < s["reynolds"]["value"] < 2.5e4
    assert s["newton_iterations"] == 20
    # Newton from Stokes failed, and so did a continuation in the inflow, down to 1/64 of it
    for figure in ("Reynolds number 1.9", "the last steps of the continuation's last stage", "20: residual",
                   "a continuation in the inflow (5 stages) reached 0 of it", "a finer mesh"):
        assert figure in s["diagnosis"], figure
    # every clause of the diagnosis on a line of its own, none cut short
    assert "\n  Reynolds number 1.9" in res.stderr and "\n  try a finer mesh" in res.stderr
    # the iteration Newton failed in has its row, with the Newton figures
    rows = history(tmp_path)
    assert len(rows) == 1 and rows[0]["note"] == "stopped: newton_not_converged"
    assert rows[0]["newton_iterations"] == "20" and float(rows[0]["newton_residual"]) > 0
    assert rows[0]["newton_continuation"] == "0.0"
    assert "Newton 20 (residual" in res.stderr and "continuation to 0 of the inflow" in res.stderr  # the progress line
    log = (tmp_path / "run" / "logs" / "fluid_0001.log").read_text()
    assert "Newton 1: residual 1, update" in log and "Newton 20: residual" in log
    assert "continuation: Newton under 0.015625 of the inflow" in log
    # the last iterate, said to be one
    assert (tmp_path / "run" / "figures" / "velocity.png").is_file()
    assert (tmp_path / "run" / "vtk" / "fluid_final.vtu").is_file()
    text = json.loads((tmp_path / "run" / "vtk" / "fields.json").read_text())
    assert "not a solution" in text["fluid_final_state"]
    assert (tmp_path / "run" / "vtk" / "structure_final.vtu").is_file()


def test_newton_iterations_of_the_fluid_and_the_structure_reach_history_and_the_progress_line(tmp_path):
    res = run(tmp_path, "--set", "coupling.tolerance=0.1", "--set", "output.pictures=false", "--accept-invalid")
    assert res.exit_code == 0, res.output
    rows = history(tmp_path)
    assert len(rows) >= 2
    for row in rows:
        assert int(row["newton_iterations"]) >= 1 and float(row["newton_residual"]) >= 0
        assert float(row["newton_update"]) < 1e-6  # below fluid.newton_tolerance: it converged
        assert int(row["structure_newton_iterations"]) >= 1 and float(row["structure_newton_update"]) < 1e-6
    assert "  Newton " in res.stderr and "  structure Newton " in res.stderr
    assert "Newton 1: residual 1, update" in (tmp_path / "run" / "logs" / "structure_0001.log").read_text()


def test_a_failed_structure_newton_is_diagnosed_with_its_steps(tmp_path):
    res = run(tmp_path, "--set", "structure.newton_max_iterations=1", "--set", "output.pictures=false")
    assert res.exit_code == 3, res.output
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == "structure_newton_not_converged"
    assert "1: residual 1.0e+00, update" in s["diagnosis"] and "try" in s["diagnosis"]
    row = history(tmp_path)[-1]
    assert row["note"] == "stopped: structure_newton_not_converged" and row["structure_newton_iterations"] == "1"
    assert int(row["newton_iterations"]) >= 1  # the fluid step of that iteration is recorded too


def test_a_newton_whose_residual_still_falls_asks_for_more_steps_not_a_continuation():
    from fsi_cli import protocol as p
    from fsi_cli.case import load
    from fsi_cli.physics import convection

    case = load(FLAP)
    falling = {p.NEWTON_CHANGE: 1e-3, **{f"{p.NEWTON_RESIDUAL}{i}": 10.0 ** -i for i in range(1, 6)},
               **{f"{p.NEWTON_UPDATE}{i}": 10.0 ** -i for i in range(1, 6)}}
    text = convection.diagnosis(case, falling)  # no inflow speed among the scalars: no Reynolds number
    assert "still falling" in text and "fluid.newton_max_iterations (20 now)" in text and "continuation" not in text
    assert "2: residual 1.0e-02" in text and "1: residual" not in text  # the last four steps only


def test_a_running_steps_newton_lines_become_progress_events_whole_lines_only(tmp_path):
    from fsi_cli.runner import newton

    log = tmp_path / "fluid_0001.log"
    log.write_bytes(b"$ FreeFem++ ...\ninit MUMPS_SEQ: MPI_Init\nNewton 1: residual 1, update 0.5\nNewton 2: resid")
    events = []
    watch = newton.LogWatch(log, "fluid", 3, events.append, quiet=0.0)
    watch.poll()
    assert events == [{"event": "newton", "step": "fluid", "iteration": 3, "newton": 1, "residual": 1.0, "update": 0.5}]
    with open(log, "ab") as f:
        f.write(b"ual 0.0123, update 4.5e-05\nNewton 3: residual nan, update x\n")
    watch.poll()
    assert [(e["newton"], e["residual"], e["update"]) for e in events[1:]] == [(2, 0.0123, 4.5e-05)]
    # a watch that ends reads what its polls had not: the step's last lines are never lost
    with open(log, "ab") as f:
        f.write(b"Newton 4: residual 1e-9, update 1e-12\n")
    with newton.LogWatch(log, "fluid", 3, events.append, quiet=0.0) as last:
        last._offset = watch._offset   # as if it had read what the first one read
    assert [e["newton"] for e in events] == [1, 2, 4]
