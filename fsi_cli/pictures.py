"""The pictures of a run (matplotlib, off screen; PNG, PDF or SVG): the deformed structure, the
flow around it, and the convergence of the coupling. Every picture has axes in metres, a title
saying what it shows (and what it leaves out: a window of the box, points a log axis cannot
draw), its colour bar beside the plot, never over it, and every text inside the figure.

Each function returns the layout it drew (figure-pixel boxes of the plot, the colour bar and the
structure), so tests can check that nothing covers the structure.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np

from .fields import TriMesh
from .output import DEFAULT_DPI, _pyplot, save_figure

# matplotlib's pyplot state is global: sweeps run points in threads, so pictures take turns
_LOCK = threading.Lock()
DRAWN_FRACTION = 0.15  # the largest drawn displacement, as a fraction of the structure's size


def preload() -> None:
    """Import matplotlib (a quarter of a second) while FreeFem++ works."""
    _pyplot()


def magnification_for(mesh: TriMesh, displacement: np.ndarray) -> float:
    """1, 2 or 5 x 10^k, nearest (in ratio) to drawing the largest displacement as
    DRAWN_FRACTION of the structure's size: a 4.6 m deflection of a 180 m building is drawn
    about 27 m long, not 230 m. Never below 1: a large deflection is drawn as it is, not shrunk
    (a case that wants it smaller says so in output.magnification)."""
    size = float(np.max(np.ptp(mesh.points, axis=0)))
    largest = float(np.max(np.hypot(displacement[:, 0], displacement[:, 1]))) if len(displacement) else 0.0
    return magnification_of(size, largest)


def magnification_of(size: float, largest: float) -> float:
    """magnification_for's rule, from the structure's size and its largest displacement."""
    if largest <= 0 or size <= 0:
        return 1.0
    wanted = math.log10(DRAWN_FRACTION * size / largest)
    candidates = [m * 10.0**k for k in range(math.floor(wanted) - 1, math.floor(wanted) + 2) for m in (1, 2, 5)]
    return max(1.0, min(candidates, key=lambda m: abs(math.log10(m) - wanted)))


def _figure(width: float, height: float):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(width, height), layout="constrained")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    return fig, ax


def _plot_size(width: float, height: float, longest: float = 5.5, shortest: float = 1.6) -> tuple[float, float]:
    """The size in inches of a plot of a width x height region drawn to scale: its longer side
    `longest`, its shorter one at least `shortest` (a flap 20 times longer than thick stays
    readable; the equal aspect then leaves the rest blank)."""
    if width <= 0 or height <= 0:
        return longest, longest
    scale = longest / max(width, height)
    return max(shortest, width * scale), max(shortest, height * scale)


def _colorbar_side(width: float, height: float) -> str:
    # a long flat region keeps its length for the plot: its colour bar goes below
    return "bottom" if width > 1.6 * height else "right"


def _close(fig) -> None:
    _pyplot().close(fig)


def _box(artist, fig) -> list[float]:
    """An artist's box in figure pixels: [x0, y0, x1, y1]."""
    bb = artist.get_window_extent(fig.canvas.get_renderer())
    return [float(bb.x0), float(bb.y0), float(bb.x1), float(bb.y1)]


def _data_box(ax, points: np.ndarray) -> list[float]:
    lo = ax.transData.transform(points.min(axis=0))
    hi = ax.transData.transform(points.max(axis=0))
    return [float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])]


def _triangulation(mesh: TriMesh, points: np.ndarray | None = None):
    import matplotlib.tri as mtri

    pts = mesh.points if points is None else points
    return mtri.Triangulation(pts[:, 0], pts[:, 1], mesh.triangles)


def deformed_structure(path: Path, mesh: TriMesh, displacement: np.ndarray,
                       magnification: float | None = None, dpi: int = DEFAULT_DPI) -> dict:
    """The initial (grey) and the deformed structure, coloured by the displacement magnitude;
    the magnification is the case's, or chosen by magnification_for, and said in the title."""
    with _LOCK:
        auto = magnification is None
        m = magnification_for(mesh, displacement) if auto else float(magnification)
        moved = mesh.points + m * displacement
        size = np.hypot(displacement[:, 0], displacement[:, 1])
        everything = np.vstack([mesh.points, moved])
        lo, hi = everything.min(axis=0), everything.max(axis=0)
        pad = 0.08 * float(np.max(hi - lo))
        width, height = float(hi[0] - lo[0]) + 2 * pad, float(hi[1] - lo[1]) + 2 * pad
        side = _colorbar_side(width, height)
        w, h = _plot_size(width, height)
        # at least the title's width: a tall building's plot alone is narrower than its three lines
        fig, ax = _figure(max(4.4, w + (1.6 if side == "right" else 0.9)), h + (1.9 if side == "bottom" else 1.2))
        ax.triplot(_triangulation(mesh), color="0.7", linewidth=0.6)
        shaded = ax.tripcolor(_triangulation(mesh, moved), size, shading="gouraud", cmap="viridis")
        ax.triplot(_triangulation(mesh, moved), color="k", linewidth=0.4)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        bar = fig.colorbar(shaded, ax=ax, location=side, shrink=0.8)
        bar.set_label("displacement magnitude (m)")
        if side == "bottom":
            _few_ticks(bar)
        how = "chosen from the displacement" if auto else "as the case sets it"
        ax.set_title(f"initial (grey) and deformed structure\ndisplacement drawn x {m:g} ({how})\n"
                     f"largest displacement |u| = {float(size.max()):.3g} m", fontsize=9)
        outside = save_figure(fig, path, close=False, dpi=dpi)  # drawn once: the layout below is the saved one's
        layout = {"magnification": m, "axes": _box(ax, fig), "colorbar": _box(bar.ax, fig),
                  "structure": _data_box(ax, everything), "texts_outside": outside}
        _close(fig)
        return layout


