"""What fsi costs on top of FreeFEM: `fsi run` against Algorithm 1 in one FreeFem++ process.

    .venv/bin/python benchmarks/overhead.py [--sizes 7.43,3.715,1.8575] [--repeat 3] [--load quiet,busy] [--fsi1]

For each fluid mesh size it runs, side by side on the same meshes: the `fsi run`
command (a fresh process, as a user types it) on the tall building, in several
configurations (per-step FreeFem++ processes and the resident one, run.resident), and benchmarks/algorithm1.edp (the whole Algorithm 1 in a single
FreeFem++ process). It prints the wall times (best of --repeat), their ratios and
the growth of wall time with the number of fluid unknowns (fitted exponent), first with both
cores free, then with one kept busy (--load). With --fsi1, also the FSI1 validation case's wall
time and errors per mode.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fsi_cli import freefem  # noqa: E402

PER_STEP = ["run.resident=false"]
CONFIGS = {
    # name: --set assignments. A run's mode is chosen when left out (resident where fsi's MUMPS
    # plugin is built): each configuration says its own
    "fsi per-step, defaults (VTK per iteration, pictures)": PER_STEP,
    "fsi per-step, no pictures, final VTK only": PER_STEP + ["output.pictures=false", "output.vtk_every_iteration=false"],
    "fsi per-step, as above, no reuse of an unchanged fluid": PER_STEP + [
        "output.pictures=false", "output.vtk_every_iteration=false", "run.reuse_fluid=false"],
    # run.resident: every step in one FreeFem++ process for the run
    "fsi resident, defaults": ["run.resident=true"],
    "fsi resident, no pictures, final VTK only": ["run.resident=true", "output.pictures=false",
                                                  "output.vtk_every_iteration=false"],
    # two fluid solves on the paper's mesh, as at 16x where chi changes: the Stokes part assembled once
    "fsi resident, as above, no reuse of an unchanged fluid": ["run.resident=true", "output.pictures=false",
                                                               "output.vtk_every_iteration=false", "run.reuse_fluid=false"],
}
LEAN = "fsi resident, no pictures, final VTK only"


def fsi_command() -> list[str]:
    exe = shutil.which("fsi", path=os.path.dirname(sys.executable))
    return [exe] if exe else [sys.executable, "-m", "fsi_cli"]


def run_peak(argv: list[str], cwd: Path | None = None, env: dict | None = None) -> tuple[int, str, str, float, float]:
    """(exit code, stdout, stderr, wall seconds, peak memory in MB) of one command: the peak is the
    largest resident set of the command or any process under it (wait4's rusage, descendants
    included once waited for), so a resident FreeFem++ and a per-step one are measured alike."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return proc.returncode, out.read().decode(), err.read().decode(), wall, usage.ru_maxrss / 1024


def run_fsi(args: list[str], sets: list[str]) -> tuple[float, dict]:
    """(wall seconds, summary with its peak_mb) of `fsi run ARGS --json --set ...`, a whole process."""
    argv = fsi_command() + ["run", *args, "--force", "--json"]
    for s in sets:
        argv += ["--set", s]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # the checkout's modules with their bytecode cached, as an installed fsi has them: without it
    # every run compiles them again (a tenth of a second)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    code, stdout, stderr, wall, peak = run_peak(argv, env=env)
    if code != 0:
        raise SystemExit(f"fsi run {' '.join(args)} failed:\n{stderr}")
    return wall, {**json.loads(stdout), "peak_mb": peak}


def time_fsi(mesh_size: float, sets: list[str], folder: Path) -> tuple[float, dict]:
    return run_fsi(["--out", str(folder)], [f"geometry.fluid.mesh_size={mesh_size}", *sets])


def _timed_script(ff: freefem.FreeFem, work: Path, script: str, pattern: str) -> tuple[float, tuple[str, ...]]:
    """Wall time of one benchmark script in one FreeFem++ process, and the groups of its result line."""
    code, stdout, stderr, wall, peak = run_peak([ff.executable, "-nw", "-v", "0", str(ROOT / "benchmarks" / script)],
                                                cwd=work, env=ff.environment())
    m = re.search(pattern, stdout)
    if code != 0 or not m:
        raise SystemExit(f"{script} failed:\n{stdout}\n{stderr}")
    _PEAKS[script] = peak
    return wall, m.groups()


