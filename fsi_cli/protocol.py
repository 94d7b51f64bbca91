"""The names shared by Python and the FreeFEM scripts: files and scalar keys, spelled once;
and the names of a run folder's files.

The templates get every one of these through their context (`names()`, as `p`), so a rename
here renames both sides. No name the user chose is part of the protocol: holes and probes are
numbered, and Python maps the numbers back to the names of the case.
"""

from __future__ import annotations

import re
import sys
from types import SimpleNamespace

# ------------------------------------------------------------------ a run folder's own files
SUMMARY = "summary.json"
HISTORY = "history.csv"
RUN_MARK = "run.json"


def hole_force(index: int) -> tuple[str, str]:
    """Scalar keys of the fluid's force on the hole at `index` of geometry.holes."""
    return f"force_hole{index}_x", f"force_hole{index}_y"


def hole_force3(index: int) -> tuple[str, str, str]:
    """Scalar keys of the fluid's force on the hole at `index` of a 3D case's geometry.holes."""
    return f"force_hole{index}_x", f"force_hole{index}_y", f"force_hole{index}_z"


def probe(index: int) -> str:
    """Scalar key of the fluid probe at `index` (in the case's order)."""
    return f"probe{index}"


def probe_velocity(index: int) -> tuple[str, str]:
    """Scalar keys of a velocity probe's components."""
    return f"{probe(index)}_x", f"{probe(index)}_y"


def probe_velocity3(index: int) -> tuple[str, str, str]:
    """Scalar keys of a 3D velocity probe's components."""
    return f"{probe(index)}_x", f"{probe(index)}_y", f"{probe(index)}_z"


# ------------------------------------------------------------------ files the mesh step writes
FLUID_MESH = "fluid.msh"
STRUCTURE_MESH = "structure.msh"
FLUID_VERTEX_DOFS = "fluid_vertex_dofs.bin"  # per fluid vertex, its dofs in the flow vector (binary arrays)
STRUCTURE_VERTICES = "structure_vertices.bin"  # the vertices to full precision (the .msh rounds them), binary
FLUID_INPUT_MESH, STRUCTURE_INPUT_MESH = "fluid_input.msh", "structure_input.msh"  # a case's gmsh meshes, converted
MASS = "mass.bin"  # the structure's mass matrix, for the L2(Omega_S) norm: its shape and COO triples, binary
DOFS = "dofs.bin"  # the coordinates of the displacement nodes, interleaved, binary
VELOCITY_X, VELOCITY_Y, PRESSURE = "velocity_x", "velocity_y", "pressure"  # arrays of FLUID_VERTEX_DOFS
PRESSURE_HYDROSTATIC = "pressure_hydrostatic"  # a value per vertex, not a dof index
# FLUID_VERTEX_DOFS holds one bfstream array per name, in this order (binary arrays carry no names)
FLUID_VERTEX_ARRAYS = (VELOCITY_X, VELOCITY_Y, PRESSURE, PRESSURE_HYDROSTATIC)


# ------------------------------------------------------------------ files of the iterations (k: the iterate)
# the file of iterate k is prefix + k + suffix
ITERATE_FILES = {
    "displacement": ("u_", ".txt"),          # u^k (u_0 is the initial displacement, written by the mesh step)
    "proposal": ("utilde_", ".txt"),         # the structure step's proposal u~^k, from u^(k-1)
    "structure_scalars": ("structure_", ".scalars"),
    "fluid_scalars": ("fluid_", ".scalars"),  # the fluid step on u^k
    "flow": ("flow_", ".bin"),               # the fluid step's solution vector (binary)
    "indicator": ("chi_", ".bin"),           # chi on the fluid triangles (binary)
    "load": ("load_", ".txt"),               # the fluid's load on the structure, read only by the structure step
    "rejected": ("rejected_u_", ".txt"),     # a proposal the run refused (Python writes it)
}


def _iterate(kind: str, k: int) -> str:
    prefix, suffix = ITERATE_FILES[kind]
    return f"{prefix}{k}{suffix}"


def displacement(k: int) -> str:
    return _iterate("displacement", k)


def proposal(k: int) -> str:
    return _iterate("proposal", k)


def structure_scalars(k: int) -> str:
    return _iterate("structure_scalars", k)


def fluid_scalars(k: int) -> str:
    return _iterate("fluid_scalars", k)


def flow(k: int) -> str:
    return _iterate("flow", k)


def indicator(k: int) -> str:
    return _iterate("indicator", k)


def load(k: int) -> str:
    return _iterate("load", k)


