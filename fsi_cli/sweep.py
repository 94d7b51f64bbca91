"""`fsi sweep-eps` (the paper's Table 1) and `fsi sweep` (a Cartesian product of case values): their
points, folder names and tables. Each names its points and writes its index in its own way; what
they share is the batch that runs the points (batch.py) and the result columns (results.py)."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from . import batch, files, output, protocol, runlock
from .runner import folder as run_folder
from .case import Case, parse_values, paths, with_overrides
from .results import RESULT_COLUMNS, SCHEMA_VERSION, result_row, worst_exit_code
from .errors import CaseError

# Table 1 of the paper (section 8): epsilon -> (||v|| in L2 of the deformed structure, ||v||/epsilon)
PAPER_TABLE_1 = {
    1e-3: (0.009443, 9.44397),
    5e-4: (0.004723, 9.44766),
    1e-4: (0.000949, 9.49400),
    5e-5: (0.000607, 12.1533),
}
EPS_KEY = "penalization.epsilon"
COLUMNS = [EPS_KEY, *RESULT_COLUMNS, "v_over_epsilon", "folder"]  # results.py: one layout for every table


@dataclass
class SweepResult:
    folder: Path
    rows: list[dict]
    reference: str | None

    @property
    def all_converged(self) -> bool:
        return all(r["converged"] for r in self.rows)

    @property
    def any_freefem_failure(self) -> bool:
        return any(r["status"] == "freefem_failed" for r in self.rows)


def parse_eps_list(text: str) -> list[float]:
    values = []
    for part in text.split(","):
        part = part.strip()
        try:
            value = float(part)
        except ValueError:
            raise CaseError("--eps", f"{part!r} is not a number") from None
        if not value > 0 or value != value or value == float("inf"):
            raise CaseError("--eps", f"{part!r}: epsilon must be a positive finite number")
        values.append(value)
    if not values:
        raise CaseError("--eps", "give at least one value")
    if len(set(values)) != len(values):
        raise CaseError("--eps", "a value is listed twice")
    batch.check_count(len(values), "--eps")
    return values


def point_folder(out: Path, eps: float) -> Path:
    # four digits name most epsilons exactly; one they do not gets all its digits, so that
    # two distinct values never share a folder
    short = f"{eps:.3e}"
    return out / f"eps_{short if float(short) == eps else repr(eps)}"


def paper_value(eps: float) -> tuple[float, float] | None:
    for key, value in PAPER_TABLE_1.items():
        if abs(key - eps) <= 1e-9 * key:
            return value
    return None


def sweep_eps(case: Case, eps_values: list[float], out: Path, *, jobs: int = 1, force: bool = False,
              progress: Callable[[dict], None] | None = None) -> SweepResult:
    if jobs < 1:
        raise CaseError("--jobs", "must be at least 1")
    out = Path(out)
    if not case.has_structure:
        raise CaseError("case", "a fluid-only scene has no penalization to sweep")
    points = [batch.Point(f"eps={eps:.2e}", with_overrides(case, "--eps", **{"penalization.epsilon": eps}), point_folder(out, eps))
              for eps in eps_values]
    if (out / "sweep.csv").exists() and not force:
        raise CaseError("--out", f"{out} holds another sweep; choose another folder or use --force")
    for p in points:
        if run_folder.holds_run(p.folder) and not force:
            raise CaseError("--out", f"{p.folder} holds another run; use --force")
    # the executor checked, then the folder made (a read-only or full disk is an I/O error naming it) and locked
    with batch.session(points, out, jobs) as backend, output.plotting_in_background():
        try:
            outcomes = batch.run_points(points, jobs=jobs, force=force, progress=progress,
                                        mesh_cache_dir=out / batch.MESH_CACHE, backend=backend)
        except batch.Interrupted as stop:  # index what finished, then let the interrupt end the command
            _eps_result(case, eps_values, stop.outcomes, out)
            raise
        return _eps_result(case, eps_values, outcomes, out)


def _eps_result(case: Case, eps_values: list[float], outcomes: list[batch.Outcome], out: Path) -> SweepResult:
    rows = []
    for eps, o in zip(eps_values, outcomes):
        s = o.summary
        row = {
            EPS_KEY: eps,
            **result_row({**s, "status": o.status}),
            "v_over_epsilon": s.get("v_structure_l2_over_epsilon"),
            "folder": os.path.relpath(o.point.folder, out),
        }
        if s.get("error"):
            row["error"] = s["error"]
        rows.append(row)
    reference = case.case.reference
    output.write_csv(out / "sweep.csv", rows, COLUMNS)
    files.write_json(out / "sweep.json", {"schema_version": SCHEMA_VERSION, "case": case.name, "reference": reference,
                                           "rows": rows})
    plot(out / "sweep.png", rows, reference == "paper-section-8")
    return SweepResult(out, rows, reference)


def plot(path: Path, rows: list[dict], with_paper: bool) -> None:
    pts = sorted((r[EPS_KEY], r["v_structure_l2"]) for r in rows if r["v_structure_l2"])
    fig, ax = output.new_figure((6, 4.5))
    if pts:
        ax.loglog(*zip(*pts), "o-", label="fsi")
    if with_paper:
        paper = sorted((e, v[0]) for e, v in PAPER_TABLE_1.items())
        ax.loglog(*zip(*paper), "s--", label="paper, Table 1")
    if len({e for e, _ in pts}) > 1:  # a reference line needs a range to span
        e0, v0 = pts[-1]
        xs = [pts[0][0], pts[-1][0]]
        # drawn at half the values: through them it would hide under a line of slope 1 (the usual case)
        ax.loglog(xs, [0.5 * v0 * x / e0 for x in xs], ":", color="gray", linewidth=2,
                  label="slope 1 (||v|| proportional to epsilon), for reference")
    ax.set_xlabel("penalization epsilon (m^3 s / kg: (1/eps) v is a force per volume)")
    # sqrt(int |v|^2 dx) over a plane region: (m/s) * m
    ax.set_ylabel("||v|| in L2 of the deformed structure (m^2/s)")
    ax.set_title("velocity left in the penalized structure against epsilon", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)  # the lines rise to the right: the upper left is free
    fig.tight_layout()
    output.save_figure(fig, path)


def table(result: SweepResult) -> str:
    paper = result.reference == "paper-section-8"
    head = f"{'epsilon':>10} {'||v||_L2(S)':>12} {'||v||/eps':>10} {'iter':>5} {'max|u| (m)':>11} {'seconds':>8} {'converged':>10}"
    if paper:
        head += f"  | {'paper ||v||':>11} {'paper ratio':>11}"
    lines = [head, "-" * len(head)]
    for r in result.rows:
        def f(v, fmt):
            return format(v, fmt) if v is not None else "-"
        line = (f"{r[EPS_KEY]:>10.2e} {f(r['v_structure_l2'], '12.6f'):>12} {f(r['v_over_epsilon'], '10.5f'):>10} "
                f"{f(r['iterations'], 'd'):>5} {f(r['max_displacement'], '11.5f'):>11} {f(r['seconds'], '8.1f'):>8} "
                f"{str(r['converged']).lower():>10}")
        if paper:
            ref = paper_value(r[EPS_KEY])
            line += f"  | {ref[0]:>11.6f} {ref[1]:>11.5f}" if ref else f"  | {'-':>11} {'-':>11}"
        lines.append(line)
    ratios = [r["v_over_epsilon"] for r in result.rows if r["v_over_epsilon"]]
    if len(ratios) > 1:
        spread = (max(ratios) - min(ratios)) / min(ratios)
        lines.append(f"||v||/eps varies by {100 * spread:.1f}% over the sweep")
    return "\n".join(lines)


# ------------------------------------------------------------------ fsi sweep
GRID_COLUMNS = [*RESULT_COLUMNS, "folder"]


def parse_grid_vary(text: str) -> tuple[str, list]:
    """--vary key.path=v1,v2,... with TOML values (numbers, booleans, quoted or bare strings, arrays):
    the one parser --set and study's --vary use too (case/assign.py)."""
    return parse_values(text, "--vary")