_PEAKS: dict[str, float] = {}  # the last peak memory of each benchmark script, in MB


def time_script(ff: freefem.FreeFem, work: Path) -> tuple[float, dict]:
    wall, (iterations, umax) = _timed_script(ff, work, "algorithm1.edp", r"RESULT iterations (\d+) max_displacement (\S+)")
    return wall, {"iterations": int(iterations), "max_displacement": float(umax), "peak_mb": _PEAKS["algorithm1.edp"]}


def time_floor(ff: freefem.FreeFem, work: Path) -> tuple[float, dict]:
    wall, groups = _timed_script(ff, work, "floor.edp", r"FLOOR assembly (\S+) solve (\S+) structure (\S+) total (\S+)")
    return wall, dict(zip(("assembly", "solve", "structure", "inside"), map(float, groups)))


@contextlib.contextmanager
def one_core_taken(on: bool):
    """A busy process on one of the cores, as in a batch of runs or a sweep with --jobs 2."""
    if not on:
        yield
        return
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        yield
    finally:
        hog.kill()
        hog.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="7.43,3.715,1.8575",
                        help="fluid mesh sizes (m); 7.43 is the paper's, then 4x and 16x the triangles")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--load", default="quiet,busy",
                        help="quiet (both cores free), busy (one core kept busy), or both, measured one after the other")
    parser.add_argument("--fsi1", action="store_true",
                        help="also the FSI1 validation case's wall time per mode (a minute or two each)")
    parser.add_argument("--loaded", action="store_true", help="the same as --load busy")
    args = parser.parse_args()
    loads = ["busy"] if args.loaded else [x.strip() for x in args.load.split(",") if x.strip()]
    for load in loads:
        if load not in ("quiet", "busy"):
            raise SystemExit(f"--load: {load!r} is neither quiet nor busy")
        args.loaded = load == "busy"  # what measure() says of the machine
        with one_core_taken(args.loaded):
            print(f"\n## {'one core kept busy' if load == 'busy' else 'both cores free'}\n", flush=True)
            measure(args)
            if args.fsi1:
                measure_fsi1(args)


FSI1_MODES = {
    "per-step, no pictures, final VTK only": PER_STEP + ["output.pictures=false", "output.vtk_every_iteration=false"],
    "resident, no pictures, final VTK only": ["run.resident=true", "output.pictures=false",
                                              "output.vtk_every_iteration=false"],
    "resident, defaults": ["run.resident=true"],
}


def measure_fsi1(args) -> None:
    """The FSI1 validation case as its file is, per mode: wall time, iterations and its errors
    against the case's references (Turek & Hron), best of --repeat (at most 2: a minute or two each)."""
    case = ROOT / "cases" / "validation" / "fsi1.toml"
    import tomllib

    refs = tomllib.loads(case.read_text())["case"]["references"]
    tmp = Path(tempfile.mkdtemp(prefix="fsi-bench-fsi1-"))
    print("\n| FSI1, mode | wall (s) | iterations | peak MB | ux error | uy error | drag error | lift error |")
    print("|---|---|---|---|---|---|---|---|")
    for i, (name, sets) in enumerate(FSI1_MODES.items()):
        best = min((run_fsi([str(case), "--out", str(tmp / f"m{i}")], sets) for _ in range(min(args.repeat, 2))),
                   key=lambda r: r[0])
        wall, summary = best
        peak = summary["peak_mb"]
        forces = summary["forces"]
        drag = sum(f["drag"] for f in forces.values())
        lift = sum(f["lift"] for f in forces.values())
        ux, uy = summary["probes"]["tip"]["value"]
        err = lambda value, key: f"{100 * (value - refs[key]) / refs[key]:+.2f} %"  # noqa: E731
        print(f"| {name} | {wall:.1f} | {summary['iterations']} | {peak:.0f} | {err(ux, 'probe_tip_x')} | "
              f"{err(uy, 'probe_tip_y')} | {err(drag, 'drag')} | {err(lift, 'lift')} |", flush=True)


