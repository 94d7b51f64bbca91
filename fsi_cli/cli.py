"""The command line. The only module that imports click: it parses arguments,
prints progress, and maps the core's typed errors to exit codes. One module by design
(each command a small body on the core's functions): keeping click here alone is worth more
than splitting it."""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

import click

from . import files, protocol
from .version import __version__
from .errors import (EXIT_BAD_INPUT, EXIT_FREEFEM, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_INVALID, EXIT_IO,
                     EXIT_NOT_CONVERGED, EXIT_OK, CaseError, FsiError, exit_codes, one_line)
from .escaping import printable
from .results import status_exit_code, worst_exit_code

# fsi's case models need no pydantic plugin, and looking for one reads the metadata of every
# installed package: 30 ms of every command's start. A user's own setting stands.
os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")

def _exit_help(**kwargs) -> str:
    """A command's "Exit codes:" epilog, from errors.py's one table of meanings."""
    import textwrap

    rows = [f"  {code:<4} " + "\n       ".join(textwrap.wrap(text, 80)) for code, text in exit_codes(**kwargs)]
    return "\b\nExit codes:\n" + "\n".join(rows) + "\n"


EXIT_CODES_HELP = _exit_help()
# commands that do not iterate (render, check, doctor) give fewer codes, 0 in their own words
TOOL_EXIT_CODES_HELP = _exit_help(
    only=[EXIT_OK, EXIT_BAD_INPUT, EXIT_FREEFEM, EXIT_IO, EXIT_INTERRUPTED, EXIT_INTERNAL], ok="the command succeeded",
    freefem="FreeFem++ missing or incomplete (render, doctor)")
# report's code is the worst status among the runs it lists (results.worst_exit_code)
REPORT_EXIT_CODES_HELP = _exit_help(
    ok="every run listed converged", not_converged="a listed run did not converge, or is still running or not run",
    freefem="a listed run failed in FreeFem++ (status freefem_failed)",
    io="a listed run could not write its results, or the table could not be written",
    invalid="a listed run converged but failed a validity check (converged_invalid)",
    interrupted="a listed run was interrupted, or the report was")


def _say(text: str, lines: bool = False) -> None:
    """One line on stderr (with `lines`, each of its lines), escaped: much of what fsi prints
    (warnings, statuses, notes) was read back from files anyone may have edited, and a newline in
    it must not forge a line of its own. A terminal that hung up takes no more lines."""
    text = "\n".join(printable(line) for line in str(text).split("\n")) if lines else printable(text)
    try:
        click.echo(text, err=True)
    except OSError:
        pass


def _err(message: str) -> None:
    # an error's message may end with the last lines of a FreeFem++ log
    _say(f"fsi: error: {message}", lines=True)


class _Context:
    def __init__(self, debug: bool):
        self.debug = debug


_SIGNALS = [0]  # Ctrl-C and SIGTERM received by the running command


def _terminate(signum, frame):
    # a batch system's SIGTERM, or the terminal closing (SIGHUP), stops the run like Ctrl-C: children
    # ended, summaries and the index written. Only the first signal raises: a second one raising inside that shutdown skipped the
    # index; later ones hurry it instead (the children killed again, no more waiting for running
    # points), and every wait of that shutdown is bounded, so it ends without SIGKILL.
    _SIGNALS[0] += 1
    if _SIGNALS[0] == 1:
        batch = sys.modules.get("fsi_cli.batch")
        if batch is not None:
            batch.interrupt()
        raise KeyboardInterrupt
    # in a thread: the interrupted code may hold the lock of the children's table
    threading.Thread(target=_hurry, daemon=True).start()


def _hurry() -> None:
    batch = sys.modules.get("fsi_cli.batch")
    if batch is not None:
        batch.hurry()
    freefem = sys.modules.get("fsi_cli.freefem")
    if freefem is not None:
        freefem.stop_children()


def _guard(ctx: click.Context, func, *args, as_json: bool = False, **kwargs):
    """Run a command body; turn the core's errors into a message and an exit code. With
    `as_json` the error is also one JSON object on stdout, for a batch script to read."""
    debug = ctx.find_object(_Context).debug if ctx.find_object(_Context) else False
    main = threading.current_thread() is threading.main_thread()
    previous = {}
    if main:
        _SIGNALS[0] = 0
        watched = [signal.SIGTERM, signal.SIGINT]
        if signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN:  # under nohup a hang-up is to be ignored
            watched.append(signal.SIGHUP)
        previous = {sig: signal.signal(sig, _terminate) for sig in watched}
    try:
        return _guarded(ctx, debug, func, *args, as_json=as_json, **kwargs)
    finally:
        if main:
            # once the command has ended on a signal, later ones are ignored: Python's exit puts the
            # default actions back, under which one more SIGTERM turned exit 130 into 143
            for sig, handler in previous.items():
                signal.signal(sig, signal.SIG_IGN if _SIGNALS[0] else handler)


def _guarded(ctx: click.Context, debug: bool, func, *args, as_json: bool = False, **kwargs):
    try:
        return _closing_displays(func, *args, **kwargs)
    except FsiError as exc:
        if debug:
            traceback.print_exc()
        problems = getattr(exc, "problems", None)
        if problems:  # a case's every problem, each its own error line
            for key, reason in problems:
                _err(exc.line(key, reason))
        else:
            _err(str(exc))
        if as_json:
            _json_error(exc.exit_code, getattr(exc, "key", None), getattr(exc, "reason", str(exc).splitlines()[0]),
                        getattr(exc, "source", None), problems)
        ctx.exit(exc.exit_code)
    except BrokenPipeError:  # `fsi check | head`: the reader left, nothing is wrong
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        ctx.exit(141)
    except KeyboardInterrupt as exc:
        folder = getattr(exc, "resume_folder", None)
        _err("interrupted" + (f"; continue with: fsi run --resume {folder}" if folder else ""))
        if as_json:
            _json_error(EXIT_INTERRUPTED, None, "interrupted")
        ctx.exit(EXIT_INTERRUPTED)
    except click.exceptions.Exit:
        raise
    except Exception as exc:  # a bug of ours: say so briefly unless --debug
        if debug:
            traceback.print_exc()
        _err(f"internal error: {type(exc).__name__}: {one_line(exc)} (rerun with --debug for the traceback)")
        if as_json:
            _json_error(EXIT_INTERNAL, None, f"internal error: {type(exc).__name__}: {one_line(exc)}")
        ctx.exit(EXIT_INTERNAL)


