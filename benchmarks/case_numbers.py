"""The numbers every case in cases/ gives, to the last digit written: a before/after check for
changes that must not change results (refactors, speed work).

    .venv/bin/python benchmarks/case_numbers.py record before.json [--only NAME ...] [--variants]
    .venv/bin/python benchmarks/case_numbers.py compare before.json after.json

`record` runs each case (pictures off) and keeps its status, iterations, the summary's results
(displacement, ||v||, forces, probes, Reynolds number) and every history row's numbers.
`compare` prints, for each case, "identical", "rounding" (every difference below 1e-8
relative, linear residuals aside: MUMPS with OpenBLAS is not bitwise reproducible from one run
to the next here, the same code differs at 1e-15 relative in the forces) or the largest
difference, and exits 1 if any case differs by more than rounding (`--tolerance`: another bound). `record --umfpack` solves
every system with UMFPACK, which is bitwise reproducible, for a check to the last digit; `record
--resident` runs each case with run.resident, against a per-step record. --variants also runs the tall building with each effect variant the
templates have (indicators, transport, power law, P2 elements, UMFPACK), so that every branch
of the templates is compared.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
def _is_3d(path: Path) -> bool:
    import tomllib

    fluid = tomllib.loads(path.read_text()).get("geometry", {}).get("fluid", {})
    return len(fluid.get("origin", ())) == 3


# the 2D cases: their numbers must not change; a 3D case's are in docs/3d.md
CASES = sorted(p for p in (ROOT / "cases").rglob("*.toml") if not _is_3d(p))
TALL = ROOT / "cases" / "tall_building.toml"
COARSE = ["geometry.fluid.mesh_size=20", "geometry.structure.mesh_size=10"]
VARIANTS = {
    "tall_quadrature": COARSE + ["effects.indicator=\"quadrature\""],
    "tall_regularized": COARSE + ["effects.indicator=\"regularized\""],
    "tall_full_transport": COARSE + ["effects.transport=\"full\""],
    "tall_power_law": COARSE + ["effects.penalty_law=\"power\"", "penalization.alpha=1.5"],
    "tall_p2": COARSE + ["fluid.element=\"P2\"", "structure.element=\"P2\""],
    "tall_umfpack_no_reuse": COARSE + ["run.solver=\"umfpack\"", "run.reuse_fluid=false"],
    "tall_body_weight": COARSE + ["effects.fluid_weight=\"body\""],
    "tall_convection": COARSE + ["effects.convection=true"],
    "tall_conforming": COARSE + ["effects.indicator=\"conforming\""],
    "tall_svk": COARSE + ["structure.law=\"saint_venant_kirchhoff\""],
}
RESULT_KEYS = ("status", "iterations", "max_displacement", "v_structure_l2", "forces", "probes", "reynolds",
               "displacement_change", "chi_area_ratio")
HISTORY_SKIP = ("seconds", "elapsed", "note")


ROUNDING = 1e-8


def run_case(name: str, path: Path, sets: list[str], folder: Path) -> dict:
    argv = [sys.executable, "-m", "fsi_cli", "run", str(path), "--out", str(folder), "--quiet", "--force",
            "--set", "output.pictures=false", "--set", "output.vtk_every_iteration=false"]
    for s in sets:
        argv += ["--set", s]
    t = time.perf_counter()
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - t
    summary_file = folder / "summary.json"
    if not summary_file.is_file():
        return {"exit_code": proc.returncode, "error": proc.stderr.strip()[-300:]}
    summary = json.loads(summary_file.read_text())
    rows = []
    history = folder / "history.csv"
    if history.is_file():
        import csv

        with open(history) as f:
            rows = [{k: v for k, v in row.items() if not any(s in k for s in HISTORY_SKIP)} for row in csv.DictReader(f)]
    print(f"{name:40s} exit {proc.returncode}  {summary.get('status')}  {seconds:6.1f} s", file=sys.stderr)
    return {"exit_code": proc.returncode, **{k: summary.get(k) for k in RESULT_KEYS}, "history": rows}


def record(out: Path, only: list[str], variants: bool, umfpack: bool = False, resident: bool = False) -> None:
    jobs = [(p.stem, p, []) for p in CASES]
    if variants:
        jobs += [(name, TALL, sets) for name, sets in VARIANTS.items()]
    if only:
        jobs = [j for j in jobs if j[0] in only]
    results = {}
    with tempfile.TemporaryDirectory(prefix="fsi-numbers-") as tmp:
        for name, path, sets in jobs:
            sets = sets + (['run.solver="umfpack"'] if umfpack else []) + (["run.resident=true"] if resident else [])
            results[name] = run_case(name, path, sets, Path(tmp) / name)
    out.write_text(json.dumps(results, indent=1, sort_keys=True))


def _differences(a, b, path=""):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            yield from _differences(a.get(k), b.get(k), f"{path}.{k}")
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            yield from _differences(x, y, f"{path}[{i}]")
    elif a != b:
        try:
            rel = abs(float(a) - float(b)) / max(abs(float(a)), 1e-300)
        except (TypeError, ValueError):
            rel = float("inf")
        yield path, a, b, rel


def compare(before: Path, after: Path, tolerance: float = ROUNDING) -> int:
    a, b = json.loads(before.read_text()), json.loads(after.read_text())
    bad = 0
    for name in sorted(set(a) | set(b)):
        diffs = list(_differences(a.get(name), b.get(name)))
        if not diffs:
            print(f"{name:40s} identical")
            continue
        worst = max(diffs, key=lambda d: d[3])
        real = [d for d in diffs if d[3] > tolerance and "residual" not in d[0]]
        if not real:
            values = [d for d in diffs if "residual" not in d[0]] or diffs
            worst = max(values, key=lambda d: d[3])
            print(f"{name:40s} rounding ({len(diffs)} differences, largest relative {worst[3]:.1e} at {worst[0]})")
            continue
        bad += 1
        worst = max(real, key=lambda d: d[3])
        print(f"{name:40s} {len(diffs)} differences, largest relative {worst[3]:.2e} at {worst[0]}: {worst[1]} -> {worst[2]}")
    return 1 if bad else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("out", type=Path)
    rec.add_argument("--only", nargs="*", default=[])
    rec.add_argument("--variants", action="store_true")
    rec.add_argument("--umfpack", action="store_true", help="solve with UMFPACK: bitwise reproducible")
    rec.add_argument("--resident", action="store_true", help="run.resident: every step in one FreeFem++ process")
    cmp = sub.add_parser("compare")
    cmp.add_argument("before", type=Path)
    cmp.add_argument("after", type=Path)
    cmp.add_argument("--tolerance", type=float, default=ROUNDING, help=f"largest relative difference that is rounding "
                     f"(default {ROUNDING:g})")
    args = parser.parse_args()
    if args.command == "record":
        record(args.out, args.only, args.variants, args.umfpack, args.resident)
        return 0
    return compare(args.before, args.after, args.tolerance)


if __name__ == "__main__":
    sys.exit(main())
