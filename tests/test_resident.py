"""The resident FreeFem++ process (run.resident): the numbers of per-step runs, one process per
run, and its faults (killed mid-step, hung past the step timeout, garbage answers), each exit 4
naming the step, and --resume continuing from the checkpoint in a new process."""

import json
import pytest
from click.testing import CliRunner

from conftest import make_counting_freefem, make_fake_resident, processes_running, same_result, run_probe
from fsi_cli import case as case_mod
from fsi_cli import fields, pipeline, protocol, templates
from fsi_cli.cli import main
from fsi_cli.resources import default_case_path
from test_faults import soft_case


RESIDENT = {"run.resident": True, "run.solver": "umfpack"}


@pytest.fixture(scope="module")
def per_step(tmp_path_factory):
    folder = tmp_path_factory.mktemp("per_step")
    return pipeline.run(case_mod.load(soft_case(folder)), folder / "run")


@pytest.fixture(scope="module")
def resident_run(tmp_path_factory):
    """An uninterrupted resident run: what a resumed one must give. With UMFPACK, which is bitwise
    reproducible: a resumed process that computes anything from what an earlier one left in memory
    (sharing the meshes between steps did: 5e-10 in the load after a resume) shows in the digits."""
    folder = tmp_path_factory.mktemp("resident")
    return pipeline.run(case_mod.load(soft_case(folder, **RESIDENT)), folder / "run")


def test_resident_gives_the_per_step_numbers_in_one_process(tmp_path, monkeypatch, per_step):
    fake, started = make_counting_freefem(tmp_path)
    monkeypatch.setenv("FREEFEM", fake)
    res = CliRunner().invoke(main, ["run", str(soft_case(tmp_path, **{"run.resident": True})), "--accept-invalid"])
    assert res.exit_code == 0, res.output
    run = tmp_path / "run"
    # one FreeFem++ process for the whole run, the mesh step's too
    assert [line.split()[-1] for line in started.read_text().splitlines()] == [str(run / "scripts" / "resident.edp")]
    s = json.loads((run / "summary.json").read_text())
    # the same iterations, and the numbers to rounding: the fluid matrix is summed as Stokes + penalization,
    # which rounds differently from one assembly of both (Aitken's six iterations amplify it to ~1e-12)
    assert s["status"] == per_step.summary["status"] and s["iterations"] == per_step.summary["iterations"]
    assert s["max_displacement"] == pytest.approx(per_step.summary["max_displacement"], rel=1e-9)
    n = s["iterations"]
    # the mesh step started the resident process, which ran every fluid and structure step and ended with the run
    mesh_log = (run / "logs" / "mesh.log").read_text()
    assert "resident.edp" in mesh_log and "> mesh 0\n" in mesh_log and "fluid mesh: " in mesh_log
    for i in range(1, n + 1):
        for step in ("fluid", "structure"):
            log = (run / "logs" / f"{step}_{i:04d}.log").read_text()
            assert f"> {step} {i - 1}\n" in log and "resident.edp" not in log
    assert processes_running(run / "scripts" / "resident.edp") == []
    # the mesh step's files are the per-step mesh step's, byte for byte (but for comment lines:
    # FreeFEM's text matrices carry the matrix's address in memory in one)
    def content(path):
        return b"".join(line for line in path.read_bytes().splitlines(True) if not line.startswith(b"#"))

    for name in protocol.mesh_step_files():
        assert content(run / "work" / name) == content(per_step.folder / "work" / name), name
    for i in range(n):
        a = fields.read_binary_array(run / "work" / f"flow_{i}.bin")
        b = fields.read_binary_array(per_step.folder / "work" / f"flow_{i}.bin")
        assert abs(a - b).max() <= 1e-9 * abs(b).max()


def test_the_resident_script_leaves_the_per_step_scripts_as_they_are():
    c = case_mod.with_overrides(case_mod.load(default_case_path()), **{"run.resident": True})
    scripts = templates.render(c)
    resident = scripts.pop("resident")
    # the scripts fsi render writes, and per-step runs use, do not depend on run.resident
    assert scripts == templates.render(case_mod.with_overrides(c, **{"run.resident": False}))
    assert resident.count("load \"") == scripts["fluid"].count("load \"")  # plugins loaded once
    # what is set up once: the Stokes matrix (P0 indicator) and the linear law's factorized matrix
    assert "if (stokesA.n == 0)" in resident and "if (structureA.n == 0)" in resident
    assert "matrix A = fluidStep" not in resident
    # the mesh step is a branch of the loop, its body the per-step mesh script's without its header
    assert 'if (command == "mesh")' in resident
    body = scripts["mesh"][scripts["mesh"].index("// Meshes of the fluid box D"):]
    assert body in resident