SLUG_CHARS = 24  # readable part of each value in a point's folder name
NAME_CHARS = 120  # a point's folder name at most (file systems allow 255 bytes)


def _canonical(value) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def _digest(value) -> str:
    return hashlib.sha256(_canonical(value).encode()).hexdigest()[:6]


def _slug(value, limit: int = SLUG_CHARS) -> str:
    """A readable, file-name-safe rendering of a value: [A-Za-z0-9._=+-] only, never '.' first."""
    text = value if isinstance(value, str) else _canonical(value)
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text)[:limit].strip("_.") or "x"


def point_name(params: dict) -> str:
    """A point's folder name: per varied key its readable slug and a hash of the exact key and
    value, so that values with the same slug ("50*2", "50/2") and the same value under two keys
    of one name (fluid.boundary.top.x, fluid.boundary.left.x) never share a folder."""
    name = "__".join(f"{_slug(k.split('.')[-1], 16)}={_slug(v)}-{_digest([k, v])}" for k, v in params.items())
    if len(name) > NAME_CHARS:  # many keys: a readable start, then a hash of the whole point
        name = name[: NAME_CHARS - 7].rstrip("_.=-") + "-" + _digest(sorted(params.items()))
    return name


def grid_points(case: Case, varies: list[tuple[str, list]], out: Path) -> list[batch.Point]:
    keys = [k for k, _ in varies]
    if len(set(keys)) != len(keys):
        raise CaseError("--vary", "a key is varied twice")
    batch.check_count(math.prod(len(values) for _, values in varies), "--vary")
    points = []
    # values the case reads as one (1e-3 and 0.001, 1 and 1.0) would run one point twice, in two folders
    read_as: list[dict[str, int]] = [{} for _ in varies]
    for combo in itertools.product(*[range(len(values)) for _, values in varies]):
        params = {key: values[j] for (key, values), j in zip(varies, combo)}
        label = ", ".join(f"{k}={v}" for k, v in params.items())
        point = batch.Point(label, with_overrides(case, "--vary", **params), out / point_name(params), params)
        dump = point.case.model_dump(mode="json")
        for i, ((key, values), j) in enumerate(zip(varies, combo)):
            value = paths.lookup(dump, key)
            seen = _canonical(params[key] if value is paths.MISSING else value)
            first = read_as[i].setdefault(seen, j)
            if first != j:
                raise CaseError("--vary", f"{key}: values {first + 1} and {j + 1} ({values[first]!r} and {values[j]!r}) "
                                          f"are the same value once read ({seen}): list each value once")
        points.append(point)
    names = [p.folder.name for p in points]
    if len(set(names)) != len(names):  # a 24-bit hash collision: improbable, but never two points in one folder
        raise CaseError("--vary", "two points would share a folder name; vary the values differently")
    return points


