"""Speed-up of `fsi sweep-eps --jobs 2` over `--jobs 1` on this machine, side by side in one run.

    .venv/bin/python benchmarks/sweep_scaling.py [--eps 1e-3,5e-4,1e-4,5e-5] [--repeat 2]

Runs the tall building (final VTK only, no pictures) for each epsilon, first one
point at a time, then two at a time, and prints both wall times and their ratio.
Then it measures what two cores give at best: one fluid step of the sweep (the
FreeFem++ script fsi rendered, in a copy of its folder) alone, and two copies of
it at once; the ratio of the two wall times bounds any 2-job speed-up.
"""

from __future__ import annotations

import argparse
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


def sweep(eps: str, jobs: int, out: Path, extra: list[str]) -> float:
    args = fsi_command() + ["sweep-eps", "--eps", eps, "--out", str(out), "--jobs", str(jobs), "--force", "--quiet",
                            *LEAN, *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"sweep failed:\n{proc.stdout}\n{proc.stderr}")
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--eps", default="1e-3,5e-4,1e-4,5e-5")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--mesh-size", default="7.43", help="fluid mesh size (m); 7.43 is the paper's")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="fsi-bench-sweep-"))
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


if __name__ == "__main__":
    main()
