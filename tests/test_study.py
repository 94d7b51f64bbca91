"""fsi study and fsi sweep: the bookkeeping, on a tiny case with the real FreeFem++,
and the extrapolation maths on synthetic sequences."""

import json
import math
import re

import pytest
from click.testing import CliRunner

from conftest import make_case
from fsi_cli import study
from fsi_cli.cli import main

TINY = {"geometry__fluid__mesh_size": 15.0, "geometry__structure__mesh_size": 15.0, "output__pictures": False,
        "output__vtk_every_iteration": False}


def test_richardson_recovers_limit_and_order_of_a_synthetic_sequence():
    h = [1.0, 0.5, 0.25]
    q = [1 + 0.5 * x**2 for x in h]
    limit, order = study.richardson(q, 2.0)
    assert limit == pytest.approx(1.0) and order == pytest.approx(2.0)
    q = [3 - 0.2 * x**1.5 for x in (0.1, 0.01, 0.001)]
    limit, order = study.richardson(q, 10.0)
    assert limit == pytest.approx(3.0) and order == pytest.approx(1.5)


def test_richardson_refuses_non_monotone_or_diverging_sequences():
    assert study.richardson([1.0, 2.0, 1.5], 2.0) is None  # oscillates
    assert study.richardson([1.0, 1.1, 1.3], 2.0) is None  # the gaps grow
    assert study.richardson([1.0, 1.0, 1.0], 2.0) is None
    assert study.richardson([1.0, 2.0], 2.0) is None


def test_estimates_contain_the_error_of_a_converging_sequence():
    from fsi_cli.error_estimates import estimate

    h = [0.4, 0.2, 0.1, 0.05]
    q = [2 + x + 0.3 * x**2 for x in h]  # limit 2, order 1 with a second-order term
    est = estimate(q, h)
    assert all(e.asymptotic and e.method == "richardson" for e in est)
    assert est[-1].extrapolated == pytest.approx(2.0, abs=5e-3)
    assert all(e.error >= abs(v - 2.0) for e, v in zip(est, q))  # every estimate contains the true error
    assert est[-1].error < 1.5 * abs(q[-1] - 2.0)  # and is not much larger: a useful bar


def test_an_oscillating_or_slow_sequence_is_flagged_and_not_extrapolated():
    from fsi_cli.error_estimates import estimate

    wobbly = estimate([1.0, 3.0, 2.0], [1.0, 0.5, 0.25])
    assert not wobbly[-1].asymptotic and wobbly[-1].extrapolated is None and wobbly[-1].method == "last_changes"
    assert wobbly[-1].error == pytest.approx(6.0)  # three times the largest of the last two changes
    slow = [1 - x**0.2 for x in (0.4, 0.2, 0.1)]  # order 0.2: too slow to extrapolate
    est = estimate(slow, [0.4, 0.2, 0.1])
    assert not est[-1].asymptotic and est[-1].order == pytest.approx(0.2) and est[-1].method == "slow_tail"
    assert est[-1].error >= abs(slow[-1] - 1.0)  # still contains the true error (x^0.2 -> 0)
    two = estimate([1.1, 1.05], [1.0, 0.5])
    assert two[-1].method == "two_levels" and two[-1].error == pytest.approx(0.15)


def test_an_observed_order_above_the_formal_one_is_capped():
    # errors of two orders: at the coarse levels h^4 adds to h^2 and the observed order is 3.3,
    # so Richardson at that order puts the limit too close and the bar below the finest error
    from fsi_cli.error_estimates import estimate

    h = [0.4, 0.2, 0.1]
    q = [1 + x**2 + 20 * x**4 for x in h]
    free = estimate(q, h)[-1]
    assert free.order == pytest.approx(3.32, abs=0.01) and free.error < q[-1] - 1  # misses the error
    capped = estimate(q, h, formal_order=2.0)[-1]
    true = q[-1] - 1
    assert capped.method == "richardson" and capped.order == pytest.approx(free.order)  # the row says what it saw
    assert true <= capped.error <= 3 * true
    assert capped.extrapolated == pytest.approx(q[-1] + (q[-1] - q[-2]) / 3)  # Richardson at the formal order
    # an observed order below the formal one is kept: the slower order gives the wider bar
    slow = [1 + x**1.5 for x in h]
    e = estimate(slow, h, formal_order=2.0)[-1]
    assert e.order == pytest.approx(1.5) and e.error >= slow[-1] - 1


