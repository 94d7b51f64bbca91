"""The tall building from Python, as a notebook would drive it: a coarse mesh, two values of the
penalization epsilon, the results side by side. tests/test_examples.py runs this script.

    .venv/bin/python examples/epsilon_in_python.py [OUT_FOLDER]
"""

import sys
from pathlib import Path

import fsi_cli as fsi

out = Path(sys.argv[1] if len(sys.argv) > 1 else "fsi-results/api-example")
coarse = {"geometry.fluid.mesh_size": 15.0, "geometry.structure.mesh_size": 15.0, "output.pictures": False}
rows = []
for eps in (1e-3, 1e-4):
    case = fsi.load_case(Path(__file__).resolve().parent.parent / "cases" / "tall_building.toml",
                         **coarse, **{"penalization.epsilon": eps})
    result = fsi.run(case, out / f"eps_{eps:g}", force=True)
    history = result.history()
    fluid, structure = result.fields()
    rows.append((eps, result.converged, int(history["iteration"][-1]), result.summary["max_displacement"],
                 float(abs(structure.point_data["displacement"][:, 0]).max())))
print(f"{'epsilon':>8} {'converged':>9} {'iters':>5} {'max |u| (m)':>12} {'max |u_x| (m)':>13}")
for eps, ok, iters, umax, ux in rows:
    print(f"{eps:>8.0e} {str(ok):>9} {iters:>5d} {umax:>12.5f} {ux:>13.3e}")
