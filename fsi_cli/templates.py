"""Render the FreeFEM scripts of a case from the Jinja templates.

Only numbers formatted here and formulas re-emitted from their parse tree
reach a template, so no text of the case file lands in a script verbatim.
Undefined template variables are errors, never empty text.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import jinja2

from . import physics, protocol, scene
from .version import __version__
from .files import atomic_write_text
from .formula import number
from .case import SIDE_LABELS, Case
from .resources import templates_dir

SCRIPTS = ("mesh", "fluid", "structure")


class _BestEffortCache(jinja2.FileSystemBytecodeCache):
    """Jinja's bytecode cache, but a cache folder that vanished or filled up only costs the
    30 ms of compiling again, never a run."""

    def load_bytecode(self, bucket) -> None:
        try:
            super().load_bytecode(bucket)
        except (OSError, EOFError, ValueError):
            bucket.reset()

    def dump_bytecode(self, bucket) -> None:
        try:
            super().dump_bytecode(bucket)
        except OSError:
            pass


@functools.lru_cache(maxsize=1)
def _environment() -> jinja2.Environment:
    # One environment per process (a sweep's points share its compiled templates), and Jinja's
    # bytecode cache across processes: compiling the templates costs 30 ms a run otherwise. The
    # cache lives in Jinja's private per-user folder, which it checks is the user's own.
    try:
        cache = _BestEffortCache()
    except (OSError, RuntimeError):
        cache = None
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
        bytecode_cache=cache,
    )


def context(case: Case, plugin_dir: str | None = None) -> dict:
    """Everything the templates need, as FreeFEM-ready strings: the scene's geometry and
    boundary conditions here, and what each effect adds (fsi_cli/physics); the plugins from
    `plugin_dir` (default: the one found here)."""
    fb, sb = case.geometry.fluid, case.geometry.structure
    fnx, fny = fb.segments()
    labels = fb.boundary_names()
    velocity_bcs, outflow = [], []
    for side in sorted(case.fluid.boundary, key=lambda name: labels[name]):
        bc = case.fluid.boundary[side]
        if bc.type == "outflow":
            outflow.append(labels[side])
            continue
        if bc.type == "no_slip":
            velocity_bcs.append({"label": labels[side], "x": "0", "y": "0", "kind": "no-slip"})
        else:
            velocity_bcs.append({"label": labels[side], "kind": "given velocity",
                                 "x": bc.x.to_freefem(), "y": bc.y.to_freefem()})
    holes = []
    for i, hole in enumerate(case.geometry.holes):
        label = 5 + i
        force_x, force_y = protocol.hole_force(i)
        common = {"index": i, "label": label, "force_x": force_x, "force_y": force_y}
        if hole.shape == "circle":
            holes.append({**common, "shape": "circle", "cx": number(hole.center[0]),
                          "cy": number(hole.center[1]), "r": number(hole.radius), "n": hole.segments()})
        else:
            holes.append({**common, "shape": "polygon", "edges": [
                {"x0": number(a[0]), "y0": number(a[1]), "dx": number(b[0] - a[0]), "dy": number(b[1] - a[1]), "n": n}
                for a, b, n in hole.edges()]})
        if hole.condition == "velocity":
            velocity_bcs.append({"label": label, "kind": "given velocity",
                                 "x": hole.velocity.x.to_freefem(), "y": hole.velocity.y.to_freefem()})
        else:
            velocity_bcs.append({"label": label, "x": "0", "y": "0", "kind": "no-slip"})
    ctx = {
        "version": __version__,
        "p": protocol.names(),
        "plugins": plugins(plugin_dir),
        "holes": holes,
        "band": None,
        "fluid_element": case.fluid.element,
        "dirichlet_labels": [bc["label"] for bc in velocity_bcs],
        "inflow_labels": [labels[side] for side, bc in case.fluid.boundary.items() if bc.type == "velocity"],
        "fluid_mesh_file": fb.mesh_file is not None,
        "solver": case.run.solver,
        "reuse_fluid": case.run.reuse_fluid,
        "resident": False,  # True while a step's body is rendered into resident.edp (its header is resident.edp's)
        "has_structure": case.has_structure,
        "fluid_flow": scene.plan(case).fluid_solve,
        "fluid_box": {
            "x0": number(fb.origin[0]), "y0": number(fb.origin[1]),
            "lx": number(fb.size[0]), "ly": number(fb.size[1]), "nx": fnx, "ny": fny,
        },
        "fluid": {"viscosity": number(case.fluid.viscosity), "density": number(case.fluid.density)},
        "velocity_bcs": velocity_bcs,
        "outflow_labels": outflow,
        "fluid_probes": [
            {"scalar": protocol.probe(i), "scalars": protocol.probe_velocity(i), "x": number(p.point[0]), "y": number(p.point[1]), "field": p.field}
            for i, p in enumerate(case.probes.values()) if p.field != "displacement"
        ],
        **physics.context(case),
    }
    ctx["splits"] = case.geometry.splits
    if fb.mesh_file is None:
        ctx["fluid_borders"] = fluid_borders(case, holes, _band(case) if case.has_structure else None)
        # the refinement band's circle is not among them: it places vertices, it is no boundary of the scene
        ctx["fluid_curves"] = curves(ctx["fluid_borders"])
    if case.has_structure:
        snx, sny = sb.divisions()
        lam, mu = case.structure.lame()
        init = case.coupling.initial_displacement if case.coupling else None
        ctx.update({
            "structure_element": case.structure.element,
            "structure_box": {
                "shape": sb.shape,
                "x0": number(sb.origin[0]), "y0": number(sb.origin[1]),
                "lx": number(sb.size[0]), "ly": number(sb.size[1]), "nx": snx, "ny": sny,
                "cx": number(sb.center[0]) if sb.center else None, "cy": number(sb.center[1]) if sb.center else None,
                "r": number(sb.radius) if sb.radius else None,
                "n": sb.circle_segments() if sb.shape == "circle" else None,
                "curve": curve(1, number(sb.center[0]), number(sb.center[1]), number(sb.radius))
                         if sb.shape == "circle" else None,
                "edges": [] if sb.shape != "polygon" else [
                    {"x0": number(a[0]), "y0": number(a[1]), "dx": number(b[0] - a[0]), "dy": number(b[1] - a[1]),
                     "n": max(1, math.ceil(math.dist(a, b) / sb.mesh_size)), "label": i + 1}
                    for i, (a, b) in enumerate(zip(sb.points, sb.points[1:] + sb.points[:1]))],
            },
            "band": _band(case),
            "initial_displacement": {
                "x": init.x.to_freefem() if init else "0", "y": init.y.to_freefem() if init else "0",
            },
            "structure": {"lame_lambda": number(lam), "lame_mu": number(mu), "law": case.structure.law,
                          # the linear law's step also measures what St. Venant-Kirchhoff would change
                          "large_displacement_forms": case.structure.law == "saint_venant_kirchhoff" or case.elastic,
                          "newton_tolerance": number(case.structure.newton_tolerance),
                          "newton_max_iterations": case.structure.newton_max_iterations},
            "epsilon": number(case.penalization.epsilon),
            "clamped_labels": [sb.boundary_names()[s] for s in sb.clamped],
            "structure_mesh_file": sb.mesh_file is not None,
            "roller_conditions": [
                {"label": SIDE_LABELS[s], "component": "sx" if s in ("left", "right") else "sy"}
                for s in sb.rollers
            ],
        })
    return ctx


BOX_SIDES = (("bottom", 1, "fx0 + t * flx", "fy0"), ("right", 2, "fx0 + flx", "fy0 + t * fly"),
             ("top", 3, "fx0 + flx * (1 - t)", "fy0 + fly"), ("left", 4, "fx0", "fy0 + fly * (1 - t)"))


def border(name: str, x: str, y: str, label, n, t0="0", t1="1", comment: str = "") -> dict:
    """A border of the fluid mesh: its FreeFEM curve (x, y of t from t0 to t1), label, and
    segments n (negative: traversed clockwise, a hole)."""
    return {"name": name, "x": x, "y": y, "label": label, "n": n, "t0": t0, "t1": t1, "comment": comment}


def curve(label, cx, cy, r) -> dict:
    """A circle a border lies on: after a split its new vertices are moved back onto it."""
    return {"label": label, "cx": cx, "cy": cy, "r": r}


def curves(borders: list[dict]) -> list[dict]:
    """The circles of the fluid mesh's borders, one per label (a hole drawn in arcs is one circle)."""
    return list({b["curve"]["label"]: b["curve"] for b in borders if b.get("curve")}.values())


