"""`fsi study`: what each digit of accuracy costs.

A study varies one accuracy knob at a time (the mesh, by halving every mesh length
per level: by default the coarsest level's mesh split in four per level, or any case value
given with --vary; a 3D scene's levels are meshed anew by gmsh, every length divided by the
study's ratio, and each level's h is measured from its mesh), runs each level, and compares
the quantities of interest with a reference: Richardson extrapolation when the
three finest levels converge monotonically with a constant ratio, else the
finest level. The pure maths (extrapolation, observed orders) has no I/O.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from . import batch, files, output
from .case import Case, with_overrides
from .case.coefficients3d import coefficients
from .case.geometry import MAX_SPLITS
from .errors import CaseError
from . import error_estimates
from .results import INVALID, RESULT_COLUMNS, SCHEMA_VERSION, result_row, total_force

QUANTITIES = ("max_displacement", "v_structure_l2")  # the table's columns; forces and probes join them in the CSV


def quantities(summary: dict, case=None) -> dict[str, float | None]:
    """The quantities of interest of a run: max displacement, ||v||, forces and probes, flattened;
    of a 3D scene (`case` its Case3D) also the holes' drag and lift coefficients."""
    out = {q: summary.get(q) for q in QUANTITIES}
    out["drag"], out["lift"] = total_force(summary)
    forces = summary.get("forces") or {}
    for body, f in (forces.items() if len(forces) > 1 else ()):  # one body: its force is the total
        out[f"{body}_drag"], out[f"{body}_lift"] = f.get("drag"), f.get("lift")
    if getattr(case, "dimension", 2) == 3:
        coeffs = coefficients(case, forces)
        for body, c in coeffs.items():  # one hole: drag_coefficient, as the benchmarks name it
            prefix = f"{body}_" if len(coeffs) > 1 else ""
            out[f"{prefix}drag_coefficient"], out[f"{prefix}lift_coefficient"] = c.get("drag"), c.get("lift")
    for name, probe in (summary.get("probes") or {}).items():
        value = probe.get("value")
        if isinstance(value, list):  # two components in 2D, three in 3D
            out.update({f"probe_{name}_{c}": v for c, v in zip("xyz", value)})
        else:
            out[f"probe_{name}"] = value
    return out


# the maths (error_estimates.py); re-exported for the callers that knew them here
richardson, constant_ratio, observed_orders = error_estimates.richardson, error_estimates.constant_ratio, \
    error_estimates.observed_orders
MIN_ORDER = error_estimates.MIN_ORDER


# ------------------------------------------------------------------ the study
@dataclass
class Knob:
    name: str                 # "mesh" or a dotted case key
    values: list              # what the case key takes at each level (mesh: scale factors)
    params: list[float]       # the accuracy parameter that shrinks (h, epsilon, tolerance)
    order: float | None = None  # the order the discretization converges at in that parameter, if known
    nested: bool = False      # mesh: each level the coarsest level's mesh split (geometry.splits), not a new mesh
    measured: bool = False    # mesh in 3D: each level's h is its mesh's, (volume / tetrahedra)^(1/3)


# P1b/P1 (and P2/P1) flows and P1/P2 displacements: forces and point values converge at second
# order in h where the solution is smooth (the orders FSI1's study observes: docs/validation.md)
MESH_ORDER = 2.0


MAX_RATIO = 4.0  # a larger ratio leaves too few levels in the asymptotic range to say anything
NESTED_RATIO = 2.0  # a split halves every length


