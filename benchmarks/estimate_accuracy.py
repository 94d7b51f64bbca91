"""How close `fsi check`'s triangle estimate is to the mesh FreeFEM builds.

    .venv/bin/python benchmarks/estimate_accuracy.py [--only NAME ...]

For each case (the validation cases, the tall building, and coarse variants with other hole,
structure and box mesh sizes) it renders the mesh script, runs it with FreeFem++, and prints
the estimated and the meshed fluid and structure triangles and their ratios. Only the mesh
step runs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fsi_cli import case as case_mod  # noqa: E402
from fsi_cli import freefem, templates  # noqa: E402

FSI1 = ROOT / "cases" / "validation" / "fsi1.toml"
CFD1 = ROOT / "cases" / "validation" / "cfd1.toml"
TALL = ROOT / "cases" / "tall_building.toml"

CASES: dict[str, tuple[Path, dict]] = {
    "fsi1": (FSI1, {}),
    "cfd1": (CFD1, {}),
    "fsi1 holes 0.004": (FSI1, {"geometry.holes.cylinder.mesh_size": 0.004}),
    "fsi1 holes 0.004 structure 0.004": (FSI1, {"geometry.holes.cylinder.mesh_size": 0.004,
                                                 "geometry.structure.mesh_size": 0.004}),
    "fsi1 structure 0.005": (FSI1, {"geometry.structure.mesh_size": 0.005}),
    "fsi1 coarse box 0.05": (FSI1, {"geometry.fluid.mesh_size": 0.05, "geometry.holes.0.mesh_size": 0.005,
                                     "geometry.structure.mesh_size": 0.005}),
    "fsi1 fine box 0.01": (FSI1, {"geometry.fluid.mesh_size": 0.01, "geometry.holes.0.mesh_size": 0.003,
                                   "geometry.structure.mesh_size": 0.003}),
    "fsi1 uniform 0.01": (FSI1, {"geometry.fluid.mesh_size": 0.01, "geometry.holes.0.mesh_size": 0.01,
                                  "geometry.structure.mesh_size": 0.01}),
    "tall conforming": (TALL, {"effects.indicator": "conforming"}),
    "tall conforming coarse": (TALL, {"effects.indicator": "conforming", "geometry.fluid.mesh_size": 20.0,
                                      "geometry.structure.mesh_size": 5.0}),
    # the P0 indicator: the structure is not in the fluid mesh
    "tall building (p0)": (TALL, {}),
    "tall p0 coarse": (TALL, {"geometry.fluid.mesh_size": 20.0, "geometry.structure.mesh_size": 10.0}),
    "fsi1 p0": (FSI1, {"effects.indicator": "p0"}),
    "schaefer_turek_2d1": (ROOT / "cases" / "validation" / "schaefer_turek_2d1.toml", {}),
    "schaefer_turek_2d1_penalized": (ROOT / "cases" / "validation" / "schaefer_turek_2d1_penalized.toml", {}),
}


def meshed(case, ff: freefem.FreeFem) -> tuple[int, int]:
    """(fluid, structure) triangles of the mesh FreeFEM builds for the case."""
    import re
    import subprocess

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        templates.write(templates.render(case), folder)
        templates.write_input_meshes(case, folder)
        proc = subprocess.run([ff.executable, "-nw", "-v", "0", "mesh.edp"], cwd=folder, env=ff.environment(1),
                              capture_output=True, text=True, check=True)
    fluid = re.search(r"fluid mesh: (\d+) triangles", proc.stdout)
    structure = re.search(r"structure mesh: (\d+) triangles", proc.stdout)
    return int(fluid.group(1)), int(structure.group(1)) if structure else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="case names (as the table prints them)")
    args = parser.parse_args()
    ff = freefem.locate()
    print(f"{'case':36s} {'indicator':>10s} {'fluid est':>10s} {'meshed':>8s} {'ratio':>6s}"
          f" {'struct est':>10s} {'meshed':>7s} {'ratio':>6s}")
    worst = 0.0
    for name, (path, changes) in CASES.items():
        if args.only and name not in args.only:
            continue
        case = case_mod.with_overrides(case_mod.load(path), **changes) if changes else case_mod.load(path)
        est = case_mod.estimate(case)
        fluid, structure = meshed(case, ff)
        ratio = est["fluid_triangles"] / fluid
        sratio = est["structure_triangles"] / structure if structure else float("nan")
        if case.effects.indicator == "conforming":
            worst = max(worst, abs(ratio - 1))
        print(f"{name:36s} {case.effects.indicator:>10s} {est['fluid_triangles']:10d} {fluid:8d} {ratio:6.3f}"
              f" {est['structure_triangles']:10d} {structure:7d} {sratio:6.3f}")
    print(f"largest deviation of a conforming scene's fluid estimate: {100 * worst:.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