def measure(args) -> None:
    ff = freefem.locate()
    tmp = Path(tempfile.mkdtemp(prefix="fsi-bench-overhead-"))
    rows = []
    for h in (float(x) for x in args.sizes.split(",")):
        runs: dict[str, list[tuple[float, dict]]] = {name: [] for name in CONFIGS}
        scripts, floors = [], []
        work = tmp / f"h{h}-script"
        # repeats are interleaved, so that a drift in the machine's load hits every configuration alike
        for _ in range(args.repeat):
            for i, (name, sets) in enumerate(CONFIGS.items()):
                runs[name].append(time_fsi(h, sets, tmp / f"h{h}-{i}"))
            if not work.exists():  # the script runs on the meshes fsi made
                work.mkdir()
                for f in ("fluid.msh", "structure.msh"):
                    shutil.copy(tmp / f"h{h}-1" / "work" / f, work / f)
            scripts.append(time_script(ff, work))
            floors.append(time_floor(ff, work))
        best = {name: min(r, key=lambda x: x[0]) for name, r in runs.items()}
        script = min(scripts, key=lambda r: r[0])
        floor = min(floors, key=lambda r: r[0])
        summary = best[LEAN][1]
        rows.append({"h": h, "triangles": summary["mesh"]["fluid_triangles"], "unknowns": summary["mesh"]["fluid_unknowns"],
                     "script": script, "floor": floor, "fsi": best})
        print(f"h={h}: script {script[0]:.2f} s, fsi lean {best[LEAN][0]:.2f} s", file=sys.stderr, flush=True)

    print(f"\nmachine: {os.cpu_count()} cores, {platform_line()}; best of {args.repeat}; wall time of whole commands"
          + ("; one core kept busy" if args.loaded else "; both cores free") + "\n")
    print("| fluid triangles | unknowns | Algorithm 1 in one FreeFem++ (s) | floor (s) | "
          + " | ".join(f"{n} (s, x script, x floor)" for n in CONFIGS) + " |")
    print("|---|---|---|---|" + "---|" * len(CONFIGS))
    for r in rows:
        cells = [f"{r['fsi'][n][0]:.2f} ({r['fsi'][n][0] / r['script'][0]:.2f}x, {r['fsi'][n][0] / r['floor'][0]:.2f}x)"
                 for n in CONFIGS]
        print(f"| {r['triangles']:,} | {r['unknowns']:,} | {r['script'][0]:.2f} | {r['floor'][0]:.2f} | "
              + " | ".join(cells) + " |")
    print("\npeak memory of the largest process (MB), against the script's:")
    for r in rows:
        script_peak = r["script"][1]["peak_mb"]
        print(f"  {r['triangles']:,} triangles: script {script_peak:.0f}; "
              + "; ".join(f"{n} {r['fsi'][n][1]['peak_mb']:.0f} ({r['fsi'][n][1]['peak_mb'] / script_peak:.2f}x)"
                          for n in CONFIGS))
    print("\nthe floor: one fluid assembly, one fluid solve and one structure step in one FreeFem++ process "
          "(benchmarks/floor.edp), inside FreeFEM:")
    for r in rows:
        print(f"  {r['triangles']:,} triangles: " + ", ".join(f"{k} {v:.2f} s" for k, v in r["floor"][1].items()))
    print("\nsame answer:")
    for r in rows:
        s = r["fsi"][LEAN][1]
        print(f"  {r['triangles']:,} triangles: script {r['script'][1]['iterations']} it, max|u| "
              f"{r['script'][1]['max_displacement']:.8f} m; fsi {s['iterations']} it, max|u| {s['max_displacement']:.8f} m")
    if len(rows) >= 2:
        x = np.log([r["unknowns"] for r in rows])
        print("\ngrowth of wall time with unknowns (fitted exponent of t ~ n^a):")
        print(f"  Algorithm 1 in one FreeFem++: a = {np.polyfit(x, np.log([r['script'][0] for r in rows]), 1)[0]:.2f}")
        for n in CONFIGS:
            print(f"  {n}: a = {np.polyfit(x, np.log([r['fsi'][n][0] for r in rows]), 1)[0]:.2f}")
    lean = rows[0]["fsi"][LEAN][1]["timings"]
    print(f"\nwhere fsi's time goes ({rows[0]['triangles']:,} triangles, {LEAN}): " + json.dumps(lean))
    print(f"\nresults in {tmp}", file=sys.stderr)


def platform_line() -> str:
    try:
        model = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        model = "unknown CPU"
    return f"{model}, FreeFem++ 4.9 (Debian 12)"


if __name__ == "__main__":
    main()
