"""`fsi report`: one table of every run, sweep and study folder given, for batch jobs that ran
`fsi run` in a shell loop (`xargs -P 2`) and want no hand-written aggregation.

A folder is recognised by what fsi wrote in it: a run (run.json with fsi's mark and
summary.json), a sweep (manifest.json), a sweep-eps (sweep.json) or a study (study.json).
Each row is results.RESULT_COLUMNS, after the folder, its kind, the point and what it varied.

What a batch's index says is not believed: it only names the point folders, and each must be
inside the batch (no link on the way), carry fsi's mark, and hold a summary of the case its mark
names, with the values the index says it varied. A point folder that fails is left out with a
note; the row's results always come from the point's own summary. A run still going (its lock
held, or no summary yet) is a row with the status "running".
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import stat
from pathlib import Path

from . import files, protocol, runlock
from .errors import CaseError
from .escaping import csv_cell, markdown_cell, printable
from .results import RESULT_COLUMNS, SCHEMA_VERSION, result_row
from .case.checks import probe_columns
from .runner.folder import LOCK_FILE, read_marker

LEAD_COLUMNS = ["folder", "kind", "point"]
CASE = "\0case"  # a row's case while the table is made, never a column
IGNORED_CASE_KEYS = ("output.folder",)
FORMATS = ("csv", "json", "markdown")
RUNNING, NOT_RUN = "running", "not_run"
# a point folder as sweeps and studies name it, relative to the batch: at most two plain components
_COMPONENT = re.compile(r"[A-Za-z0-9][A-Za-z0-9._=+-]{0,254}")


def _json(path: Path):
    try:
        return files.read_json(path)
    except (OSError, ValueError, RecursionError):
        return None


class _Skip(Exception):
    """A point folder the report does not read from, and why."""


def _inside(batch: Path, name) -> Path:
    """`batch`/`name`, checked to be a folder of the batch reached without a link."""
    parts = name.split("/") if isinstance(name, str) else []
    if not 1 <= len(parts) <= 2 or not all(_COMPONENT.fullmatch(p) for p in parts):
        raise _Skip(f"{name!r} is not the name of a point folder of the batch")
    path = batch
    for part in parts:
        path = path / part
        try:
            mode = os.lstat(path).st_mode
        except FileNotFoundError:
            return batch.joinpath(*parts)  # never created: the point has not run
        except OSError as exc:
            raise _Skip(f"{path}: {exc.strerror}") from None
        if stat.S_ISLNK(mode) or not stat.S_ISDIR(mode):
            raise _Skip(f"{path} is {'a symbolic link' if stat.S_ISLNK(mode) else 'not a folder'}")
    if batch.resolve() not in path.resolve().parents:
        raise _Skip(f"{path} is outside the batch {batch}")
    return path


def _lookup(case, dotted: str):
    node = case
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _run_row(folder: Path, kind: str = "run", point: str = "", params: dict | None = None) -> dict:
    """The row of one run folder; _Skip when fsi did not write what it holds."""
    lead = {"folder": str(folder), "kind": kind, "point": point, **(params or {})}
    if not folder.exists():
        return {**lead, **result_row({"status": NOT_RUN})}
    marker = read_marker(folder)
    if marker is None:
        raise _Skip(f"{folder} holds no run.json written by fsi")
    case = marker.get("case")
    for key, value in (params or {}).items():
        # the index's values against the case the run started with, where both are numbers
        found = _lookup(case, key)
        if _number(value) and _number(found) and float(found) != float(value):
            raise _Skip(f"{folder}: the index says {key} = {value!r}, its run.json says {found!r}")
    if runlock.is_held(folder / LOCK_FILE):
        return {**lead, **result_row({"status": RUNNING}), CASE: case}
    path = folder / protocol.SUMMARY
    try:
        summary = files.read_json(path)
    except FileNotFoundError:
        return {**lead, **result_row({"status": RUNNING}), CASE: case}  # started, no summary yet
    except OSError as exc:
        raise _Skip(f"cannot read {path}: {exc.strerror or exc}") from None
    except (ValueError, RecursionError):
        raise _Skip(f"{path} is not JSON") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("status"), str):
        raise _Skip(f"{path} is not a run summary (no status)")
    if "case" in summary and summary["case"] != case:
        raise _Skip(f"{path} is not the summary of the case in its run.json")
    return {**lead, **result_row(summary), **_probe_cells(summary.get("probes")), CASE: case}


def _probe_cells(probes) -> dict:
    """A summary's probe values in history.csv's probe columns (a vector probe as _x and _y)."""
    out = {}
    for name, probe in (probes.items() if isinstance(probes, dict) else ()):
        if not (isinstance(probe, dict) and isinstance(name, str) and _COMPONENT.fullmatch(name)):
            continue
        value, columns = probe.get("value"), probe_columns(name, str(probe.get("field")))
        values = [value] if len(columns) == 1 else (value if isinstance(value, list) and len(value) == 2 else [None, None])
        out.update({c: v if _number(v) else None for c, v in zip(columns, values)})
    return out


def _leaves(node, prefix: str = ""):
    """(dotted key, value) of every value of a case as run.json holds it; an array of tables by its
    entries' names where they have them, a list of numbers as one value."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaves(value, f"{prefix}{key}.")
    elif isinstance(node, list) and node and all(isinstance(e, dict) for e in node):
        for i, entry in enumerate(node):
            name = entry.get("name")
            yield from _leaves(entry, f"{prefix}{name if isinstance(name, str) else i}.")
    else:
        yield prefix[:-1], json.dumps(node) if isinstance(node, list) else node


