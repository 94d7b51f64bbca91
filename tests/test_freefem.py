"""The FreeFem++ runner and the agreement of Python's norm with FreeFEM's integrals (real FreeFem++)."""

import numpy as np
import pytest

from fsi_cli import fields, freefem
from fsi_cli.errors import FreeFemError
from conftest import l2_norm, p1_mass_matrix


@pytest.fixture(scope="module")
def ff():
    return freefem.locate()


def test_freefem_and_plugins_are_found(ff):
    assert ff.plugin_dir is not None, "libfreefem++ plugins not found"


def test_missing_executable_is_a_freefem_error(monkeypatch):
    monkeypatch.setenv("FREEFEM", "/nonexistent/FreeFem++")
    with pytest.raises(FreeFemError, match="not an executable"):
        freefem.locate()


def test_failure_names_the_step_and_shows_the_log_tail(ff, tmp_path):
    script = tmp_path / "bad.edp"
    script.write_text("real a = 1;\nthis is not freefem;\n")
    with pytest.raises(FreeFemError) as info:
        freefem.run_script(ff, script, tmp_path, tmp_path / "bad.log", step="fluid step, iteration 3")
    text = str(info.value)
    assert "fluid step, iteration 3" in text and "bad.log" in text and "exit code" in text
    assert "Error line number 2" in info.value.log_tail


def test_hang_past_the_timeout_is_killed(ff, tmp_path):
    script = tmp_path / "hang.edp"
    script.write_text("real s = 0;\nwhile (1) { s += 1; }\n")
    with pytest.raises(FreeFemError, match="timeout of 1 s"):
        freefem.run_script(ff, script, tmp_path, tmp_path / "hang.log", timeout=1.0)


def test_python_norm_matches_freefem_integral(ff, tmp_path):
    # FreeFEM integrates |u|^2 of a P1 field exactly; the Python mass matrix must agree
    script = tmp_path / "norm.edp"
    script.write_text(
        """
mesh Ts = square(3, 11, [180 + 30 * x, 180 * y]);
savemesh(Ts, "s.msh");
fespace Ws(Ts, [P1, P1]);
Ws [ux, uy] = [1e-3 * y * sin(x), -2e-4 * y^2 + x];
{ ofstream f("u.txt"); f.precision(17); f << ux[] << endl; }
{ ofstream f("n.txt"); f.precision(17); f << sqrt(int2d(Ts, qforder = 5)(ux^2 + uy^2)) << endl; }
"""
    )
    freefem.run_script(ff, script, tmp_path, tmp_path / "norm.log")
    mesh = fields.read_mesh(tmp_path / "s.msh")
    u = fields.split_vector(fields.read_array(tmp_path / "u.txt", expected=2 * mesh.n_vertices))
    expected = float((tmp_path / "n.txt").read_text())
    assert l2_norm(u, p1_mass_matrix(mesh.points, mesh.triangles)) == pytest.approx(expected, rel=1e-12)
    assert mesh.n_triangles == 66 and np.isclose(mesh.areas().sum(), 30 * 180)