def rejected(k: int) -> str:
    return _iterate("rejected", k)


# ------------------------------------------------------------------ the resident process's lines (run.resident)
RESIDENT_STEPS = ("mesh", "fluid", "structure")  # what fsi hands it, as "NAME K" (the mesh step: "mesh 0")
RESIDENT_QUIT = "quit"  # the line that ends it
RESIDENT_DONE = "fsi-done"  # its answer, "fsi-done NAME K", when the step's files are written
RESIDENT_PREFIX = "fsi-"  # every answer starts so: any other such line is garbage, and the process is killed


def resident_answer(name: str, k: int) -> str:
    return f"{RESIDENT_DONE} {name} {k}"


# ------------------------------------------------------------------ what work/ may hold
# FreeFem++ runs in work/ and looks there first for what it loads: `load "/x/MUMPS_seq"` opens
# ./x/MUMPS_seq.so if it exists, and a freefem++.pref there rewrites its load path. So work/ holds
# only the files above (and fsi's temporaries on their way to one of them): nothing else, no folder.
CHECKPOINT_FILES = ("checkpoint.json", "checkpoint.npz")


# ------------------------------------------------------------------ the 3D fluid step's files (fsi_cli/run3d.py)
MESH3D_SPEC = "fluid3d_spec.json"  # the numbers gmsh is handed (fsi_cli/mesh3d.py)
MESH3D_REPORT = "fluid3d_mesh.json"  # what gmsh made: tetrahedra, labels
MESH3D = "fluid3d.msh"  # gmsh's tetrahedra, format 2.2
MESH3D_SAVED = "fluid3d.mesh"  # the mesh as FreeFEM numbers its vertices (medit's format)
FLOW3D = "flow3d.txt"  # the flow at those vertices: named arrays vx, vy, vz, p
FLUID3D_SCALARS = "fluid3d.scalars"
FLUID3D_SCRIPT = "fluid3d.edp"
TETRAHEDRA = "tetrahedra"
FLUX_IN, FLUX_OUT = "flux_in", "flux_out"  # int v.n over the velocity faces and the outflow faces


# a 3D structure (fsi_cli/coupled3d.py): its gmsh tetrahedra, as FreeFEM numbers them, its set-up's
# scalars; the iterations use the 2D iterates' names (u_k.txt, utilde_k.txt, load_k.txt, ...)
STRUCTURE3D_MESH = "structure3d.msh"
STRUCTURE3D_SAVED = "structure3d.mesh"
STRUCTURE3D_SCALARS = "structure3d.scalars"
STRUCTURE3D_SETUP_SCRIPT, STRUCTURE3D_SCRIPT = "structure3d_setup.edp", "structure3d.edp"
STRUCTURE_VOLUME = "structure_volume"
DEFORMED_VOLUME, CHI_VOLUME = "deformed_volume", "chi_volume"
LOAD_Z, FORCE_Z, LOAD_HELD_Z = "load_z", "force_z", "load_held_z"


def cad_hole(index: int) -> str:
    """A 3D CAD hole's file in work/, as fsi_cli/mesh3d.py reads it."""
    return f"hole_{int(index)}.step"


def mesh3d_files() -> tuple[str, ...]:
    return (MESH3D_SPEC, MESH3D_REPORT, MESH3D, MESH3D_SAVED, FLOW3D, FLUID3D_SCALARS, STRUCTURE3D_MESH,
            STRUCTURE3D_SAVED, STRUCTURE3D_SCALARS)


def mesh_step_files() -> tuple[str, ...]:
    return (FLUID_MESH, STRUCTURE_MESH, FLUID_VERTEX_DOFS, STRUCTURE_VERTICES, MASS, DOFS, displacement(0))


def work_file(name: str) -> bool:
    """Is `name` one of the files above, or fsi's temporary on its way to one?"""
    fixed = mesh_step_files() + (FLUID_INPUT_MESH, STRUCTURE_INPUT_MESH) + CHECKPOINT_FILES + mesh3d_files()
    iterates = "|".join(f"{re.escape(a)}\\d{{1,9}}{re.escape(b)}" for a, b in ITERATE_FILES.values())
    temporary = r"\.[A-Za-z0-9_]{1,64}\.tmp\d{1,10}(-[0-9a-f]{8})?\.(txt|msh|scalars|bin|json|npz)"  # files.replacing's
    cad = r"hole_\d{1,3}\.step"  # cad_hole's
    return re.fullmatch("|".join([*map(re.escape, fixed), iterates, temporary, cad]), name) is not None