def fluid_borders(case: Case, holes: list[dict], band: dict | None) -> list[dict]:
    """The borders of the fluid mesh in the order buildmesh takes them (the order numbers the
    mesh): the box's sides, the holes, the refinement band; then the effects' changes."""
    fb = case.geometry.fluid
    nx, ny = fb.segments()
    out = [border(f"f{side}", x, y, label, nx if side in ("bottom", "top") else ny)
           for side, label, x, y in BOX_SIDES]
    for hole in holes:
        note = f"hole {hole['index']}: a rigid body cut out of the fluid mesh, label {hole['label']}"
        if hole["shape"] == "circle":
            out.append({**border(f"hole{hole['label']}", f"{hole['cx']} + {hole['r']} * cos(t)",
                                 f"{hole['cy']} + {hole['r']} * sin(t)", hole["label"], -hole["n"], t1="2 * pi",
                                 comment=note), "curve": curve(hole["label"], hole["cx"], hole["cy"], hole["r"])})
        else:
            out += [border(f"hole{hole['label']}e{i}", f"{e['x0']} + t * {e['dx']}", f"{e['y0']} + t * {e['dy']}",
                           hole["label"], -e["n"], comment=note if i == 1 else "")
                    for i, e in enumerate(hole["edges"], start=1)]
    if band and band["shape"] == "circle":
        out.append(border("band", f"{band['cx']} + {band['r']} * cos(t)", f"{band['cy']} + {band['r']} * sin(t)", 99,
                          band["n"], t1="2 * pi",
                          comment="refinement band around the structure: an inner border whose segments set the mesh size inside"))
    elif band:
        x0, y0, lx, ly = band["x0"], band["y0"], band["lx"], band["ly"]
        out += [border("band1", f"{x0} + t * {lx}", y0, 99, band["nx"],
                       comment="refinement band around the structure: an inner border whose segments set the mesh size inside"),
                border("band2", f"{x0} + {lx}", f"{y0} + t * {ly}", 99, band["ny"]),
                border("band3", f"{x0} + {lx} * (1 - t)", f"{y0} + {ly}", 99, band["nx"]),
                border("band4", x0, f"{y0} + {ly} * (1 - t)", 99, band["ny"])]
    return physics.fluid_borders(case, out)


