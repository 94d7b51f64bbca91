"""How the fluid sees the deformed structure: the paper's P0 chi, chi evaluated at the points of
a 9-point quadrature rule, the regularized H(j_u) of section 5 (Yosida, width
penalization.regularization), or a fluid mesh that conforms to the structure and moves with it
(chi exact: the structure's triangles of the fluid mesh; docs/accuracy.md)."""

from __future__ import annotations

import math
from typing import Literal

from .. import protocol as p
from ..formula import number
from . import Effect, Finding, conforming, require

SIDE_LABELS = {"bottom": 1, "right": 2, "top": 3, "left": 4}  # the fluid box's, as mesh.edp draws it


def obstacle(case) -> tuple[str, str] | None:
    """Why the conforming indicator cannot follow this case's structure: (key, reason), or None."""
    if not case.has_structure:
        return "effects.indicator", "a conforming fluid mesh follows a structure, and there is none"
    sb = case.geometry.structure
    if sb.mesh_file is not None:
        return "effects.indicator", "the conforming mesh is built from a rectangle, polygon or circle, not a mesh file"
    if case.geometry.fluid.mesh_file is not None:
        return "effects.indicator", "the conforming mesh is built from the fluid box, not a mesh file"
    if case.effects.transport != "small":
        return ("effects.transport",
                "the conforming indicator assembles the load on the deformed structure itself: leave transport 'small'")
    try:
        conforming.outline(sb, case.geometry.holes)
        conforming.inner_point(sb, case.geometry.holes)
    except ValueError as exc:
        return "geometry.structure", f"the conforming mesh cannot follow it: {exc}"
    return None


def _check(case) -> None:
    if case.effects.indicator != "conforming":
        return
    why = obstacle(case)
    if why is not None:
        require(False, *why)


def _between(piece, side, fb, t) -> bool:
    """Is the point at parameter t of the box's side on the structure's piece lying on it?"""
    x0, x1, y0, y1 = fb.bounds
    p = {"bottom": (x0 + t * (x1 - x0), y0), "right": (x1, y0 + t * (y1 - y0)),
         "top": (x1 - t * (x1 - x0), y1), "left": (x0, y1 - t * (y1 - y0))}[side]
    (ax, ay), (bx, by) = piece["a"], piece["b"]
    return min(ax, bx) <= p[0] <= max(ax, bx) and min(ay, by) <= p[1] <= max(ay, by)


def _conforming(case) -> dict:
    """The structure's sides as internal borders of the fluid mesh (labels BORDER_LABEL + side),
    the hole arcs that close it, and the relabelling that gives the structure mesh its sides."""
    sb, holes = case.geometry.structure, case.geometry.holes
    h = sb.mesh_size
    pieces, closing, wetted = conforming.outline(sb, holes)
    if sb.shape == "circle":
        borders = []
        circle = {"cx": number(sb.center[0]), "cy": number(sb.center[1]), "r": number(sb.radius),
                  "n": sb.circle_segments(), "label": conforming.BORDER_LABEL + 1}
        relabel = [conforming.BORDER_LABEL + 1, 1]
    else:
        circle = None
        inner = [e for e in pieces if conforming.on_box(e, case.geometry.fluid) is None]
        borders = [{"x0": number(e["a"][0]), "y0": number(e["a"][1]), "dx": number(e["b"][0] - e["a"][0]),
                    "dy": number(e["b"][1] - e["a"][1]), "n": max(1, math.ceil(math.dist(e["a"], e["b"]) / h)),
                    "label": conforming.BORDER_LABEL + e["label"]} for e in inner]
        labels = sorted({e["label"] for e in inner})
        relabel = [x for lab in labels for x in (conforming.BORDER_LABEL + lab, lab)]
        # a side on the box's boundary is an edge of the box there: it carries the box side's label
        for e in pieces:
            side = conforming.on_box(e, case.geometry.fluid)
            if side is not None and SIDE_LABELS[side] != e["label"]:
                relabel += [SIDE_LABELS[side], e["label"]]
    arcs: dict[int, list] = {}
    for arc in closing + wetted:
        hole = holes[arc["hole"]]
        # the arc closing the structure is the structure's boundary: its mesh size
        size = min(h, hole.mesh_size) if arc in closing else hole.mesh_size
        arcs.setdefault(arc["hole"], []).append({
            "t0": number(arc["t0"]), "t1": number(arc["t1"]),
            "n": max(2, math.ceil(hole.radius * (arc["t1"] - arc["t0"]) / size))})
    if closing:
        present = {e["label"] for e in pieces}
        count = len(sb.points) if sb.shape == "polygon" else 4
        gone = [lab for lab in range(1, count + 1) if lab not in present]
        # the side inside the hole is replaced by the arc it meets: the arc takes its label
        relabel += [5 + closing[0]["hole"], gone[0] if gone else 5 + closing[0]["hole"]]
    px, py = conforming.inner_point(sb, holes)
    breaks = conforming.box_breaks(case.geometry.fluid, pieces) if sb.shape != "circle" else {}
    box = None
    if any(breaks.values()):
        # the box's sides in pieces, so that the structure's corners on them are mesh vertices
        fb = case.geometry.fluid
        counts = dict(zip(("bottom", "right", "top", "left"), fb.segments() * 2))
        lengths = dict(zip(("bottom", "right", "top", "left"), fb.size * 2))
        sides = {conforming.on_box(e, fb) for e in pieces} - {None}

        def n(side, a, b):
            # under the structure the box's side is the structure's side: its mesh size
            mid = (a + b) / 2
            within = side in sides and any(conforming.on_box(e, fb) == side and _between(e, side, fb, mid) for e in pieces)
            return max(1, math.ceil(lengths[side] * (b - a) / h - 1e-9)) if within else max(1, round(counts[side] * (b - a)))

        box = {side: [{"t0": number(a), "t1": number(b), "n": n(side, a, b)}
                      for a, b in zip([0.0] + ts, ts + [1.0])] for side, ts in breaks.items()}
    return {"borders": borders, "circle": circle, "hole_arcs": arcs, "relabel": ", ".join(map(str, relabel)),
            "px": number(px), "py": number(py), "box": box}


