"""The PNG pictures of a run (matplotlib, off screen): the deformed structure, the flow around it,
and the convergence of the coupling. Every picture has axes in metres, a title saying what it
shows, and its colour bar beside the plot, never over it.

Each function returns the layout it drew (figure-pixel boxes of the plot, the colour bar and the
structure), so tests can check that nothing covers the structure.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np

from .fields import TriMesh
from .output import _pyplot, save_figure

# matplotlib's pyplot state is global: sweeps run points in threads, so pictures take turns
_LOCK = threading.Lock()
DRAWN_FRACTION = 0.15  # the largest drawn displacement, as a fraction of the structure's size


def preload() -> None:
    """Import matplotlib (a quarter of a second) while FreeFem++ works."""
    _pyplot()


def magnification_for(mesh: TriMesh, displacement: np.ndarray) -> float:
    """1, 2 or 5 x 10^k, nearest (in ratio) to drawing the largest displacement as
    DRAWN_FRACTION of the structure's size: a 4.6 m deflection of a 180 m building is drawn
    about 27 m long, not 230 m."""
    size = float(np.max(np.ptp(mesh.points, axis=0)))
    largest = float(np.max(np.hypot(displacement[:, 0], displacement[:, 1]))) if len(displacement) else 0.0
    if largest <= 0 or size <= 0:
        return 1.0
    wanted = math.log10(DRAWN_FRACTION * size / largest)
    candidates = [m * 10.0**k for k in range(math.floor(wanted) - 1, math.floor(wanted) + 2) for m in (1, 2, 5)]
    return min(candidates, key=lambda m: abs(math.log10(m) - wanted))


def _figure(width: float, height: float):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(width, height), layout="constrained")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    return fig, ax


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
                       magnification: float | None = None) -> dict:
    """The initial (grey) and the deformed structure, coloured by the displacement magnitude;
    the magnification is the case's, or chosen by magnification_for, and said in the title."""
    with _LOCK:
        auto = magnification is None
        m = magnification_for(mesh, displacement) if auto else float(magnification)
        moved = mesh.points + m * displacement
        size = np.hypot(displacement[:, 0], displacement[:, 1])
        fig, ax = _figure(5.5, 6.5)
        ax.triplot(_triangulation(mesh), color="0.7", linewidth=0.6)
        shaded = ax.tripcolor(_triangulation(mesh, moved), size, shading="gouraud", cmap="viridis")
        ax.triplot(_triangulation(mesh, moved), color="k", linewidth=0.4)
        everything = np.vstack([mesh.points, moved])
        lo, hi = everything.min(axis=0), everything.max(axis=0)
        pad = 0.08 * float(np.max(hi - lo))
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        bar = fig.colorbar(shaded, ax=ax, location="right", shrink=0.8)
        bar.set_label("displacement magnitude (m)")
        how = "chosen from the displacement" if auto else "as the case sets it"
        ax.set_title(f"initial (grey) and deformed structure\ndisplacement drawn x {m:g} ({how})\n"
                     f"largest displacement |u| = {float(size.max()):.3g} m", fontsize=9)
        save_figure(fig, path, close=False)  # drawing it once: the layout below is the saved one's
        layout = {"magnification": m, "axes": _box(ax, fig), "colorbar": _box(bar.ax, fig),
                  "structure": _data_box(ax, everything)}
        _close(fig)
        return layout


