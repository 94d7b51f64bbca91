"""The Python API, for notebooks and scripts. It and the command line (cli.py) both call the core
(case.load, pipeline.run, pipeline.resume): the API adds the Result wrapper, the CLI its printing.

    import fsi_cli as fsi
    case = fsi.load_case("cases/tall_building.toml", **{"penalization.epsilon": 1e-4})
    result = fsi.run(case, "runs/eps_1e-4")
    result.summary["max_displacement"], result.history()["convergence_measure"]
    fluid, structure = result.fields()              # meshio meshes of the final state
    grid = result.pyvista("fluid")                   # or as a pyvista grid

Errors are the core's typed errors (fsi_cli.errors): CaseError (bad input, with .key and
.reason, and .problems listing every problem found), FreeFemError, IOFailure; a run that does not converge returns a Result whose
.converged is False.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .case import Case, check_size, revalidate, validate, with_overrides
from .case import load as _load_file
from . import files, protocol
from .results import SummaryView


def load_case(source: str | Path | dict, **overrides: Any) -> Case:
    """A validated case from a case file or a dict (a parsed TOML document), with dotted-key
    overrides as `--set` gives them: load_case("case.toml", **{"penalization.epsilon": 1e-4})."""
    case = validate(source) if isinstance(source, dict) else _load_file(source)
    return with_overrides(case, **overrides) if overrides else case


@dataclass
class Result(SummaryView):
    """What a run left in its folder, read back on demand."""

    folder: Path
    summary: dict

    def history(self) -> dict[str, "Any"]:
        """history.csv as numpy arrays by column (NaN where a row has no value)."""
        import numpy as np

        rows = list(csv.DictReader(io.StringIO(files.read_text(self.folder / protocol.HISTORY), newline="")))
        out = {}
        for column in (rows[0] if rows else {}):
            cells = [r[column] for r in rows]
            try:
                out[column] = np.array([float(c) if c not in ("", "true", "false") else
                                        (1.0 if c == "true" else 0.0 if c == "false" else np.nan) for c in cells])
            except ValueError:
                out[column] = np.array(cells, dtype=object)
        return out

    def fields(self):
        """(fluid, structure) final states as meshio meshes (structure None for a fluid-only scene)."""
        import meshio

        vtk = self.folder / "vtk"
        fluid = meshio.read(vtk / "fluid_final.vtu") if (vtk / "fluid_final.vtu").exists() else None
        structure = meshio.read(vtk / "structure_final.vtu") if (vtk / "structure_final.vtu").exists() else None
        return fluid, structure

    def pyvista(self, which: str = "fluid"):
        """The final fluid or structure state as a pyvista grid."""
        import pyvista

        return pyvista.read(self.folder / "vtk" / f"{which}_final.vtu")


def run(case: Case, folder: str | Path | None = None, *, force: bool = False,
        progress: Callable[[dict], None] | None = None) -> Result:
    """Run a case (as `fsi run` does: the size limit applies unless forced) and return its Result.
    The case is validated again first, as its file was: a value changed on the Case since it was
    loaded (case.structure.poisson_ratio = 0.7) meets the same checks, and a CaseError naming it."""
    from . import pipeline

    case = revalidate(case)
    check_size(case, force=force)
    result = pipeline.run(case, Path(folder) if folder is not None else None, force=force, progress=progress)
    return Result(result.folder, result.summary)


def resume(folder: str | Path, *, progress: Callable[[dict], None] | None = None) -> Result:
    """Continue an interrupted run from its last complete iteration."""
    from . import pipeline

    result = pipeline.resume(Path(folder), progress=progress)
    return Result(result.folder, result.summary)