def mesh_knob(levels: int, coarse: bool = False, nested: bool = True, ratio: float = NESTED_RATIO,
              three_d: bool = False) -> Knob:
    """Mesh-size scale factors, dividing by `ratio` per level: from the case's sizes down, or
    (coarse) up to them, so that the finest level is the case as written (a validation case at its
    goal mesh). Nested, the coarsest level is meshed at its sizes and every other level is that
    mesh split (every triangle in four per level); else each level is meshed anew at its sizes.
    A 3D scene's levels are always meshed anew (gmsh; nothing splits tetrahedra), and their h is
    measured from each mesh: gmsh does not hit a ratio exactly."""
    if not (isinstance(ratio, (int, float)) and math.isfinite(ratio) and 1.0 < ratio <= MAX_RATIO):
        raise CaseError("--ratio", f"{ratio!r} is not a ratio between 1 (excluded) and {MAX_RATIO:g}")
    nested = nested and not three_d
    if nested and ratio != NESTED_RATIO:
        raise CaseError("--ratio", f"nested levels split every triangle in four, a ratio of {NESTED_RATIO:g} "
                                   f"(got {ratio:g}): give --remesh for another ratio")
    scales = [ratio**-i * (ratio ** (levels - 1) if coarse else 1.0) for i in range(levels)]
    return Knob("mesh", scales, scales, MESH_ORDER, nested, measured=three_d)


def level_splits(knob: Knob, value) -> int:
    """How many times a nested level splits the coarsest level's mesh: one per halving."""
    return round(math.log2(knob.values[0] / value)) if knob.nested else 0


def parse_vary(text: str) -> Knob:
    """--vary key=v1,v2,... (numbers) for a study."""
    from .case import parse_assignment

    key, raw = parse_assignment(text, "--vary")[0], text.partition("=")[2]
    values = []
    for part in (v.strip() for v in raw.split(",") if v.strip()):
        try:
            value = float(part)
        except ValueError:
            raise CaseError("--vary", f"{key}: {part[:40]!r} is not a number (a study varies numbers)") from None
        if not math.isfinite(value):
            raise CaseError("--vary", f"{key}: {part[:40]!r} is not a finite number")
        if value in values:
            raise CaseError("--vary", f"{key}: {part[:40]!r} equals another value of the list")
        values.append(value)
    if len(values) < 2:
        raise CaseError("--vary", f"{key}: give at least two values")
    return Knob(key, values, [abs(v) for v in values])


def level_case(case: Case, knob: Knob, value) -> Case:
    if knob.name == "mesh" and getattr(case, "dimension", 2) == 3:
        # the box's size, every hole's and the structure's (also the fluid's in its box) together;
        # gmsh meshes the level anew
        g = case.geometry
        changes = {"geometry.fluid.mesh_size": g.fluid.mesh_size * value}
        if g.holes:
            changes["geometry.holes"] = [{**h.model_dump(mode="json"), "mesh_size": h.mesh_size * value} for h in g.holes]
        if g.structure is not None:
            if g.structure.shape == "mesh":
                raise CaseError("geometry.structure.mesh_file", "--refine cannot refine a mesh read from a file; give "
                                "the structure's shape and its mesh_size instead")
            changes["geometry.structure.mesh_size"] = g.structure.mesh_size * value
        return with_overrides(case, "--refine", **changes)
    if knob.name == "mesh":
        # every mesh size of the scene shrinks together: fluid box, structure, band and holes (a
        # band's margin and the shapes are lengths of the scene, not of the mesh: they stay).
        # epsilon = "auto" is resolved again from the level's mesh size by with_overrides.
        g = case.geometry
        for key, part in (("geometry.fluid.mesh_file", g.fluid), ("geometry.structure.mesh_file", g.structure)):
            if part is not None and part.mesh_file is not None:
                # a mesh read from a file has no size to halve: every level would be the same mesh,
                # and the study would report a converged quantity with no error
                raise CaseError(key, "--refine cannot refine a mesh read from a file; give the shape and its "
                                     "mesh_size, or study other knobs with --vary")
        splits = level_splits(knob, value)
        if splits:
            # the split coarsest mesh: its sizes, and every length halved by each split
            value = knob.values[0]
            changes = {"geometry.splits": g.splits + splits}
            if g.splits + splits > MAX_SPLITS:
                raise CaseError("geometry.splits", f"{g.splits} splits of the case and {splits} of the study's finest "
                                                   f"level: more than {MAX_SPLITS}")
        else:
            changes = {}
        changes["geometry.fluid.mesh_size"] = g.fluid.mesh_size * value
        if g.structure is not None:
            changes["geometry.structure.mesh_size"] = g.structure.mesh_size * value
        if g.fluid.refinement is not None:
            changes["geometry.fluid.refinement"] = {"margin": g.fluid.refinement.margin,
                                                    "mesh_size": g.fluid.refinement.mesh_size * value}
        if g.holes:
            changes["geometry.holes"] = [{**h.model_dump(mode="json"), "mesh_size": h.mesh_size * value} for h in g.holes]
        return with_overrides(case, "--refine", **changes)
    return with_overrides(case, "--vary", **{knob.name: value})