def velocity_around_structure(path: Path, fluid_mesh: TriMesh, velocity: np.ndarray,
                              structure_mesh: TriMesh | None, displacement: np.ndarray | None,
                              note: str | None = None) -> dict:
    """The fluid speed around the final position of the structure (all of D without one); `note`, a
    second title line, says what the field is when it is not a solution (a failed Newton's last iterate)."""
    with _LOCK:
        speed = np.hypot(velocity[:, 0], velocity[:, 1])
        fb = fluid_mesh.points
        fig, ax = _figure(7.0, 5.5)
        layout = {}
        moved = None
        if structure_mesh is None:
            window = (fb[:, 0].min(), fb[:, 0].max(), fb[:, 1].min(), fb[:, 1].max())
        else:
            moved = structure_mesh.points + (0.0 if displacement is None else displacement)
            (x0, y0), (x1, y1) = moved.min(axis=0), moved.max(axis=0)
            pad = max(x1 - x0, y1 - y0)
            window = (max(fb[:, 0].min(), x0 - pad), min(fb[:, 0].max(), x1 + pad),
                      max(fb[:, 1].min(), y0 - 0.5 * pad), min(fb[:, 1].max(), y1 + 0.5 * pad))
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
        bar = fig.colorbar(shaded, ax=ax, location="right", shrink=0.85)
        bar.mappable.set_clim(float(speed.min()), float(speed.max()))
        bar.set_label("speed |v| (m/s)")
        ax.set_title("fluid speed" + ("" if structure_mesh is None else " around the final structure (white)")
                     + ("" if note is None else f"\n{note}"), fontsize=10)
        save_figure(fig, path, close=False)
        layout.update(axes=_box(ax, fig), colorbar=_box(bar.ax, fig))
        if structure_mesh is not None:
            layout["structure"] = _data_box(ax, moved)
        _close(fig)
        return layout


def convergence(path: Path, history: list[dict], tolerance: float, measure: str) -> dict:
    """Per iteration: the tested measure against the tolerance (log scale) with the relaxation
    factor, the largest displacement, and the drag on the structure, as preCICE's convergence
    files and PyFoam's residual plots show them."""
    with _LOCK:
        plt = _pyplot()
        rows = [r for r in history if r.get("iteration") is not None]
        its = [r["iteration"] for r in rows]
        panels = [("convergence_measure", f"{measure} change"), ("max_displacement", "max |u| (m)"),
                  ("drag", "drag on the structure (N/m)")]
        panels = [p for p in panels if any(isinstance(r.get(p[0]), (int, float)) for r in rows)]
        height = 2.3 * len(panels) + 0.6
        fig, axes = plt.subplots(len(panels), 1, figsize=(6.0, height), sharex=True, squeeze=False)
        # fixed margins: the constrained layout engine took half of this picture's time
        fig.subplots_adjust(left=0.16, right=0.86, top=1 - 0.45 / height, bottom=0.5 / height, hspace=0.12)
        axes = axes[:, 0]
        for ax, (key, label) in zip(axes, panels):
            values = [r.get(key) for r in rows]
            pts = [(i, v) for i, v in zip(its, values) if isinstance(v, (int, float))]
            ax.plot(*zip(*pts), "o-", color="C0", label=label)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
            if key != "convergence_measure":  # "1e-7+1.02291e-1" on the axis is not a number a person reads
                ax.ticklabel_format(axis="y", useOffset=False, style="plain")
            if key == "convergence_measure":
                ax.set_yscale("log")
                ax.axhline(tolerance, color="C3", linestyle="--", label=f"tolerance {tolerance:g}")
                relax = [(i, r["relaxation"]) for i, r in zip(its, rows) if isinstance(r.get("relaxation"), (int, float))]
                if relax:
                    twin = ax.twinx()
                    twin.plot(*zip(*relax), "s:", color="C2", label="relaxation factor")
                    twin.set_ylabel("relaxation factor")
                    twin.set_ylim(0.0, max(1.0, 1.1 * max(v for _, v in relax)))
                    handles = ax.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
                    ax.legend(handles=handles, fontsize=8, loc="lower left")
                else:
                    ax.legend(fontsize=8, loc="best")
        axes[-1].set_xlabel("coupling iteration")
        axes[-1].xaxis.get_major_locator().set_params(integer=True)
        fig.suptitle("convergence of the fixed point (Algorithm 1)", fontsize=10)
        save_figure(fig, path)
        return {"panels": [p[0] for p in panels]}
