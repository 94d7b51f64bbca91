"""The numerics a case leaves out, chosen from its scene for accuracy, each with its reason.

A key the user gives is obeyed, never overridden. A key left out gets the choice that gives
the accurate answer for this scene (docs/accuracy.md measures each against the paper's
settings). The choices are recorded on the Case, reported by `fsi check` and in summary.json
(`choices`), and written back as left out, so that a changed scene (--set, a sweep) is
chosen for again.
"""

from __future__ import annotations

from dataclasses import dataclass

# the coupling a case without [coupling] gets: a relative change far below the discretization
# error of any mesh fsi draws, and Aitken's relaxation, which needs no tuning
DEFAULT_COUPLING = {"tolerance": 1e-4, "measure": "relative", "method": "aitken", "max_iterations": 100}


@dataclass(frozen=True)
class Choice:
    key: str      # dotted, as in the case file
    value: object
    reason: str
    shown: bool = True   # False: a placeholder where nothing reads the key; written back as left out, not reported

    def as_dict(self) -> dict:
        return {"key": self.key, "value": self.value, "reason": self.reason}

    def line(self) -> str:
        return f"{self.key}: {self.value}, chosen: {self.reason}"


def _slenderness(case) -> tuple[float, float] | None:
    """(length, thickness) of a rectangle structure, None for the other shapes."""
    sb = case.geometry.structure
    if sb.shape != "rectangle" or sb.mesh_file is not None:
        return None
    return max(sb.size), min(sb.size)


def fluid_element() -> Choice:
    return Choice("fluid.element", "P2",
                  "Taylor-Hood P2/P1: second-order velocity, so the pressure and the forces on a body converge "
                  "faster than with the paper's P1b at the same mesh")


def element(case) -> Choice:
    shape = _slenderness(case)
    detail = f" (length / thickness {shape[0] / shape[1]:.3g})" if shape else ""
    return Choice("structure.element", "P2",
                  f"quadratic displacements do not lock in bending as P1 triangles do{detail}")


def law(case) -> Choice:
    return Choice("structure.law", "saint_venant_kirchhoff",
                  "large-displacement law: it keeps the rotations and the shortening a bending structure "
                  "makes, and equals linear elasticity where displacements are small")


def coupling() -> Choice:
    d = DEFAULT_COUPLING
    return Choice("coupling", dict(d), f"a relative change below {d['tolerance']:g}, far below the discretization "
                                       "error; Aitken's relaxation")


def resident(case) -> bool:
    """One FreeFem++ process for the run where it gives the per-step numbers to the bit: its
    linear solver must keep no state from one factorization to the next (MUMPS_seq's Scotch
    ordering does, so a resumed run would differ in its last digits: docs/runs.md). How a run is
    run, not what it answers: set, not listed among the choices, and written back as set, so
    that a resumed run runs as it started (summary.json's `freefem` says which)."""
    from .. import resources

    return case.run.solver == "umfpack" or resources.fsi_mumps_built()


def choose(case) -> list[Choice]:
    """Choose every numerics key the case left out (None after validation) and set it on the case.
    Called by the Case's validation before anything reads these keys."""
    from .. import physics

    out: list[Choice] = []
    if case.run.resident is None:
        case.run.resident = resident(case)
    if case.fluid.element is None:
        if physics.forcing(case):
            out.append(fluid_element())
            case.fluid.element = out[-1].value
        else:  # the fluid is at rest: no velocity is ever solved for
            out.append(Choice("fluid.element", "P1b", "the fluid is at rest", shown=False))
            case.fluid.element = out[-1].value
    for effect in physics.effects():
        if effect.choose is not None and getattr(case.effects, effect.name) is None:
            value, reason = effect.choose(case)
            setattr(case.effects, effect.name, value)
            if reason is not None:
                out.append(Choice(f"effects.{effect.name}", value, reason))
    st = case.structure
    if st is not None:
        elastic = not st.rigid
        if st.element is None:
            st.element = "P2" if elastic else "P1"
            if elastic:
                out.append(element(case))
        if st.law is None:
            st.law = "saint_venant_kirchhoff" if elastic else "linear"
            if elastic:
                out.append(law(case))
    return out


def choose_3d(case) -> list[Choice]:
    """choose() for a 3D case: the fluid's element, and the elastic structure's element and law,
    by the rules of 2D (the same reasons hold on tetrahedra: docs/3d.md)."""
    out: list[Choice] = []
    if case.fluid.element is None:
        flows = bool(case.velocity_faces())
        out.append(fluid_element() if flows else Choice("fluid.element", "P2", "the fluid is at rest", shown=False))
        case.fluid.element = out[-1].value
    st = case.structure
    if st is not None:
        if st.element is None:
            out.append(Choice("structure.element", "P2", "quadratic displacements do not lock in bending as P1 "
                                                         "tetrahedra do"))
            st.element = "P2"
        if st.law is None:
            out.append(law(case))
            st.law = out[-1].value
    return out