def mesh_length(case, tetrahedra) -> float | None:
    """A 3D mesh's h: the edge of the cube each tetrahedron would fill of the fluid's volume."""
    if not isinstance(tetrahedra, int) or tetrahedra <= 0:
        return None
    g = case.geometry
    return ((g.fluid.volume - sum(h.volume() for h in g.holes)) / tetrahedra) ** (1 / 3)


def run_study(case: Case, knobs: list[Knob], out: Path, *, jobs: int = 1, force: bool = False,
              progress: Callable[[dict], None] | None = None) -> list[dict]:
    out = Path(out)
    points = []
    for knob in knobs:
        for level, value in enumerate(knob.values):
            label = f"{knob.name}={value:g}"
            folder = out / knob.name.replace(".", "_") / f"level{level}_{value:g}"
            points.append((knob, level, batch.Point(label, level_case(case, knob, value), folder)))
    batch.check_count(len(points), "--vary")
    plain = [p for _, _, p in points]
    # levels that already ran with the same case are taken as they are, unless forced
    with batch.session(plain, out, jobs) as backend, output.plotting_in_background():
        try:
            outcomes = batch.run_points(plain, jobs=jobs, skip_finished=not force, force=force,
                                        progress=progress, mesh_cache_dir=out / batch.MESH_CACHE, backend=backend)
        except batch.Interrupted as stop:  # index what finished, then let the interrupt end the command
            _study_rows(case, knobs, points, stop.outcomes, out)
            raise
        return _study_rows(case, knobs, points, outcomes, out)


ESTIMATE_COLUMNS = ("", "_estimated_error", "_estimated_relative_error", "_order", "_extrapolated", "_asymptotic",
                    "_estimate_method", "_reference", "_error")


def _study_rows(case: Case, knobs: list[Knob], points: list, outcomes: list[batch.Outcome], out: Path) -> list[dict]:
    """One row per level: the results, and for each quantity its estimated error (error_estimates),
    and its true error where the case gives a published reference (case.references)."""
    rows = []
    names: list[str] = []
    references = case.case.references
    for knob in knobs:
        mine = [(lvl, p, o) for (k, lvl, p), o in zip(points, outcomes) if k is knob]
        krows = [_row(knob, lvl, o, out) for lvl, p, o in mine]
        for r in krows:
            names += [q for q in r["_quantities"] if q not in names]
        for q in names:
            # a level a validity check refused still measures how the answer moves with the knob
            good = [r for r in krows if r["status"] in ("converged", INVALID) and isinstance(r.get(q), (int, float))]
            if not good:
                continue
            if knob.measured:  # a level whose mesh is not known has no h to place it by
                good = [r for r in good if r.get("h")]
            params = [r["h"] if knob.measured else knob.params[r["level"]] for r in good]
            for r, e in zip(good, error_estimates.estimate([r[q] for r in good], params, knob.order,
                                                           measured=knob.measured)):
                r.update({f"{q}_estimated_error": e.error, f"{q}_estimated_relative_error": e.relative_error,
                          f"{q}_order": e.order, f"{q}_extrapolated": e.extrapolated, f"{q}_asymptotic": e.asymptotic,
                          f"{q}_estimate_method": e.method})
                if q in references:
                    ref = references[q]
                    r[f"{q}_reference"] = ref
                    r[f"{q}_error"] = abs(r[q] - ref) / abs(ref) if ref else abs(r[q])
        rows += krows
    # a quantity no level has (a force without a body) is left out, not written as empty columns
    names = [q for q in names if any(isinstance(r.get(q), (int, float)) for r in rows)]
    solid = ["tetrahedra", "h"] if any(r.get("tetrahedra") for r in rows) else []  # a 3D scene's levels
    columns = (["knob", "level", "value", *RESULT_COLUMNS, "dofs", *solid, "epsilon", "splits"]
               + [f"{q}{x}" for q in names for x in ESTIMATE_COLUMNS if x not in ("_reference", "_error") or q in references]
               + ["folder"])
    for r in rows:
        r.pop("_quantities", None)
    output.write_csv(out / "study.csv", rows, columns)
    files.write_json(out / "study.json", {"schema_version": SCHEMA_VERSION, "case": case.name,
                                           "quantities": names, "references": references, "rows": rows})
    plot(output.picture_path(out, "study", case.output.picture_format), rows, names, references, dpi=case.output.dpi)
    return rows