class _Interrupted(KeyboardInterrupt):
    """An interrupted run, with the folder to resume it from."""

    def __init__(self, folder: Path):
        super().__init__()
        self.resume_folder = folder


@contextlib.contextmanager
def _resumable(folder: Path):
    try:
        yield
    except KeyboardInterrupt:
        # only a run that left a checkpoint or a summary can go on; a refused folder cannot
        if (folder / protocol.RUN_MARK).is_file():
            raise _Interrupted(folder) from None
        raise


def _json_error(code: int, key: str | None, reason: str, source: str | None = None,
                problems: list | None = None) -> None:
    """The error as one JSON object on stdout; `problems` lists every problem found, the first
    one (key, reason) included, so a script needs to read only the list."""
    from .results import SCHEMA_VERSION

    problems = problems or [(key, reason)]
    try:
        click.echo(json.dumps({"schema_version": SCHEMA_VERSION, "status": "error", "exit_code": code, "key": key,
                               "reason": reason, "source": source,
                               "problems": [{"key": k, "reason": r} for k, r in problems]}))
    except OSError:  # the terminal hung up (SIGHUP): the exit code still tells
        pass


def _closing_displays(func, *args, **kwargs):
    try:
        return func(*args, **kwargs)
    finally:
        while _DISPLAYS:
            _DISPLAYS.pop().close()


def _load(case_path: str | None, force: bool = False, assignments: tuple[str, ...] = (), three_d: bool = False):
    from . import case as case_mod
    from .resources import default_case_path

    case = case_mod.load(Path(case_path) if case_path else default_case_path())
    if assignments:
        case = case_mod.with_overrides(case, **dict(case_mod.parse_assignment(a) for a in assignments))
    if getattr(case, "dimension", 2) == 3 and not three_d:
        raise CaseError("geometry.fluid.origin", "a 3D case runs with fsi run and fsi check (this command is 2D only yet)",
                        case_path)
    case_mod.check_size(case, force=force)
    return case


_SET_HELP = ("Override a case value: --set penalization.epsilon=1e-4; an array's entry by name or index: "
             "--set geometry.holes.cylinder.mesh_size=0.002, geometry.holes.0.mesh_size or geometry.holes[0].mesh_size "
             "(repeatable; validated like the file).")


def _progress_printer(quiet: bool):
    def show(event: dict) -> None:
        if quiet:
            return
        kind = event["event"]
        if kind == "start":
            _say(f"fsi: case {event['case']} -> {event['folder']}")
        elif kind == "meshes" and "fluid_tetrahedra" in event:
            _say(f"mesh: fluid {_fmt(event['fluid_tetrahedra'], 'd')} tetrahedra (gmsh)")
        elif kind == "meshes":
            _say(f"meshes: fluid {_fmt(event.get('fluid_triangles'), 'd')} triangles, "
                 f"structure {_fmt(event.get('structure_triangles'), 'd')} triangles")
        elif kind == "iteration":
            # a rejected iterate (inverted elements, left the box) is reported before its row is
            # timed, and a failed fluid step leaves its columns empty: any number may be None
            f = lambda key, spec: _fmt(event.get(key), spec)  # noqa: E731
            # the measure the stopping test compares with the tolerance, by its name
            measure = event.get("measure", "absolute")
            tested = f"{measure} change {f('convergence_measure', '.3e')} (tol {f('tolerance', '.1e')})"
            if measure != "absolute":
                tested += f", absolute {f('displacement_change', '.3e')}"
            _say(
                f"iter {f('iteration', '3d')}  {tested}"
                f"  max|u| {f('max_displacement', '.5g')} m  ||v||_S {f('v_structure_l2', '.4e')}"
                f"{_newton_part(event)}  {f('elapsed_seconds', '7.1f')} s" + (f"  ({event['note']})" if event.get("note") else ""),
            )
        elif kind == "newton":
            # a long Newton, step by step while it runs (a quick one shows only in its iteration's line)
            which = "Newton" if event["step"] == "fluid" else "structure Newton"
            _say(f"  iteration {event['iteration']}: {which} {event['newton']}: residual {event['residual']:.2e}, "
                 f"update {event['update']:.2e}")
        elif kind == "single":
            _say(f"single pass ({event['note'].removeprefix('single pass: ')})")
        elif kind == "resumed":
            _say(f"resuming after iteration {event['iteration']}")
        elif kind == "stopped":
            # a diagnosis names its figures and what to try, clause by clause: a line each, none cut short
            _say(f"stopped at iteration {event['iteration']}: {event['status']}: "
                 + str(event["diagnosis"]).replace("; ", "\n  "), lines=True)
        elif kind in ("batch_start", "point_submitted", "point"):
            batch.update(event)
    batch = BatchDisplay(quiet)
    _DISPLAYS.append(batch)
    return show


def _newton_part(event: dict) -> str:
    """The inner Newton iterations of an iteration's steps: how many, and the last residual."""
    out = ""
    for prefix, name in (("newton", "Newton"), ("structure_newton", "structure Newton")):
        n = event.get(f"{prefix}_iterations")
        if n:
            out += f"  {name} {n} (residual {_fmt(event.get(f'{prefix}_residual'), '.1e')})"
    if event.get("newton_continuation") is not None:
        out += f", continuation to {event['newton_continuation']:.3g} of the inflow"
    return out


_DISPLAYS: list = []  # live displays of this process, stopped by _guard whatever ends the command


