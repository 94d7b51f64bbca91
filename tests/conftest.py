"""Shared fixtures: the default case, coarse versions of it written as TOML."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest
import tomli_w

from fsi_cli.resources import default_case_path

# Coarse tall building: a few thousand fluid triangles, 2 x 12 structure squares.
# a process per step: what the fault-injection stand-in (make_fake_freefem) wraps, where a run
# would otherwise choose its resident process (tests/test_resident.py has the resident stand-in)
PER_STEP = {"run.resident": False}

COARSE = {
    ("geometry", "fluid", "mesh_size"): 15.0,  # two triangles across the building: resolved (validity)
    ("geometry", "structure", "mesh_size"): 15.0,
}


def default_case_dict() -> dict:
    return tomllib.loads(default_case_path().read_text())


def set_key(data: dict, dotted: str | tuple, value) -> dict:
    parts = dotted.split(".") if isinstance(dotted, str) else list(dotted)
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return data


def case_with(**changes):
    """The default case (full size), validated, with dotted-key changes (a__b for a.b)."""
    from fsi_cli import case as case_mod

    data = default_case_dict()
    for key, value in changes.items():
        set_key(data, key.replace("__", "."), value)
    return case_mod.validate(data)


@pytest.fixture(autouse=True)
def _in_tmp_path(tmp_path, monkeypatch):
    """Every test runs in its own tmp_path: a case file's output.folder is relative to the folder
    fsi runs in (it may not name another), so the cases the helpers write name folders under it."""
    monkeypatch.chdir(tmp_path)


def relative_folder(folder: Path) -> str | None:
    """`folder` as a case file's output.folder: relative to the current folder, without '..';
    None (no output.folder: the caller names the folder, with --out or pipeline.run) for a folder
    elsewhere, such as a module fixture's, made before the test's chdir."""
    import os

    rel = os.path.relpath(folder)
    return None if rel.split(os.sep)[0] == ".." else rel


def make_case(folder: Path, coarse: bool = True, name: str = "case.toml", **overrides) -> Path:
    """Write a case file: the default case, coarse, with dotted-key overrides (a__b for a.b)."""
    data = copy.deepcopy(default_case_dict())
    if coarse:
        for key, value in COARSE.items():
            set_key(data, key, value)
    if relative_folder(folder / "run") is not None:
        set_key(data, "output.folder", relative_folder(folder / "run"))
    for key, value in overrides.items():
        set_key(data, key.replace("__", "."), value)
    path = folder / name
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.fixture
def coarse_case(tmp_path) -> Path:
    return make_case(tmp_path)


FAKE_TEMPLATE = '''#!{python}
"""A FreeFem++ stand-in for fault injection: runs the real FreeFem++ and misbehaves at one step."""
import os, pathlib, signal, subprocess, sys, time
args = sys.argv[1:]
script = next((a for a in args if a.endswith(".edp")), "")
name = pathlib.Path(script).stem
k = int(args[args.index("-k") + 1]) if "-k" in args else None
hit = name == {step!r} and k == {k!r}
if hit:
{before}
code = subprocess.call([{real!r}] + args)
if hit and code == 0:
{after}
sys.exit(code)
'''


def make_fake_freefem(folder: Path, step: str, k: int | None, before: str = "pass", after: str = "pass") -> str:
    """Write a fake FreeFem++ that runs the real one but runs `before`/`after` (Python, in the
    step's work folder) around the given step ('mesh', 'fluid', 'structure') and iteration index k."""
    from fsi_cli import freefem

    indent = lambda code: "\n".join("    " + line for line in code.splitlines())  # noqa: E731
    import sys

    fake = folder / "FreeFem++"
    fake.write_text(FAKE_TEMPLATE.format(python=sys.executable, step=step, k=k, real=freefem.find_executable(),
                                         before=indent(before), after=indent(after)))
    fake.chmod(0o755)
    return str(fake)


FAKE_RESIDENT = '''#!{python}
"""A FreeFem++ stand-in for the resident process: runs the real FreeFem++ between fsi and it,
passing every line of fsi's on, and misbehaves once (marker file) when fsi hands it one step."""
import os, pathlib, signal, subprocess, sys, threading, time
real = {real!r}
args = sys.argv[1:]
if not any(a.endswith("resident.edp") for a in args):
    os.execv(real, [real] + args)
child = subprocess.Popen([real] + args, stdin=subprocess.PIPE)   # its output is fsi's

def follow():
    # the stand-in ends as the real process did: by the same signal, or with its exit code
    code = child.wait()
    if code < 0:
        os.kill(os.getpid(), -code)
    os._exit(code if code >= 0 else 128 - code)

threading.Thread(target=follow, daemon=True).start()
marker = pathlib.Path({marker!r})
for line in sys.stdin:
    if line.split() == [{step!r}, str({k!r})] and not marker.exists():
        marker.write_text("hit")
{action}
    child.stdin.write(line.encode())
    child.stdin.flush()
child.stdin.close()
time.sleep(3600)
'''

RESIDENT_FAULTS = {
    # mid-step: handed on, then killed at once, before the step can have answered
    "killed": "        child.stdin.write(line.encode()); child.stdin.flush(); child.kill()",
    "hang": "        time.sleep(120)",
    "garbage": "        sys.stdout.buffer.write(b'\\x00\\xff not an answer\\nfsi-done structure 99\\n'); sys.stdout.flush()",
    # gone without a word and with exit code 0 (the real process then reads the end of its input)
    "ended": "        os._exit(0)",
}


def make_fake_resident(folder: Path, step: str, k: int, fault: str) -> str:
    """A FreeFem++ stand-in that runs per-step scripts as the real one, and the resident process
    through a proxy that, the first time fsi hands it step `step` with index k, does `fault`
    (RESIDENT_FAULTS: killed mid-step, hangs, answers garbage)."""
    import sys

    from fsi_cli import freefem

    fake = folder / "FreeFem++"
    fake.write_text(FAKE_RESIDENT.format(python=sys.executable, real=freefem.find_executable(), step=step, k=k,
                                         marker=str(folder / "fault.hit"), action=RESIDENT_FAULTS[fault]))
    fake.chmod(0o755)
    return str(fake)


COUNTING = '''#!{python}
"""A FreeFem++ stand-in that writes down each process fsi starts (its arguments), then becomes the real one."""
import os, sys
with open({record!r}, "a") as f:
    f.write(" ".join(sys.argv[1:]) + "\\n")
os.execv({real!r}, [{real!r}] + sys.argv[1:])
'''


def make_counting_freefem(folder: Path) -> tuple[str, Path]:
    """A FreeFem++ stand-in (for FREEFEM) and the file where it lists every process started, one line each."""
    import sys

    from fsi_cli import freefem

    fake, record = folder / "FreeFem++", folder / "started.txt"
    fake.write_text(COUNTING.format(python=sys.executable, record=str(record), real=freefem.find_executable()))
    fake.chmod(0o755)
    return str(fake), record


def processes_running(marker, *more) -> list[int]:
    """Pids whose command line mentions every marker (what pgrep -f does, without procps, which a
    minimal Debian lacks)."""
    import os

    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if all(str(m) in cmdline for m in (marker, *more)):
                pids.append(int(entry.name))
    return pids


# Modules whose tests run the real FreeFem++ (or its stand-in) are marked `freefem`, so that
# `pytest -m "not freefem"` runs the pure tests (parsing, validation, templates, maths) in seconds.
FREEFEM_MODULES = {
    "test_run", "test_faults", "test_resident", "test_examples", "test_hard_cases", "test_signals", "test_executors", "test_fsi1",
    "test_physics", "test_render", "test_freefem", "test_folders", "test_study", "test_meshfiles", "test_pictures",
    "test_report", "test_install", "test_mesh_estimates", "test_shared_folders", "test_state", "test_batch_limits",
    "test_resume_exact", "test_solver_reports",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__.rsplit(".", 1)[-1] in FREEFEM_MODULES:
            item.add_marker(pytest.mark.freefem)


def same_result(resumed: Path, reference) -> None:
    """A resumed run's summary, last iterate and history are the uninterrupted run's."""
    import json

    import numpy as np

    from fsi_cli import fields

    s = json.loads((resumed / "summary.json").read_text())
    assert s["status"] == reference.summary["status"] and s["iterations"] == reference.summary["iterations"]
    assert s["max_displacement"] == pytest.approx(reference.summary["max_displacement"], rel=1e-12)
    n = s["iterations"]
    a = fields.read_array(resumed / "work" / f"u_{n}.txt")
    b = fields.read_array(reference.folder / "work" / f"u_{n}.txt")
    assert np.allclose(a, b, rtol=1e-12, atol=1e-14)
    history = (resumed / "history.csv").read_text().splitlines()
    assert len(history) == 1 + n  # no iteration counted twice or lost


# ------------------------------------------------------------------ a reference P1 mass matrix
# The product reads the structure's mass matrix from FreeFEM (work/mass.bin); this one, built from
# the mesh alone, is what the tests hold FreeFEM's matrix and norms against.
_P1_LOCAL = [[2.0, 1.0, 1.0], [1.0, 2.0, 1.0], [1.0, 1.0, 2.0]]  # times area / 12: exact on a triangle


def p1_mass_matrix(points, triangles):
    """M_ij = integral of phi_i phi_j over the mesh, for scalar P1 hat functions."""
    import numpy as np

    from fsi_cli.norms import SparseMatrix

    points, triangles = np.asarray(points, dtype=float), np.asarray(triangles, dtype=np.int64)
    a, b, c = (points[triangles[:, i]] for i in range(3))
    area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    rows = np.repeat(triangles, 3, axis=1).ravel()
    cols = np.tile(triangles, (1, 3)).ravel()
    vals = (area[:, None, None] * np.array(_P1_LOCAL)[None, :, :] / 12.0).ravel()
    return SparseMatrix(rows, cols, vals, (len(points), len(points)))


def l2_norm(field, mass) -> float:
    """sqrt(integral |f|^2) of a P1 field at the vertices, (n,) or (n, components), through the
    product's own dof_norm, one component at a time."""
    import numpy as np

    from fsi_cli.norms import dof_norm

    field = np.asarray(field, dtype=float)
    columns = field[:, None] if field.ndim == 1 else field
    return float(np.sqrt(sum(dof_norm(columns[:, j], mass) ** 2 for j in range(columns.shape[1]))))



def complete(*words: str) -> list[str]:
    """What the shell's completion of `fsi WORDS...` offers for the last word, as bash asks click."""
    from click.testing import CliRunner

    from fsi_cli.cli import main

    res = CliRunner().invoke(main, [], prog_name="fsi", env={
        "_FSI_COMPLETE": "bash_complete", "COMP_WORDS": " ".join(("fsi",) + words), "COMP_CWORD": str(len(words))})
    assert res.exit_code == 0, res.output
    return [line.split(",", 1)[1] for line in res.output.splitlines() if "," in line]


def run_probe(probe: str, cwd: Path):
    """`python -c PROBE` in cwd with the fsi_cli under test first on the path (not an installed
    one): for what only a fresh interpreter shows, such as which modules are loaded when."""
    import os
    import subprocess
    import sys

    import fsi_cli

    checkout = str(Path(fsi_cli.__file__).resolve().parent.parent)
    env = {**os.environ, "PYTHONPATH": checkout + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=cwd, env=env)
    assert proc.returncode == 0, proc.stderr
    return proc
