"""What the mesh step's files cost in text and in binary (bfstream), written by FreeFEM and read
by fsi, on a case's own meshes: the measurement behind which of them are binary.

    .venv/bin/python benchmarks/mesh_files.py [CASE ...] [--repeats N] [--set KEY=VALUE ...]

For each case (default: the tall building and FSI1, whose structure is 25 times finer) it runs
the case's mesh step, then one FreeFem++ process that writes each file both ways REPEATS times
(the fluid vertex dof map and hydrostatic pressure as the named text arrays fsi wrote before, at
12 digits, and as bfstream arrays; the mass matrix, the structure's vertices, its dof coordinates
and u^0 as FreeFEM's `<<` text, at 17 digits, and as bfstream arrays, the matrix as its COO
triples), then reads each file REPEATS times with fsi's reader of that format (the text dof map
and the mass matrix with the parses fsi used before). It prints the best time of each, in milliseconds.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fsi_cli import case as case_mod  # noqa: E402
from fsi_cli import fields, freefem, templates  # noqa: E402
from fsi_cli.case.assign import parse_assignment  # noqa: E402
from fsi_cli.resources import cases_dir, default_case_path  # noqa: E402

TIMING = r"""
load "{plugins}/bfstream"
mesh Th = readmesh("fluid.msh");
mesh Ts = readmesh("structure.msh");
int repeats = {repeats};
fespace Xh(Th, [{fluid}, {fluid}, P1]);
Xh [dofx, dofy, dofp];
for (int i = 0; i < Xh.ndof; ++i) dofx[][i] = i;
fespace Vh1(Th, P1);
Vh1 vdx = dofx, vdy = dofy, vdp = dofp, ph = 1000 * 9.81 * (100 - y);
fespace Ws(Ts, [{structure}, {structure}]);
varf mass([ax, ay], [bx, by]) = int2d(Ts)(ax * bx + ay * by);
matrix M = mass(Ws, Ws);
fespace Vxy(Ts, [P1, P1]);
Vxy [vtx, vty] = [x, y];
Ws [cx, cy] = [x, y];
Ws [ux, uy] = [0, 0];
int[int] I(1), J(1); real[int] C(1);
[I, J, C] = M;
{writes}
cout << "sizes " << Xh.ndof << " " << Th.nv << " " << Ws.ndof << " " << M.nnz << endl;
"""


WRITES = {
    "dofs_text": 'ofstream f("dofs_map.txt"); f.precision(12); f << "velocity_x\\n" << vdx[] << "\\n"; '
                 'f << "velocity_y\\n" << vdy[] << "\\n"; f << "pressure\\n" << vdp[] << "\\n"; '
                 'f << "pressure_hydrostatic\\n" << ph[] << "\\n";',
    "dofs_binary": 'ofstream f("dofs_map.bin"); f.write(vdx[]); f.write(vdy[]); f.write(vdp[]); f.write(ph[]);',
    "mass_text": 'ofstream f("mass.txt"); f.precision(17); f << M;',
    "mass_binary": 'int[int] shape = [M.n, M.m]; ofstream f("mass.bin"); f.write(shape); f.write(I); f.write(J); f.write(C);',
    "vertices_text": 'ofstream f("vertices.txt"); f.precision(17); f << vtx[] << endl;',
    "vertices_binary": 'ofstream f("vertices.bin"); f.write(vtx[]);',
    "coordinates_text": 'ofstream f("coordinates.txt"); f.precision(17); f << cx[] << endl;',
    "coordinates_binary": 'ofstream f("coordinates.bin"); f.write(cx[]);',
    "u0_text": 'ofstream f("u0.txt"); f.precision(17); f << ux[] << endl;',
    "u0_binary": 'ofstream f("u0.bin"); f.write(ux[]);',
}
LOOP = """{{ real t = 1e30;
  for (int r = 0; r < repeats; ++r) {{ real t0 = clock(); {{ {code} }} t = min(t, clock() - t0); }}
  cout << "write {name} " << t << endl; }}"""


def old_dof_map(path: Path, nv: int) -> dict:
    """The parse of the text dof map fsi used before it was binary (named arrays, checked sizes)."""
    tokens = path.read_text().split()
    out, i = {}, 0
    while i < len(tokens):
        n = int(tokens[i + 1])
        values = np.array(tokens[i + 2 : i + 2 + n], dtype=float)
        if len(values) != n or not np.all(np.isfinite(values)):
            raise ValueError(path)
        out[tokens[i]] = values
        i += 2 + n
    for name in ("velocity_x", "velocity_y", "pressure"):
        out[name] = np.rint(out[name]).astype(np.int64)
    return out


def old_matrix(path: Path):
    """The parse of the text mass matrix (FreeFEM's `f << M`) fsi used before it was binary."""
    from fsi_cli.norms import SparseMatrix

    lines = [line for line in path.read_text().splitlines() if line.strip() and not line.lstrip().startswith("#")]
    n, m, nnz = (int(v) for v in lines[0].split()[:3])
    triples = np.array(" ".join(lines[1:]).split(), dtype=float).reshape(nnz, 3)
    if not np.all(np.isfinite(triples)):
        raise ValueError(path)
    return SparseMatrix(triples[:, 0].astype(np.int64), triples[:, 1].astype(np.int64), triples[:, 2], (n, m))


def best(fn, repeats: int) -> float:
    t = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        t = min(t, time.perf_counter() - t0)
    return t


def measure(path: Path, repeats: int, sets: dict) -> None:
    c = case_mod.with_overrides(case_mod.load(path), **{"output.pictures": False, **sets})
    ff = freefem.locate()
    with tempfile.TemporaryDirectory(prefix="fsi-mesh-files-") as tmp:
        work = Path(tmp)
        (work / "mesh.edp").write_text(templates.render(c, ff.plugin_dir)["mesh"])
        templates.write_input_meshes(c, work)
        subprocess.run([ff.executable, "-nw", "-v", "0", "mesh.edp"], cwd=work, check=True, capture_output=True,
                       env=ff.environment())
        (work / "timing.edp").write_text(TIMING.format(
            plugins=ff.plugin_dir, repeats=repeats, fluid=c.fluid.element, structure=c.structure.element,
            writes="\n".join(LOOP.format(name=name, code=code) for name, code in WRITES.items())))
        out = subprocess.run([ff.executable, "-nw", "-v", "0", "timing.edp"], cwd=work, check=False,
                             capture_output=True, text=True, env=ff.environment())
        if out.returncode:
            raise SystemExit(f"timing.edp failed:\n{out.stdout[-2000:]}")
        out = out.stdout
        writes = {line.split()[1]: float(line.split()[2]) for line in out.splitlines() if line.startswith("write ")}
        ndof, nv, nu, nnz = (int(v) for v in next(line for line in out.splitlines() if line.startswith("sizes")).split()[1:])
        sizes = {name: nv for name in ("velocity_x", "velocity_y", "pressure", "pressure_hydrostatic")}
        reads = {
            "dofs_text": best(lambda: old_dof_map(work / "dofs_map.txt", nv), repeats),
            "dofs_binary": best(lambda: fields.read_binary_arrays(work / "dofs_map.bin", sizes,
                                                                  ("velocity_x", "velocity_y", "pressure")), repeats),
            "mass_text": best(lambda: old_matrix(work / "mass.txt"), repeats),
            "mass_binary": best(lambda: fields.read_binary_matrix(work / "mass.bin"), repeats),
        }
        for name, file in (("vertices", "vertices"), ("coordinates", "coordinates"), ("u0", "u0")):
            reads[f"{name}_text"] = best(lambda: fields.read_array(work / f"{file}.txt"), repeats)
            reads[f"{name}_binary"] = best(lambda: fields.read_binary_array(work / f"{file}.bin"), repeats)
        print(f"\n{path.stem}: {ndof} fluid unknowns, {nv} fluid vertices, {nu} displacement unknowns, "
              f"mass matrix {nnz} entries; best of {repeats}, ms")
        print("| file | text: write, read, bytes | binary: write, read, bytes |")
        print("|---|---|---|")
        for name in ("dofs", "mass", "vertices", "coordinates", "u0"):
            files = {"dofs": "dofs_map", "u0": "u0"}.get(name, name)
            row = []
            for kind, ext in (("text", "txt"), ("binary", "bin")):
                read = reads[f"{name}_{kind}"]
                row.append(f"{1e3 * writes[f'{name}_{kind}']:.2f}, {1e3 * read:.2f}, "
                           f"{(work / f'{files}.{ext}').stat().st_size}")
            print(f"| {name} | {row[0]} | {row[1]} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("cases", nargs="*", type=Path)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--set", action="append", default=[], help="a case key, as fsi run's --set")
    args = parser.parse_args()
    sets = dict(parse_assignment(s) for s in args.set)
    for path in args.cases or [default_case_path(), cases_dir() / "validation" / "fsi1.toml"]:
        measure(path, args.repeats, sets)
    return 0


if __name__ == "__main__":
    sys.exit(main())
