"""Crash consistency of what a run leaves (issue #19, item 5): a run killed at any instant of its
checkpoint writes resumes to the uninterrupted result; SIGHUP ends a run like SIGTERM; text read
back from a checkpoint is printed escaped. Through the real FreeFem++."""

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

from conftest import same_result, relative_folder, make_fake_freefem, processes_running, PER_STEP
from fsi_cli import case as case_mod
from fsi_cli import pipeline, report
from fsi_cli.cli import main
from fsi_cli.resources import cases_dir

ENDED = 120  # seconds: only to tell "it ended" from "it hangs", never a measure

# Run in a child process: every rename into work/checkpoint* is counted, and at the one asked for
# the process SIGKILLs itself just before or just after it, as a power cut or the OOM killer would.
CRASHING_RUN = """
import os, signal, sys
from pathlib import Path
when, at = sys.argv[1], int(sys.argv[2])
real, seen = os.replace, [0]
def replace(src, dst, *args, **kwargs):
    hit = Path(os.fspath(dst)).parent.name == "work" and Path(os.fspath(dst)).name.startswith("checkpoint")
    seen[0] += hit
    if hit and seen[0] == at and when == "before":
        os.kill(os.getpid(), signal.SIGKILL)
    real(src, dst, *args, **kwargs)
    if hit and seen[0] == at and when == "after":
        os.kill(os.getpid(), signal.SIGKILL)
os.replace = replace
from fsi_cli.cli import main
main(["run", sys.argv[3], "--quiet"])
"""


def soft_case(folder: Path, **changes) -> Path:
    """The soft building, coarse: six Aitken iterations, so the coupling state is not trivial."""
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "hard" / "soft_building.toml"), **{
        "geometry.fluid.mesh_size": 15.0, "geometry.structure.mesh_size": 15.0, "output.pictures": False,
        "output.folder": relative_folder(folder / "run"), **changes})
    path = folder / "soft.toml"
    path.write_text(tomli_w.dumps(c.model_dump(mode="json", exclude_none=True)))
    return path


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reference")
    return pipeline.run(case_mod.load(soft_case(folder)), folder / "run")


# the k-th rename of a checkpoint file; the old pair (checkpoint.npz then checkpoint.json) made
# "after 3" and "after 5" a kill between the two halves of iterations 2 and 3
@pytest.mark.parametrize("when, at", [("after", 1), ("before", 3), ("after", 3), ("after", 5)],
                         ids=["after-1", "before-3", "after-3", "after-5"])
def test_a_kill_at_a_checkpoint_write_resumes_to_the_uninterrupted_result(tmp_path, uninterrupted, when, at):
    path = soft_case(tmp_path)
    crashed = subprocess.run([sys.executable, "-c", CRASHING_RUN, when, str(at), str(path)], capture_output=True,
                             text=True, timeout=ENDED)
    assert crashed.returncode == -signal.SIGKILL, crashed.stderr  # the kill happened, midway
    assert not (tmp_path / "run" / "summary.json").exists()
    res = CliRunner().invoke(main, ["run", "--resume", str(tmp_path / "run"), "--accept-invalid"])
    assert res.exit_code == 0, res.output
    same_result(tmp_path / "run", uninterrupted)
    # the resumed run's summary is of the case its run.json names: the report takes it
    assert [r["status"] for r in report.rows_of(tmp_path / "run")] == [uninterrupted.summary["status"]]


def test_sighup_ends_a_run_like_sigterm_and_it_resumes(tmp_path, uninterrupted):
    fake = make_fake_freefem(tmp_path, "fluid", 2, "time.sleep(120)")
    env = {**os.environ, "FREEFEM": fake}
    # the hang-up's default action in the child, as a terminal's shell gives it: a suite started
    # under nohup passes SIG_IGN down, and fsi rightly keeps ignoring a hang-up it was told to
    proc = subprocess.Popen([sys.executable, "-m", "fsi_cli", "run", str(soft_case(tmp_path, **PER_STEP)), "--quiet"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
    try:
        end = time.monotonic() + ENDED
        while not processes_running(fake, "fluid.edp -k 2"):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < end, "the third fluid step never started"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGHUP)  # the terminal closed
        _, err = proc.communicate(timeout=ENDED)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        left = processes_running(fake)
        for pid in left:
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 130, err.decode()
    assert left == []  # the hanging step was ended with the run
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["iterations"] == 2
    res = CliRunner().invoke(main, ["run", "--resume", str(tmp_path / "run"), "--quiet", "--accept-invalid"])
    assert res.exit_code == 0, res.output
    same_result(tmp_path / "run", uninterrupted)


def test_text_from_a_tampered_checkpoint_is_printed_escaped(tmp_path):
    path = soft_case(tmp_path, **{"coupling.max_iterations": 1})
    assert CliRunner().invoke(main, ["run", str(path), "--quiet"]).exit_code == 3
    run = tmp_path / "run"
    meta = json.loads((run / "run.json").read_text())
    meta["case"]["coupling"]["max_iterations"] = 2
    (run / "run.json").write_text(json.dumps(meta))
    summary = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps({**summary, "status": "interrupted"}))
    npz = run / "work" / "checkpoint.npz"
    with np.load(npz) as data:
        entries = {k: data[k] for k in data.files}
    records = json.loads(entries.pop("meta").tobytes())
    records["warnings"].append("\x1b]0;owned\x07\x1b[2J\rfake line\nsecond")
    np.savez(npz, meta=np.frombuffer(json.dumps(records).encode(), dtype=np.uint8), **entries)
    res = CliRunner().invoke(main, ["run", "--resume", str(run)])
    assert res.exit_code in (0, 3, 6), res.output
    assert "\x1b" not in res.stderr and "\r" not in res.stderr
    assert "fsi: warning: \\x1b]0;owned\\x07\\x1b[2J\\rfake line\\nsecond" in res.stderr