class BatchDisplay:
    """Progress of a sweep or a study: points converged, skipped (finished by an earlier run),
    failed, running and queued, elapsed time, an ETA from each point's estimated work, and where
    each running point is (batch.point_state: read from its folder, so it works wherever the
    points run: threads, Dask workers, Slurm jobs, as long as the folder is shared). A live display
    on a terminal; on a batch log, one plain line per finished point."""

    def __init__(self, quiet: bool):
        self.quiet, self.total, self.slots, self.start = quiet, 0, 1, time.monotonic()
        self.since = time.time()
        self.submitted: dict[str, dict] = {}
        self.finished: dict[str, dict] = {}
        self.first_seen: dict[str, float] = {}  # when each point was first seen running (monotonic)
        self.live = None

    def update(self, event: dict) -> None:
        kind = event["event"]
        if kind == "batch_start":
            self.total, self.start = event["total"], time.monotonic()
            self.slots = max(int(event.get("slots") or 1), 1)
            # a second back: a run.json written as the batch starts, on a file server whose clock
            # lags this one by a little, still counts as this batch's
            self.since = time.time() - 1.0
            if not self.quiet and sys.stderr.isatty():
                from rich.console import Console
                from rich.live import Live

                self.live = Live(self._render(), console=Console(stderr=True), refresh_per_second=2,
                                 get_renderable=self._render, transient=False)
                self.live.start()
        elif kind == "point_submitted":
            self.submitted[event["label"]] = event
        elif kind == "point":
            self.finished[event["label"]] = event
            if self.live is None and not self.quiet:
                state = ("already done, " if event.get("skipped") else "") + event["status"]
                _say(f"{self._counts()}  {event['label']}: {state}"
                     + (f", {event['seconds']:.1f} s" if event.get("seconds") is not None and not event.get("skipped")
                        else ""))
            if len(self.finished) >= self.total:
                self.close()

    def _counts(self, running: list | None = None) -> str:
        from . import batch

        running = self._running() if running is None else running
        done = [e for e in self.finished.values() if not e.get("skipped")]
        skipped = len(self.finished) - len(done)
        converged = sum(1 for e in done if e["status"] == "converged")
        queued = self.total - len(self.finished) - len(running)
        elapsed = time.monotonic() - self.start
        eta = batch.eta_seconds(self._rate(), self._remaining(running), self.slots)
        return (f"[{len(self.finished)}/{self.total} finished: {converged} converged, {len(done) - converged} not, "
                f"{skipped} skipped; {len(running)} running, {max(queued, 0)} queued] "
                f"elapsed {elapsed:.0f} s, ETA {'-' if eta is None else f'{eta:.0f} s'}")

    def _rate(self) -> float | None:
        """Seconds per unit of estimated work, over the points this batch ran to an end."""
        seconds = work = 0.0
        for label, e in self.finished.items():
            w = self.submitted.get(label, {}).get("work")
            if e.get("skipped") or e.get("seconds") is None or not w:
                continue
            seconds, work = seconds + e["seconds"], work + w
        return seconds / work if work > 0 else None

    def _remaining(self, running: list) -> list[float]:
        rate, now = self._rate() or 0.0, time.monotonic()
        busy = {label for label, _ in running}
        out = []
        for label, w in self.submitted.items():
            if label in self.finished:
                continue
            estimate = rate * (w.get("work") or 0.0)
            out.append(max(estimate - (now - self.first_seen[label]), 0.0) if label in busy else estimate)
        # points not handed out yet (the window is bounded): the mean work of the known ones
        unknown = self.total - len(self.finished) - len(out)
        if unknown > 0 and self.submitted:
            mean = sum(w.get("work") or 0.0 for w in self.submitted.values()) / len(self.submitted)
            out += [rate * mean] * unknown
        return out

    def _running(self) -> list[tuple[str, dict]]:
        from . import batch

        out = []
        for label, w in self.submitted.items():
            if label in self.finished:
                continue
            state = batch.point_state(w, self.since)
            if state is None:
                continue  # queued, or finished before this batch and about to be skipped
            self.first_seen.setdefault(label, time.monotonic())
            out.append((label, state))
        return out

    @staticmethod
    def _where(state: dict) -> str:
        n = state["iterations"]
        if state["phase"] == "meshing":
            return "meshing"
        if state["phase"] == "finishing":
            return f"{n} iteration{'s' if n != 1 else ''} done, writing results"
        newton = f" (Newton {state['newton_iterations']} at the last)" if state.get("newton_iterations") else ""
        return f"iteration {n + 1} running{newton}"

    def lines(self) -> list[str]:
        """What the live display shows on a terminal: the counts, then where each running point is."""
        running = self._running()
        return [self._counts(running)] + [printable(f"  {label}: {self._where(st)}") for label, st in running]

    def _render(self):
        from rich.text import Text

        return Text("\n".join(self.lines()))

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
            self.live = None


_EXECUTOR_HELP = ("Where the points run: threads of this process; dask (a LocalCluster of --jobs workers, "
                  "or the cluster at --scheduler); slurm (Dask workers as Slurm jobs, see [run.slurm]). See docs/cluster.md.")


def _executor_options(func):
    """--executor and --scheduler, shared by every batch command."""
    func = click.option("--scheduler", metavar="tcp://HOST:PORT",
                        help="With --executor dask: the scheduler of an existing Dask cluster.")(func)
    return click.option("--executor", "executor", default="threads", show_default=True,
                        type=click.Choice(["threads", "dask", "slurm"]), help=_EXECUTOR_HELP)(func)


def _executor_spec(case, executor: str, scheduler: str | None):
    """The executor asked for, checked before anything runs; Slurm's settings come from the case."""
    from . import executors

    slurm = case.run.slurm.model_dump() if case.run.slurm is not None else None
    return executors.parse_spec(executor, scheduler, slurm)


def _folder(ctx: click.Context, param, value):
    """--out: a folder name, never empty (an empty one would quietly mean the default folder)."""
    if value is not None and not str(value).strip():
        raise click.BadParameter("is empty: give a folder")
    return value


def _set_debug(ctx: click.Context, param, value: bool) -> None:
    if value and ctx.find_object(_Context) is not None:
        ctx.find_object(_Context).debug = True


def _complete_keys(ctx, param, incomplete: str):
    """Shell completion of --set and --vary: the keys of the case given (or of the default case),
    entries of its tables by their names, and the choices of a key with a fixed set of values
    (fsi_cli/completion.py)."""
    from . import completion
    from .case import schema

    data: dict = {}
    case_file = (getattr(ctx, "params", None) or {}).get("case_file") or _typed_case_file(ctx)
    try:  # completion must never fail: an unreadable or broken file offers the schema's keys only
        import stat
        import tomllib

        from .case import MAX_CASE_BYTES
        from .resources import default_case_path

        path = Path(case_file) if case_file else default_case_path()
        info = path.stat()
        if not stat.S_ISREG(info.st_mode) or info.st_size > MAX_CASE_BYTES:  # a FIFO would hang the shell
            raise ValueError(path)
        data = tomllib.loads(path.read_text())
    except Exception:
        pass
    many = getattr(param, "name", None) == "varies"
    return completion.complete(schema.Case, data if isinstance(data, dict) else {}, incomplete, many=many)


