"""A 3D case rendered: the numbers gmsh meshes the box and its holes with (fsi_cli/mesh3d.py),
and the 3D fluid step's script (templates/fluid3d.edp.j2). The 2D scripts are rendered by
templates.py and know nothing of this."""

from __future__ import annotations

from . import protocol
from .case.geometry3d import FACE_LABELS, FACES, CylinderHole, hole_label, surface_label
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
        if h.shape == "step":
            entry.update(index=i)  # its file is copied into work/ (fsi_cli/run3d.py): no path here
        elif h.shape == "box":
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
            "holes": holes, "face_labels": labels, "threads": int(threads),
            **({"structure": _structure_spec(case)} if case.has_structure else {})}


def _structure_spec(case: Case3D) -> dict:
    """The structure's box; the fluid at the structure's size in that box widened by one fluid
    cell (room for the deformed structure), graded to the box's size over one box cell."""
    # a fluid at rest is not solved: nothing to refine
    sb, h = case.geometry.structure, case.mesh_size_at_structure() if fluid_flow(case) else case.geometry.fluid.mesh_size
    # origin and size: the structure's bounding box, which the fluid is refined in
    (x0, x1), (y0, y1), (z0, z1) = sb.extent()
    out = {"shape": sb.shape, "origin": [float(x0), float(y0), float(z0)],
           "size": [float(x1 - x0), float(y1 - y0), float(z1 - z0)], "mesh_size": float(sb.mesh_size),
           "fluid_mesh_size": float(h), "margin": float(h), "thickness": float(case.geometry.fluid.mesh_size),
           "labels": sb.labels()}
    if sb.shape == "cylinder":
        out.update(center=list(map(float, sb.center)), axis=sb.along, radius=float(sb.radius), length=float(sb.length),
                   side_label=surface_label("side"))
    return out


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
        # a coupled step writes the iteration's scalars (an expression in k), a fluid scene its one file
        "scalars": protocol.names().at("fluid_scalars") if case.has_structure else f'"{protocol.FLUID3D_SCALARS}"',
        # the fluid probes: the flow evaluated at each point by FreeFEM, exact for the element
        "probes": [{"field": pr.field, "x": number(pr.point[0]), "y": number(pr.point[1]), "z": number(pr.point[2]),
                    "scalars": protocol.probe_velocity3(i) if pr.field == "velocity" else (protocol.probe(i),)}
                   for i, pr in enumerate(case.probes.values()) if pr.field != "displacement"],
        "structure": {"element": case.structure.element, "epsilon": number(case.epsilon()),
                      "clamped_labels": clamped_labels(case), "reuse": case.run.reuse_fluid,
                      "power_law": _power_law(case),
                      # the structure feels the flow's pressure and the fluid's hydrostatic one
                      "hydrostatic_pressure": hydrostatic_pressure(case) if case.effects.fluid_weight != "off" else None}
        if case.has_structure else None,
    }


def _power_law(case: Case3D) -> dict | None:
    pen = case.penalization
    if case.effects.penalty_law != "power":
        return None
    return {"alpha": number(pen.alpha), "delta": number(pen.delta), "tolerance": number(pen.picard_tolerance),
            "max_iterations": pen.picard_max_iterations}


def clamped_labels(case: Case3D) -> list[int]:
    sb = case.geometry.structure
    return sorted(sb.label(f) for f in sb.clamped)


def structure_context(case: Case3D, plugin_dir: str | None, script: str) -> dict:
    lam, mu = case.structure.lame()
    e, g = case.effects, case.gravity
    weighs = e.fluid_weight != "off"
    # (37)'s f_S - f_F, each present only when its effect is on
    rho = (case.structure.density if e.gravity else 0.0) - (case.fluid.density if weighs else 0.0)
    note = ("f_S - f_F = (rho_S - rho_F) g" if e.gravity and weighs else "its weight f_S = rho_S g" if e.gravity
            else "no body force (effects.gravity is off)")
    return {
        "script": script, "version": __version__, "p": protocol.names(), "plugins": plugins(plugin_dir),
        "solver": case.run.solver, "element": case.structure.element,
        "lame_lambda": number(lam), "lame_mu": number(mu),
        "body_force": {"on": rho != 0.0, "x": number(rho * g[0]), "y": number(rho * g[1]), "z": number(rho * g[2]),
                       "note": note},
        # a fluid at rest: its hydrostatic pressure alone acts on the structure (buoyancy, with f_S - f_F)
        "hydrostatic_pressure": hydrostatic_pressure(case) if weighs and not fluid_flow(case) else None,
        "fluid_flow": fluid_flow(case), "clamped_labels": clamped_labels(case),
        "law": case.structure.law,
        # the St. Venant-Kirchhoff forms: the law itself, or the linear law's check of what it leaves out
        "large_displacement_forms": True,
        # grad u and the stress S(u) are exactly these elements' functions (straight tetrahedra)
        "gradient_element": {"P1": "P0", "P2": "P1dc"}[case.structure.element],
        "stress_element": {"P1": "P0", "P2": "P2dc"}[case.structure.element],
        "newton_tolerance": number(case.structure.newton_tolerance),
        "newton_max_iterations": case.structure.newton_max_iterations,
    }


def hydrostatic_pressure(case: Case3D) -> str:
    """p_h = rho_F g . (x - x_ref), 0 at the height hydrostatic_reference_y: a FreeFEM expression of numbers."""
    (gx, gy, gz), (x0, _, z0) = case.gravity, case.geometry.fluid.origin
    return (f"{number(case.fluid.density)} * ({number(gx)} * (x - {number(x0)}) + {number(gy)} * "
            f"(y - {number(case.hydrostatic_reference_y())}) + {number(gz)} * (z - {number(z0)}))")


def fluid_flow(case: Case3D) -> bool:
    return case.fluid_flows


def render(case: Case3D, plugin_dir: str | None = None) -> dict[str, str]:
    """The 3D case's scripts, name -> FreeFEM source: its fluid step; with a structure, the
    structure's set-up and its step too (and no fluid step in a fluid at rest)."""
    env = _environment()
    out = {}
    if not case.has_structure or fluid_flow(case):
        out["fluid3d"] = env.get_template("fluid3d.edp.j2").render(**context(case, plugin_dir))
    if case.has_structure:
        for name, script in (("structure3d_setup", protocol.STRUCTURE3D_SETUP_SCRIPT),
                             ("structure3d", protocol.STRUCTURE3D_SCRIPT)):
            out[name] = env.get_template(f"{name}.edp.j2").render(**structure_context(case, plugin_dir, script))
    return out