def _fluid_borders(case, borders: list) -> list:
    """On a conforming mesh: the box's sides in pieces (the structure's corners on them are mesh
    vertices), the hole the structure is clamped on in arcs (the arc it is clamped on is also the
    structure's boundary), and the structure's boundary as internal borders, whose labels are never
    in a Dirichlet list: the fluid crosses them, held only by the penalization."""
    if not EFFECT.follows_structure(case):
        return borders
    c = _conforming(case)
    out = []
    for b in borders:
        side = b["name"][1:] if b["name"] in ("fbottom", "fright", "ftop", "fleft") else None
        hole = next((h for h in c["hole_arcs"] if b["name"] == f"hole{5 + h}"), None)
        if side is not None and c["box"]:
            out += [{**b, "name": f"f{side}{i}", "t0": piece["t0"], "t1": piece["t1"], "n": piece["n"],
                     "comment": "the box's sides in pieces: the structure's corners on them are vertices of the mesh"
                                if side == "bottom" and i == 1 else ""}
                    for i, piece in enumerate(c["box"][side], start=1)]
        elif hole is not None:
            out += [{**b, "name": f"{b['name']}a{i}", "t0": arc["t0"], "t1": arc["t1"], "n": -arc["n"],
                     "comment": b["comment"] + "; in two arcs: the one the structure is clamped on is also the "
                                "structure's boundary" if i == 1 else ""}
                    for i, arc in enumerate(c["hole_arcs"][hole], start=1)]
        else:
            out.append(b)
    note = ("the structure's boundary as internal borders: the fluid mesh conforms to Omega_S^0, chi is a union of "
            "its triangles and the structure mesh is those triangles")
    out += [{"name": f"sborder{i}", "x": f"{e['x0']} + t * {e['dx']}", "y": f"{e['y0']} + t * {e['dy']}",
             "label": e["label"], "n": e["n"], "t0": "0", "t1": "1", "comment": note if i == 1 else ""}
            for i, e in enumerate(c["borders"], start=1)]
    if c["circle"]:
        k = c["circle"]
        out.append({"name": "sborder0", "x": f"{k['cx']} + {k['r']} * cos(t)", "y": f"{k['cy']} + {k['r']} * sin(t)",
                    "label": k["label"], "n": k["n"], "t0": "0", "t1": "2 * pi", "comment": note,
                    "curve": {"label": k["label"], "cx": k["cx"], "cy": k["cy"], "r": k["r"]}})
    return out


def _context(case) -> dict:
    """What the fragment and the fluid step read: the expression in the fluid integrals (`ind`,
    with the quadrature `qf`), where the penalization is integrated (`penalized`: the region chi
    covers where chi is 0 elsewhere), the weight of the penalization load in the structure step
    (`sind`), the space of that load (`load_space`), whether chi is P0 (`chi_p0`: the structure's
    integrals over the triangles it covers) and whether an unchanged chi lets the fluid step reuse
    the previous solution (`chi_reusable`)."""
    kind = case.effects.indicator
    return {**_variant(case, kind), "load_space": "WsD" if EFFECT.follows_structure(case) else "Ws",
            "chi_p0": kind in ("p0", "conforming"), "chi_reusable": kind == "p0"}