def _hooks(env: jinja2.Environment, ctx: dict):
    """hook(name, *args, joiner): what the effects' fragments emit at a hook of the scripts, in
    the order the effects are registered. The fragments see the whole context."""
    modules = [_fragment(env, path).make_module(ctx) for path in physics.fragments()]

    def hook(name: str, *args, joiner: str = "\n") -> str:
        parts = [str(getattr(m, name)(*args)).strip("\n") for m in modules if hasattr(m, name)]
        return joiner.join(part for part in parts if part.strip())

    return hook


def _fragment(env: jinja2.Environment, path) -> jinja2.Template:
    """An effect's fragment: a template under templates/, or (an effect registered from
    outside the package) a file anywhere."""
    if isinstance(path, Path):
        return env.from_string(path.read_text())
    return env.get_template(path)


def _band(case: Case) -> dict | None:
    """The refinement band around the structure: a circle around a circle, a rectangle around a rectangle."""
    band, sb = case.geometry.fluid.refinement, case.geometry.structure
    if band is None:
        return None
    m, h = band.margin, band.mesh_size
    if sb.shape == "circle":
        r = sb.radius + m
        return {"shape": "circle", "cx": number(sb.center[0]), "cy": number(sb.center[1]), "r": number(r),
                "n": max(8, math.ceil(2 * math.pi * r / h))}
    x0, y0 = sb.origin[0] - m, sb.origin[1] - m
    lx, ly = sb.size[0] + 2 * m, sb.size[1] + 2 * m
    return {"shape": "rectangle", "x0": number(x0), "y0": number(y0), "lx": number(lx), "ly": number(ly),
            "nx": max(1, math.ceil(lx / h)), "ny": max(1, math.ceil(ly / h))}


def plugins(plugin_dir: str | None = None) -> dict[str, str]:
    """What the scripts' `load` lines name: each plugin by its absolute path in the trusted plugin
    folder (`plugin_dir`, or the one found on this machine); FreeFemError when there is none."""
    from . import freefem

    folder = freefem.trusted_plugin_dir(plugin_dir if plugin_dir is not None else freefem.find_plugin_dir())
    # `mumps`: the plugin that makes `sparsesolver` MUMPS, fsi's own (AMD ordering) where it was built
    return {**{name: f"{folder}/{name}" for name in freefem.PLUGINS}, "mumps": freefem.mumps_plugin(folder)}


def render(case: Case, plugin_dir: str | None = None) -> dict[str, str]:
    """The scripts of a case (no structure script for a fluid-only scene), name -> FreeFEM source,
    loading their plugins from `plugin_dir` (default: the one found here)."""
    env = _environment()
    names = SCRIPTS if case.has_structure else ("mesh", "fluid")
    base = context(case, plugin_dir)
    scripts = {name: env.get_template(f"{name}.edp.j2").render(**script_context(base, name)) for name in names}
    if case.run.resident:
        scripts["resident"] = render_resident(base, names)
    return scripts


