"""fsi check's estimated tetrahedra of a 3D scene against what gmsh makes (docs/3d.md).

    .venv/bin/python benchmarks/tetra_estimates.py

Meshes the Schaefer-Turek 3D-1Z channel and a box with a sphere at a few box and hole mesh
sizes (fsi_cli/mesh3d.py, in a child process as a run does), and prints each estimate, the
tetrahedra gmsh made and their ratio."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fsi_cli import case as case_mod  # noqa: E402
from fsi_cli import templates3d  # noqa: E402

ST = tomllib.loads((ROOT / "cases" / "validation" / "schaefer_turek_3d1z.toml").read_text())
SPHERE = copy.deepcopy(ST)
SPHERE["geometry"]["holes"] = [{"name": "ball", "shape": "sphere", "center": [0.5, 0.2, 0.205], "radius": 0.05,
                                "mesh_size": 0.01}]
POINTS = [("3d1z", ST, h, hc) for h, hc in ((0.1, 0.025), (0.08, 0.02), (0.06, 0.012), (0.05, 0.01), (0.04, 0.008), (0.1, 0.006),
                                            (0.08, 0.008), (0.04, 0.004))]
POINTS += [("sphere", SPHERE, h, hc) for h, hc in ((0.08, 0.02), (0.05, 0.01), (0.04, 0.006))]
POINTS += [("box only", {**ST, "geometry": {"fluid": ST["geometry"]["fluid"]}}, h, None) for h in (0.08, 0.05, 0.04)]


def main() -> None:
    print(f"{'scene':10s} {'h':>6s} {'h_hole':>7s} {'estimate':>9s} {'gmsh':>9s} {'ratio':>6s} {'seconds':>7s}")
    for name, data, h, hc in POINTS:
        data = copy.deepcopy(data)
        data["geometry"]["fluid"]["mesh_size"] = h
        if hc is not None:
            data["geometry"]["holes"][0]["mesh_size"] = hc
        case = case_mod.validate(data)
        est = case_mod.estimate(case)["fluid_tetrahedra"]
        with tempfile.TemporaryDirectory() as tmp:
            Path(tmp, "spec.json").write_text(json.dumps(templates3d.mesh_spec(case)))
            import time

            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "fsi_cli.mesh3d", "spec.json", "m.msh", "r.json"], cwd=tmp, check=True,
                           capture_output=True, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
            seconds = time.perf_counter() - t
            made = json.loads(Path(tmp, "r.json").read_text())["tetrahedra"]
        print(f"{name:10s} {h:6g} {hc if hc else '-':>7} {est:9d} {made:9d} {est / made:6.2f} {seconds:7.1f}", flush=True)


if __name__ == "__main__":
    main()