def _few_ticks(bar) -> None:
    """At most five labels along a horizontal colour bar: seven 6-digit numbers run together."""
    from matplotlib.ticker import MaxNLocator

    bar.ax.xaxis.set_major_locator(MaxNLocator(5))


def _window_note(window: tuple, box: tuple) -> str:
    """The line that says the picture shows part of the box, and which part."""
    def span(a: float, b: float) -> str:
        return f"{a:.3g} to {b:.3g}"
    return (f"cropped to x {span(window[0], window[1])} m, y {span(window[2], window[3])} m\n"
            f"of the box x {span(box[0], box[1])} m, y {span(box[2], box[3])} m; all of it: vtk/fluid_final.vtu")


def velocity_around_structure(path: Path, fluid_mesh: TriMesh, velocity: np.ndarray,
                              structure_mesh: TriMesh | None, displacement: np.ndarray | None,
                              dpi: int = DEFAULT_DPI, note: str | None = None) -> dict:
    """The fluid speed around the final position of the structure (all of D without one); a
    window smaller than D is said in the picture; `note`, a second title line, says what the field is
    when it is not a solution (a failed Newton's last iterate)."""
    with _LOCK:
        speed = np.hypot(velocity[:, 0], velocity[:, 1])
        fb = fluid_mesh.points
        box = (float(fb[:, 0].min()), float(fb[:, 0].max()), float(fb[:, 1].min()), float(fb[:, 1].max()))
        layout = {}
        moved = None
        if structure_mesh is None:
            window = box
        else:
            moved = structure_mesh.points + (0.0 if displacement is None else displacement)
            (x0, y0), (x1, y1) = moved.min(axis=0), moved.max(axis=0)
            pad = max(x1 - x0, y1 - y0)
            window = (max(box[0], x0 - pad), min(box[1], x1 + pad), max(box[2], y0 - 0.5 * pad), min(box[3], y1 + 0.5 * pad))
        window = tuple(float(v) for v in window)
        cropped = window != box
        width, height = window[1] - window[0], window[3] - window[2]
        side = _colorbar_side(width, height)
        w, h = _plot_size(width, height, longest=6.0)
        fig, ax = _figure(w + (1.6 if side == "right" else 0.9), h + (1.9 if side == "bottom" else 1.1) + 0.3 * cropped)
        # only the triangles that reach into the window are drawn: a tenth of D's on the tall building
        xy = fb[fluid_mesh.triangles]
        seen = ((xy[:, :, 0].max(axis=1) >= window[0]) & (xy[:, :, 0].min(axis=1) <= window[1])
                & (xy[:, :, 1].max(axis=1) >= window[2]) & (xy[:, :, 1].min(axis=1) <= window[3]))
        import matplotlib.tri as mtri

        shaded = ax.tripcolor(mtri.Triangulation(fb[:, 0], fb[:, 1], fluid_mesh.triangles[seen]), speed,
                              shading="gouraud", cmap="turbo")
        if moved is not None:
            ax.triplot(_triangulation(structure_mesh, moved), color="white", linewidth=0.5, alpha=0.8)
        ax.set_xlim(window[0], window[1])
        ax.set_ylim(window[2], window[3])
        bar = fig.colorbar(shaded, ax=ax, location=side, shrink=0.85)
        bar.mappable.set_clim(float(speed.min()), float(speed.max()))
        bar.set_label("speed |v| (m/s)")
        if side == "bottom":
            _few_ticks(bar)
        title = ("fluid speed" + ("" if structure_mesh is None else " around the final structure (white)")
                 + ("" if note is None else f"\n{note}"))
        ax.set_title(title, fontsize=10)
        if cropped:
            fig.suptitle(_window_note(window, box), fontsize=7, color="0.3")
        outside = save_figure(fig, path, close=False, dpi=dpi)
        layout.update(axes=_box(ax, fig), colorbar=_box(bar.ax, fig), cropped=cropped, window=list(window),
                      texts_outside=outside)
        if structure_mesh is not None:
            layout["structure"] = _data_box(ax, moved)
        _close(fig)
        return layout


MIN_RELATIVE_SPAN = 0.01  # a value axis spans at least 1 % of its values: ticks of 3-4 digits


