"""Faults: FreeFEM crashing, hanging, writing garbage; Ctrl-C, SIGTERM and SIGKILL midway, and --resume."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner

from conftest import same_result, processes_running, make_fake_freefem, relative_folder, PER_STEP
from fsi_cli import case as case_mod
from fsi_cli import pipeline
from fsi_cli.cli import main
from fsi_cli.resources import cases_dir

ROOT = Path(__file__).resolve().parent.parent
COARSE = {"geometry.fluid.mesh_size": 15.0, "geometry.structure.mesh_size": 15.0,
          "output.pictures": False}


def soft_case(tmp_path: Path, **changes) -> Path:
    """The soft building at a coarse size: six Aitken iterations, enough to stop midway."""
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "hard" / "soft_building.toml"),
                                **{**COARSE, **PER_STEP, "output.folder": relative_folder(tmp_path / "run"), **changes})
    path = tmp_path / "soft.toml"
    path.write_text(tomli_w.dumps(c.model_dump(mode="json", exclude_none=True)))
    return path


def invoke(args, env_freefem=None, monkeypatch=None):
    if env_freefem:
        monkeypatch.setenv("FREEFEM", env_freefem)
    return CliRunner().invoke(main, args)


@pytest.mark.parametrize(
    "step, k, before, after, expected",
    [
        ("structure", 1, "os.kill(os.getpid(), signal.SIGSEGV)", "pass", "killed by signal 11"),
        ("structure", 1, "pass", "pathlib.Path('utilde_2.txt').write_text('garbage')", "expected an array length"),
        ("fluid", 0, "pass", "p = pathlib.Path('flow_0.bin'); p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])",
         "truncated"),
        ("structure", 1, "pass", "pathlib.Path('utilde_2.txt').unlink()", "field file missing"),
        ("mesh", None, "pass", "pathlib.Path('mass.bin').write_bytes(b'')", "empty"),
        ("mesh", None, "pass",
         "p = pathlib.Path('fluid_vertex_dofs.bin'); p.write_bytes(p.read_bytes()[:-8])",
         "'pressure_hydrostatic' has"),
    ],
    ids=["crash-by-signal", "garbage", "truncated", "missing", "empty-matrix", "dof-map-truncated"],
)
def test_a_broken_step_is_exit_4_naming_step_iteration_and_log(tmp_path, monkeypatch, step, k, before, after, expected):
    fake = make_fake_freefem(tmp_path, step, k, before, after)
    res = invoke(["run", str(soft_case(tmp_path))], fake, monkeypatch)
    assert res.exit_code == 4, res.output
    where = "mesh" if step == "mesh" else f"{step} step, iteration {k + 1}"
    assert where in res.stderr and expected in res.stderr
    assert "log:" in res.stderr and ".log" in res.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == "freefem_failed" and not s["converged"]


def test_a_hang_is_killed_at_the_step_timeout(tmp_path, monkeypatch):
    fake = make_fake_freefem(tmp_path, "fluid", 0, "time.sleep(60)")
    start = time.monotonic()
    res = invoke(["run", str(soft_case(tmp_path, **{"run.step_timeout": 2.0}))], fake, monkeypatch)
    assert res.exit_code == 4 and "timeout of 2 s" in res.stderr and "fluid step, iteration 1" in res.stderr
    assert time.monotonic() - start < 30


def _start(case_path: Path, fake: str) -> subprocess.Popen:
    env = {**os.environ, "FREEFEM": fake, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "fsi_cli", "run", str(case_path), "--quiet"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _wait_for(path: Path, proc: subprocess.Popen, seconds: float = 60) -> None:
    end = time.monotonic() + seconds
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, f"{path} never appeared"
        time.sleep(0.05)
    time.sleep(0.3)


_processes_running = processes_running


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reference")
    c = case_mod.load(soft_case(folder))
    return pipeline.run(c, folder / "run")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupt_ends_the_child_keeps_results_and_resumes(tmp_path, uninterrupted, sig):
    fake = make_fake_freefem(tmp_path, "fluid", 2, "time.sleep(120)")
    path = soft_case(tmp_path)
    proc = _start(path, fake)
    _wait_for(tmp_path / "run" / "logs" / "fluid_0003.log", proc)
    os.kill(proc.pid, sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert err.decode().rstrip().endswith("interrupted; continue with: fsi run --resume run")  # output.folder is relative
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["iterations"] == 2
    # the sleeping FreeFem++ stand-in was ended with the run
    assert _processes_running(fake) == []
    res = CliRunner().invoke(main, ["run", "--resume", str(tmp_path / "run"), "--quiet", "--accept-invalid"])
    assert res.exit_code == 0, res.output
    same_result(tmp_path / "run", uninterrupted)


def test_a_killed_run_resumes_to_the_uninterrupted_result(tmp_path, uninterrupted):
    fake = make_fake_freefem(tmp_path, "structure", 3, "time.sleep(120)")
    proc = _start(soft_case(tmp_path), fake)
    _wait_for(tmp_path / "run" / "logs" / "structure_0004.log", proc)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    for pid in _processes_running(fake):  # the stand-in, orphaned by the SIGKILL
        os.kill(pid, signal.SIGKILL)
    assert not (tmp_path / "run" / "summary.json").exists()  # killed: no summary, but checkpoints
    with np.load(tmp_path / "run" / "work" / "checkpoint.npz") as checkpoint:
        assert json.loads(checkpoint["meta"].tobytes())["iteration"] == 3
    res = CliRunner().invoke(main, ["run", "--resume", str(tmp_path / "run"), "--accept-invalid"])
    assert res.exit_code == 0, res.output
    assert "resuming after iteration 3" in res.stderr
    same_result(tmp_path / "run", uninterrupted)


def test_resume_refuses_finished_runs_and_other_folders(tmp_path, uninterrupted):
    res = CliRunner().invoke(main, ["run", "--resume", str(uninterrupted.folder)])
    assert res.exit_code == 2 and "nothing to resume" in res.stderr
    res = CliRunner().invoke(main, ["run", "--resume", str(tmp_path)])
    assert res.exit_code == 2 and "not an fsi run folder" in res.stderr
