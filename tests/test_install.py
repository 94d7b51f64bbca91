"""The installed `fsi` (not the checkout) finds its templates and the embedded case."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

FSI = shutil.which("fsi", path=os.path.dirname(sys.executable)) or shutil.which("fsi")


@pytest.mark.skipif(FSI is None, reason="fsi console script not installed in this environment")
def test_installed_console_script_renders_the_default_case(tmp_path):
    out = tmp_path / "scripts"
    proc = subprocess.run([FSI, "render", "--out", str(out)], cwd=tmp_path, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": ""})
    assert proc.returncode == 0, proc.stderr
    # and the resident process's script where the run would take it (fsi's MUMPS plugin built)
    from fsi_cli import resources

    resident = ["resident.edp"] if resources.fsi_mumps_built() else []
    assert sorted(p.name for p in out.iterdir()) == sorted([".fsi-render", "fluid.edp", "mesh.edp", "run.sh", "stop.edp",
                                                            "structure.edp", *resident])
    mesh = (out / "mesh.edp").read_text()
    assert "real fx0 = 0.0, fy0 = 0.0, flx = 750.0, fly = 540.0;" in mesh  # the tall building's box
    assert "macro stokes(" in (out / "fluid.edp").read_text()  # templates/_forms.edp.j2 was installed
    assert "macro totalPressure(" in (out / "fluid.edp").read_text()  # and templates/effects/


@pytest.mark.skipif(FSI is None, reason="fsi console script not installed in this environment")
def test_installed_package_data_is_inside_the_package(tmp_path):
    code = "from fsi_cli import resources; print(resources.templates_dir()); print(resources.default_case_path())"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": ""})
    assert proc.returncode == 0, proc.stderr
    templates, case = proc.stdout.split()
    assert Path(templates).is_dir() and Path(case).is_file()
    assert "site-packages" in templates, "templates must come from the installed package"


def test_help_documents_exit_codes():
    from click.testing import CliRunner

    from fsi_cli.cli import main

    res = CliRunner().invoke(main, ["--help"])
    text = " ".join(res.output.split())
    for code in ("0 converged", "1 internal error", "2 bad case file", "3 not converged", "4 FreeFem++ missing",
                 "5 a file or folder could not be written", "130 interrupted"):
        assert code in text


@pytest.mark.skipif(FSI is None, reason="fsi console script not installed in this environment")
def test_doctor_reports_version_and_plugins():
    proc = subprocess.run([FSI, "doctor"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "version:       4." in proc.stdout
    for plugin in ("iovtk", "gmsh", "medit"):
        assert f"{plugin}" in proc.stdout and "DOES NOT LOAD" not in proc.stdout


@pytest.mark.skipif(FSI is None, reason="fsi console script not installed in this environment")
def test_every_subpackage_is_installed(tmp_path):
    """pyproject lists the packages by hand (the templates and cases are mapped in): one left out
    installs an fsi that fails at its first import of it."""
    root = Path(__file__).resolve().parent.parent / "fsi_cli"
    subpackages = sorted(p.parent.name for p in root.glob("*/__init__.py"))
    code = "; ".join(f"import fsi_cli.{name}" for name in subpackages)
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": ""})
    assert proc.returncode == 0, proc.stderr