def _typed_case_file(ctx) -> str | None:
    """The CASE_FILE on the line being completed. click parses that line up to the option whose
    value is being completed, finds it without its value and drops the arguments before it, so
    the line is read again from the shell's words without that last option."""
    try:
        from click.shell_completion import split_arg_string

        words = split_arg_string(os.environ.get("COMP_WORDS", ""))
        cword = int(os.environ.get("COMP_CWORD", len(words)))
        words = words[:cword]
        if ctx is None or ctx.info_name not in words:
            return None
        rest = words[words.index(ctx.info_name) + 1:]
        if rest and rest[-1].startswith("-"):
            rest = rest[:-1]
        sub = ctx.command.make_context(ctx.info_name, rest, resilient_parsing=True)
        return sub.params.get("case_file")
    except Exception:  # completion never fails
        return None


# The options every command shares mean the same everywhere: --out is the folder the command
# writes, --force lifts the mesh-size limit and lets the command replace its own earlier results,
# --jobs 1..64, --json puts the results (or the error) on stdout as JSON, --debug shows tracebacks.
DEBUG = click.option("--debug", is_flag=True, expose_value=False, callback=_set_debug, is_eager=True,
                     help="Show tracebacks of errors (also accepted before the command).")
JSON = click.option("--json", "as_json", is_flag=True, help="Print the results, or the error, as JSON on stdout.")
SET = click.option("--set", "assignments", multiple=True, metavar="KEY=VALUE", help=_SET_HELP,
                   shell_complete=_complete_keys)
JOBS = click.option("--jobs", default=1, show_default=True, type=click.IntRange(1, 64), help="Runs at once.")
QUIET = click.option("--quiet", is_flag=True, help="Print only the results.")


ACCEPT_INVALID = click.option(
    "--accept-invalid", is_flag=True,
    help="Exit 0 for runs that converged but failed a validity check (status converged_invalid).")


def _batch_options(out_help: str, jobs_help: str, force_help: str, quiet_help: str):
    """The options that study and sweep share."""
    options = [
        click.option("--out", "out", required=True, type=click.Path(file_okay=False), callback=_folder, help=out_help),
        click.option("--jobs", default=1, show_default=True, type=click.IntRange(1, 64), help=jobs_help),
        click.option("--force", is_flag=True, help=force_help),
        click.option("--quiet", is_flag=True, help=quiet_help),
        SET, JSON, DEBUG, ACCEPT_INVALID,
        _executor_options,
        click.pass_context,
    ]

    def wrap(func):
        for option in reversed(options):
            func = option(func)
        return func
    return wrap


def _fmt(value, spec: str) -> str:
    """`value` formatted, or '-' as wide as the spec asks when it is None."""
    if value is None:
        width = "".join(itertools.takewhile(str.isdigit, spec.lstrip("<>^=")))
        return "-".rjust(int(width or 0))
    return format(value, spec)


def _final_line(result) -> str:
    s = result.summary
    if s.get("dimension") == 3:
        return _final_line_3d(result)
    single = s["scene"]["steps"]["coupling"] == "skipped"
    done = ("done in a single pass (" + ", ".join(f"{k} {v}" for k, v in s["scene"]["steps"].items()) + ")"
            if single else f"converged in {s['iterations']} iterations")
    if s["converged"]:
        state = done
    elif s["status"] == "converged_invalid":
        bad = [c["name"] for c in s["validity"] if c["verdict"] == "fail"]
        state = f"{done} but NOT VALID (failed: {', '.join(bad)})"
    elif s["status"] == "not_converged":
        state = f"NOT converged after {s['iterations']} iterations"
    else:
        state = f"STOPPED ({s['status']}) at iteration {s['stopped_at_iteration']}, last good iterate {s['iterations']}"
    return (f"{state}: max displacement {_fmt(s['max_displacement'], '.4g')} m, "
            f"||v||_L2(S) {_fmt(s['v_structure_l2'], '.4e')}, last change {_fmt(s['displacement_change'], '.3e')}, "
            f"{s['seconds']:.1f} s; results in {result.folder}/ (summary.json)")


def _final_line_3d(result) -> str:
    s = result.summary
    if "max_displacement" in s:  # a structure: Algorithm 1 in 3D (fsi_cli/coupled3d.py)
        finished = ("done in a single pass (the fluid at rest)" if s["scene"]["steps"]["coupling"] == "skipped"
                    else f"converged in {s['iterations']} iterations")
        bad = [c["name"] for c in s.get("validity", []) if c["verdict"] == "fail"]
        done = (finished if s["converged"]
                else f"{finished} but NOT VALID (failed: {', '.join(bad)})" if s["status"] == "converged_invalid"
                else f"NOT converged after {s['iterations']} iterations" if s["status"] == "not_converged"
                else f"STOPPED ({s['status']}) after iteration {s['iterations']}")
        drag = (s["forces"].get("structure") or {}).get("drag")
        return (f"{done}: max displacement {_fmt(s['max_displacement'], '.4g')} m, force on the structure "
                f"{_fmt(drag, '.6g')} N along x, {s['seconds']:.1f} s; results in {result.folder}/ (summary.json)")
    state = "done in a single pass (mesh, fluid)" if s["converged"] else f"STOPPED ({s['status']})"
    forces = "; ".join(f"force on {name} ({_fmt(f['drag'], '.6g')}, {_fmt(f['lift'], '.6g')}, {_fmt(f['side'], '.6g')}) N"
                       for name, f in s["forces"].items())
    mesh = s.get("mesh") or {}
    return (f"{state}: {_fmt(mesh.get('tetrahedra'), 'd')} tetrahedra, {_fmt(mesh.get('unknowns'), 'd')} unknowns"
            + (f"; {forces}" if forces else "") + f", {s['seconds']:.1f} s; results in {result.folder}/ (summary.json)")


