"""--resume continues a run to the uninterrupted run's result, to the last bit: every accelerator's
state is checkpointed exactly, and each FreeFem++ step is a function of its input files alone
(issue #23). Through the real FreeFem++."""

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w
from click.testing import CliRunner

from conftest import relative_folder
from fsi_cli import case as case_mod
from fsi_cli import freefem, pipeline
from fsi_cli.cli import main
from fsi_cli.resources import cases_dir

ROOT = Path(__file__).resolve().parent.parent
ENDED = 300  # seconds: only to tell "it ended" from "it hangs", never a measure
# wall-clock columns: the only ones a resumed run may differ in
TIMES = {"fluid_seconds", "structure_seconds", "fluid_assembly_seconds", "fluid_solve_seconds", "read_seconds",
         "write_seconds", "iteration_seconds", "elapsed_seconds", "newton_seconds"}

# Run in a child process: after the k-th checkpoint is in place, the process sends itself SIGINT,
# as a Ctrl-C right after iteration k would.
STOPPING_RUN = """
import os, signal, sys
from pathlib import Path
at = int(sys.argv[1])
real, seen = os.replace, [0]
def replace(src, dst, *args, **kwargs):
    real(src, dst, *args, **kwargs)
    if Path(os.fspath(dst)).name == "checkpoint.npz":
        seen[0] += 1
        if seen[0] == at:
            os.kill(os.getpid(), signal.SIGINT)
os.replace = replace
from fsi_cli.cli import main
main(["run", sys.argv[2], "--quiet"])
"""


def soft_case(folder: Path, method: str) -> Path:
    """The soft building, coarse, to a tight tolerance: eight iterations whose last digits the
    accelerators carry from one iteration to the next."""
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "hard" / "soft_building.toml"), **{
        "geometry.fluid.mesh_size": 15.0, "geometry.structure.mesh_size": 15.0, "output.pictures": False,
        "coupling.tolerance": 1e-7, "coupling.method": method, "output.folder": relative_folder(folder / "run")})
    path = folder / "soft.toml"
    path.write_text(tomli_w.dumps(c.model_dump(mode="json", exclude_none=True)))
    return path


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    out = {}
    for method in ("aitken", "iqn-ils"):
        folder = tmp_path_factory.mktemp(method)
        out[method] = pipeline.run(case_mod.load(soft_case(folder, method)), folder / "run")
    return out


def _rows(folder: Path) -> list[dict]:
    with open(folder / "history.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIMES} for row in csv.DictReader(f)]


@pytest.mark.parametrize("method, at", [("aitken", 2), ("aitken", 5), ("iqn-ils", 3), ("iqn-ils", 6)],
                         ids=["aitken-2", "aitken-5", "iqn-ils-3", "iqn-ils-6"])
def test_an_interrupted_run_resumes_to_the_uninterrupted_result_bit_for_bit(tmp_path, references, method, at):
    reference = references[method]
    n = reference.summary["iterations"]
    assert n > at + 1  # the interrupt lands midway
    stopped = subprocess.run([sys.executable, "-c", STOPPING_RUN, str(at), str(soft_case(tmp_path, method))],
                             capture_output=True, text=True, timeout=ENDED, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert stopped.returncode == 130, stopped.stderr
    run = tmp_path / "run"
    res = CliRunner().invoke(main, ["run", "--resume", str(run), "--accept-invalid"])
    assert res.exit_code == 0, res.output
    assert f"resuming after iteration {at}" in res.stderr
    # every digit of every iteration: the changes, the relaxation factors, the forces, the residuals
    assert _rows(run) == _rows(reference.folder)
    # the final fields, byte for byte: the iterate and the last fluid solution
    for name in (f"u_{n}.txt", f"flow_{n - 1}.bin", f"utilde_{n}.txt"):
        assert (run / "work" / name).read_bytes() == (reference.folder / "work" / name).read_bytes(), name


def test_a_fluid_step_started_twice_writes_the_same_bytes(tmp_path, references):
    """What the resume relies on: FreeFem++ (MUMPS, and the Scotch ordering under it) gives the
    same digits for the same input files at every start."""
    ref = references["aitken"].folder
    work = tmp_path / "work"
    work.mkdir()
    for f in (ref / "work").iterdir():
        if f.name.endswith((".msh", ".txt")) and not f.name.startswith(("utilde", "load", "u_")) or f.name == "u_0.txt":
            (work / f.name).write_bytes(f.read_bytes())
    ff = freefem.locate()
    outputs = []
    for attempt in range(3):
        log = tmp_path / f"fluid_{attempt}.log"
        freefem.run_script(ff, ref / "scripts" / "fluid.edp", work, log, args=["-k", "0"], step="fluid")
        outputs.append((work / "flow_0.bin").read_bytes())
        (work / "flow_0.bin").unlink()
    assert outputs[0] == outputs[1] == outputs[2]


def test_a_flap_with_navier_stokes_warm_starts_and_svk_resumes_bit_for_bit(tmp_path):
    """The state kept between steps as files: Newton's warm start from the last flow, the moving
    conforming mesh, St. Venant-Kirchhoff's Newton from the last iterate."""
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "validation" / "fsi1.toml"), **{
        "geometry.fluid.mesh_size": 0.08, "geometry.holes.cylinder.mesh_size": 0.0072,
        "geometry.structure.mesh_size": 0.0072, "output.pictures": False, "coupling.tolerance": 1e-4})
    assert c.fluid.warm_start is not False and c.structure.law == "saint_venant_kirchhoff"
    ref_folder, stopped_folder = tmp_path / "ref", tmp_path / "stopped"
    ref_folder.mkdir()
    stopped_folder.mkdir()
    reference = pipeline.run(c, ref_folder / "run")
    n = reference.summary["iterations"]
    path = stopped_folder / "flap.toml"
    path.write_text(tomli_w.dumps(c.model_dump(mode="json", exclude_none=True) | {
        "output": {**c.output.model_dump(mode="json", exclude_none=True), "folder": relative_folder(stopped_folder / "run")}}))
    at = 3
    assert n > at + 1
    stopped = subprocess.run([sys.executable, "-c", STOPPING_RUN, str(at), str(path)], capture_output=True, text=True,
                             timeout=ENDED, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert stopped.returncode == 130, stopped.stderr
    run = stopped_folder / "run"
    res = CliRunner().invoke(main, ["run", "--resume", str(run), "--accept-invalid"])
    assert res.exit_code == 0, res.output
    assert _rows(run) == _rows(reference.folder)
    for name in (f"u_{n}.txt", f"flow_{n - 1}.bin"):
        assert (run / "work" / name).read_bytes() == (reference.folder / "work" / name).read_bytes(), name