def _row(knob: Knob, level: int, o: batch.Outcome, out: Path) -> dict:
    s = o.summary
    mesh = s.get("mesh") or {}
    case = o.point.case
    solid = {}
    if getattr(case, "dimension", 2) == 3:
        tetrahedra = mesh.get("tetrahedra")
        solid = {"tetrahedra": tetrahedra, "h": mesh_length(case, tetrahedra)}
    return {
        "knob": knob.name, "level": level, "value": knob.values[level],
        **result_row({**s, "status": o.status}),
        "dofs": ((mesh.get("fluid_unknowns") or 0) + (mesh.get("structure_unknowns") or 0)
                 or mesh.get("unknowns") or None),
        **solid,
        "epsilon": s.get("epsilon"),
        "splits": getattr(case.geometry, "splits", None),
        **(values := quantities(s, case)),
        "_quantities": list(values),
        "folder": os.path.relpath(o.point.folder, out),
    }


def table(rows: list[dict]) -> str:
    """Per quantity and level: its value, estimated error (and true error against a reference),
    and whether the levels are in the asymptotic range."""
    def f(v, spec):
        return "-" if v is None else format(v, spec)

    quantities_ = list(dict.fromkeys(q for r in rows for q in
                                     (k.removesuffix("_estimate_method") for k in r if k.endswith("_estimate_method"))))
    solid = any(r.get("tetrahedra") for r in rows)  # a 3D scene's levels: their tetrahedra and measured h
    head = (f"{'knob':22s} {'lvl':>3} {'value':>10} {'dofs':>9} "
            + (f"{'tetrahedra':>10} {'h':>9} " if solid else "")
            + f"{'it':>3} {'seconds':>8}  {'quantity':24s} "
            f"{'value':>13} {'est. error':>11} {'true error':>11} {'order':>6}  range")
    lines = [head, "-" * len(head)]
    for q in quantities_:
        for r in rows:
            if r.get(f"{q}_estimate_method") is None:
                continue
            rel = r.get(f"{q}_estimated_relative_error")
            est = f"{100 * rel:10.3f}%" if rel is not None else f(r.get(f"{q}_estimated_error"), "11.3e")
            true = r.get(f"{q}_error")
            lines.append(
                f"{r['knob']:22s} {r['level']:>3d} {r['value']:>10.4g} {f(r['dofs'], 'd'):>9} "
                + (f"{f(r.get('tetrahedra'), 'd'):>10} {f(r.get('h'), '9.4g'):>9} " if solid else "")
                + f"{f(r['iterations'], 'd'):>3} "
                f"{f(r['seconds'], '8.1f'):>8}  {q:24s} {f(r.get(q), '13.6g'):>13} {est:>11} "
                f"{(f'{100 * true:10.3f}%' if true is not None else '-'):>11} {f(r.get(f'{q}_order'), '6.2f'):>6}  "
                + ("asymptotic" if r.get(f"{q}_asymptotic") else f"NOT asymptotic ({r[f'{q}_estimate_method']})"))
    lines += ["", "est. error: Richardson with a safety factor of 1.25 in the asymptotic range (three levels, constant "
                  "ratio, monotone, order >= 0.5; the mesh's order capped at 2); two levels: 3 times Richardson's at "
                  "the knob's order; otherwise three times the last changes, and no extrapolation"]
    if solid:
        lines.append("3D: h = (fluid volume / tetrahedra)^(1/3) of each level's mesh; the orders and the estimate "
                     "use these measured ratios")
    return "\n".join(lines)