@pytest.mark.parametrize("fault, step, k, expected", [
    ("killed", "fluid", 2, "killed by signal 9"),
    ("hang", "structure", 1, "timeout of 3 s"),
    ("garbage", "fluid", 1, "answered 'fsi-done structure 99' instead of 'fsi-done fluid 1'"),
    ("ended", "structure", 2, "ended without answering"),
])
def test_a_resident_fault_is_exit_4_naming_the_step_and_resume_continues(tmp_path, monkeypatch, resident_run,
                                                                         fault, step, k, expected):
    fake = make_fake_resident(tmp_path, step, k, fault)
    monkeypatch.setenv("FREEFEM", fake)
    path = soft_case(tmp_path, **RESIDENT, **{"run.step_timeout": 3.0})
    res = CliRunner().invoke(main, ["run", str(path), "--accept-invalid"])
    assert res.exit_code == 4, res.output
    assert f"{step} step, iteration {k + 1}" in res.stderr and expected in res.stderr, res.stderr
    assert f"{step}_{k + 1:04d}.log" in res.stderr
    run = tmp_path / "run"
    s = json.loads((run / "summary.json").read_text())
    assert s["status"] == "freefem_failed" and s["iterations"] == k
    assert processes_running(fake) == [] and processes_running(run / "scripts" / "resident.edp") == []
    meshes = {name: (run / "work" / name).read_bytes() for name in protocol.mesh_step_files()}
    mesh_log = (run / "logs" / "mesh.log").read_text()
    res = CliRunner().invoke(main, ["run", "--resume", str(run), "--accept-invalid"])
    assert res.exit_code == 0, res.output
    same_result(run, resident_run)
    # the resumed run started a new resident process at its first step, iteration k + 1's fluid step,
    # and did not mesh again: it read the meshes the first process left
    log = (run / "logs" / f"fluid_{k + 1:04d}.log").read_text()
    assert "resident.edp" in log and "> mesh" not in log
    assert (run / "logs" / "mesh.log").read_text() == mesh_log
    assert {name: (run / "work" / name).read_bytes() for name in meshes} == meshes


@pytest.mark.parametrize("fault, expected", [
    ("killed", "killed by signal 9"),
    ("ended", "ended without answering"),
    ("garbage", "answered 'fsi-done structure 99' instead of 'fsi-done mesh 0'"),
])
def test_a_mesh_step_fault_in_the_resident_process_is_exit_4_naming_it_and_resume_meshes_again(
        tmp_path, monkeypatch, resident_run, fault, expected):
    fake = make_fake_resident(tmp_path, "mesh", 0, fault)
    monkeypatch.setenv("FREEFEM", fake)
    res = CliRunner().invoke(main, ["run", str(soft_case(tmp_path, **RESIDENT)), "--accept-invalid"])
    assert res.exit_code == 4, res.output
    assert "error: mesh: " in res.stderr and expected in res.stderr, res.stderr
    run = tmp_path / "run"
    assert "(log: run/logs/mesh.log)" in res.stderr
    s = json.loads((run / "summary.json").read_text())
    assert s["status"] == "freefem_failed" and s["iterations"] == 0
    assert not (run / "logs" / "fluid_0001.log").exists()
    assert processes_running(fake) == [] and processes_running(run / "scripts" / "resident.edp") == []
    # nothing was checkpointed: the resumed run starts again, its mesh step in a new resident process
    res = CliRunner().invoke(main, ["run", "--resume", str(run), "--accept-invalid"])
    assert res.exit_code == 0, res.output
    same_result(run, resident_run)
    assert "resident.edp" in (run / "logs" / "mesh.log").read_text()


def test_a_fluid_only_scene_runs_resident_with_the_per_step_numbers(tmp_path):
    from fsi_cli.resources import cases_dir

    c = case_mod.with_overrides(case_mod.load(cases_dir() / "validation" / "poiseuille.toml"),
                                **{"output.pictures": False, "run.solver": "umfpack"})
    per_step = pipeline.run(c, tmp_path / "per_step")
    resident = pipeline.run(case_mod.with_overrides(c, **{"run.resident": True}), tmp_path / "resident")
    assert resident.summary["status"] == per_step.summary["status"] == "converged"
    assert "> fluid 0" in (tmp_path / "resident" / "logs" / "fluid_0001.log").read_text()
    for name, probe in per_step.summary["probes"].items():
        assert resident.summary["probes"][name]["value"] == pytest.approx(probe["value"], rel=1e-12, abs=1e-14)


