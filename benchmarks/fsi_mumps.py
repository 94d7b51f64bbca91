"""A run with fsi's MUMPS plugin (fsi_cli/plugins/fsi_mumps.cpp, the AMD ordering) against the same
run with FreeFEM's MUMPS_seq (FSI_PLUGIN_DIR empty), interleaved, as whole `fsi run` processes.

    .venv/bin/python benchmarks/fsi_mumps.py [--repeat 3] [--case cases/tall_building.toml] [--set KEY=VALUE ...]

By default the tall building's lean resident run (run.resident, no pictures, the final VTK only).
Prints, per solver, the best and worst wall time of the process and the best of summary.json's
FreeFEM fluid_solve seconds (the solves inside FreeFem++, summed over the run), with the load
average before and after: figures of a loaded machine are read as ratios only.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LEAN = ["run.resident=true", "output.pictures=false", "output.vtk_every_iteration=false"]


def once(case: Path, sets: list[str], folder: Path, plugin: bool) -> tuple[float, dict]:
    env = dict(os.environ)
    if plugin:
        env.pop("FSI_PLUGIN_DIR", None)
    else:
        env["FSI_PLUGIN_DIR"] = ""
    argv = [str(Path(sys.prefix) / "bin" / "fsi"), "run", str(case), "--out", str(folder), "--force", "--quiet"]
    for s in sets:
        argv += ["--set", s]
    t = time.perf_counter()
    subprocess.run(argv, env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t
    return wall, json.loads((folder / "summary.json").read_text())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--case", type=Path, default=ROOT / "cases" / "tall_building.toml")
    parser.add_argument("--set", dest="sets", action="append", default=[])
    args = parser.parse_args()
    sets = LEAN + args.sets
    print(f"load before: {os.getloadavg()[0]:.2f}")
    runs: dict[bool, list[tuple[float, dict]]] = {True: [], False: []}
    with tempfile.TemporaryDirectory(prefix="fsi-mumps-") as tmp:
        for i in range(args.repeat):
            for plugin in (True, False) if i % 2 == 0 else (False, True):
                runs[plugin].append(once(args.case, sets, Path(tmp) / f"run{int(plugin)}", plugin))
    print(f"load after:  {os.getloadavg()[0]:.2f}")
    best = {}
    for plugin in (True, False):
        walls = [w for w, _ in runs[plugin]]
        solves = [s["timings"]["freefem"]["inside"].get("fluid_solve", float("nan")) for _, s in runs[plugin]]
        first = runs[plugin][0][1]
        best[plugin] = (min(walls), min(solves))
        print(f"{first['freefem']['sparse_solver']:36s} wall {min(walls):.3f} s (worst {max(walls):.3f}), "
              f"fluid_solve {min(solves):.3f} s (worst {max(solves):.3f}), {first['status']} in {first['iterations']}")
    print(f"fsi_mumps / MUMPS_seq: wall {best[True][0] / best[False][0]:.2f}x, "
          f"fluid_solve {best[True][1] / best[False][1]:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
