"""The progress of batch work: counts, ETA and each running point's iteration (from its folder,
so it works whatever runs the points); plain lines on a batch log."""

from fsi_cli.cli import BatchDisplay


def test_plain_lines_count_points_and_read_each_running_points_iteration(tmp_path, capsys):
    d = BatchDisplay(quiet=False)
    d.update({"event": "batch_start", "total": 3})
    for name in ("a", "b", "c"):
        d.update({"event": "point_submitted", "label": name, "folder": str(tmp_path / name)})
    (tmp_path / "a" / "logs").mkdir(parents=True)
    (tmp_path / "a" / "history.csv").write_text("iteration\n1\n2\n")
    shown = d.lines()  # b and c are queued: no logs yet; a is in its third iteration
    assert shown[0].startswith("[0/3 done, 1 running, 0 not converged]") and shown[1:] == ["  a: iteration 3 running"]
    d.update({"event": "point", "label": "b", "status": "converged", "seconds": 1.0})
    d.update({"event": "point", "label": "c", "status": "diverged_nan", "seconds": 2.0})
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("[1/3 done, 1 running, 0 not converged] elapsed") and err[0].endswith("b: converged, 1.0 s")
    assert err[1].startswith("[2/3 done, 1 running, 1 not converged]") and "ETA" in err[1]
