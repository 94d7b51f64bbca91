"""What MUMPS's options and FreeFEM's other solvers buy on the systems fsi factorizes.

    .venv/bin/python benchmarks/factorization.py [--systems tall1,tall4,fsi1] [--repeat 3] [--keep DIR]

For each system it makes a real fsi run (per-step, so that the rendered fluid script is the one
fsi runs), runs that fluid script again in the run's work/ folder with lines added after its solve
that write the matrix, the right-hand side and the solution (FreeFEM's [I, J, C] = A, bfstream), and
then times, side by side in one call, best of --repeat with the spread:

- FreeFEM's solvers in one FreeFem++ process on the written matrices (`set(A, solver = ...)`, the
  first solve after it: analysis, factorization and solve): MUMPS_seq, which fsi uses and whose
  options a script cannot set (its source hard-codes ICNTL(7) = 7 and leaves the rest to MUMPS),
  FreeFEM's UMFPACK, the UMFPACK64 plugin; and GMRES on the second system preconditioned with the
  first one's MUMPS factors (once); with libfreefem++-dev installed, also benchmarks/mumps_ordering.cpp,
  a prototype plugin built here (MUMPS_seq's library and options, the ordering chosen), so that an
  ordering's gain is measured inside FreeFem++ as fsi would get it;
- Debian's MUMPS library itself (benchmarks/mumps_options.c, built here; it needs
  libmumps-headers-dev), with each ordering ICNTL(7) it has and the scaling and permutation options
  ICNTL(6), ICNTL(8): analysis, factorization, solve, and the factorization of the second system
  with the first one's analysis kept (its pattern is the same).

The systems: "tall1" and "tall4" the tall building's fluid matrix (P1b/P1 Stokes and the
penalization) at the paper's mesh (geometry.fluid.mesh_size 7.43) and at 4x the triangles (3.715),
the second system the same step with the displacement magnified (MAGNIFY), so that chi covers
other triangles;
"fsi1" the FSI1 validation case's fluid Newton matrix at its case-file mesh, the first and second
Newton iterations of its first fluid step. Every FreeFem++ and MUMPS process runs in the
environment fsi gives FreeFem++ (SCOTCH_PTHREAD_NUMBER=1, OpenBLAS, the heap settings).

Each option's solutions are compared with MUMPS_seq's (largest difference relative to the largest
entry), so that an option is kept only if it gives the same answers.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fsi_cli import freefem  # noqa: E402

# the tall building's second system: iteration 1's displacement (0.1 m at the top) times this, so that
# the top of the building moves by about a third of the paper's mesh size
MAGNIFY = 25
SYSTEMS = {
    # name: (case file, --set assignments, what the two systems are)
    "tall1": ("cases/tall_building.toml", ["geometry.fluid.mesh_size=7.43"], "step"),
    "tall4": ("cases/tall_building.toml", ["geometry.fluid.mesh_size=3.715"], "step"),
    "fsi1": ("cases/validation/fsi1.toml", ["coupling.max_iterations=1"], "newton"),
}
# ICNTL(7) values; 1 (a given ordering) needs a permutation, 5 (METIS) is not in Debian's MUMPS_seq
ORDERINGS = {7: "automatic (the plugin's)", 0: "AMD", 2: "AMF", 3: "SCOTCH", 4: "PORD", 5: "METIS", 6: "QAMD"}
ORDERING_USED = {0: "AMD", 2: "AMF", 3: "SCOTCH", 4: "PORD", 5: "METIS", 6: "QAMD"}
# (ICNTL(6), ICNTL(8)): MUMPS's defaults are 7 and 77 (each chosen automatically)
SCALINGS = {(7, 77): "defaults", (0, 77): "no column permutation (ICNTL(6) = 0)",
            (7, 0): "no scaling (ICNTL(8) = 0)", (0, 0): "neither"}

DUMP = """
{ // factorization.py: the system just solved, as triplets, and its solution
  int[int] fbI(1), fbJ(1); real[int] fbC(1);
  [fbI, fbJ, fbC] = MATRIX;
  real[int] fbRI(fbI.n), fbRJ(fbJ.n);
  for (int fbK = 0; fbK < fbI.n; ++fbK) { fbRI[fbK] = fbI[fbK]; fbRJ[fbK] = fbJ[fbK]; }
  { ofstream f("fb_A_" + NAME + ".bin"); f.write(fbRI); f.write(fbRJ); f.write(fbC); }
  { ofstream f("fb_b_" + NAME + ".bin"); f.write(RHS); }
  { real[int] fbX = MATRIX^-1 * RHS; ofstream f("fb_x_" + NAME + ".bin"); f.write(fbX); }
}
"""

SOLVERS_EDP = r"""
load "PLUGIN_MUMPS_seq"
load "PLUGIN_UMFPACK64"
load "PLUGIN_bfstream"
string[int] names = [NAMES];
int[int] orders = [ORDERS];
PROTOTYPE
int repeat = REPEAT;
macro readMatrix(M, name) {
  real[int] ri(1), rj(1), c(1);
  { ifstream f("fb_A_" + name + ".bin"); f.read(ri); f.read(rj); f.read(c); }
  int[int] i(ri.n), j(rj.n);
  for (int k = 0; k < ri.n; ++k) { i[k] = lrint(ri[k]); j[k] = lrint(rj[k]); }
  M = [i, j, c];
} //
matrix A0, A1;
readMatrix(A0, "0")
readMatrix(A1, "1")
real[int] b0(1), b1(1);
{ ifstream f("fb_b_0.bin"); f.read(b0); }
{ ifstream f("fb_b_1.bin"); f.read(b1); }
real[int] x(b0.n);
func real[int] op(real[int]& u) { real[int] v = A1 * u; return v; }
func real[int] pre(real[int]& u) { real[int] v = A0^-1 * u; return v; }
// a first solve sorts each matrix (FreeFEM's CSR), as fsi's assembly with tgv = -1 leaves it
set(A0, solver = "MUMPS"); x = A0^-1 * b0;
set(A1, solver = "MUMPS"); x = A1^-1 * b1;
for (int r = 0; r < repeat; ++r) {
  for (int s = 0; s < names.n; ++s) {
    int[int] lp = [orders[s]];   // the prototype plugin's ICNTL(7); -1: a solver without parameters
    string label = names[s] + (orders[s] < 0 ? "" : "-" + orders[s]);
    for (int which = 0; which < 2; ++which) {
      real t = clock();
      if (which == 0) {
        if (orders[s] < 0) set(A0, solver = names[s]); else set(A0, solver = names[s], lparams = lp);
        x = A0^-1 * b0;
      } else {
        if (orders[s] < 0) set(A1, solver = names[s]); else set(A1, solver = names[s], lparams = lp);
        x = A1^-1 * b1;
      }
      t = clock() - t;
      cout << "FBSOLVE " << label << " " << which << " " << t << endl;
      { ofstream f("fb_ff_" + label + "_" + which + ".bin"); f.write(x); }
    }
  }
  // the second system by GMRES, preconditioned with the first one's MUMPS factors: once (at 4x it
  // runs its 200 iterations without converging, a minute a time)
  if (r > 0) continue;
  set(A0, solver = "MUMPS");
  x = A0^-1 * b1;   // factorizes A0 (not timed: the previous step would have them)
  real t = clock();
  int converged = LinearGMRES(op, x, b1, precon = pre, eps = -1e-12, nbiter = 200, verbosity = 0);
  t = clock() - t;
  real[int] res = A1 * x; res -= b1;
  cout << "FBGMRES " << t << " relres " << res.l2 / b1.l2 << endl;
  { ofstream f("fb_ff_GMRES_1.bin"); f.write(x); }
}
"""


def read_bf(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    n = int(np.frombuffer(raw[:8], dtype="<i8")[0])
    return np.frombuffer(raw[8:8 + 8 * n], dtype="<f8")


def fsi_run(case: str, sets: list[str], folder: Path) -> None:
    exe = shutil.which("fsi", path=os.path.dirname(sys.executable))
    argv = ([exe] if exe else [sys.executable, "-m", "fsi_cli"]) + [
        "run", str(ROOT / case), "--out", str(folder), "--force", "--quiet",
        "--set", "output.pictures=false", "--set", "output.vtk_every_iteration=false",
        "--set", "run.reuse_fluid=false", "--set", "run.resident=false"]
    for s in sets:
        argv += ["--set", s]
    code = subprocess.run(argv, capture_output=True, text=True).returncode
    if code not in (0, 3):  # fsi1 stops after one iteration on purpose: exit 3
        sys.exit(f"fsi run {case} failed ({code})")


def inject(script: str, after: str, matrix: str, rhs: str, name: str) -> str:
    line = next((ln for ln in script.splitlines() if ln.strip() == after), None)
    if line is None:
        sys.exit(f"the fluid script has no line {after!r}: the template changed")
    dump = DUMP.replace("MATRIX", matrix).replace("RHS", rhs).replace("NAME", name)
    return script.replace(line, line + "\n" + dump, 1)


def prepare(name: str, work_root: Path, ff: freefem.FreeFem) -> Path:
    """The run folder's work/ with fb_A_0, fb_A_1 (and b, x) written by fsi's own fluid script."""
    case, sets, kind = SYSTEMS[name]
    folder = work_root / name
    work = folder / "work"
    if (work / "fb_A_1.bin").exists():
        return work
    fsi_run(case, sets, folder)
    script = (folder / "scripts" / "fluid.edp").read_text()
    env = ff.environment()
    if kind == "step":
        # the second system: the same fluid step with iteration 1's displacement magnified, so that
        # the structure covers other fluid triangles (0.1 m moves no triangle's centre across it)
        u = np.loadtxt(work / "u_1.txt")
        n = int(u[0])
        (work / "u_9.txt").write_text(f"{n}\n" + "\n".join(repr(MAGNIFY * float(v)) for v in u[1:1 + n]) + "\n")
        edp = inject(script, "vx[] = A^-1 * b;", "A", "b", '"" + min(k, 1)')
        (work / "fb_fluid.edp").write_text(edp)
        for k in ("0", "9"):
            subprocess.run([ff.executable, "-nw", "-v", "0", "fb_fluid.edp", "-k", k], cwd=work, env=env,
                           check=True, capture_output=True)
    else:
        edp = inject(script, "dvx[] = J^-1 * r;", "J", "r", '"" + it')
        # only the first two Newton iterations are written
        edp = edp.replace("{ // factorization.py", "if (it < 2) { // factorization.py", 1)
        (work / "fb_fluid.edp").write_text(edp)
        subprocess.run([ff.executable, "-nw", "-v", "0", "fb_fluid.edp", "-k", "0"], cwd=work, env=env,
                       check=True, capture_output=True)
    return work


def build_mumps(out: Path) -> Path:
    exe = out / "mumps_options"
    if not exe.exists():
        if not Path("/usr/include/dmumps_c.h").exists():
            sys.exit("benchmarks/mumps_options.c needs MUMPS's headers: apt-get install libmumps-headers-dev")
        lib = Path("/usr/lib/x86_64-linux-gnu")
        subprocess.run(["gcc", "-O2", "-I/usr/include/mumps_seq", "-o", str(exe),
                        str(ROOT / "benchmarks" / "mumps_options.c"),
                        str(lib / "libdmumps_seq-5.5.so"), str(lib / "libmumps_common_seq-5.5.so")], check=True)
    return exe


def build_plugin(out: Path) -> Path | None:
    """benchmarks/mumps_ordering.cpp as a FreeFEM plugin, or None without FreeFEM's headers."""
    so = out / "mumps_ordering.so"
    if not so.exists():
        if not Path("/usr/include/freefem++/ff++.hpp").exists():
            return None
        lib = Path("/usr/lib/x86_64-linux-gnu")
        # the defines of Debian's build of FreeFEM (ff-c++ -n prints them): its headers' layout follows them
        subprocess.run(["g++", "-w", "-O2", "-shared", "-fPIC", "-std=c++14", "-DBAMG_LONG_LONG", "-DNCHECKPTR", "-DNDEBUG",
                        "-I/usr/include/freefem++", "-I/usr/include/mumps_seq", "-o", str(so),
                        str(ROOT / "benchmarks" / "mumps_ordering.cpp"),
                        str(lib / "libdmumps_seq-5.5.so"), str(lib / "libmumps_common_seq-5.5.so")], check=True)
    return so


def rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def fmt(times: list[float]) -> str:
    return f"{min(times):.3f} (+{max(times) - min(times):.3f})"


def measure(name: str, work: Path, ff: freefem.FreeFem, exe: Path, plugin: Path | None, repeat: int) -> None:
    env = ff.environment()
    x0, x1 = read_bf(work / "fb_x_0.bin"), read_bf(work / "fb_x_1.bin")
    n = x0.size
    nnz = read_bf(work / "fb_A_0.bin").size
    a0 = work / "fb_A_0.bin"
    # the values are the file's last nnz doubles (rows, columns, values, each after its length)
    raw0, raw1 = a0.read_bytes(), (work / "fb_A_1.bin").read_bytes()
    vals_changed = int(np.count_nonzero(np.frombuffer(raw0, "<f8")[-nnz:] != np.frombuffer(raw1, "<f8")[-nnz:]))
    print(f"\n## {name}: {n} unknowns, {nnz} entries, {vals_changed} entries differ between the two systems")

    # FreeFEM's solvers, one FreeFem++ process (its clock(): CPU time of a single-threaded process)
    solvers = [("MUMPS", -1)]
    if plugin:  # the prototype: MUMPS_seq's library and options, with the ordering chosen
        solvers += [("MUMPSORDER", 7), ("MUMPSORDER", 0), ("MUMPSORDER", 6)]
    solvers += [("UMFPACK", -1), ("UMFPACK64", -1)]
    labels = [s if o < 0 else f"{s}-{o}" for s, o in solvers]
    edp = SOLVERS_EDP
    for name in ("MUMPS_seq", "UMFPACK64", "bfstream"):
        edp = edp.replace(f"PLUGIN_{name}", freefem.plugin(ff, name))
    edp = edp.replace("PROTOTYPE", f'load "{plugin.with_suffix("")}"' if plugin else "")
    edp = edp.replace("NAMES", ", ".join(f'"{s}"' for s, _ in solvers))
    edp = edp.replace("ORDERS", ", ".join(str(o) for _, o in solvers)).replace("REPEAT", str(repeat))
    (work / "fb_solvers.edp").write_text(edp)
    proc = subprocess.run([ff.executable, "-nw", "-v", "0", "fb_solvers.edp"], cwd=work, env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"fb_solvers.edp failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    ff_times: dict[tuple[str, int], list[float]] = {}
    for s, which, t in re.findall(r"FBSOLVE (\S+) (\d) (\S+)", proc.stdout):
        ff_times.setdefault((s, int(which)), []).append(float(t))
    gmres = [(float(t), float(r)) for t, r in re.findall(r"FBGMRES (\S+) relres (\S+)", proc.stdout)]
    print("\nFreeFEM's solvers (first solve after set(): analysis, factorization, solve; CPU s, min (+spread) of "
          f"{repeat}); differences against MUMPS_seq's solution:")
    print("| solver | system 1 (s) | system 2 (s) | x / MUMPS's, system 1 | system 2 |")
    print("|---|---|---|---|---|")
    base = ff_times[("MUMPS", 0)]
    for s in labels:
        d0 = rel_diff(read_bf(work / f"fb_ff_{s}_0.bin"), x0)
        d1 = rel_diff(read_bf(work / f"fb_ff_{s}_1.bin"), x1)
        ratio = min(ff_times[(s, 0)]) / min(base)
        shown = f"{s} (prototype plugin, ICNTL(7) = {s.split('-')[1]})" if s.startswith("MUMPSORDER") else s
        print(f"| {shown} | {fmt(ff_times[(s, 0)])} ({ratio:.2f}x) | {fmt(ff_times[(s, 1)])} | {d0:.1e} | {d1:.1e} |")
    g = [t for t, _ in gmres]
    print(f"| GMRES on system 2, system 1's MUMPS factors as preconditioner (one run) | | {fmt(g)} "
          f"(relative residual {gmres[-1][1]:.1e}) | | {rel_diff(read_bf(work / 'fb_ff_GMRES_1.bin'), x1):.1e} |")

    # Debian's MUMPS itself: every option in turn, interleaved, best of repeat (wall s)
    variants = [(o, 7, 77) for o in ORDERINGS] + [(7, i6, i8) for (i6, i8) in SCALINGS if (i6, i8) != (7, 77)]
    results: dict[tuple[int, int, int], dict[str, list[float]]] = {}
    used: dict[tuple[int, int, int], str] = {}
    failed: dict[tuple[int, int, int], str] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            for v in variants:
                if v in failed:
                    continue
                out = Path(tmp) / "x"
                p = subprocess.run([str(exe), str(a0), str(work / "fb_b_0.bin"), str(work / "fb_A_1.bin"),
                                    str(work / "fb_b_1.bin"), str(out), *map(str, v)], env=env,
                                   capture_output=True, text=True)
                m = re.search(r"TIMES analysis (\S+) factorization (\S+) solve (\S+) refactorization (\S+) "
                              r"resolve (\S+) used (-?\d+)", p.stdout)
                if p.returncode != 0 or not m:
                    failed[v] = (p.stderr or p.stdout).strip().splitlines()[-1] if (p.stderr or p.stdout) else "failed"
                    continue
                r = results.setdefault(v, {})
                for key, val in zip(("analysis", "factorization", "solve", "refactorization", "resolve"), m.groups()):
                    r.setdefault(key, []).append(float(val))
                r.setdefault("total", []).append(float(m.group(1)) + float(m.group(2)) + float(m.group(3)))
                r.setdefault("kept", []).append(float(m.group(4)) + float(m.group(5)))
                used[v] = ORDERING_USED.get(int(m.group(6)), m.group(6))
                r["d0"] = [rel_diff(read_bf(Path(tmp) / "x.0"), x0)]
                r["d1"] = [rel_diff(read_bf(Path(tmp) / "x.1"), x1)]
    print(f"\nDebian's MUMPS (libdmumps_seq 5.5), wall s, min (+spread) of {repeat}; "
          "'kept analysis': system 2 factorized and solved with system 1's analysis")
    print("| ICNTL(7) | ICNTL(6), ICNTL(8) | ordering used | analysis | factorization | solve | "
          "total | x ratio to default | kept analysis: factorization + solve | vs a fresh total | "
          "x / MUMPS_seq's: system 1, system 2 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    default = min(results[(7, 7, 77)]["total"]) if (7, 7, 77) in results else float("nan")
    for v in variants:
        label = f"{v[0]} {ORDERINGS[v[0]]}"
        scal = SCALINGS[(v[1], v[2])]
        if v in failed:
            print(f"| {label} | {scal} | failed: {failed[v][:80]} | | | | | | | | |")
            continue
        r = results[v]
        print(f"| {label} | {scal} | {used[v]} | {fmt(r['analysis'])} | {fmt(r['factorization'])} | "
              f"{fmt(r['solve'])} | {fmt(r['total'])} | {min(r['total']) / default:.2f}x | {fmt(r['kept'])} | "
              f"{min(r['kept']) / min(r['total']):.2f}x | {r['d0'][0]:.1e}, {r['d1'][0]:.1e} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--systems", default="tall1,tall4,fsi1")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--keep", type=Path, help="folder for the runs and matrices (kept, reused by a later call)")
    args = parser.parse_args()
    ff = freefem.locate()
    with work_folder(args.keep) as root:
        exe = build_mumps(root)
        plugin = build_plugin(root)
        if plugin is None:
            print("(no prototype plugin: it needs libfreefem++-dev, apt-get install libfreefem++-dev)")
        print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1, 5, 15 min)")
        for name in args.systems.split(","):
            work = prepare(name, root, ff)
            measure(name, work, ff, exe, plugin, args.repeat)
        print(f"\nload at the end: {os.getloadavg()[0]:.2f}")


class work_folder:
    """The --keep folder, or a temporary one removed at the end."""

    def __init__(self, keep: Path | None):
        self.keep, self.tmp = keep, None

    def __enter__(self) -> Path:
        if self.keep:
            self.keep.mkdir(parents=True, exist_ok=True)
            return self.keep.resolve()
        self.tmp = tempfile.TemporaryDirectory()
        return Path(self.tmp.name)

    def __exit__(self, *exc) -> None:
        if self.tmp:
            self.tmp.cleanup()


if __name__ == "__main__":
    main()
