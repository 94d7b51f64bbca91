"""The checkpoint a run leaves after each accepted iteration, and --resume reading it back.

work/checkpoint.npz is the whole checkpoint, one file replaced in one rename: the records
(iteration, changes, history, VTK series, warnings) as JSON text in its "meta" entry, the coupling
method's state in the others. A run killed at any instant therefore leaves the previous checkpoint
or the new one, never half of each. The iterates and the last fluid step are the work files
themselves, which later iterations never overwrite. All of it is checked like input before
anything is restored from it.
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import coupling, fields, files, protocol as p
from ..errors import CaseError
from .folder import CHECKPOINT
from .records import row_columns
from .state import FluidResult, Geometry
from .steps import Steps

META = "meta"  # the entry of checkpoint.npz holding the records


def save(work: Path, iteration: int, changes: list[float], updater: coupling.Update, history: list[dict],
         vtk_series: dict, warnings: list[str]) -> None:
    """What the next iteration needs, in one file replaced atomically."""
    meta = json.dumps({"iteration": iteration, "changes": changes, "history": history,
                       "vtk_series": vtk_series, "warnings": warnings}, default=files.jsonable)
    arrays = {f"updater_{k}": v for k, v in updater.state().items()}
    arrays[META] = np.frombuffer(meta.encode("utf-8"), dtype=np.uint8)
    with files.replacing(work / CHECKPOINT) as tmp:
        np.savez(tmp, **arrays)


@dataclass
class Restored:
    """The state after the last checkpointed iteration."""

    iteration: int
    changes: list[float]
    iterates: list[np.ndarray]  # u^0 ... u^iteration
    history: list[dict]
    vtk_series: dict[str, list[tuple[float, str]]]
    warnings: list[str]
    fluid: FluidResult  # the fluid step on u^(iteration-1)


def restore(steps: Steps, g: Geometry, updater: coupling.Update, method: str) -> Restored:
    """The checkpoint is input like a case file: any file of it missing or malformed is a
    CaseError under --resume naming the file, never a crash halfway. `updater` gets its state."""
    work = steps.work
    meta = restore_records(work, g.n_u, updater, method)
    n = meta["iteration"]
    history = meta["history"]
    vtk_series = {k: [tuple(e) for e in v] for k, v in meta["vtk_series"].items()}
    warnings = meta["warnings"]
    iterates = [steps.read(fields.read_array, p.displacement(i), n, "", expected=g.n_u) for i in range(n + 1)]
    scalars = steps.read(fields.read_scalars, p.fluid_scalars(n - 1), n, "")
    unknowns = scalars.get(p.UNKNOWNS)
    if unknowns is None or unknowns < 0 or not unknowns.is_integer():
        raise CaseError("--resume", f"{work / p.fluid_scalars(n - 1)} has no count of unknowns")
    flow = steps.read(fields.read_binary_array, p.flow(n - 1), n, "", expected=int(scalars[p.UNKNOWNS]))
    if max(int(d.max(initial=0)) for d in g.fluid_dofs.values()) >= len(flow):
        raise CaseError("--resume", f"{work / p.flow(n - 1)} is shorter than the mesh's unknowns")
    vertices = steps.vertex_fields(g, flow, n - 1)
    return Restored(n, list(meta["changes"]), iterates, history, vtk_series, warnings,
                    FluidResult(flow, vertices, scalars))


def restore_records(work: Path, n_u: int, updater: coupling.Update, method: str) -> dict:
    """The records of work/checkpoint.npz, checked, and `updater` given its state: what a 2D or a
    3D run (fsi_cli/coupled3d.py) continues from; its iterates are the run's own work files."""
    npz = work / CHECKPOINT
    arrays = _checkpoint_file(npz)
    meta = _checkpoint_meta(arrays.pop(META, None), npz)
    state = _checkpoint_arrays(arrays, npz, n_u)
    try:
        updater.restore(state)
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise CaseError("--resume", f"{npz} does not hold the state of coupling method "
                                    f"{method!r} ({type(exc).__name__}: {exc})") from None
    return meta


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)


def _checkpoint_file(path: Path) -> dict[str, np.ndarray]:
    """The entries of checkpoint.npz, read bounded and without pickles."""
    try:
        data = files.read_bytes(path, files.FIELD_LIMIT)
    except FileNotFoundError:
        raise CaseError("--resume", f"{path} is missing (the checkpoint is incomplete)") from None
    except OSError as exc:
        raise CaseError("--resume", f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except Exception as exc:  # noqa: BLE001  (np.load of a damaged file raises from zipfile, pickle, format...)
        raise CaseError("--resume", f"{path} is not a checkpoint ({type(exc).__name__}: {exc})") from None


def _checkpoint_meta(entry, path: Path) -> dict:
    """The records of the checkpoint, checked to be what save writes (restore then cannot trip on it)."""
    def bad(what: str):
        return CaseError("--resume", f"{path}: {what} (the checkpoint is damaged)")

    if entry is None or entry.dtype != np.uint8 or entry.ndim != 1:
        raise bad("no records (an older fsi's checkpoint, or not fsi's)")
    try:
        meta = json.loads(entry.tobytes().decode("utf-8"))
    except (ValueError, RecursionError) as exc:
        raise bad(f"its records are not JSON ({type(exc).__name__})") from None
    if not isinstance(meta, dict):
        raise bad("not a JSON object")
    n = meta.get("iteration")
    if type(n) is not int or n < 1:
        raise bad("'iteration' is not a positive integer")
    changes, history = meta.get("changes"), meta.get("history")
    if not isinstance(changes, list) or len(changes) != n or not all(_number(c) for c in changes):
        raise bad(f"'changes' is not a list of {n} numbers")
    if not isinstance(history, list) or len(history) != n or not all(isinstance(r, dict) for r in history):
        raise bad(f"'history' is not a list of {n} rows")
    numeric_columns = set(row_columns())
    for row in history:
        for key, value in row.items():
            numeric = key in numeric_columns and key != "note"
            if not (value is None or isinstance(value, bool) or _number(value) or (isinstance(value, str) and not numeric)):
                raise bad(f"history value {key} = {value!r} is not a number")
    if not all(_number(history[-1].get(k)) for k in ("displacement_change", "convergence_measure")):
        raise bad("the last history row has no displacement_change and convergence_measure")
    series = meta.get("vtk_series")
    if not (isinstance(series, dict) and set(series) == {"fluid", "structure"} and all(
            isinstance(v, list) and all(isinstance(e, list) and len(e) == 2 and _number(e[0]) and isinstance(e[1], str)
                                        and re.fullmatch(r"[A-Za-z0-9_.-]+", e[1]) for e in v) for v in series.values())):
        raise bad("'vtk_series' is not two lists of [time, file name]")
    warnings = meta.get("warnings")
    if not isinstance(warnings, list) or not all(isinstance(w, str) for w in warnings):
        raise bad("'warnings' is not a list of strings")
    return meta


def _checkpoint_arrays(arrays: dict[str, np.ndarray], path: Path, n_u: int) -> dict[str, np.ndarray]:
    """The coupling method's state among the entries of checkpoint.npz."""
    state = {}
    for name, a in arrays.items():
        if not name.startswith("updater_") or a.dtype.kind != "f" or not np.all(np.isfinite(a)) \
                or not (a.shape == (1,) or (a.ndim in (1, 2) and a.shape[-1] == n_u)):
            raise CaseError("--resume", f"{path}: {name} is not a coupling state of this structure (damaged?)")
        state[name.removeprefix("updater_")] = a
    return state