def sweep_grid(case: Case, varies: list[tuple[str, list]], out: Path, *, jobs: int = 1, force: bool = False,
               progress: Callable[[dict], None] | None = None) -> list[batch.Outcome]:
    """The Cartesian product of the varied values, one folder per point, resumable:
    points already finished with the same case are skipped, failed ones run again.
    The folder's index (manifest.json, sweep.csv) gathers every sweep run into it."""
    if jobs < 1:
        raise CaseError("--jobs", "must be at least 1")
    out = Path(out)
    points = grid_points(case, varies, out)
    _read_manifest(out)  # a damaged index is refused before anything runs, not found broken at the end
    with batch.session(points, out, jobs) as backend:
        return _run_grid(case, varies, points, out, jobs, force, progress, backend)


def _run_grid(case: Case, varies: list[tuple[str, list]], points: list[batch.Point], out: Path, jobs: int,
              force: bool, progress, backend) -> list[batch.Outcome]:
    interrupted = None
    last = [time.monotonic()]

    def index_so_far(finished: list[batch.Outcome]) -> None:
        # the index as results arrive, at most every INDEX_EVERY seconds: rewriting it for every point
        # of a 2000-point sweep would cost O(n^2); a point's own folder is complete before it counts
        if time.monotonic() - last[0] >= INDEX_EVERY:
            write_index(case, varies, finished, out)
            last[0] = time.monotonic()

    try:
        # --force means what it means on every command: this command's earlier results are replaced
        outcomes = batch.run_points(points, jobs=jobs, skip_finished=not force, force=force, progress=progress,
                                    mesh_cache_dir=out / batch.MESH_CACHE, on_outcome=index_so_far, backend=backend)
    except batch.Interrupted as stop:  # index what finished, then let the interrupt end the command
        outcomes, interrupted = stop.outcomes, stop
    write_index(case, varies, outcomes, out)
    if interrupted is not None:
        raise interrupted
    return outcomes


