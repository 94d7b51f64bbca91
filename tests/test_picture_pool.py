"""The picture helper (picture_pool, picture_worker): a run's pictures drawn by a warm helper
process are the pictures fsi's own process draws, byte for byte; a failure in a picture is
raised as it would be here; a helper that dies, or cannot answer, leaves the picture to this
process; Ctrl-C does not end it, and it ends with the process that started it; a user's script
without a __main__ guard is not run again."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fsi_cli import picture_pool, picture_worker, pictures
from test_pictures import bending, column

ROOT = Path(__file__).resolve().parent.parent
HISTORY = [{"iteration": i, "convergence_measure": 10.0 ** -i, "relaxation": 1.0} for i in range(1, 5)]


@pytest.fixture
def helper():
    picture_pool._stop()
    picture_pool._unusable = False  # an earlier test may have given the helper up in this process
    picture_pool.start()
    assert picture_pool.drawn_by_helper()
    yield picture_pool._helper
    picture_pool._stop()
    picture_pool._unusable = False


def test_the_helper_draws_the_pictures_this_process_draws(tmp_path, helper):
    mesh = column()
    disp = bending(mesh, 4.6)
    jobs = {
        "deformed_structure": dict(mesh=mesh, displacement=disp, magnification=None),
        "velocity_around_structure": dict(fluid_mesh=mesh, velocity=disp, structure_mesh=None, displacement=None),
        "convergence": dict(history=HISTORY, tolerance=1e-3, measure="absolute"),
    }
    drawing = {name: picture_pool.draw(name, path=tmp_path / f"helper_{name}.png", **kw) for name, kw in jobs.items()}
    layouts = {name: picture.result() for name, picture in drawing.items()}
    for name, kw in jobs.items():
        here = getattr(pictures, name)(path=tmp_path / f"here_{name}.png", **kw)
        assert layouts[name] == here
        assert (tmp_path / f"helper_{name}.png").read_bytes() == (tmp_path / f"here_{name}.png").read_bytes()
    assert helper.proc.poll() is None  # still there for the next run of this process


def test_a_failing_picture_raises_its_own_error(tmp_path, helper):
    picture = picture_pool.draw("convergence", path=tmp_path / "c.gif", history=HISTORY, tolerance=1e-3,
                                measure="absolute")
    with pytest.raises(ValueError, match="c.gif: pictures are png, pdf, svg"):
        picture.result()
    assert picture_pool.drawn_by_helper()  # one bad picture does not cost the helper


def test_a_helper_that_died_leaves_the_picture_to_this_process(tmp_path, helper):
    helper.proc.kill()
    helper.proc.wait()
    picture = picture_pool.draw("convergence", path=tmp_path / "c.png", history=HISTORY, tolerance=1e-3, measure="absolute")
    assert picture.result()["axes"]
    assert (tmp_path / "c.png").stat().st_size > 0
    assert not picture_pool.drawn_by_helper()


def test_an_answer_too_large_for_one_pipe_write_is_drawn_here(tmp_path):
    # the fork's answer must be one atomic write: a larger one is replaced by "draw it here"
    job = (7, "convergence", dict(path=tmp_path / "c.png", history=HISTORY, tolerance=1e-3, measure="absolute"))
    small = picture_worker._answer(*job)
    assert len(small) <= picture_worker.ATOMIC
    original = picture_worker.ATOMIC
    try:
        picture_worker.ATOMIC = 16
        job_id, ok, value = __import__("pickle").loads(picture_worker._answer(*job)[8:])
    finally:
        picture_worker.ATOMIC = original
    assert (job_id, ok, type(value)) == (7, False, picture_worker.RedrawHere)


def test_ctrl_c_does_not_reach_the_helper(tmp_path, helper):
    # a terminal's Ctrl-C goes to the foreground process group: the helper is not in fsi's
    assert os.getpgid(helper.proc.pid) != os.getpgid(0)
    picture_pool.draw("convergence", path=tmp_path / "c.png", history=HISTORY, tolerance=1e-3,
                      measure="absolute").result()
    os.kill(helper.proc.pid, signal.SIGINT)  # and, started, ignores one sent to it
    time.sleep(0.5)
    assert helper.proc.poll() is None


def test_the_helper_ends_with_a_killed_fsi_and_runs_no_unguarded_script_twice(tmp_path):
    script = tmp_path / "user_script.py"
    marker = tmp_path / "ran.txt"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        from pathlib import Path
        with open({str(marker)!r}, "a") as f:
            f.write("ran\\n")
        from fsi_cli import picture_pool
        picture_pool.start()
        picture = picture_pool.draw("convergence", path=Path({str(tmp_path / "c.png")!r}),
                                    history={HISTORY!r}, tolerance=1e-3, measure="absolute")
        picture.result()
        print(picture_pool._helper.proc.pid, flush=True)
        time.sleep(60)
    """))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    pid = int(proc.stdout.readline())
    assert marker.read_text() == "ran\n"  # the helper did not import the script again
    proc.kill()
    proc.wait()
    for _ in range(100):  # its stdin closed with the killed process: it ends (and is reaped by init)
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        if Path(f"/proc/{pid}/stat").exists() and Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z":
            break
        time.sleep(0.1)
    else:
        pytest.fail("the picture helper outlived the process that started it")
    assert (tmp_path / "c.png").stat().st_size > 0
    assert np.isfinite(pid)