class _Group(click.Group):
    """click's usage errors as one `fsi: error:` line, like every other error (a batch log greps
    for one prefix), with the hint to --help on the same line."""

    def format_commands(self, ctx, formatter) -> None:
        # click cuts each summary to the terminal's width with "..."; the summaries are one short
        # sentence each, so they are shown whole (wrapped) instead
        rows = [(name, self.get_command(ctx, name).get_short_help_str(limit=300)) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def main(self, args=None, *rest, **kwargs):
        kwargs["standalone_mode"] = False
        args = list(sys.argv[1:] if args is None else args)
        try:
            code = super().main(args, *rest, **kwargs)
        except click.UsageError as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":  # plain `fsi`: the help, as before
                click.echo(exc.ctx.get_help())
                raise SystemExit(0) from None
            command = exc.ctx.command_path if exc.ctx else "fsi"
            _err(f"{one_line(exc.format_message())} (see: {command} --help)")
            if _json_asked(args, exc.ctx):
                _json_error(exc.exit_code, _usage_key(exc), one_line(exc.format_message()))
            raise SystemExit(exc.exit_code) from None
        except click.ClickException as exc:
            _err(one_line(exc.format_message()))
            if _json_asked(args, getattr(exc, "ctx", None)):
                _json_error(exc.exit_code, None, one_line(exc.format_message()))
            raise SystemExit(exc.exit_code) from None
        except click.exceptions.Abort:
            _err("interrupted")
            if _json_asked(args, None):
                _json_error(EXIT_INTERRUPTED, None, "interrupted")
            raise SystemExit(EXIT_INTERRUPTED) from None
        except click.exceptions.Exit as exc:
            raise SystemExit(exc.exit_code) from None
        # without standalone mode click returns ctx.exit()'s code instead of exiting with it
        raise SystemExit(code if isinstance(code, int) else 0)


def _json_asked(args: list[str], ctx) -> bool:
    """Whether the command line asks for JSON (--json, or report's --format json): a usage error is
    found while the line is parsed, before any option has a value, so the words are read as given."""
    words = list(itertools.takewhile(lambda w: w != "--", args))
    formats = [w.split("=", 1)[1] for w in words if w.startswith("--format=")]
    formats += [b for a, b in zip(words, words[1:]) if a == "--format"]
    asked = ({"--json"} if "--json" in words else set()) | ({"--format"} if "json" in formats else set())
    # the command the line names, whether or not click got as far as its context
    names = [w for w in words if w in main.commands]
    command = main.commands.get(names[0]) if names else (ctx.command if ctx is not None else None)
    return command is not None and any(o in asked for p in command.params for o in p.opts)


def _usage_key(exc: click.UsageError) -> str | None:
    """The option a usage error is about (--jobs, --bogus), for the JSON error's key."""
    param = getattr(exc, "param", None)
    if param is not None:
        return (param.opts or [param.name])[0] if getattr(param, "opts", None) else param.name
    return getattr(exc, "option_name", None)


@click.group(cls=_Group, epilog=EXIT_CODES_HELP,
             context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 110})
@click.version_option(__version__, prog_name="fsi")
@click.option("--debug", is_flag=True, help="Show tracebacks of errors.")
@click.pass_context
def main(ctx: click.Context, debug: bool) -> None:
    """Steady fluid-structure interaction: a Stokes fluid penalized in a fictitious
    domain, a linear elastic structure, and the partitioned fixed point of
    Algorithm 1, driving FreeFem++.

    With no case file, commands use the embedded default case, the paper's tall
    building (section 8).
    """
    ctx.obj = _Context(debug)


@main.command(epilog=EXIT_CODES_HELP)
@click.argument("case_file", required=False, type=click.Path(dir_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), callback=_folder, help="Run folder (default: the case's output.folder).")
@click.option("--force", is_flag=True, help="Replace a previous run in the folder; lift the mesh-size limit.")
@click.option("--quiet", is_flag=True, help="Print only the final line.")
@JSON
@SET
@DEBUG
@click.option("--resume", "resume_dir", type=click.Path(file_okay=False), metavar="DIR",
              help="Continue the interrupted or failed run in DIR from its last complete iteration.")
@ACCEPT_INVALID
@click.pass_context
def run(ctx, case_file, out, force, quiet, as_json, assignments, resume_dir, accept_invalid):
    """Run CASE_FILE (default: the paper's tall building) to convergence."""

    def body():
        from . import pipeline

        progress = _progress_printer(quiet or as_json)
        if resume_dir:
            if case_file or out or assignments:
                raise CaseError("--resume", "takes the case from the run folder: give no CASE_FILE, --out or --set")
            folder = Path(resume_dir)
            with _resumable(folder):
                result = pipeline.resume(folder, progress=progress)
        else:
            case = _load(case_file, force, assignments, three_d=True)
            folder = Path(out) if out else case.output_folder()
            if not quiet and not as_json:
                for c in case.choices:
                    click.echo(f"chosen: {c.line()}", err=True)
            with _resumable(folder):
                result = pipeline.run(case, folder, force=force, progress=progress)
        s = result.summary
        for w in s["warnings"]:
            _say(f"fsi: warning: {w}")
        balance = s.get("force_balance")
        if balance and not quiet and not as_json:
            f, load, held = (", ".join(f"{c:.6g}" for c in balance[k])
                             for k in ("fluid_on_structure", "applied_to_structure", "held_by_supports"))
            unit = "N" if len(balance["fluid_on_structure"]) == 3 else "N/m"
            click.echo(f"force balance: fluid on the structure ({f}) {unit} = applied ({load}) + held by the supports "
                       f"({held}); mismatch {balance['relative_mismatch']:.1e}", err=True)
        checks = s.get("validity") or []
        if checks and not quiet and not as_json and all(c["verdict"] == "pass" for c in checks):
            click.echo(f"validity: {len(checks)} checks passed ({', '.join(c['name'] for c in checks)})", err=True)
        if as_json:
            click.echo(json.dumps(s, indent=2))
        else:
            click.echo(printable(_final_line(result)))
        ctx.exit(status_exit_code(s["status"], accept_invalid))

    _guard(ctx, body, as_json=as_json)