def test_an_interrupt_ends_the_resident_process_and_resume_continues(tmp_path, resident_run):
    import os
    import signal

    from test_faults import _start, _wait_for

    fake = make_fake_resident(tmp_path, "fluid", 2, "hang")
    proc = _start(soft_case(tmp_path, **RESIDENT), fake)
    run = tmp_path / "run"
    _wait_for(run / "logs" / "fluid_0003.log", proc)
    os.kill(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    s = json.loads((run / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["iterations"] == 2
    # the stand-in and the real FreeFem++ behind it ended with the run
    assert processes_running(fake) == [] and processes_running(run / "scripts" / "resident.edp") == []
    res = CliRunner().invoke(main, ["run", "--resume", str(run), "--quiet", "--accept-invalid"])
    assert res.exit_code == 0, res.output
    same_result(run, resident_run)


def test_a_sweep_of_resident_runs_on_threads_gives_the_per_step_numbers(tmp_path):
    from conftest import make_case

    def sweep(name, resident):
        path = make_case(tmp_path, name=f"{name}.toml", output__pictures=False, output__vtk_every_iteration=False,
                         run__resident=resident)
        out = tmp_path / name
        res = CliRunner().invoke(main, ["sweep", str(path), "--vary", "penalization.epsilon=1e-3,1e-4",
                                        "--out", str(out), "--jobs", "2"])
        assert res.exit_code == 0, res.output
        return out, sorted(p for p in out.iterdir() if (p / "summary.json").is_file())

    out, points = sweep("resident", True)
    _, reference = sweep("per_step", False)
    assert len(points) == len(reference) == 2
    for point, ref in zip(points, reference):
        # one resident process per point: started by its mesh step, or by its first fluid step
        # when the point took the mesh another point's step left in the sweep's mesh cache
        mesh_log, fluid_log = ((point / "logs" / name).read_text() for name in ("mesh.log", "fluid_0001.log"))
        if "not run again" in mesh_log:
            assert "resident.edp" in fluid_log
        else:
            assert "resident.edp" in mesh_log and "resident.edp" not in fluid_log
        a, b = (json.loads((p / "summary.json").read_text()) for p in (point, ref))
        assert a["iterations"] == b["iterations"]
        assert a["max_displacement"] == pytest.approx(b["max_displacement"], rel=1e-10)
    assert processes_running(out) == []


def test_a_killed_fsi_takes_its_resident_process_along(tmp_path):
    import os
    import signal
    import time

    from test_faults import _start, _wait_for

    fake = make_fake_resident(tmp_path, "fluid", 2, "hang")
    proc = _start(soft_case(tmp_path, **RESIDENT), fake)
    run = tmp_path / "run"
    _wait_for(run / "logs" / "fluid_0003.log", proc)
    assert processes_running(run / "scripts" / "resident.edp")
    os.killpg(proc.pid, signal.SIGKILL)  # fsi's own group: its FreeFem++ child has a session of its own
    proc.wait(timeout=30)
    # the parent-death signal ends the stand-in, and the real process behind it reads the end of its input
    end = time.monotonic() + 30
    while processes_running(run / "scripts" / "resident.edp") and time.monotonic() < end:
        time.sleep(0.1)
    assert processes_running(run / "scripts" / "resident.edp") == []


def test_the_resident_mesh_step_starts_before_the_numerical_modules_load(tmp_path):
    """As per step (test_run.py), the mesh step is handed to the resident process before numpy and
    the run's modules are imported, so that they load while it meshes."""

    case_file = soft_case(tmp_path, **RESIDENT)
    probe = f"""
import sys
from fsi_cli import case, pipeline, resident
handed = []
original = resident.Resident.begin
def begin(self, name, *args, **kw):
    handed.append((name, "numpy" in sys.modules))
    return original(self, name, *args, **kw)
resident.Resident.begin = begin
result = pipeline.run(case.load({str(case_file)!r}), {str(tmp_path / "run")!r})
print(result.summary["status"], handed[:2])
"""
    proc = run_probe(probe, tmp_path)
    assert "[('mesh', False), ('fluid', True)]" in proc.stdout, proc.stdout