def test_a_relative_path_is_where_this_process_means_it(tmp_path, helper, monkeypatch):
    # the helper started elsewhere: a relative name must land in this process's working folder
    monkeypatch.chdir(tmp_path)
    picture_pool.draw("convergence", path=Path("c.png"), history=HISTORY, tolerance=1e-3,
                      measure="absolute").result()
    assert (tmp_path / "c.png").stat().st_size > 0


def test_a_helper_that_never_answers_is_not_waited_for_forever(tmp_path, helper, monkeypatch):
    monkeypatch.setattr(picture_pool, "PATIENCE", 0.5)
    os.kill(helper.proc.pid, signal.SIGSTOP)  # alive, silent
    try:
        picture = picture_pool.draw("convergence", path=tmp_path / "c.png", history=HISTORY, tolerance=1e-3,
                                    measure="absolute")
        assert picture.result()["axes"]
        assert (tmp_path / "c.png").stat().st_size > 0
        assert not picture_pool.drawn_by_helper()
    finally:
        if helper.proc.poll() is None:
            os.kill(helper.proc.pid, signal.SIGCONT)
    assert helper.proc.poll() is not None  # given up on: ended, not left stopped


def test_a_helper_that_stops_reading_does_not_block_the_run(tmp_path, helper, monkeypatch):
    # a job larger than a pipe's buffer, to a helper that reads nothing: the run hands it over
    # at once and draws the picture itself after PATIENCE
    monkeypatch.setattr(picture_pool, "PATIENCE", 0.5)
    history = [{"iteration": i, "convergence_measure": 1.0 / i, "relaxation": 1.0} for i in range(1, 4001)]
    os.kill(helper.proc.pid, signal.SIGSTOP)
    done = {}

    def hand_over():
        picture = picture_pool.draw("convergence", path=tmp_path / "c.png", history=history, tolerance=1e-3,
                                    measure="absolute")
        done["layout"] = picture.result()

    try:
        worker = threading.Thread(target=hand_over, daemon=True)
        worker.start()
        worker.join(timeout=60)
        assert not worker.is_alive(), "the run waited on a helper that reads nothing"
        assert done["layout"]["axes"]
        assert (tmp_path / "c.png").stat().st_size > 0
    finally:
        if helper.proc.poll() is None:
            os.kill(helper.proc.pid, signal.SIGCONT)


def test_a_job_that_cannot_be_pickled_is_drawn_here(tmp_path, helper, monkeypatch):
    drawn = []
    monkeypatch.setattr(picture_worker, "draw", lambda name, kwargs: drawn.append(name) or {"axes": 1})
    picture = picture_pool.draw("convergence", path=tmp_path / "c.png", history=HISTORY, tolerance=1e-3,
                                measure="absolute", unpicklable=lambda: None)
    assert picture.result() == {"axes": 1} and drawn == ["convergence"]
    assert picture_pool.drawn_by_helper()  # not given up for that