@main.command(epilog=TOOL_EXIT_CODES_HELP)
@click.argument("case_file", required=False, type=click.Path(dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), callback=_folder, help="Folder for the scripts.")
@SET
@DEBUG
@click.pass_context
def render(ctx, case_file, out, assignments):
    """Write the FreeFEM scripts of CASE_FILE without running them."""

    def body():
        from . import freefem, templates

        case = _load(case_file, assignments=assignments)
        ff = freefem.locate()
        rendered = templates.render(case, ff.plugin_dir or "")
        by_hand = templates.render_by_hand(case, ff.executable, ff.plugin_dir or "")
        templates.prepare_render_folder(Path(out))
        paths = templates.write(rendered, Path(out))
        templates.write_input_meshes(case, Path(out))
        for name, text in by_hand.items():
            paths[name] = templates.write_file(Path(out) / name, text, executable=name.endswith(".sh"))
        for p in paths.values():
            click.echo(str(p))
        click.echo(f"run Algorithm 1 by hand (plain fixed point, files written beside the scripts): sh {Path(out) / 'run.sh'}",
                   err=True)

    _guard(ctx, body)


@main.command(epilog=TOOL_EXIT_CODES_HELP)
@click.argument("case_file", required=False, type=click.Path(dir_okay=False))
@SET
@DEBUG
@click.option("--json", "as_json", is_flag=True, help="Print the resolved case, the estimates and the plan as JSON.")
@click.option("--toml", "as_toml", is_flag=True, help="Print the resolved case as a case file `fsi run` accepts back.")
@click.pass_context
def check(ctx, case_file, assignments, as_json, as_toml):
    """Validate CASE_FILE; print what it asks for, the mesh sizes and the memory it will take."""

    def body():
        from . import case as case_mod
        from .scene import plan

        if as_json and as_toml:
            raise CaseError("--toml", "give --json or --toml, not both")
        from .validity import Outcome, evaluate

        case = _load(case_file, force=True, assignments=assignments, three_d=True)
        if getattr(case, "dimension", 2) == 3:
            return _check_3d(case, as_json, as_toml)
        fb, sb = case.geometry.fluid, case.geometry.structure
        est = case_mod.estimate(case)
        the_plan = plan(case)
        est["scene"] = the_plan.as_dict()
        # what can be judged before the run (the mesh against the structure, epsilon); the rest after it
        before = [c for c in evaluate(Outcome(case, the_plan, {})) if c.verdict != "pass"]
        size_note = _size_note(case)
        if as_json:
            from .results import SCHEMA_VERSION

            click.echo(json.dumps({"schema_version": SCHEMA_VERSION, "status": "valid", "case": case.model_dump(mode="json"),
                                   "choices": [c.as_dict() for c in case.choices],
                                   "validity_before_run": [c.as_dict() for c in before],
                                   "estimate": est, "warnings": case.warnings() + ([size_note] if size_note else [])},
                                  indent=2))
            return
        if as_toml:
            click.echo(case_mod.to_toml(case), nl=False)
            return
        nx, ny = fb.segments()
        click.echo(f"case {case.name}: valid" + (f" ({case.case.title})" if case.case.title else ""))
        click.echo(f"fluid mesh: {nx} x {ny} boundary segments, about {est['fluid_triangles']:,} triangles, "
                   f"{est['fluid_unknowns']:,} unknowns")
        if sb is not None:
            shape = f"a {sb.shape}" if sb.shape != "rectangle" else f"{sb.divisions()[0]} x {sb.divisions()[1]} squares"
            click.echo(f"structure mesh: {shape}, about {est['structure_triangles']} triangles")
        click.echo("effects: " + (", ".join(est["scene"]["effects"]) or "none") + "; steps: "
                   + ", ".join(f"{k} {v}" for k, v in est["scene"]["steps"].items()))
        click.echo(f"memory: about {est['memory_mb']:,} MB per FreeFem++ fluid step")
        for c in case.choices:
            click.echo(f"chosen: {c.line()}")
        for c in before:
            click.echo(f"fsi: warning: {c.line()} (judged before the run)", err=True)
        for w in case.warnings() + ([size_note] if size_note else []):
            click.echo(f"fsi: warning: {w}", err=True)

    _guard(ctx, body, as_json=as_json)


def _size_note(case) -> str | None:
    """What `fsi check` says of a scene larger than the size rule lets run without --force."""
    from . import case as case_mod

    try:
        case_mod.check_size(case)
    except CaseError as exc:
        return f"{exc} (fsi run refuses it without --force)"
    return None


def _check_3d(case, as_json: bool, as_toml: bool) -> None:
    """fsi check of a 3D case: the dimension, the estimated tetrahedra, memory and time of its fluid step."""
    from . import case as case_mod

    est = case_mod.estimate(case)
    size_note = _size_note(case)
    if as_json:
        from .results import SCHEMA_VERSION

        click.echo(json.dumps({"schema_version": SCHEMA_VERSION, "status": "valid", "dimension": 3,
                               "case": case.model_dump(mode="json"), "choices": [c.as_dict() for c in case.choices],
                               "estimate": est, "warnings": [size_note] if size_note else []}, indent=2))
        return
    if as_toml:
        click.echo(case_mod.to_toml(case), nl=False)
        return
    effects = case.effects.named()
    click.echo(f"case {case.name}: valid, 3D" + (f" ({case.case.title})" if case.case.title else ""))
    click.echo(f"fluid mesh: a box with {len(case.geometry.holes)} hole(s), about {est['fluid_tetrahedra']:,} tetrahedra, "
               f"{est['fluid_unknowns']:,} unknowns ({case.fluid.element}/P1)")
    from .templates3d import fluid_flow

    if case.has_structure:
        flow = fluid_flow(case)
        sb = case.geometry.structure
        shape = (f"a mesh file, {est['structure_tetrahedra']:,} tetrahedra" if sb.shape == "mesh"
                 else f"a {sb.shape}, about {est['structure_tetrahedra']:,} tetrahedra")
        click.echo(f"structure: {shape} ({case.structure.element}, "
                   f"{case.structure.law.replace('_', ' ')}), clamped {', '.join(case.geometry.structure.clamped)}"
                   + (f"; epsilon {case.epsilon():.3g}" if flow else ""))
        steps = ("mesh (gmsh), structure set-up, then per iteration fluid" + (" (Newton)" if case.effects.convection
                 else "") + f" and structure (coupling {case.coupling.method}, tolerance {case.coupling.tolerance:g}, "
                 f"at most {case.coupling.max_iterations})") if flow else "mesh (gmsh), structure set-up, structure (the fluid is at rest)"
    else:
        steps = "mesh (gmsh), fluid" + (" (Newton)" if case.effects.convection else "")
    click.echo("effects: " + (", ".join(effects) or "none") + "; steps: " + steps)
    if case.has_structure and not fluid_flow(case):
        click.echo("memory and time: no fluid step (the structure's solve is small beside one)")
    else:
        click.echo(f"memory: about {est['memory_mb']:,} MB, time: about {est['seconds']:,.0f} s for the FreeFem++ fluid step")
    for c in case.choices:
        click.echo(f"chosen: {c.line()}")
    if size_note:
        click.echo(f"fsi: warning: {size_note}", err=True)