def test_two_levels_assume_the_knobs_order():
    # second order, h halved: the finest error is a third of the change. Assuming first order put
    # the bar at nine times the error; the formal order with Roache's safety factor 3 at three
    from fsi_cli.error_estimates import estimate

    q = [1 + x**2 for x in (0.2, 0.1)]
    true = q[1] - 1
    e = estimate(q, [0.2, 0.1], formal_order=2.0)
    assert e[1].method == "two_levels" and true <= e[1].error <= 3 * true * (1 + 1e-9)
    assert e[0].error >= q[0] - 1
    assert estimate(q, [0.2, 0.1])[1].error == pytest.approx(9 * true)  # without an order: first order


def test_orders_between_levels():
    assert study.constant_ratio([1e-3, 1e-4, 1e-5]) == pytest.approx(10.0)
    assert study.constant_ratio([1e-3, 5e-4, 1e-4]) is None
    h = [0.4, 0.2, 0.1, 0.05]
    errors = [abs(x) / 2 for x in h]
    orders = study.observed_orders(errors, h)
    assert orders[0] is None and all(o == pytest.approx(1.0) for o in orders[1:])
    assert study.observed_orders([0.1, None], [1.0, 0.5]) == [None, None]


def test_parse_vary():
    k = study.parse_vary("penalization.epsilon=1e-3,1e-4")
    assert k.name == "penalization.epsilon" and k.values == [1e-3, 1e-4]
    for bad in ("penalization.epsilon", "penalization.epsilon=1e-3", "coupling.method=none,aitken"):
        with pytest.raises(Exception):
            study.parse_vary(bad)


def test_study_levels_rows_and_plot(tmp_path):
    # the coarsest level does not resolve the building (30 m of fluid mesh across 30 m): a study
    # that wants such levels accepts them, and each row says what it is
    path = make_case(tmp_path, **{**TINY, "geometry__fluid__mesh_size": 30.0})
    out = tmp_path / "study"
    args = ["study", str(path), "--refine", "2", "--vary", "coupling.tolerance=1e-1,1e-2,1e-3", "--out", str(out)]
    refused = CliRunner().invoke(main, args + ["--jobs", "2", "--quiet"])
    assert refused.exit_code == 6, refused.output
    res = CliRunner().invoke(main, args + ["--jobs", "2", "--quiet", "--accept-invalid"])
    assert res.exit_code == 0, res.output
    rows = json.loads((out / "study.json").read_text())["rows"]
    mesh = [r for r in rows if r["knob"] == "mesh"]
    assert [r["level"] for r in mesh] == [0, 1, 2] and [r["value"] for r in mesh] == [1, 0.5, 0.25]
    assert [r["status"] for r in mesh] == ["converged_invalid", "converged", "converged"]
    # each level halves the mesh size: about four times the triangles
    t = [r["fluid_triangles"] for r in mesh]
    assert 3 < t[1] / t[0] < 5 and 3 < t[2] / t[1] < 5 and mesh[0]["dofs"] < mesh[1]["dofs"] < mesh[2]["dofs"]
    assert all(r["seconds"] > 0 and r["iterations"] >= 1 for r in rows)
    assert mesh[-1]["max_displacement_estimated_error"] is not None
    assert mesh[-1]["max_displacement_estimate_method"] in ("richardson", "last_changes")
    tol = [r for r in rows if r["knob"] == "coupling.tolerance"]
    assert len(tol) == 3 and tol[-1]["iterations"] >= tol[0]["iterations"]
    header = (out / "study.csv").read_text().splitlines()[0].split(",")
    assert header[:13] == ["knob", "level", "value", "status", "converged", "iterations", "max_displacement",
                           "v_structure_l2", "drag", "lift", "fluid_triangles", "seconds", "dofs"]
    assert {"max_displacement_estimated_error", "max_displacement_order", "max_displacement_asymptotic"} <= set(header)
    assert {"drag", "drag_estimated_error", "lift"} <= set(header)  # forces are quantities too
    assert not any(h.endswith("_reference") for h in header)  # the case gives no references
    assert (out / "study.png").read_bytes()[:4] == b"\x89PNG"
    assert "est. error" in res.stdout and "asymptotic" in res.stdout
    # the same study again reuses every level
    again = CliRunner().invoke(main, args + ["--accept-invalid"])
    assert again.exit_code == 0 and again.stderr.count("already done") == 6