def render_resident(base: dict, names: tuple[str, ...]) -> str:
    """resident.edp: the mesh, fluid and structure steps' own templates, each rendered as its
    script would be but without the header, as the branches of one loop over the steps fsi hands it."""
    env = _environment()
    inner = {**base, "resident": True}
    body = {name: env.get_template(f"{name}.edp.j2").render(**script_context(inner, name)) if name in names else ""
            for name in protocol.RESIDENT_STEPS}
    return env.get_template("resident.edp.j2").render(
        **script_context(base, "resident"), bodies=body,
        resident_steps=protocol.RESIDENT_STEPS, resident_quit=protocol.RESIDENT_QUIT,
        resident_done=protocol.RESIDENT_DONE, resident_prefix=protocol.RESIDENT_PREFIX)


def script_context(base: dict, name: str) -> dict:
    """The context of one script: the case's, its name, and the effects' hooks."""
    env = _environment()
    ctx = {**base, "script": f"{name}.edp"}
    ctx["fluid_loads"] = _hooks(env, ctx)("fluid_load", joiner=" + ")
    ctx["hook"] = _hooks(env, ctx)
    return ctx


def render_by_hand(case: Case, freefem_executable: str, plugin_dir: str | None) -> dict[str, str]:
    """run.sh and stop.edp: Algorithm 1 by hand from the scripts of `render`, for a user who wants
    to run or change the FreeFEM steps without fsi, with this machine's FreeFEM and plugin folder."""
    import re

    def path(text: str | None, fallback: str) -> str:  # a plain path, or the fallback: no shell text
        return text if text and re.fullmatch(r"[A-Za-z0-9_./+-]+", text) else fallback

    env = _environment()
    plan = scene.plan(case)
    ctx = {**context(case, plugin_dir), "iterate": plan.iterate,
           "plugin_dir": path(plugin_dir, ""), "freefem": path(freefem_executable, "FreeFem++"),
           "max_iterations": case.coupling.max_iterations if case.coupling else 1,
           "tolerance": number(case.coupling.tolerance) if case.coupling else "0",
           "measure": case.coupling.measure if case.coupling else "absolute"}
    out = {"run.sh": env.get_template("run.sh.j2").render(**script_context(ctx, "run"))}
    if case.has_structure and plan.iterate:
        out["stop.edp"] = env.get_template("stop.edp.j2").render(**script_context(ctx, "stop"))
    return out


def write_input_meshes(case: Case, folder: Path) -> None:
    """The gmsh meshes of a case, converted to FreeFEM's format beside the scripts that read them."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, box in ((protocol.FLUID_INPUT_MESH, case.geometry.fluid), (protocol.STRUCTURE_INPUT_MESH, case.geometry.structure)):
        if box is not None and box.mesh_file is not None:
            from . import meshfiles  # numpy: only for a case that has gmsh meshes

            meshfiles.write_freefem_mesh(folder / name, meshfiles.load(Path(box.mesh_file)).mesh)


RENDER_MARK = ".fsi-render"  # in a folder `fsi render` made: it may render there again


def prepare_render_folder(folder: Path) -> None:
    """`fsi render --out` writes into a new or empty folder, or one an earlier `fsi render` made
    (its mark): never into a folder of the user's, whose run.sh or scripts it would overwrite."""
    import os

    from .errors import CaseError, IOFailure

    folder = Path(folder)
    try:
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            raise CaseError("--out", f"{folder} is not a folder fsi render made (a link or a file): choose a new folder")
        if folder.is_dir() and os.listdir(folder):
            mark = folder / RENDER_MARK
            if mark.is_symlink() or not mark.is_file():
                raise CaseError("--out", f"{folder} is not empty and was not made by fsi render (no {RENDER_MARK}); "
                                         "fsi render overwrites only its own files: choose an empty or new folder")
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(folder / RENDER_MARK, f"made by fsi render {__version__}: it may render here again\n")
    except ValueError:
        raise CaseError("--out", f"{folder!r}: a folder name cannot hold a NUL character") from None
    except OSError as exc:
        raise IOFailure.from_os(exc, folder) from None


def write_file(path: Path, text: str, executable: bool = False) -> Path:
    atomic_write_text(path, text)
    if executable:
        path.chmod(0o755)
    return path


def write(scripts: dict[str, str], folder: Path) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, text in scripts.items():
        path = folder / f"{name}.edp"
        atomic_write_text(path, text)
        paths[name] = path
    return paths