def _differing(cases: list) -> list[tuple[str, dict]]:
    """The case keys whose values differ between the runs (the one a batch of `fsi run` varied),
    with each run's value; the output folder, which always differs, is the folder column already."""
    flat = [dict(_leaves(c)) for c in cases]
    keys = dict.fromkeys(k for f in flat for k in f)
    return [(k, [f.get(k) for f in flat]) for k in keys
            if k not in IGNORED_CASE_KEYS and len({json.dumps(f.get(k)) for f in flat}) > 1]


def _batch_rows(folder: Path, entries: list, kind: str, notes: list[str], describe) -> list[dict]:
    out = []
    for entry in entries:
        try:
            if not isinstance(entry, dict):
                raise _Skip("an index entry is not an object")
            point, params = describe(entry)
            out.append(_run_row(_inside(folder, entry.get("folder")), kind, point, params))
        except _Skip as why:
            notes.append(printable(f"{folder}: left out: {why}"))
    return out


def _sweep_point(entry: dict) -> tuple[str, dict]:
    params = entry.get("params") if isinstance(entry.get("params"), dict) else {}
    label = entry.get("label")
    return (label if isinstance(label, str) else entry.get("folder", "")), params


def _sweep_eps_point(entry: dict) -> tuple[str, dict]:
    eps = entry.get("penalization.epsilon")
    return f"penalization.epsilon={eps}", {"penalization.epsilon": eps}


def _study_point(entry: dict) -> tuple[str, dict]:
    knob, level, value = entry.get("knob"), entry.get("level"), entry.get("value")
    return f"{knob}[{level}]={value}", {"knob": knob, "level": level, "value": value}


def rows_of(folder: Path, notes: list[str] | None = None) -> list[dict]:
    """The rows of one folder; a CaseError naming it when fsi wrote nothing there it can read.
    Point folders left out of a batch add a line to `notes`."""
    folder = Path(folder)
    notes = [] if notes is None else notes
    if not folder.is_dir():
        raise CaseError("DIR", f"{folder} is not a folder")
    manifest = _json(folder / "manifest.json")
    if isinstance(manifest, dict) and isinstance(manifest.get("points"), list):
        return _batch_rows(folder, manifest["points"], "sweep", notes, _sweep_point)
    for name, kind, describe in (("sweep.json", "sweep-eps", _sweep_eps_point), ("study.json", "study", _study_point)):
        index = _json(folder / name)
        if isinstance(index, dict) and isinstance(index.get("rows"), list):
            return _batch_rows(folder, index["rows"], kind, notes, describe)
    if read_marker(folder) is None:
        raise CaseError("DIR", f"{folder} holds no fsi run, sweep or study results (no run.json written by fsi, "
                               "manifest.json, sweep.json or study.json)")
    try:
        return [_run_row(folder)]
    except _Skip as why:
        raise CaseError("DIR", str(why)) from None


def collect(folders: list[Path], notes: list[str] | None = None) -> tuple[list[dict], list[str]]:
    """Rows of every folder, and the columns: the lead ones, every varied key (a batch's, and the
    case values that differ between the runs), the results, every probe. A path that is not a
    folder (a shell glob that also matched a file) is left out with a note."""
    notes = [] if notes is None else notes
    rows = []
    for folder in folders:
        if Path(folder).exists() and not Path(folder).is_dir():
            notes.append(printable(f"{folder}: left out: not a folder"))
            continue
        rows += rows_of(folder, notes)
    if not rows and folders:
        raise CaseError("FOLDERS", "none of them is a folder: " + ", ".join(printable(f) for f in folders[:3])
                        + (", ..." if len(folders) > 3 else ""))
    known = [r for r in rows if isinstance(r.get(CASE), dict)]  # a point not run yet has no case
    for key, values in _differing([r[CASE] for r in known]):
        for row, value in zip(known, values):
            row.setdefault(key, value)
    for row in rows:
        row.pop(CASE, None)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    probes = [k for k in keys if k.startswith("probe_") and k not in RESULT_COLUMNS]
    varied = [k for k in keys if k not in LEAD_COLUMNS and k not in RESULT_COLUMNS and k not in probes]
    return rows, LEAD_COLUMNS + varied + RESULT_COLUMNS + probes


def render(rows: list[dict], columns: list[str], fmt: str) -> str:
    if fmt == "json":
        return json.dumps({"schema_version": SCHEMA_VERSION, "columns": columns, "rows": rows}, indent=2)
    if fmt == "csv":
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        # printable too: the table may go to a terminal
        writer.writerow([csv_cell(printable(c)) for c in columns])
        writer.writerows([[csv_cell(printable(v) if isinstance(v, str) else v) for v in (r.get(c) for c in columns)]
                          for r in rows])
        return buf.getvalue()
    if fmt == "markdown":
        def short(v):
            return f"{v:.6g}" if isinstance(v, float) else markdown_cell(csv_cell(v) if not isinstance(v, str) else v)
        lines = ["| " + " | ".join(markdown_cell(c) for c in columns) + " |", "|" + "---|" * len(columns)]
        lines += ["| " + " | ".join(short(r.get(c)) for c in columns) + " |" for r in rows]
        return "\n".join(lines) + "\n"
    raise CaseError("--format", f"{fmt!r} is not one of {', '.join(FORMATS)}")
