"""The run's outputs for people: VTK files (per iteration, as .pvd series, and final) and pictures."""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from .. import output, picture_pool
from ..case import Case
from ..timing import Timer
from .state import Geometry, RunState


class Writers:
    def __init__(self, case: Case, folder: Path, timer: Timer):
        self.case, self.timer = case, timer
        self.vtk, self.figures = folder / "vtk", folder / "figures"
        # (time, file name) of each per-iteration file: kept in the checkpoint, so a resumed run extends them
        self.vtk_series: dict[str, list[tuple[float, str]]] = {"fluid": [], "structure": []}
        self._pool: ThreadPoolExecutor | None = None
        self._pending: Future | None = None
        self._sidecar_written = False
        self.fluid_note: str | None = None

    def _sidecar(self) -> None:
        """vtk/fields.json, the text of the .vtu files (output.write_vtu), once per run."""
        if not self._sidecar_written:
            output.write_fields_sidecar(self.vtk, self.case.name, self._meta(None))
            self._sidecar_written = True

    def _meta(self, iteration: int | None) -> dict:
        meta = {"case": self.case.name}
        if self.case.penalization is not None:
            meta["epsilon"] = float(self.case.penalization.epsilon)
        if iteration is not None:
            meta["iteration"] = int(iteration)
        return meta

    def iteration_vtk(self, iteration: int, g: Geometry, fluid: dict, u: np.ndarray) -> None:
        """Written by a thread while FreeFem++ works on the next iteration: nobody reads them
        before the run ends, and the other core is idle then. final() waits for them."""
        fname, sname = f"fluid_{iteration:04d}.vtu", f"structure_{iteration:04d}.vtu"
        self.vtk_series["fluid"].append((iteration, fname))
        self.vtk_series["structure"].append((iteration, sname))
        series = {k: list(v) for k, v in self.vtk_series.items()}
        disp = g.vertex_displacement(u)

        def write() -> None:
            self._sidecar()
            output.fluid_vtu(self.vtk / fname, g.fluid_mesh, fluid, meta=self._meta(iteration))
            output.structure_vtu(self.vtk / sname, g.structure_mesh, disp, meta=self._meta(iteration))
            output.write_pvd(self.vtk / "fluid.pvd", series["fluid"])
            output.write_pvd(self.vtk / "structure.pvd", series["structure"])

        self.wait()
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fsi-vtk")
        self._pending = self._pool.submit(write)

    def wait(self) -> None:
        """The per-iteration files written so far; a failure to write them surfaces here."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.result()

    def close(self) -> None:
        self.wait()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def final(self, st: RunState, history: list[dict] | None = None, fluid_note: str | None = None) -> None:
        """The final state's VTK files and pictures: those of the last good iterate, if any.
        `fluid_note` says what the fluid field is when it is not a solution (a failed Newton's last
        iterate): in vtk/fields.json ("fluid_final_state") and in the velocity picture's title."""
        self.fluid_note = fluid_note
        with self.timer.measure("write_vtk"):
            self.close()
        g = st.geometry
        has_fluid = st.fluid is not None
        disp = g.vertex_displacement(st.u) if st.u is not None else None
        if not has_fluid and (disp is None or not st.iterations):
            return  # nothing valid was computed
        # handed to the picture workers first: they draw while the files below are written
        drawing = self._pictures(st, disp, has_fluid, history) if self.case.output.pictures else []
        with self.timer.measure("write_vtk"):
            self._sidecar()
            if has_fluid and fluid_note:  # text: in the sidecar, as the units are (output.write_vtu)
                output.write_fields_sidecar(self.vtk, self.case.name, {**self._meta(None), "fluid_final_state": fluid_note})
            if has_fluid:
                # a failed Newton's iterate is in no per-iteration file: written, not linked
                self._final_file("fluid", None if fluid_note else st.iterations,
                                 lambda path: output.fluid_vtu(path, g.fluid_mesh, st.fluid.vertices,
                                                               meta=self._meta(st.iterations)))
            if disp is not None:
                self._final_file("structure", st.iterations,
                                 lambda path: output.structure_vtu(path, g.structure_mesh, disp, meta=self._meta(st.iterations)))
        with self.timer.measure("pictures"):
            for picture in drawing:
                picture.result()

    def _final_file(self, which: str, iteration: int | None, write) -> None:
        """X_final.vtu: the last iteration's file when it holds the final state (a hard link, not a
        second copy), else written here."""
        final = self.vtk / f"{which}_final.vtu"
        series = self.vtk_series[which]
        last = self.vtk / series[-1][1] if series else None
        if last is not None and iteration is not None and series[-1][0] == iteration and last.is_file():
            final.unlink(missing_ok=True)
            try:
                os.link(last, final)
                return
            except OSError:  # a file system without hard links: write it
                pass
        write(final)

    def _pictures(self, st: RunState, disp: np.ndarray | None, has_fluid: bool,
                  history: list[dict] | None) -> list[picture_pool.Picture]:
        g = st.geometry
        out = self.case.output
        fmt, dpi = out.picture_format, out.dpi
        drawing = []
        if has_fluid:  # the largest picture first: the others share the second worker
            velocity = np.column_stack([st.fluid.vertices["velocity_x"], st.fluid.vertices["velocity_y"]])
            drawing.append(picture_pool.draw(
                "velocity_around_structure", path=output.picture_path(self.figures, "velocity", fmt),
                fluid_mesh=g.fluid_mesh, velocity=velocity, structure_mesh=g.structure_mesh, displacement=disp,
                dpi=dpi, note=self.fluid_note))
        if disp is not None and self.case.elastic:
            drawing.append(picture_pool.draw(
                "deformed_structure", path=output.picture_path(self.figures, "deformed_structure", fmt),
                mesh=g.structure_mesh, displacement=disp, magnification=out.magnification, dpi=dpi))
        if history and self.case.coupling is not None and any(r.get("convergence_measure") is not None for r in history):
            drawing.append(picture_pool.draw(
                "convergence", path=output.picture_path(self.figures, "convergence", fmt), history=history,
                tolerance=self.case.coupling.tolerance, measure=self.case.coupling.measure, dpi=dpi))
        return drawing