def test_study_refuses_no_knob_and_bad_levels(tmp_path):
    path = make_case(tmp_path, **TINY)
    res = CliRunner().invoke(main, ["study", str(path), "--out", str(tmp_path / "s")])
    assert res.exit_code == 2 and "--refine" in res.stderr
    res = CliRunner().invoke(main, ["study", str(path), "--vary", "penalization.epsilon=1e-3,-1", "--out", str(tmp_path / "s")])
    assert res.exit_code == 2 and "penalization.epsilon" in res.stderr
    assert not (tmp_path / "s").exists()


def test_sweep_product_manifest_and_skipping_finished_points(tmp_path):
    path = make_case(tmp_path, **TINY)
    out = tmp_path / "grid"
    args = ["sweep", str(path), "--vary", "penalization.epsilon=1e-3,1e-4", "--vary", "structure.element=P1,P2",
            "--out", str(out), "--jobs", "2"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["points"]) == 4 and manifest["exit_code"] == 0 and manifest["not_converged"] == []
    folders = sorted(p["folder"] for p in manifest["points"])
    # a readable slug per value, and a hash of the exact key and value that keeps folders apart
    assert [re.sub(r"-[0-9a-f]{6}(?=__|$)", "", f) for f in folders] == [
        "epsilon=0.0001__element=P1", "epsilon=0.0001__element=P2",
        "epsilon=0.001__element=P1", "epsilon=0.001__element=P2"]
    assert all(re.fullmatch(r"(\w+=[\w.+-]+-[0-9a-f]{6})(__\w+=[\w.+-]+-[0-9a-f]{6})*", f) for f in folders)
    assert {tuple(sorted(p["params"].items())) for p in manifest["points"]} == {
        (("penalization.epsilon", e), ("structure.element", el)) for e in (1e-3, 1e-4) for el in ("P1", "P2")}
    lines = (out / "sweep.csv").read_text().splitlines()
    assert lines[0].startswith("penalization.epsilon,structure.element,status,converged") and len(lines) == 5
    stamp = (out / folders[0] / "summary.json").stat().st_mtime_ns

    # the same command again: nothing runs
    again = CliRunner().invoke(main, args)
    assert again.exit_code == 0 and "(4 already done)" in again.stdout
    assert (out / folders[0] / "summary.json").stat().st_mtime_ns == stamp
    assert all(p["skipped"] for p in json.loads((out / "manifest.json").read_text())["points"])

    # a failed point is retried, the others are not
    failed = out / folders[1] / "summary.json"
    s = json.loads(failed.read_text())
    s["status"] = "freefem_failed"
    failed.write_text(json.dumps(s))
    third = CliRunner().invoke(main, args)
    assert third.exit_code == 0 and "(3 already done)" in third.stdout
    assert json.loads(failed.read_text())["status"] == "converged"
    # --force means what it means everywhere: this command's earlier results are run again
    forced = CliRunner().invoke(main, args + ["--force"])
    assert forced.exit_code == 0 and "(0 already done)" in forced.stdout


def test_sweep_exit_code_says_a_point_did_not_converge(tmp_path):
    path = make_case(tmp_path, **TINY)
    out = tmp_path / "grid"
    res = CliRunner().invoke(main, ["sweep", str(path), "--vary", "coupling.max_iterations=1,10", "--out", str(out)])
    assert res.exit_code == 3, res.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["not_converged"] == ["coupling.max_iterations=1"]
    codes = {p["params"]["coupling.max_iterations"]: p["exit_code"] for p in manifest["points"]}
    assert codes == {1: 3, 10: 0}


