"""The names shared by Python and the FreeFEM scripts: files and scalar keys, spelled once.

The templates get these through their context, so a rename here renames both sides. No name
the user chose is part of the protocol: holes and probes are numbered, and Python maps the
numbers back to the names of the case.
"""

from __future__ import annotations

import re


def hole_force(index: int) -> tuple[str, str]:
    """Scalar keys of the fluid's force on the hole at `index` of geometry.holes."""
    return f"force_hole{index}_x", f"force_hole{index}_y"


def probe(index: int) -> str:
    """Scalar key of the fluid probe at `index` (in the case's order); velocity adds _x and _y."""
    return f"probe{index}"


# ------------------------------------------------------------------ files the mesh step writes
FLUID_MESH = "fluid.msh"
STRUCTURE_MESH = "structure.msh"
FLUID_VERTEX_DOFS = "fluid_vertex_dofs.txt"  # per fluid vertex, its dofs in the flow vector
STRUCTURE_VERTICES = "structure_vertices.txt"  # the vertices to full precision (the .msh rounds them)
MASS = "mass.txt"  # the structure's mass matrix, for the L2(Omega_S) norm
DOFS = "dofs.txt"  # the coordinates of the displacement nodes, interleaved
VELOCITY_X, VELOCITY_Y, PRESSURE = "velocity_x", "velocity_y", "pressure"  # sections of FLUID_VERTEX_DOFS
PRESSURE_HYDROSTATIC = "pressure_hydrostatic"  # a value per vertex, not a dof index


# ------------------------------------------------------------------ files of the iterations (k: the iterate)
def displacement(k: int) -> str:
    """The iterate u^k (u_0 is the initial displacement, written by the mesh step)."""
    return f"u_{k}.txt"


def proposal(k: int) -> str:
    """The structure step's proposal u~^k, from u^(k-1)."""
    return f"utilde_{k}.txt"


def structure_scalars(k: int) -> str:
    return f"structure_{k}.scalars"


def fluid_scalars(k: int) -> str:
    """The fluid step on u^k."""
    return f"fluid_{k}.scalars"


def flow(k: int) -> str:
    """The fluid step's solution vector (binary)."""
    return f"flow_{k}.bin"


def indicator(k: int) -> str:
    """chi on the fluid triangles (binary)."""
    return f"chi_{k}.bin"


def load(k: int) -> str:
    """The fluid's load on the structure, read only by the structure step."""
    return f"load_{k}.txt"


# ------------------------------------------------------------------ the resident process's lines (run.resident)
RESIDENT_STEPS = ("fluid", "structure")  # what fsi hands it, as "NAME K"; the mesh step keeps its own process
RESIDENT_QUIT = "quit"  # the line that ends it
RESIDENT_DONE = "fsi-done"  # its answer, "fsi-done NAME K", when the step's files are written
RESIDENT_PREFIX = "fsi-"  # every answer starts so: any other such line is garbage, and the process is killed


def resident_answer(name: str, k: int) -> str:
    return f"{RESIDENT_DONE} {name} {k}"


# ------------------------------------------------------------------ what work/ may hold
# FreeFem++ runs in work/ and looks there first for what it loads: `load "/x/MUMPS_seq"` opens
# ./x/MUMPS_seq.so if it exists, and a freefem++.pref there rewrites its load path. So work/ holds
# only the files above (and fsi's temporaries on their way to one of them): nothing else, no folder.
MESH_STEP_FILES = (FLUID_MESH, STRUCTURE_MESH, FLUID_VERTEX_DOFS, STRUCTURE_VERTICES, MASS, DOFS, "u_0.txt")
WORK_FILE = re.compile(
    r"(fluid|structure)(_input)?\.msh|fluid_vertex_dofs\.txt|structure_vertices\.txt|mass\.txt|dofs\.txt"
    r"|(u|utilde|load|rejected_u)_\d{1,9}\.txt|(fluid|structure)_\d{1,9}\.scalars|(flow|chi)_\d{1,9}\.bin"
    r"|checkpoint\.(json|npz)"
    r"|\.[A-Za-z0-9_]{1,64}\.tmp\d{1,10}(-[0-9a-f]{8})?\.(txt|msh|scalars|bin|json|npz)"  # files.replacing's
)


def step_outputs(name: str, k: int | None) -> tuple[str, ...]:
    """The files FreeFEM writes in the step `name` run with -k k: removed before it runs, so that
    FreeFEM creates each anew and never writes through a hard link into a file outside the run."""
    if name == "mesh":
        return MESH_STEP_FILES
    if name == "fluid":
        return (flow(k), indicator(k), load(k), fluid_scalars(k))
    if name == "structure":
        return (proposal(k + 1), structure_scalars(k + 1))
    return ()


# ------------------------------------------------------------------ scalar keys of the fluid and structure steps
RESIDUAL = "residual"  # the linear solver's |Ax-b|/|b|
SECONDS = "seconds_"  # + a phase: the time FreeFEM spent in it
PHASES = ("mesh", "assembly", "solve", "export")
REUSED = "reused"  # 1: chi did not change, the previous solution stands
UNKNOWNS = "unknowns"  # the length of the flow vector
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
# linear solution, + x or y (the validity check's estimate of what the linear law leaves out)
SVK_STEP = "svk_step_"
NEWTON_ITERATIONS, NEWTON_CHANGE = "newton_iterations", "newton_change"
PICARD_ITERATIONS, PICARD_CHANGE = "picard_iterations", "picard_change"
INFLOW_MEAN_SPEED = "inflow_mean_speed"