def step_outputs(name: str, k: int | None) -> tuple[str, ...]:
    """The files FreeFEM writes in the step `name` run with -k k: removed before it runs, so that
    FreeFEM creates each anew and never writes through a hard link into a file outside the run."""
    if name == "mesh":
        return mesh_step_files()
    if name == "fluid":
        return (flow(k), indicator(k), load(k), fluid_scalars(k))
    if name == "structure":
        return (proposal(k + 1), structure_scalars(k + 1))
    return ()


# ------------------------------------------------------------------ scalar keys of the fluid and structure steps
RESIDUAL = "residual"  # the linear solver's |Ax-b|/|b|
SECONDS = "seconds_"  # + a phase: the time FreeFEM spent in it
PHASES = ("mesh", "assembly", "solve", "forces", "export")
REUSED = "reused"  # 1: chi did not change, the previous solution stands
UNKNOWNS = "unknowns"  # the length of the flow vector
EPSILON = "epsilon"  # the penalization parameter the fluid step used
STRUCTURE_AREA = "structure_area"
DEFORMED_AREA = "deformed_area"
CHI_AREA = "chi_area"
V_STRUCTURE_L2 = "v_structure_l2"  # ||v||_L2 on the structure: zero in the limit epsilon -> 0
FORCE_X, FORCE_Y = "force_x", "force_y"  # the fluid's force on the structure
# the net load the structure step applies (its free rows) and what the supports take (the clamped
# and roller rows): with the force above, the force balance of every run
LOAD_X, LOAD_Y, LOAD_HELD_X, LOAD_HELD_Y = "load_x", "load_y", "load_held_x", "load_held_y"
SVK_ITERATIONS, SVK_CHANGE = "svk_iterations", "svk_change"  # Newton of a St. Venant-Kirchhoff structure
# under the linear law: the largest component of one St. Venant-Kirchhoff Newton step from the
# linear solution, + x, y or z (the validity check's estimate of what the linear law leaves out)
SVK_STEP_X, SVK_STEP_Y, SVK_STEP_Z = "svk_step_x", "svk_step_y", "svk_step_z"
NEWTON_ITERATIONS, NEWTON_CHANGE = "newton_iterations", "newton_change"
# + the step's number (1, 2, ...): each Newton step's residual |R(v)| / |R(v_0)| and update |dv| / |v|,
# of the fluid (Navier-Stokes) and of a St. Venant-Kirchhoff structure
NEWTON_RESIDUAL, NEWTON_UPDATE = "newton_residual_", "newton_update_"
SVK_RESIDUAL, SVK_UPDATE = "svk_residual_", "svk_update_"
# written when Newton from the Stokes solution failed and a continuation in the inflow ran: the
# fraction of the inflow it reached (1: all of it) and its stages
NEWTON_RAMP, NEWTON_RAMP_STAGES = "newton_ramp", "newton_ramp_stages"


def steps(scalars: dict, residual: str, update: str) -> list[tuple[float, float]]:
    """(residual, update) of each Newton step a step's scalars list, in order."""
    out = []
    while f"{residual}{len(out) + 1}" in scalars and f"{update}{len(out) + 1}" in scalars:
        out.append((scalars[f"{residual}{len(out) + 1}"], scalars[f"{update}{len(out) + 1}"]))
    return out
PICARD_ITERATIONS, PICARD_CHANGE = "picard_iterations", "picard_change"
INFLOW_MEAN_SPEED = "inflow_mean_speed"


def names() -> SimpleNamespace:
    """Every name above, for the templates (`p` in their context): the constants by their
    Python names (p.V_STRUCTURE_L2), and p.at(kind, k), the FreeFEM expression of an iterate's
    file (p.at("flow", "k - 1") is "flow_" + (k - 1) + ".bin"), and p.file(kind, k) its name
(for run.sh). Read when a case is rendered,
    so that a rename here reaches the scripts."""
    module = sys.modules[__name__]
    constants = {k: v for k, v in vars(module).items() if k.isupper() and isinstance(v, (str, tuple))}

    def at(kind: str, k: str = "k") -> str:
        prefix, suffix = ITERATE_FILES[kind]
        return f'"{prefix}" + ({k}) + "{suffix}"' if not k.isidentifier() else f'"{prefix}" + {k} + "{suffix}"'

    def file(kind: str, k) -> str:  # the file name itself, k a number or shell text
        prefix, suffix = ITERATE_FILES[kind]
        return f"{prefix}{k}{suffix}"

    return SimpleNamespace(**constants, at=at, file=file)
