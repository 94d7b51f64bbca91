"""A 3D case rendered: the numbers gmsh meshes the box and its holes with (fsi_cli/mesh3d.py),
and the 3D fluid step's script (templates/fluid3d.edp.j2). The 2D scripts are rendered by
templates.py and know nothing of this."""

from __future__ import annotations

from . import protocol
from .case.geometry3d import FACE_LABELS, FACES, CylinderHole, hole_label
from .case.schema3d import Case3D
from .formula import number
from .templates import _environment, plugins
from .version import __version__


def mesh_spec(case: Case3D, threads: int = 1) -> dict:
    """What gmsh is handed: numbers and shape words chosen here, none of the case file's text."""
    box = case.geometry.fluid
    holes = []
    for i, h in enumerate(case.geometry.holes):
        entry = {"shape": h.shape, "label": hole_label(i), "mesh_size": float(h.mesh_size),
                 "extent": [list(map(float, e)) for e in h.extent()]}
        if h.shape == "box":
            entry.update(origin=list(map(float, h.origin)), size=list(map(float, h.size)))
        else:
            entry.update(center=list(map(float, h.center)), radius=float(h.radius))
        if isinstance(h, CylinderHole):
            entry.update(direction=list(map(float, h.direction)), length=float(h.length))
        holes.append(entry)
    labels = [[0, 0] for _ in range(3)]
    for face, (axis, end) in FACES.items():
        labels[axis][end] = FACE_LABELS[face]
    return {"box": {"origin": list(map(float, box.origin)), "size": list(map(float, box.size)),
                    "mesh_size": float(box.mesh_size)},
            "holes": holes, "face_labels": labels, "threads": int(threads)}


def context(case: Case3D, plugin_dir: str | None = None) -> dict:
    bcs = case.fluid.boundary
    velocity = [{"label": FACE_LABELS[f], "x": bc.x.to_freefem(), "y": bc.y.to_freefem(), "z": bc.z.to_freefem()}
                for f, bc in bcs.items() if bc.type == "velocity"]
    hole_labels = [hole_label(i) for i in range(len(case.geometry.holes))]
    walls = sorted(FACE_LABELS[f] for f, bc in bcs.items() if bc.type == "no_slip") + hole_labels
    return {
        "script": protocol.FLUID3D_SCRIPT,
        "version": __version__,
        "p": protocol.names(),
        "plugins": plugins(plugin_dir),
        "solver": case.run.solver,
        "viscosity": number(case.fluid.viscosity),
        "density": number(case.fluid.density),
        "element": {"P1b": "P1b", "P2": "P2"}[case.fluid.element],
        "convection": case.effects.convection,
        "newton_tolerance": number(case.fluid.newton_tolerance),
        "newton_max_iterations": case.fluid.newton_max_iterations,
        "velocity_bcs": velocity,
        "velocity_labels": [v["label"] for v in velocity],
        "wall_labels": walls,
        "outflow_labels": sorted(FACE_LABELS[f] for f, bc in bcs.items() if bc.type == "outflow"),
        "dirichlet_labels": sorted([v["label"] for v in velocity] + walls),
        "holes": [{"index": i, "label": hole_label(i), "forces": protocol.hole_force3(i)}
                  for i in range(len(case.geometry.holes))],
    }


def render(case: Case3D, plugin_dir: str | None = None) -> dict[str, str]:
    """The 3D case's scripts, name -> FreeFEM source: its one fluid step."""
    return {"fluid3d": _environment().get_template("fluid3d.edp.j2").render(**context(case, plugin_dir))}