def _variant(case, kind) -> dict:
    if kind == "conforming" and case.has_structure:
        # chi is exact and the load is integrated over the deformed structure: no weight
        return {"indicator": kind, "ind": "chiS", "qf": "", "penalized": "Th, regionS", "sind": "1.",
                "conforming": _conforming(case)}
    if kind == "p0" or not case.has_structure:
        return {"indicator": kind, "ind": "chiS", "qf": "", "penalized": "Th, chiRegion" if case.has_structure else "Th",
                "sind": "chiS(x + ux, y + uy)", "conforming": None}
    out = {"indicator": kind, "qf": ", qft = qf9pT", "penalized": "Th, qft = qf9pT", "conforming": None}
    if kind == "quadrature":
        # every structure point is penalized: the structure load needs no indicator factor
        return {**out, "ind": "chi(Td)", "sind": "1."}
    sb, band = case.geometry.structure, case.geometry.fluid.refinement
    mu = case.penalization.regularization or ((band.mesh_size if band else case.geometry.fluid.mesh_size)
                                              * case.geometry.split_scale)
    if sb.shape == "circle":
        dist = f"({number(sb.radius)} - sqrt((x - {number(sb.center[0])})^2 + (y - {number(sb.center[1])})^2))"
    else:
        x0, x1, y0, y1 = sb.bounds
        dist = f"min(min(x - {number(x0)}, {number(x1)} - x), min(y - {number(y0)}, {number(y1)} - y))"
    return {**out, "distance": dist, "mu_reg": number(mu),
            "ind": "(chi(Td) * min(1., max(0., jD / muReg)))", "sind": "min(1., max(0., js / muReg))"}


# structure thickness in fluid mesh sizes below which chi under-resolves it (p0, quadrature, regularized)
RESOLUTION_WARN, RESOLUTION_FAIL = None, 2.0  # the force balance judges what a coarse chi does to the load


def _validity(outcome) -> list:
    from ..verdicts import judge

    case = outcome.case
    if not case.has_structure or not outcome.plan.fluid_solve or case.effects.indicator == "conforming":
        return []
    h = case.mesh_size_at_structure()
    thickness = min(case.geometry.structure.size)
    return [judge("resolution", thickness / h, RESOLUTION_WARN, RESOLUTION_FAIL,
                  f"the structure is {thickness:g} m thick, {thickness / h:.2g} fluid mesh sizes (h = {h:g} m): "
                  f"below {RESOLUTION_FAIL:g} the {case.effects.indicator} indicator does not resolve it; "
                  'effects.indicator = "conforming" (or leaving it out) makes the fluid mesh follow it', below=True)]


CHI_AREA_WARNING = 0.05  # warn when the area of chi is off the deformed structure's area by more than this fraction


def _after_step(case, step: str, scalars: dict, iteration: int) -> list[Finding]:
    """A warning when chi's area is off the structure's: the fluid mesh under-resolves it."""
    # the regularized indicator ramps up over mu inside the boundary: its area is smaller by design
    if step != "fluid" or iteration != 1 or not case.has_structure or case.effects.indicator == "regularized":
        return []
    ratio = scalars[p.CHI_AREA] / scalars[p.DEFORMED_AREA]
    if abs(ratio - 1.0) <= CHI_AREA_WARNING:
        return []
    return [Finding(f"indicator: the area of chi is {100 * ratio:.0f}% of the structure's area: "
                    "the fluid mesh under-resolves the structure (refine geometry.fluid.mesh_size)")]


def _choose(case) -> tuple:
    if not case.has_structure:
        return "p0", None  # no structure: no indicator is ever evaluated
    why = obstacle(case)
    if why is None:
        thickness = min(case.geometry.structure.size)
        return "conforming", (f"the fluid mesh follows the structure, so chi is exact (the structure is {thickness:g} m "
                              f"thick: {thickness / case.geometry.fluid.mesh_size:.2g} times the box's mesh size)")
    return "p0", f"the paper's P0 indicator: the conforming mesh cannot be used ({why[1]})"


EFFECT = Effect(
    name="indicator", annotation=Literal["p0", "quadrature", "regularized", "conforming"] | None, default=None,
    doc="the indicator of the deformed structure: p0, quadrature, regularized or conforming (a moving fluid "
        "mesh); left out, fsi chooses conforming where it can follow the structure, else p0",
    label=lambda value: None if value == "p0" else f"{value} indicator",
    check=_check, context=_context, fragment="effects/indicator.edp.j2", validity=_validity, after_step=_after_step,
    choose=_choose, follows_structure=lambda case: case.has_structure and case.effects.indicator == "conforming",
    fluid_borders=_fluid_borders,
)