INDEX_EVERY = 10.0  # seconds between index writes while a sweep runs
MANIFEST_LOCK = "sweep.lock"  # two sweeps into one folder: one merges the index at a time
_POINT_FOLDER = re.compile(r"[A-Za-z0-9][A-Za-z0-9._=+-]{0,254}")


def _read_manifest(out: Path) -> list[dict]:
    """The index entries of earlier sweeps into `out` (none when there is no manifest)."""
    path = Path(out) / "manifest.json"
    if not path.exists():
        return []
    data = run_folder.read_json(path, "--out")
    entries = data.get("points") if isinstance(data, dict) else None
    if not isinstance(entries, list) or not all(
            isinstance(e, dict) and isinstance(e.get("folder"), str) and _POINT_FOLDER.fullmatch(e["folder"])
            and isinstance(e.get("params"), dict) for e in entries):
        raise CaseError("--out", f"{path} is not a sweep manifest written by fsi; move it away to index afresh")
    return entries


def _results(folder: Path) -> dict | None:
    """The summary of the run in `folder`, if fsi ran one there that got to write it."""
    if run_folder.read_marker(folder) is None:
        return None
    summary = batch.read_json_file(folder / protocol.SUMMARY)
    return summary if isinstance(summary, dict) and isinstance(summary.get("status"), str) else None


def _entry(params: dict, folder: str, summary: dict, skipped: bool, in_last_sweep: bool) -> dict:
    outcome = batch.Outcome(None, summary)  # its exit code depends on the summary alone
    return {
        "params": params,
        "label": ", ".join(f"{k}={v}" for k, v in params.items()),
        "folder": folder,
        "status": outcome.status,
        "exit_code": outcome.exit_code(),
        "skipped": skipped,
        "in_last_sweep": in_last_sweep,
        "summary": {k: v for k, v in summary.items() if k not in ("case", "files", "freefem")},
    }


def write_index(case: Case, varies: list[tuple[str, list]], outcomes: list[batch.Outcome], out: Path) -> dict:
    """Merge this sweep's points into manifest.json and write sweep.csv from the merged index.
    An earlier entry stays while its folder holds the results it indexes (refreshed from them);
    one whose folder this sweep ran again is replaced. Returns the manifest."""
    out = Path(out)
    new = [_entry(o.point.params, os.path.relpath(o.point.folder, out), o.summary, o.skipped, True) for o in outcomes]
    ran = {e["folder"] for e in new}
    with runlock.hold(out / MANIFEST_LOCK, "--out", wait=True):
        old_manifest = run_folder.read_json(out / "manifest.json", "--out") if (out / "manifest.json").exists() else {}
        kept = []
        for e in _read_manifest(out):
            summary = None if e["folder"] in ran else _results(out / e["folder"])
            if summary is not None:
                kept.append(_entry(e["params"], e["folder"], summary, bool(e.get("skipped")), False))
        entries = kept + new
        vary: dict[str, list] = {}
        old_vary = old_manifest.get("vary") if isinstance(old_manifest, dict) else None
        for key, values in list(old_vary.items() if isinstance(old_vary, dict) else []) + list(varies):
            known = vary.setdefault(key, [])
            listed = {_canonical(v) for v in known}
            known += [v for v in (values if isinstance(values, list) else []) if _canonical(v) not in listed]
        codes = {e["exit_code"] for e in entries}
        manifest = {
            "schema_version": SCHEMA_VERSION,
            "case": case.name,
            "vary": vary,
            "exit_code": worst_exit_code(codes),
            "not_converged": [e["label"] for e in entries if e["status"] != "converged"],
            "points": entries,
        }
        files.write_json(out / "manifest.json", manifest)
        keys = list(dict.fromkeys(k for e in entries for k in e["params"]))
        rows = [{**e["params"], **result_row({**e["summary"], "status": e["status"]}), "folder": e["folder"]}
                for e in entries]
        output.write_csv(out / "sweep.csv", rows, keys + GRID_COLUMNS)
    return manifest
