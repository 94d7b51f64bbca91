"""Issue #22, item 2: fsi's own MUMPS plugin (fsi_cli/plugins/fsi_mumps.cpp, the AMD ordering)
is built by ./dev.sh, loaded as `sparsesolver` where it exists, gives MUMPS_seq's numbers to
rounding, falls back to MUMPS_seq where it was not built, and is code: refused from a folder
another user can change."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from conftest import make_case
from test_shared_folders import canary_plugin
from fsi_cli import case as case_mod
from fsi_cli import freefem, templates
from fsi_cli.cli import main

TINY = {"geometry__fluid__mesh_size": 15.0, "geometry__structure__mesh_size": 15.0, "output__pictures": False,
        "output__vtk_every_iteration": False}
BUILT = Path(sys.prefix) / "lib" / "fsi" / "plugins" / "fsi_mumps.so"


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def loads(scripts: dict[str, str]) -> set[str]:
    return {line.split('"')[1] for text in scripts.values() for line in text.splitlines() if line.startswith("load ")}


@pytest.fixture
def built(monkeypatch):
    """The plugin ./dev.sh built into this installation; FSI_PLUGIN_DIR left to its default."""
    monkeypatch.delenv(freefem.FSI_PLUGIN_DIR, raising=False)
    assert BUILT.is_file(), f"{BUILT} is missing: ./dev.sh builds fsi's MUMPS plugin (run the tests with ./dev.sh test)"
    # built from this source, not an older one: dev.sh builds again when the source changes
    source = Path(__file__).resolve().parents[1] / "fsi_cli" / "plugins" / "fsi_mumps.cpp"
    stamp = (BUILT.parent / "fsi_mumps.sha256").read_text().strip()
    assert stamp == hashlib.sha256(source.read_bytes()).hexdigest(), "fsi_mumps.so is older than its source: ./dev.sh"
    return BUILT


# ------------------------------------------------------------------ which plugin the scripts load
def test_the_scripts_load_the_built_plugin_instead_of_mumps_seq(built):
    scripts = templates.render(case_mod.load(make_case(Path.cwd())))
    names = loads(scripts)
    assert str(built.with_suffix("")) in names and not any(n.endswith("/MUMPS_seq") for n in names), names


def test_without_the_plugin_the_scripts_load_mumps_seq(tmp_path, monkeypatch):
    monkeypatch.setenv(freefem.FSI_PLUGIN_DIR, str(tmp_path))  # a folder without it
    names = loads(templates.render(case_mod.load(make_case(tmp_path))))
    folder = freefem.trusted_plugin_dir(freefem.find_plugin_dir())
    assert f"{folder}/MUMPS_seq" in names and not any("fsi_mumps" in n for n in names), names
    assert freefem.sparse_solver("mumps").startswith("MUMPS_seq")
    monkeypatch.setenv(freefem.FSI_PLUGIN_DIR, "")  # none at all
    assert freefem.fsi_mumps() is None and freefem.sparse_solver("mumps").startswith("MUMPS_seq")


def test_umfpack_loads_neither(built, tmp_path):
    scripts = templates.render(case_mod.load(make_case(tmp_path, run__solver="umfpack")))
    assert not any("MUMPS" in n or "fsi_mumps" in n for n in loads(scripts))
    assert freefem.sparse_solver("umfpack") == "UMFPACK"


# ------------------------------------------------------------------ what FreeFEM does with it
@pytest.mark.freefem
def test_the_plugin_is_sparsesolver_and_orders_with_amd(built, tmp_path):
    """Loaded, it is what `solver = sparsesolver` builds (MUMPS's own report says AMD), and its
    solves, plain and transposed, are right."""
    script = tmp_path / "amd.edp"
    script.write_text(f'load "{built.with_suffix("")}"\n'
                      "mesh Th = square(30, 30);\nfespace Vh(Th, P1);\nVh u, v;\n"
                      "varf a(u, v) = int2d(Th)(dx(u) * dx(v) + dy(u) * dy(v) + 3 * dx(u) * v) + int2d(Th)(v)"
                      " + on(1, 2, 3, 4, u = 0);\n"
                      "verbosity = 4;\nmatrix A = a(Vh, Vh, tgv = -1, solver = sparsesolver);\nverbosity = 0;\n"
                      "real[int] b = a(0, Vh, tgv = -1);\n"
                      "u[] = A^-1 * b;\nreal[int] r = A * u[]; r -= b;\n"
                      "real[int] w = A'^-1 * b;\nreal[int] s = A' * w; s -= b;\n"
                      'cout << "RESIDUALS " << r.linfty / b.linfty << " " << s.linfty / b.linfty << endl;\n')
    ff = freefem.locate()
    freefem.run_script(ff, script, tmp_path, tmp_path / "amd.log", timeout=120)
    log = (tmp_path / "amd.log").read_text()
    assert "Ordering based on AMD" in log, log[-2000:]
    residuals = [float(x) for x in log.split("RESIDUALS")[1].split()[:2]]
    assert max(residuals) < 1e-12, residuals


def summary_of(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def close(a, b, rel=1e-10) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(close(a[k], b[k], rel) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(close(x, y, rel) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= rel * max(abs(a), abs(b), 1e-300)
    return a == b


@pytest.mark.freefem
@pytest.mark.parametrize("resident", [False, True])
def test_a_run_with_the_plugin_gives_mumps_seqs_numbers(built, tmp_path, monkeypatch, resident):
    case = make_case(tmp_path, run__resident=resident, **TINY)
    assert cli("run", case, "--out", tmp_path / "amd", "--quiet").exit_code == 0
    monkeypatch.setenv(freefem.FSI_PLUGIN_DIR, "")
    assert cli("run", case, "--out", tmp_path / "scotch", "--quiet").exit_code == 0
    amd, scotch = summary_of(tmp_path / "amd"), summary_of(tmp_path / "scotch")
    assert amd["freefem"]["sparse_solver"] == "fsi_mumps (MUMPS, AMD ordering)"
    assert scotch["freefem"]["sparse_solver"] == "MUMPS_seq (MUMPS, SCOTCH ordering)"
    assert "fsi_mumps" in (tmp_path / "amd" / "scripts" / "fluid.edp").read_text()
    assert "fsi_mumps" not in (tmp_path / "scotch" / "scripts" / "fluid.edp").read_text()
    assert amd["status"] == scotch["status"] == "converged" and amd["iterations"] == scotch["iterations"]
    for key in ("max_displacement", "v_structure_l2", "forces", "probes", "chi_area_ratio"):
        assert close(amd[key], scotch[key]), (key, amd[key], scotch[key])
    # the change of the last iteration is a difference of two nearly equal iterates: it keeps the
    # rounding of the displacement, not of itself
    assert abs(amd["displacement_change"] - scotch["displacement_change"]) <= 1e-10 * scotch["max_displacement"]
    # and not by chance: the two differ in their last digits, as two orderings' roundings do
    assert amd["max_displacement"] != scotch["max_displacement"] or amd["forces"] != scotch["forces"]


@pytest.mark.freefem
def test_doctor_names_the_sparse_solver(built):
    res = cli("doctor")
    assert "sparse solver: fsi_mumps (MUMPS, AMD ordering)" in res.output and "fsi_mumps  loads" in res.output, res.output


# ------------------------------------------------------------------ a plugin is code
def one_line_error(res, *needles) -> None:
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fsi: error: "), res.stderr
    for needle in needles:
        assert str(needle) in lines[0], (needle, lines[0])


@pytest.mark.parametrize("what", ["folder", "plugin"])
def test_a_plugin_others_can_write_is_refused_and_never_loaded(tmp_path, monkeypatch, what):
    assert shutil.which("gcc"), "gcc is needed to build the canary plugin"
    folder, canary = tmp_path / "plugins", tmp_path / "canary"
    so = canary_plugin(folder / "fsi_mumps.so", canary)
    os.chmod(folder, 0o755)
    os.chmod(so, 0o755)
    os.chmod(folder if what == "folder" else so, 0o777 if what == "folder" else 0o775)
    monkeypatch.setenv(freefem.FSI_PLUGIN_DIR, str(folder))
    res = cli("run", make_case(tmp_path, **TINY), "--out", tmp_path / "run", "--quiet")
    assert res.exit_code == 4, res.output
    one_line_error(res, "fsi's plugin folder", folder if what == "folder" else so, "is writable by other users")
    assert not (tmp_path / "run").exists() and not canary.exists()
    res = cli("render", make_case(tmp_path, **TINY), "--out", tmp_path / "rendered")
    assert res.exit_code == 4 and not canary.exists(), res.output


def test_a_plugin_another_user_owns_is_refused(tmp_path, monkeypatch):
    if os.geteuid() != 0:
        pytest.fail("run as root: the test gives the plugin to another user")
    folder, canary = tmp_path / "plugins", tmp_path / "canary"
    so = canary_plugin(folder / "fsi_mumps.so", canary)
    os.chmod(folder, 0o755)
    os.chown(so, 65534, 65534)  # nobody
    monkeypatch.setenv(freefem.FSI_PLUGIN_DIR, str(folder))
    res = cli("run", make_case(tmp_path, **TINY), "--out", tmp_path / "run", "--quiet")
    assert res.exit_code == 4, res.output
    one_line_error(res, so, "is owned by another user (uid 65534)")
    assert not (tmp_path / "run").exists() and not canary.exists()


def test_a_plugin_folder_that_is_not_a_plain_path_is_refused(tmp_path, monkeypatch):
    odd = tmp_path / "plug ins"
    odd.mkdir()
    (odd / "fsi_mumps.so").write_bytes(b"")
    monkeypatch.setenv(freefem.FSI_PLUGIN_DIR, str(odd))
    with pytest.raises(freefem.FreeFemError, match="not a plain absolute path"):
        freefem.fsi_mumps()
