"""Iterations and wall time per coupling method on each hard case, side by side in one run.

    .venv/bin/python benchmarks/coupling.py [--coarse] [--out DIR]

Prints a Markdown table (the one in the README) and writes DIR/coupling.csv.
Also prints the P1/P2 comparison of the near-incompressible building.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fsi_cli import case as case_mod  # noqa: E402
from fsi_cli import pipeline  # noqa: E402
from fsi_cli.resources import cases_dir  # noqa: E402

METHODS = {
    "none": {"coupling.method": "none"},
    "constant 0.7": {"coupling.method": "constant", "coupling.relaxation": 0.7},
    "aitken": {"coupling.method": "aitken", "coupling.relaxation": 1.0},
    "iqn-ils": {"coupling.method": "iqn-ils", "coupling.relaxation": 1.0},
}
HARD = {
    "tiny_epsilon 1e-6": ("tiny_epsilon", {"penalization.epsilon": 1e-6}),
    "tiny_epsilon 1e-7": ("tiny_epsilon", {"penalization.epsilon": 1e-7}),
    "tiny_epsilon 1e-8": ("tiny_epsilon", {}),
    "soft_building": ("soft_building", {}),
    "near_incompressible 0.49": ("near_incompressible", {"structure.poisson_ratio": 0.49}),
    "near_incompressible 0.499": ("near_incompressible", {}),
    "thin_structure": ("thin_structure", {}),
    "second_guess": ("second_guess", {}),
}
QUIET = {"output.pictures": False, "output.vtk_every_iteration": False, "coupling.max_iterations": 40}
COARSE = {"geometry.fluid.mesh_size": 30.0, "geometry.structure.mesh_size": 15.0}


def one(name: str, changes: dict, folder: Path) -> dict:
    c = case_mod.with_overrides(case_mod.load(cases_dir() / "hard" / f"{name}.toml"), **changes)
    t0 = time.perf_counter()
    s = pipeline.run(c, folder, force=True).summary
    return {"status": s["status"], "iterations": s["iterations"], "seconds": time.perf_counter() - t0,
            "max_displacement": s["max_displacement"], "v_over_eps": s["v_structure_l2_over_epsilon"],
            "chi_area_ratio": s["chi_area_ratio"], "warnings": len(s["warnings"])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--coarse", action="store_true", help="coarse meshes (a quick look, not the README figures)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="fsi-bench-coupling-"))
    base = {**QUIET, **(COARSE if args.coarse else {})}
    rows = []
    for label, (name, extra) in HARD.items():
        for method, mchanges in METHODS.items():
            r = one(name, {**base, **extra, **mchanges}, out / f"{name}-{len(rows)}")
            rows.append({"case": label, "method": method, **r})
            print(f"{label:28s} {method:13s} {r['status']:17s} {r['iterations']:3d} it {r['seconds']:6.1f} s", file=sys.stderr, flush=True)

    with open(out / "coupling.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    print("\n| hard case | " + " | ".join(METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    for label in HARD:
        cells = []
        for method in METHODS:
            r = next(x for x in rows if x["case"] == label and x["method"] == method)
            tag = "" if r["status"] == "converged" else f" ({r['status']})"
            cells.append(f"{r['iterations']} it, {r['seconds']:.1f} s{tag}")
        print(f"| {label} | " + " | ".join(cells) + " |")

    print("\n| case | max displacement (m) | ‖v‖/ε | area of χ / structure area |")
    print("|---|---|---|---|")
    for label in HARD:
        r = next(x for x in rows if x["case"] == label and x["method"] == "none")
        print(f"| {label} | {r['max_displacement']:.5f} | {r['v_over_eps']:.4f} | {r['chi_area_ratio']:.3f} |")

    print("\nnear-incompressible structure, plain coupling: max displacement (m), P1 against P2")
    print("| nu | P1 | P2 | P1/P2 |")
    print("|---|---|---|---|")
    for nu in (0.25, 0.49, 0.499):
        res = {el: one("near_incompressible", {**base, "structure.poisson_ratio": nu, "structure.element": el},
                       out / f"nu{nu}-{el}")["max_displacement"] for el in ("P1", "P2")}
        print(f"| {nu} | {res['P1']:.5f} | {res['P2']:.5f} | {res['P1'] / res['P2']:.3f} |")
    print(f"\nresults in {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