@main.command("sweep-eps", epilog=EXIT_CODES_HELP)
@click.argument("case_file", required=False, type=click.Path(dir_okay=False))
@click.option("--eps", "eps", default="1e-3,5e-4,1e-4,5e-5", show_default=True, help="Comma-separated epsilons.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), callback=_folder, help="Sweep folder.")
@JOBS
@click.option("--force", is_flag=True, help="Replace previous results in the folder; lift the mesh-size limit.")
@QUIET
@JSON
@SET
@DEBUG
@ACCEPT_INVALID
@_executor_options
@click.pass_context
def sweep_eps(ctx, case_file, eps, out, jobs, force, quiet, as_json, assignments, accept_invalid, executor, scheduler):
    """Run CASE_FILE for each penalization epsilon; write sweep.csv and sweep.png."""

    def body():
        from . import batch, freefem, sweep

        values = sweep.parse_eps_list(eps)
        case = _load(case_file, force, assignments)
        spec = _executor_spec(case, executor, scheduler)
        freefem.locate()  # fail with exit 4 before any folder is made
        with batch.executor(spec):
            result = sweep.sweep_eps(case, values, Path(out), jobs=jobs, force=force,
                                     progress=_progress_printer(quiet or as_json))
        if as_json:
            click.echo(json.dumps(result.rows, indent=2))
        else:
            click.echo("\n".join(printable(line) for line in sweep.table(result).splitlines()))
            click.echo(f"results in {result.folder}/ (sweep.csv, sweep.png)")
        ctx.exit(worst_exit_code(status_exit_code(r["status"], accept_invalid) for r in result.rows))

    _guard(ctx, body, as_json=as_json)


@main.command(epilog=EXIT_CODES_HELP)
@click.argument("case_file", required=False, type=click.Path(dir_okay=False))
@click.option("--refine", default=0, show_default=True, type=click.IntRange(0, 7),
              help="Refinements: N halvings of every mesh length, so N + 1 mesh levels (0: no mesh study); "
                   "each level the one before with every triangle split in four.")
@click.option("--coarse", is_flag=True,
              help="The mesh levels end at the case's mesh sizes (coarsened N times) instead of starting there.")
@click.option("--remesh", is_flag=True,
              help="Mesh every level anew at its sizes, instead of splitting the coarsest level's mesh "
                   "(every triangle in four per level).")
@click.option("--ratio", default=2.0, show_default=True, type=float,
              help="What each refinement divides every mesh length by (1 < R <= 4); in 2D a ratio other than 2 "
                   "needs --remesh (a split halves); a 3D scene's levels are always meshed anew, each with the "
                   "h its mesh has.")
@click.option("--vary", "varies", multiple=True, metavar="KEY=V1,V2,...",
              help="Another accuracy knob, one run per value: --vary penalization.epsilon=1e-3,1e-4,1e-5, "
                   "keys as --set names them (repeatable).", shell_complete=_complete_keys)
@_batch_options("Study folder.", "Runs at once.",
                 "Run every level again (by default levels already run are reused); lift the mesh-size limit.",
                 "Print only the table.")
def study(ctx, case_file, refine, coarse, remesh, ratio, varies, out, jobs, force, quiet, assignments, as_json,
          accept_invalid, executor, scheduler):
    """What accuracy costs: run CASE_FILE on refined meshes (--refine N) and for other
    accuracy knobs (--vary), with errors, observed orders and wall times."""

    def body():
        from . import batch, freefem
        from . import study as study_mod

        if refine < 1 and not varies:
            raise CaseError("--refine", "give --refine N (N >= 1 refinements) or at least one --vary")
        varied = [study_mod.parse_vary(v) for v in varies]
        batch.check_count((refine + 1 if refine >= 1 else 0) + sum(len(k.values) for k in varied), "--vary")
        case = _load(case_file, force, assignments, three_d=True)
        knobs = ([study_mod.mesh_knob(refine + 1, coarse, nested=not remesh, ratio=ratio,
                                      three_d=getattr(case, "dimension", 2) == 3)] if refine >= 1 else []) + varied
        spec = _executor_spec(case, executor, scheduler)
        for knob in knobs:  # validate every level before anything runs
            for value in knob.values:
                from .case import check_size

                check_size(study_mod.level_case(case, knob, value), force=force)
        freefem.locate()
        with batch.executor(spec):
            rows = study_mod.run_study(case, knobs, Path(out), jobs=jobs, force=force,
                                       progress=_progress_printer(quiet or as_json))
        if as_json:
            click.echo(files.read_text(Path(out) / "study.json"))
        else:
            click.echo("\n".join(printable(line) for line in study_mod.table(rows).splitlines()))
            click.echo(f"results in {out}/ (study.csv, study.{case.output.picture_format})")
        ctx.exit(worst_exit_code(status_exit_code(r["status"], accept_invalid) for r in rows))

    _guard(ctx, body, as_json=as_json)


@main.command(epilog=EXIT_CODES_HELP)
@click.argument("case_file", required=False, type=click.Path(dir_okay=False))
@click.option("--vary", "varies", multiple=True, required=True, metavar="KEY=V1,V2,...",
              help="Values of one case key, as --set names it (geometry.holes.cylinder.mesh_size=0.004,0.002); "
                   "repeatable: the sweep is the Cartesian product.", shell_complete=_complete_keys)
@_batch_options("Sweep folder.", "Points at once.",
                "Run finished points again (by default they are skipped); lift the mesh-size limit.",
                "Print only the final line.")
def sweep(ctx, case_file, varies, out, jobs, force, quiet, assignments, as_json, accept_invalid, executor, scheduler):
    """Run CASE_FILE on the Cartesian product of --vary values, one folder per point.
    Re-running the same command skips finished points and retries failed ones."""

    def body():
        from . import batch, freefem
        from . import sweep as sweep_mod
        from .case import check_size

        grid = [sweep_mod.parse_grid_vary(v) for v in varies]
        case = _load(case_file, force, assignments)
        spec = _executor_spec(case, executor, scheduler)
        points = sweep_mod.grid_points(case, grid, Path(out))  # validates every point before anything runs
        for p in points:
            check_size(p.case, force=force)
        freefem.locate()
        with batch.executor(spec):
            outcomes = sweep_mod.sweep_grid(case, grid, Path(out), jobs=jobs, force=force,
                                            progress=_progress_printer(quiet or as_json))
        bad = [o for o in outcomes if o.status != "converged"]
        skipped = sum(o.skipped for o in outcomes)
        if as_json:
            click.echo(files.read_text(Path(out) / "manifest.json"))
        else:
            click.echo(f"{len(outcomes) - len(bad)}/{len(outcomes)} points converged ({skipped} already done); "
                       f"results in {out}/ (manifest.json, sweep.csv)")
        for o in bad:
            _say(f"  not converged: {o.point.label}: {o.status}")
        ctx.exit(batch.exit_code(outcomes, accept_invalid))

    _guard(ctx, body, as_json=as_json)


@main.command(epilog=REPORT_EXIT_CODES_HELP)
@click.argument("folders", nargs=-1, required=True, type=click.Path())
@click.option("--format", "fmt", type=click.Choice(["csv", "json", "markdown"]), default="csv", show_default=True,
              help="The table's format.")
@click.option("--output", "output_file", type=click.Path(dir_okay=False), help="Write the table here instead of stdout.")
@DEBUG
@click.pass_context
def report(ctx, folders, fmt, output_file):
    """One table of the runs, sweeps and studies in FOLDERS (a shell glob works; what is not a
    folder is left out with a note): status, iterations and results, every probe, and beside
    them the varied keys and the case values that differ between the runs. For batches of
    `fsi run`."""

    def body():
        from . import report as report_mod
        from .files import atomic_write_text

        notes: list[str] = []
        rows, columns = report_mod.collect([Path(f) for f in folders], notes)
        for note in notes:
            _say(f"fsi: warning: report: {note}")
        text = report_mod.render(rows, columns, fmt)
        if output_file:
            atomic_write_text(Path(output_file), text)
            click.echo(f"{len(rows)} rows in {output_file}", err=True)
        else:
            click.echo(text, nl=False)
        ctx.exit(worst_exit_code(status_exit_code(str(r.get("status"))) for r in rows))

    _guard(ctx, body, as_json=fmt == "json")


@main.command(epilog=TOOL_EXIT_CODES_HELP)
@click.argument("folders", nargs=-1, required=True, type=click.Path(file_okay=False), metavar="DIR...")
@click.option("--dry-run", is_flag=True, help="List what would be removed; remove nothing.")
@DEBUG
@click.pass_context
def clean(ctx, folders, dry_run):
    """Remove the run folders fsi wrote: in each DIR, only fsi's own entries (run.json,
    run.lock, summary.json, history.csv, scripts/, logs/, work/, vtk/, figures/), then the folder
    if nothing else is left. Refused, before anything is removed, for a folder without fsi's
    run.json, with a link among those entries or a file in work/ fsi did not write, or whose run
    is still going (its lock held): the rules `fsi run --force` follows. Sweep and study folders
    are not cleaned as a whole: give their point folders."""

    def body():
        from .runner import folder as folder_mod

        plans = [(Path(f), folder_mod.cleanable(Path(f))) for f in folders]  # every refusal before any removal
        for path, entries in plans:
            removed = entries if dry_run else folder_mod.clean(path)
            for entry in removed:
                click.echo(printable(str(entry)))
            left = path.exists()
            _say(f"{path}: {len(removed)} entries {'would be removed' if dry_run else 'removed'}"
                 + ("" if dry_run else "; the folder kept: it holds other files" if left else "; the folder removed"))

    _guard(ctx, body)


@main.command(epilog=TOOL_EXIT_CODES_HELP)
@click.option("--scheduler", metavar="tcp://HOST:PORT", help="Also check that this Dask scheduler answers.")
@DEBUG
@click.pass_context
def doctor(ctx, scheduler):
    """Check FreeFem++ (version, plugin folder, whether the plugins load) and which
    executors of the batch commands are usable here."""

    def body():
        from . import executors, freefem

        if scheduler is not None:
            executors.parse_spec("dask", scheduler)
        ff = freefem.locate()
        with tempfile.TemporaryDirectory(prefix="fsi-doctor-") as tmp:
            report = freefem.probe(ff, Path(tmp))
        click.echo(f"FreeFem++:     {report['executable']}")
        click.echo(f"version:       {report['version'] or 'unknown'}")
        click.echo(f"plugin folder: {report['plugin_dir'] or 'NOT FOUND'}")
        blas = report["blas"] or "not found"
        hint = "" if "openblas" in blas.lower() else "  (reference BLAS: fluid solves ~25% slower; apt-get install libopenblas0-serial)"
        click.echo(f"BLAS:          {blas}{hint}")
        own = "" if report["sparse_solver"].startswith("fsi_mumps") else "  (fsi's fsi_mumps not built: ./dev.sh builds it)"
        click.echo(f"sparse solver: {report['sparse_solver']}{own}")
        ok = report["version"] is not None and report["plugin_dir"] is not None
        for name, loaded in report["plugins"].items():
            click.echo(f"  {name:10s} {'loads' if loaded else 'DOES NOT LOAD'}")
            ok = ok and loaded
        if report.get("error"):
            click.echo(report["error"], err=True)
        click.echo("executors (--executor):")
        usable = executors.report(scheduler)
        for name, works, why in usable:
            click.echo(f"  {name:10s} {'usable' if works else 'NOT USABLE'}: {why}")
        if not ok:
            _err("FreeFEM is incomplete (as root: apt-get install -y freefem++ libfreefem++)")
            ctx.exit(EXIT_FREEFEM)
        if scheduler is not None and not dict((n, w) for n, w, _ in usable)["dask"]:
            raise CaseError("--scheduler", f"no Dask scheduler answers at {scheduler}")
        click.echo("all good")

    _guard(ctx, body)


if __name__ == "__main__":  # pragma: no cover
    main()
