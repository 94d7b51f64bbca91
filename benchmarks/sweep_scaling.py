"""How batches scale on this machine: --jobs, the executors, and the bookkeeping of long sweeps.

    .venv/bin/python benchmarks/sweep_scaling.py [--part jobs|executors|bookkeeping|all]
                                                 [--eps 1e-3,5e-4,1e-4,5e-5] [--repeat 2]

jobs: speed-up of `fsi sweep-eps --jobs 2` over `--jobs 1`, side by side in one run.
executors: what each --executor costs: a LocalCluster's start, Slurm's start (sbatch to a worker
  connected, on the single-node Slurm of .ci/slurm-single-node, started if needed), the round trip
  of one task, and the wall time of a coarse sweep-eps under threads, dask and slurm.
bookkeeping: the driver's own cost per point (dispatch, progress, manifest, CSV) for grid sweeps
  of 250 to 2000 points, with a stand-in for a point's run, first run and rerun (all skipped).

The jobs part runs the tall building (final VTK only, no pictures) for each epsilon, first one
point at a time, then two at a time, and prints both wall times and their ratio.
Then it measures what two cores give at best: one fluid step of the sweep (the
FreeFem++ script fsi rendered, in a copy of its folder) alone, and two copies of
it at once; the ratio of the two wall times bounds any 2-job speed-up.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LEAN = ["--set", "output.pictures=false", "--set", "output.vtk_every_iteration=false"]


def fsi_command() -> list[str]:
    exe = shutil.which("fsi", path=os.path.dirname(sys.executable))
    return [exe] if exe else [sys.executable, "-m", "fsi_cli"]


def sweep(eps: str, jobs: int, out: Path, extra: list[str], case: Path | None = None) -> float:
    args = fsi_command() + ["sweep-eps", *([str(case)] if case else []), "--eps", eps, "--out", str(out), "--jobs", str(jobs), "--force", "--quiet",
                            *LEAN, *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"sweep failed:\n{proc.stdout}\n{proc.stderr}")
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=["jobs", "executors", "bookkeeping", "all"], default="all")
    parser.add_argument("--eps", default="1e-3,5e-4,1e-4,5e-5")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--mesh-size", default="7.43", help="fluid mesh size (m); 7.43 is the paper's")
    parser.add_argument("--sizes", default="250,500,1000,2000", help="bookkeeping: points per sweep")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="fsi-bench-sweep-"))
    if args.part in ("jobs", "all"):
        jobs_part(args, tmp)
    if args.part in ("executors", "all"):
        executors_part(args, tmp)
    if args.part in ("bookkeeping", "all"):
        bookkeeping_part([int(n) for n in args.sizes.split(",")], tmp)


def jobs_part(args, tmp: Path) -> None:
    extra = ["--set", f"geometry.fluid.mesh_size={args.mesh_size}"]
    times = {1: [], 2: []}
    for r in range(args.repeat):  # interleaved, so that drifts in machine load hit both alike
        for jobs in (1, 2):
            times[jobs].append(sweep(args.eps, jobs, tmp / f"j{jobs}-{r}", extra))
            print(f"jobs={jobs}: {times[jobs][-1]:.2f} s", file=sys.stderr, flush=True)
    t1, t2 = min(times[1]), min(times[2])
    n = len(args.eps.split(","))
    print(f"\nfsi sweep-eps, {n} values of epsilon, fluid mesh_size {args.mesh_size} m, {os.cpu_count()} cores, "
          f"best of {args.repeat}:")
    print("| --jobs | wall time (s) | speed-up |")
    print("|---|---|---|")
    print(f"| 1 | {t1:.2f} | 1.00 |")
    print(f"| 2 | {t2:.2f} | {t1 / t2:.2f} |")
    alone, pair = fluid_step_alone_and_paired(tmp / "j1-0", tmp / "pair", args.repeat + 1)
    print(f"\none fluid step alone {alone:.2f} s, two at once {pair:.2f} s (best of {args.repeat + 1}): "
          f"each {100 * (pair / alone - 1):.0f}% slower beside the other, so two cores give at most {2 * alone / pair:.2f}")


def fluid_step_alone_and_paired(sweep_folder: Path, scratch: Path, repeat: int) -> tuple[float, float]:
    sys.path.insert(0, str(ROOT))
    from fsi_cli import freefem

    ff = freefem.locate()
    point = sorted(p for p in sweep_folder.iterdir() if p.name.startswith("eps_"))[0]
    copies = []
    for i in range(2):
        work = scratch / f"copy{i}"
        shutil.copytree(point / "work", work)
        copies.append(work)
    script = point / "scripts" / "fluid.edp"

    def start(work: Path) -> subprocess.Popen:
        return subprocess.Popen([ff.executable, "-nw", "-v", "0", str(script), "-k", "0"], cwd=work,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ff.environment(threads=1))

    alone, pair = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        start(copies[0]).wait()
        alone.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        procs = [start(w) for w in copies]
        for proc in procs:
            proc.wait()
        pair.append(time.perf_counter() - t0)
    return min(alone), min(pair)


# ------------------------------------------------------------------ executors
def _noop(i):
    return i


def _task_round_trip(backend, n: int = 400) -> float:
    """Seconds per task through the backend, `slots` at a time, for a task that does nothing."""
    import concurrent.futures as cf

    backend.submit(_noop, -1).result()  # warm: the function reaches every worker once
    t0 = time.perf_counter()
    futures = [backend.submit(_noop, i) for i in range(n)]
    cf.wait(futures)
    return (time.perf_counter() - t0) / n


def executors_part(args, tmp: Path) -> None:
    sys.path.insert(0, str(ROOT))
    from fsi_cli import executors

    started = subprocess.run(["bash", str(ROOT / ".ci" / "slurm-single-node"), "start"], capture_output=True, text=True)
    if started.returncode != 0:
        raise SystemExit(f"no Slurm: {started.stderr}")
    os.environ["SLURM_CONF"] = started.stdout.strip().rsplit("=", 1)[-1]
    rows = []
    t0 = time.perf_counter()
    backend = executors.ThreadBackend(2)
    rows.append(("threads", time.perf_counter() - t0, _task_round_trip(backend)))
    backend.close()
    for repeat in range(args.repeat):
        t0 = time.perf_counter()
        backend = executors.DaskBackend(2)
        backend.client.wait_for_workers(2)
        start = time.perf_counter() - t0
        rows.append(("dask (LocalCluster of 2)", start, _task_round_trip(backend)))
        backend.close()
    for repeat in range(args.repeat):
        t0 = time.perf_counter()
        backend = executors.SlurmBackend(2, {"interface": "lo", "memory": "2GB", "walltime": "00:10:00"}, tmp / "slurm-logs")
        backend.client.wait_for_workers(2)
        start = time.perf_counter() - t0
        rows.append(("slurm (2 jobs of 1 worker)", start, _task_round_trip(backend)))
        backend.close()
    print(f"\nexecutors on this machine ({os.cpu_count()} cores): start until 2 workers answer, "
          f"then the round trip of one empty task, 2 at a time (400 tasks)")
    print("| executor | start (s) | per task (ms) |")
    print("|---|---|---|")
    for name, start, per in rows:
        print(f"| {name} | {start:.2f} | {1000 * per:.2f} |")
    case = tmp / "coarse.toml"
    sys.path.insert(0, str(ROOT / "tests"))
    from conftest import make_case

    make_case(tmp, name="coarse.toml", **{"run.slurm": {"interface": "lo", "memory": "2GB", "walltime": "00:10:00"}})
    walls = {}
    for executor in ("threads", "dask", "slurm"):
        walls[executor] = min(sweep(args.eps, 2, tmp / f"coarse-{executor}-{r}", ["--executor", executor], case)
                              for r in range(args.repeat))
    n = len(args.eps.split(","))
    print(f"\ncoarse tall building (~1 000 triangles, ~0.5 s a point), sweep-eps of {n} points, --jobs 2, "
          f"best of {args.repeat}, the whole command:")
    print("| --executor | wall time (s) | over threads (s) |")
    print("|---|---|---|")
    for executor, wall in walls.items():
        print(f"| {executor} | {wall:.2f} | {wall - walls['threads']:+.2f} |")


# ------------------------------------------------------------------ bookkeeping
def bookkeeping_part(sizes: list[int], tmp: Path) -> None:
    """The driver's cost per point with a stand-in for pipeline.run that writes a summary, in
    this process, one point at a time so that nothing overlaps the driver's own work."""
    sys.path.insert(0, str(ROOT))
    from fsi_cli import batch, pipeline
    from fsi_cli import sweep as sweep_mod
    from fsi_cli.case import load
    from fsi_cli.resources import default_case_path

    case = load(default_case_path())
    spent = [0.0]

    class Result:
        def __init__(self, summary):
            self.summary = summary

    def stand_in(case, folder, **kwargs):
        t0 = time.perf_counter()
        folder.mkdir(parents=True, exist_ok=True)
        summary = {"status": "converged", "converged": True, "iterations": 3, "max_displacement": 0.1,
                   "v_structure_l2": case.penalization.epsilon * 9.4, "seconds": 0.0}
        (folder / "run.json").write_text(json.dumps({"case": case.model_dump(mode="json")}))
        (folder / "summary.json").write_text(json.dumps(summary))
        spent[0] += time.perf_counter() - t0
        return Result(summary)

    pipeline.run = stand_in
    shown = []

    def progress(event):  # what the CLI's printer does per point, without the terminal
        shown.append(f"[{'#' * round(20 * event['done'] / event['total'])}] {event['done']}/{event['total']}")

    print("\nbookkeeping of `fsi sweep` (threads, --jobs 1, a stand-in point writing run.json and summary.json): "
          "ms per point, the stand-in's own time taken out")
    print("| points | points built | run: dispatch + progress | index (manifest, CSV) | driver total | rerun, all skipped |")
    print("|---|---|---|---|---|---|")
    for n in sizes:
        out = tmp / f"book-{n}"
        varies = [("penalization.epsilon", [1e-3 * (1 + i / n) for i in range(n)])]
        t0 = time.perf_counter()
        points = sweep_mod.grid_points(case, varies, out)
        t_points = time.perf_counter() - t0
        out.mkdir(parents=True)
        spent[0] = 0.0
        t0 = time.perf_counter()
        outcomes = batch.run_points(points, jobs=1, skip_finished=True, progress=progress, mesh_cache_dir=out / ".meshes")
        t_run = time.perf_counter() - t0 - spent[0]
        t0 = time.perf_counter()
        sweep_mod.write_index(case, varies, outcomes, out)
        t_index = time.perf_counter() - t0
        t0 = time.perf_counter()
        sweep_mod.sweep_grid(case, varies, out, progress=progress)
        t_rerun = time.perf_counter() - t0
        per = lambda t: 1000 * t / n  # noqa: E731
        print(f"| {n} | {per(t_points):.2f} | {per(t_run):.2f} | {per(t_index):.2f} | "
              f"{per(t_points + t_run + t_index):.2f} | {per(t_rerun):.2f} |", flush=True)


if __name__ == "__main__":
    main()