def readable_limits(values: list[float]) -> tuple[float, float] | None:
    """Axis limits for values that barely change (0.1022912 to 0.1022917): a span of at least
    MIN_RELATIVE_SPAN of their size around them, so the tick labels need a few digits, not seven;
    None when the values already spread wider (the axis's own limits)."""
    lo, hi = min(values), max(values)
    floor = MIN_RELATIVE_SPAN * max(abs(lo), abs(hi))
    if floor == 0 or hi - lo >= floor:
        return None
    middle = 0.5 * (lo + hi)
    return middle - 0.5 * floor, middle + 0.5 * floor


def relaxation_limits(factors: list[float]) -> tuple[float, float]:
    """The relaxation axis: 0 to 1 and every factor, negative ones (Aitken's) included."""
    lo, hi = min(0.0, min(factors)), max(1.0, max(factors))
    margin = 0.08 * (hi - lo)
    return lo - (margin if lo < 0 else 0.0), hi + margin


def convergence(path: Path, history: list[dict], tolerance: float, measure: str, dpi: int = DEFAULT_DPI) -> dict:
    """Per iteration: the tested measure against the tolerance (log scale) with the relaxation
    factor, the largest displacement, and the drag on the structure, as preCICE's convergence
    files and PyFoam's residual plots show them. A change of 0 (a log axis cannot draw it) is
    said in the legend."""
    with _LOCK:
        plt = _pyplot()
        rows = [r for r in history if r.get("iteration") is not None]
        its = [r["iteration"] for r in rows]
        panels = [("convergence_measure", f"{measure} change"), ("max_displacement", "max |u| (m)"),
                  ("drag", "drag on the structure (N/m)")]
        panels = [p for p in panels if any(_number(r.get(p[0])) for r in rows)]
        height = 2.3 * len(panels) + 0.9  # the legend sits between the title and the first panel
        fig, axes = plt.subplots(len(panels), 1, figsize=(6.4, height), sharex=True, squeeze=False)
        # fixed margins, wide enough for tick labels of a few digits: the constrained layout took half
        # of this picture's time (save_figure still lays it out if a text does not fit)
        fig.subplots_adjust(left=0.15, right=0.87, top=1 - 0.8 / height, bottom=0.5 / height, hspace=0.12)
        axes = axes[:, 0]
        layout: dict = {"panels": [p[0] for p in panels], "not_shown": 0}
        for ax, (key, label) in zip(axes, panels):
            pts = [(i, float(r[key])) for i, r in zip(its, rows) if _number(r.get(key))]
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
            if key != "convergence_measure":
                ax.plot(*zip(*pts), "o-", color="C0", label=label)
                # "1e-7+1.02291e-1" on the axis is not a number a person reads, nor is 0.1022917
                ax.ticklabel_format(axis="y", useOffset=False, style="plain")
                limits = readable_limits([v for _, v in pts])
                if limits is not None:
                    ax.set_ylim(*limits)
                continue
            ax.set_yscale("log")
            drawn = [(i, v) for i, v in pts if v > 0]
            if drawn:
                ax.plot(*zip(*drawn), "o-", color="C0", label=label)
            ax.axhline(tolerance, color="C3", linestyle="--", label=f"tolerance {tolerance:g}")
            handles = ax.get_legend_handles_labels()[0]
            zeros = len(pts) - len(drawn)
            if zeros:
                layout["not_shown"] = zeros
                handles.append(_note_handle(f"{zeros} iteration{'s' if zeros > 1 else ''} with a change of 0 "
                                            "not shown (log axis)"))
            relax = [(i, float(r["relaxation"])) for i, r in zip(its, rows) if _number(r.get("relaxation"))]
            if relax:
                twin = ax.twinx()
                twin.plot(*zip(*relax), "s:", color="C2", label="relaxation factor")
                twin.set_ylabel("relaxation factor")
                twin.set_ylim(*relaxation_limits([v for _, v in relax]))
                if min(v for _, v in relax) < 0:
                    twin.axhline(0.0, color="C2", linewidth=0.6, alpha=0.5)
                handles += twin.get_legend_handles_labels()[0]
                layout["relaxation_limits"] = list(twin.get_ylim())
            # above the first panel, off the data: inside it, "best" covered the first iterations
            # (it avoids one axes' lines, not its twin's)
            ax.legend(handles=handles, fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.01, 1.0, 0.2),
                      mode="expand", ncols=min(3, len(handles)), frameon=False, borderaxespad=0.0)
        axes[-1].set_xlabel("coupling iteration")
        axes[-1].xaxis.get_major_locator().set_params(integer=True)
        fig.suptitle("convergence of the fixed point (Algorithm 1)", fontsize=10, y=1 - 0.08 / height, va="top")
        layout["texts_outside"] = save_figure(fig, path, close=False, dpi=dpi)
        layout["axes"] = [_box(ax, fig) for ax in fig.axes]
        _close(fig)
        return layout


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _note_handle(text: str):
    """A legend entry with no line: a note about what the plot leaves out."""
    from matplotlib.lines import Line2D

    return Line2D([], [], linestyle="none", marker="", label=text)