KNOB_MARKERS = ("o", "s", "^", "D", "v", "P")
ROUND_OFF = 1e-12  # a relative error below this is a double's round-off: 0 for a log axis


def plot(path: Path, rows: list[dict], names: list[str], references: dict, dpi: int = output.DEFAULT_DPI) -> dict:
    """What accuracy costs: the estimated relative error of each quantity (solid) and, where the
    case gives a reference, its true error (dashed), against the wall time of each level. Each
    knob has its marker and its own colours; errors of 0 (or at round-off), which a log axis
    cannot draw, are counted in the legend; the error axis spans the decades of what is drawn.
    Returns what it drew (tests read it)."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator, NullFormatter

    fig, ax = output.new_figure((7.5, 5.5), layout="constrained")
    shown = [q for q in names if q in references] or [q for q in ("max_displacement", "drag", "lift", "v_structure_l2")
                                                       if q in names]
    drawn: list[float] = []
    notes: list[str] = []
    lines = 0
    for k, knob in enumerate(dict.fromkeys(r["knob"] for r in rows)):
        marker = KNOB_MARKERS[k % len(KNOB_MARKERS)]
        mine = sorted((r for r in rows if r["knob"] == knob and r.get("seconds")), key=lambda r: r["level"])
        hidden = 0
        for q in shown[:6]:
            color = f"C{lines % 10}"
            lines += 1
            for suffix, style, what in (("_estimated_relative_error", "-", "estimated"),
                                        ("_error", "--", "true (against the reference)")):
                values = [(r["seconds"], r.get(f"{q}{suffix}")) for r in mine]
                values = [(s, float(v)) for s, v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
                pts = [(s, 100 * v) for s, v in values if abs(v) >= ROUND_OFF]
                hidden += len(values) - len(pts)
                if pts:
                    ax.loglog(*zip(*pts), marker=marker, linestyle=style, color=color,
                              markerfacecolor=color if style == "-" else "none", label=f"{knob}: {q}, {what}")
                    drawn += [v for _, v in pts]
        if hidden:
            notes.append(f"{knob}: {hidden} point{'s' if hidden > 1 else ''} at 0 (below {100 * ROUND_OFF:g} %, "
                         "round-off) not shown")
    ax.set_xlabel("wall time of the run (s)")
    ax.set_ylabel("relative error (%)")
    ax.set_title("what accuracy costs: error of each level against its wall time", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    if drawn:  # the decades of what is drawn, not of the autoscaler's margins
        ax.set_ylim(10 ** math.floor(math.log10(min(drawn))), 10 ** math.ceil(math.log10(max(drawn))))
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(plain)
    lo, hi = ax.get_xlim()
    if hi / lo < 10:  # within a decade a log axis has a tick or two: evenly spaced ones instead
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))
        ax.xaxis.set_minor_formatter(NullFormatter())
    else:  # the minor ticks carry most labels (written 5, not 5x10^0): the 2s and 5s up to two decades
        some = FuncFormatter(lambda v, _: f"{v:g}" if f"{v:.0e}"[0] in "25" else "")
        ax.xaxis.set_minor_formatter(some if hi / lo < 100 else NullFormatter())
    ax.yaxis.set_minor_formatter(NullFormatter())
    if not ax.lines:
        notes.append("no level has an error to draw")
    handles = ax.get_legend_handles_labels()[0]
    from matplotlib.lines import Line2D

    handles += [Line2D([], [], linestyle="none", label=n) for n in notes]
    if handles:
        fig.legend(handles=handles, loc="outside lower center", fontsize=7, ncols=2 if len(handles) > 4 else 1)
    outside = output.save_figure(fig, path, dpi=dpi)
    return {"lines": [line.get_label() for line in ax.lines], "notes": notes, "ylim": list(ax.get_ylim()),
            "texts_outside": outside}
