"""The progress of batch work: true counts (converged, not, skipped, running, queued), the ETA
from each point's estimated work, and where each running point really is (from its folder, so
it works whatever runs the points); plain lines on a batch log."""

import os
import time

import pytest

from fsi_cli import batch
from fsi_cli.cli import BatchDisplay

HEADER = "iteration,displacement_change,convergence_measure,newton_iterations,note\n"


def submitted(tmp_path, name, work=1000.0, tolerance=0.01):
    return {"event": "point_submitted", "label": name, "folder": str(tmp_path / name), "work": work,
            "tolerance": tolerance, "min_iterations": 1, "max_iterations": 40}


def started(tmp_path, name, rows="", mtime=None):
    """A point's folder as a run leaves it while it iterates: run.json first, then history rows."""
    folder = tmp_path / name
    (folder / "logs").mkdir(parents=True)
    (folder / "run.json").write_text("{}")
    if mtime is not None:
        os.utime(folder / "run.json", (mtime, mtime))
    if rows:
        (folder / "history.csv").write_text(HEADER + rows)
    return folder


def where(d) -> dict[str, str]:
    """Where the live display says each running point is, by label."""
    return dict(line.strip().split(": ", 1) for line in d.lines()[1:])


def test_a_point_that_converged_is_writing_results_not_at_its_next_iteration(tmp_path):
    d = BatchDisplay(quiet=True)
    d.update({"event": "batch_start", "total": 2, "slots": 2})
    for name in ("a", "b"):
        d.update(submitted(tmp_path, name))
    started(tmp_path, "a", "1,5.4,5.4,,\n2,1e-4,1e-4,,\n")  # converged in 2: below the tolerance
    started(tmp_path, "b", "1,5.4,5.4,3,\n")
    assert where(d) == {"a": "2 iterations done, writing results", "b": "iteration 2 running (Newton 3 at the last)"}
    # a point that was stopped (a rejected iterate) is not iterating either
    (tmp_path / "b" / "history.csv").write_text(HEADER + "1,5.4,5.4,,rejected: inverted_elements\n")
    assert where(d)["b"] == "1 iteration done, writing results"


def test_a_rerun_counts_the_points_it_skips_as_skipped_never_as_running(tmp_path, capsys):
    long_ago = time.time() - 3600
    d = BatchDisplay(quiet=False)
    d.update({"event": "batch_start", "total": 3, "slots": 1})
    for name in ("a", "b", "c"):
        d.update(submitted(tmp_path, name))
    # a and b finished in an earlier run of the batch: their folders hold all their rows
    started(tmp_path, "a", "1,5.4,5.4,,\n2,5.4,5.4,,\n", mtime=long_ago)
    started(tmp_path, "b", "1,5.4,5.4,,\n", mtime=long_ago)
    assert where(d) == {}
    assert "0 running, 3 queued" in d.lines()[0]
    d.update({"event": "point", "label": "a", "status": "converged", "skipped": True, "seconds": 30.0})
    started(tmp_path, "c", "1,5.4,5.4,,\n")  # this batch runs c
    assert list(where(d)) == ["c"]
    d.update({"event": "point", "label": "b", "status": "diverged_nan", "skipped": True, "seconds": 2.0})
    d.update({"event": "point", "label": "c", "status": "converged", "seconds": 2.0})
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("[1/3 finished: 0 converged, 0 not, 1 skipped; 0 running, 2 queued]")
    assert err[0].endswith("a: already done, converged")  # no seconds: an earlier run's
    assert err[1].startswith("[2/3 finished: 0 converged, 0 not, 2 skipped; 1 running, 0 queued]")
    assert err[2].startswith("[3/3 finished: 1 converged, 0 not, 2 skipped; 0 running, 0 queued]")


def test_the_eta_weighs_each_point_by_its_estimated_work(tmp_path):
    """Five small points took 2 s each; the last has 50 times their work: about 100 s are left,
    not the 2 s a mean over points gives."""
    d = BatchDisplay(quiet=True)
    d.update({"event": "batch_start", "total": 6, "slots": 1})
    for i in range(5):
        d.update(submitted(tmp_path, f"p{i}", work=1000.0))
    d.update(submitted(tmp_path, "big", work=50_000.0))
    for i in range(5):
        d.update({"event": "point", "label": f"p{i}", "status": "converged", "seconds": 2.0})
    assert "ETA 100 s" in d.lines()[0]  # no folder of "big" yet: it is queued, all of its work left
    # skipped points cost nothing and measure nothing
    d2 = BatchDisplay(quiet=True)
    d2.update({"event": "batch_start", "total": 2, "slots": 1})
    d2.update(submitted(tmp_path, "x"))
    d2.update(submitted(tmp_path, "y"))
    d2.update({"event": "point", "label": "x", "status": "converged", "skipped": True, "seconds": 99.0})
    assert "ETA -" in d2.lines()[0]


def test_eta_spreads_the_work_over_the_slots_but_waits_for_the_longest_point():
    assert batch.eta_seconds(None, [5.0], 2) is None
    assert batch.eta_seconds(1.0, [], 2) == 0.0
    assert batch.eta_seconds(1.0, [10.0, 10.0, 10.0, 10.0], 2) == 20.0
    assert batch.eta_seconds(1.0, [100.0, 1.0, 1.0], 3) == 100.0


def test_a_points_work_grows_with_its_unknowns(tmp_path):
    from conftest import case_with

    coarse, fine = case_with(geometry__fluid__mesh_size=15.0), case_with(geometry__fluid__mesh_size=7.5)
    ratio = batch.point_work(fine) / batch.point_work(coarse)
    assert 4.0 < ratio < 6.0  # four times the unknowns, to the power 1.1
