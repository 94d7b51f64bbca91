"""The three indicators of the deformed structure against the fluid mesh size, side by side.

    .venv/bin/python benchmarks/indicators.py [--sizes 15,10,7.43] [--case hard/soft_building]

For each indicator (the paper's P0 chi, chi at the points of a 9-point quadrature rule, the
regularized H(j_u) of section 5) and each fluid mesh size, it runs the case and prints the
iterations, the max displacement, ||v|| in L2 of the structure, the drag and the wall time.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fsi_cli import case as case_mod  # noqa: E402
from fsi_cli import pipeline  # noqa: E402
from fsi_cli.resources import cases_dir  # noqa: E402

INDICATORS = ("p0", "quadrature", "regularized")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="15,10,7.43")
    parser.add_argument("--case", default="hard/soft_building")
    args = parser.parse_args()
    base = case_mod.load(cases_dir() / f"{args.case}.toml")
    tmp = Path(tempfile.mkdtemp(prefix="fsi-bench-indicators-"))
    rows = []
    for h in (float(x) for x in args.sizes.split(",")):
        for ind in INDICATORS:
            c = case_mod.with_overrides(base, **{"geometry.fluid.mesh_size": h, "effects.indicator": ind,
                                                  "output.pictures": False, "output.vtk_every_iteration": False})
            t0 = time.perf_counter()
            s = pipeline.run(c, tmp / f"{ind}-{h}", force=True).summary
            rows.append({"h": h, "indicator": ind, "status": s["status"], "iterations": s["iterations"],
                         "max_displacement": s["max_displacement"], "v": s["v_structure_l2"],
                         "drag": s["forces"]["structure"]["drag"], "triangles": s["mesh"]["fluid_triangles"],
                         "seconds": time.perf_counter() - t0})
            r = rows[-1]
            print(f"h={h} {ind}: {r['status']} {r['iterations']} it, max|u| {r['max_displacement']:.5f}, "
                  f"{r['seconds']:.1f} s", file=sys.stderr, flush=True)
    print(f"\n{args.case}, coupling {base.coupling.method}, tolerance {base.coupling.tolerance:g}:\n")
    print("| fluid mesh size (m) | triangles | indicator | status | iterations | max displacement (m) | ‖v‖ in L²(S) | drag (N/m) | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['h']:g} | {r['triangles']:,} | {r['indicator']} | {r['status']} | {r['iterations']} | "
              f"{r['max_displacement']:.4f} | {r['v']:.4e} | {r['drag']:.2f} | {r['seconds']:.1f} |")
    print(f"\nresults in {tmp}", file=sys.stderr)


if __name__ == "__main__":
    main()