def test_sweep_rejects_a_bad_value_before_running(tmp_path):
    path = make_case(tmp_path, **TINY)
    res = CliRunner().invoke(main, ["sweep", str(path), "--vary", "structure.element=P1,P9", "--out", str(tmp_path / "g")])
    assert res.exit_code == 2 and "structure.element" in res.stderr
    assert not (tmp_path / "g").exists()


def test_split_values_keeps_arrays_whole():
    from fsi_cli.case.assign import split_values

    assert split_values("[0, 0],[0, -9.81]") == ["[0, 0]", "[0, -9.81]"]
    assert split_values("1e-3, 1e-4") == ["1e-3", "1e-4"]
    assert math.isclose(float(split_values("1e-3")[0]), 1e-3)


def test_points_with_the_same_mesh_share_one_mesh_step(tmp_path):
    from fsi_cli import case as case_mod
    from fsi_cli import pipeline

    path = make_case(tmp_path, **TINY)
    out = tmp_path / "eps"
    res = CliRunner().invoke(main, ["sweep-eps", str(path), "--eps", "1e-3,1e-4,1e-5", "--out", str(out)])
    assert res.exit_code == 0, res.output
    folders = [out / f"eps_{e:.3e}" for e in (1e-3, 1e-4, 1e-5)]
    summaries = [json.loads((f / "summary.json").read_text()) for f in folders]
    shared = "shared with an earlier point of the sweep"
    assert [s["mesh"]["mesh_step"] for s in summaries] == ["run", shared, shared]
    assert "mesh" in summaries[0]["timings"]["freefem"] and "mesh" not in summaries[1]["timings"]["freefem"]
    for name in ("fluid.msh", "structure.msh", "mass.bin", "u_0.txt", "fluid_vertex_dofs.bin"):
        assert (folders[0] / "work" / name).read_bytes() == (folders[1] / "work" / name).read_bytes()
    assert "not run again" in (folders[1] / "logs" / "mesh.log").read_text()
    # the shared mesh gives the very answer the point's own mesh step gives
    alone = pipeline.run(case_mod.with_overrides(case_mod.load(path), **{"penalization.epsilon": 1e-4}),
                         tmp_path / "alone")
    assert alone.summary["max_displacement"] == summaries[1]["max_displacement"]
    assert alone.summary["mesh"]["mesh_step"] == "run"


def test_mesh_cache_keys_on_the_script_and_the_input_meshes(tmp_path):
    from fsi_cli import mesh_cache

    script, work = tmp_path / "mesh.edp", tmp_path / "work"
    work.mkdir()
    script.write_text("mesh Th = square(4, 4);\n")
    plain = mesh_cache.key(script, work)
    (work / "fluid_input.msh").write_text("3 1 3\n")
    with_input = mesh_cache.key(script, work)
    (work / "fluid_input.msh").write_text("3 1 4\n")
    assert len({plain, with_input, mesh_cache.key(script, work)}) == 3
    log = tmp_path / "mesh.log"
    assert not mesh_cache.restore(tmp_path / "cache", plain, work, log)  # nothing cached yet
    (work / "fluid.msh").write_text("mesh")
    log.write_text("FreeFem++ said so\n")
    mesh_cache.store(tmp_path / "cache", plain, work, log)
    other = tmp_path / "other"
    other.mkdir()
    assert mesh_cache.restore(tmp_path / "cache", plain, other, tmp_path / "other.log")
    assert (other / "fluid.msh").read_text() == "mesh" and not (other / "fluid_input.msh").exists()
    assert "FreeFem++ said so" in (tmp_path / "other.log").read_text()
    # an unwritable or broken cache costs mesh steps, never a point
    (tmp_path / "blocked").write_text("a file where the cache folder should be")
    mesh_cache.store(tmp_path / "blocked", plain, work, log)
    assert not mesh_cache.restore(tmp_path / "blocked", plain, other, tmp_path / "other.log")


def test_one_parser_reads_values_with_quotes_and_commas():
    from fsi_cli.case import parse_values

    assert parse_values('fluid.boundary.top.x="50*2","a,b",[1, 2],3') == (
        "fluid.boundary.top.x", ["50*2", "a,b", [1, 2], 3])
