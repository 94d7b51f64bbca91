"""Turek-Hron FSI1 under `fsi study --refine N --coarse`: per quantity (ux(A), uy(A), drag,
lift) and level, the value, the true error against the benchmark, the study's estimated error,
their ratio (an honest bar has 1 <= ratio <= 3) and the observed order.

    .venv/bin/python benchmarks/fsi1_study.py [--refine 2] [--scale 1] [--out DIR] [--jobs 1] [--remesh]

--scale multiplies every mesh size of the case file first: --scale 2 runs the levels of a
case twice as coarse (seconds, not minutes), --scale 1 the case file's own ladder, whose finest
level is the case file's mesh (docs/validation.md's table).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fsi_cli import case as case_mod  # noqa: E402
from fsi_cli import study  # noqa: E402

QUANTITIES = {"probe_tip_x": "ux(A)", "probe_tip_y": "uy(A)", "drag": "drag", "lift": "lift"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--refine", type=int, default=2)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--remesh", action="store_true", help="each level meshed anew (default: the coarsest split)")
    args = ap.parse_args()
    c = case_mod.load(ROOT / "cases" / "validation" / "fsi1.toml")
    c = case_mod.with_overrides(c, **{"output.pictures": False, "output.vtk_every_iteration": False})
    if args.scale != 1.0:
        c = study.level_case(c, study.Knob("mesh", [args.scale], [args.scale]), args.scale)
    out = args.out or Path(tempfile.mkdtemp(prefix="fsi1_study_"))
    rows = study.run_study(c, [study.mesh_knob(args.refine + 1, coarse=True, nested=not args.remesh)], out, jobs=args.jobs)
    print(f"{'quantity':8s} {'lvl':>3} {'triangles':>9} {'epsilon':>9} {'value':>12} {'true':>8} "
          f"{'estimated':>9} {'est/true':>8} {'order':>6}  method")
    for q, label in QUANTITIES.items():
        for r in rows:
            true, est = r.get(f"{q}_error"), r.get(f"{q}_estimated_relative_error")
            ratio = est / true if est is not None and true else None
            print(f"{label:8s} {r['level']:>3} {r['fluid_triangles'] or 0:>9} {r.get('epsilon') or 0:>9.2e} "
                  f"{r.get(q) or 0:>12.6g} {100 * (true or 0):>7.3f}% {100 * (est or 0):>8.3f}% "
                  f"{ratio if ratio is not None else float('nan'):>8.2f} {r.get(f'{q}_order') or float('nan'):>6.2f}  "
                  f"{r.get(f'{q}_estimate_method')}")
    print(f"results in {out}")


if __name__ == "__main__":
    main()
