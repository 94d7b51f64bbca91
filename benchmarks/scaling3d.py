"""Time and peak memory of the 3D Stokes solve against tetrahedra, MUMPS against GMRES with a block
preconditioner (docs/3d.md, "What the 3D solve costs").

    .venv/bin/python benchmarks/scaling3d.py [--sizes 0.1:0.025,0.08:0.02,...] [--solvers mumps,gmres]

The scene is Schaefer-Turek 3D-1Z's channel with its cylinder, meshed by fsi_cli/mesh3d.py (in a
child process, as a run meshes) at each box / hole mesh size. The system is fsi's 3D Stokes step
(templates/fluid3d.edp.j2): P2/P1, 2 mu eps(v):eps(w) - p div w - q div v, exact Dirichlet rows,
assembled here as 4 x 4 blocks of scalar P2 and P1 spaces so that the preconditioner can take the
velocity blocks apart. Two solvers of Debian's FreeFEM 4.9 solve it:

- mumps: the whole matrix factorized by MUMPS (MUMPS_seq, what a 3D run loads);
- gmres: FreeFEM's LinearGMRES (restart 100, relative residual 1e-10) preconditioned block-
  diagonally: each velocity component by the LU (MUMPS) of one scalar P2 Laplacian mu grad.grad
  (spectrally equivalent to the eps:eps block, Korn), the pressure by mu over its lumped mass
  (the Schur complement of Stokes). Its LU is of a third of the velocity unknowns without the
  couplings between components, which is where MUMPS's fill-in goes.

Each solve runs in its own FreeFem++ under /usr/bin/time (its peak resident memory); the script
prints per size and solver the seconds (assembly, solve), the peak, the iterations, the relative
residual and a pressure difference across the cylinder (the same solution from both), and then the
exponents of time and memory fitted against tetrahedra (least squares on the logarithms) and the
tetrahedra that 24 GB would hold by the fitted memory law. The machine is shared: print `uptime`
beside the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fsi_cli import case as case_mod  # noqa: E402
from fsi_cli import freefem, templates3d  # noqa: E402

ST = tomllib.loads((ROOT / "cases" / "validation" / "schaefer_turek_3d1z.toml").read_text())
SIZES = ((0.14, 0.035), (0.1, 0.025), (0.08, 0.02), (0.07, 0.014), (0.06, 0.012), (0.05, 0.01))
MACHINE_MB = 24 * 1024

# labels: fsi_cli/case/geometry3d.py's FACE_LABELS (left 4 the inflow, right 2 the outflow) and the hole 7
SCRIPT = """
load "msh3"
load "gmsh"
load "MUMPS_seq"
int SOLVER = {solver};
mesh3 Th = gmshload3("m.msh");
fespace Vh(Th, P2);
fespace Qh(Th, P1);
real mu = 1e-3;
func uin = 16 * 0.45 * y * z * (0.41 - y) * (0.41 - z) / 0.41^4;
real t0 = clock();
varf values(u, w) = on(4, u = uin) + on(1, 3, 5, 6, 7, u = 0);
varf mark(u, w) = on(1, 3, 4, 5, 6, 7, u = 1);
real[int] onRows = mark(0, Vh, tgv = -1);
real[int] free = onRows;
free = 1;
free -= onRows;
matrix keep = [free];
// 2 mu eps(u):eps(w) = mu sum_ik (delta_ik grad u_k . grad w_i + d_i u_k d_k w_i): block (i, k)
{blocks}
varf lap(u, w) = int3d(Th)(mu * (dx(u) * dx(w) + dy(u) * dy(w) + dz(u) * dz(w))) + on(1, 3, 4, 5, 6, 7, u = 0);
varf gx(p, w) = int3d(Th)(-p * dx(w));
varf gy(p, w) = int3d(Th)(-p * dy(w));
varf gz(p, w) = int3d(Th)(-p * dz(w));
varf mass(p, q) = int3d(Th)(p * q);
matrix Gx0 = gx(Qh, Vh), Gy0 = gy(Qh, Vh), Gz0 = gz(Qh, Vh);
matrix Gx = keep * Gx0, Gy = keep * Gy0, Gz = keep * Gz0;
matrix Dx = Gx0', Dy = Gy0', Dz = Gz0';
matrix K = [[A00, A01, A02, Gx], [A10, A11, A12, Gy], [A20, A21, A22, Gz], [Dx, Dy, Dz, 0]];
int nv = Vh.ndof, np = Qh.ndof, n = 3 * nv + np;
real[int] b(n);
b = 0;
real[int] bv = values(0, Vh, tgv = -1);
b(0:nv - 1) = bv;
real tAssembly = clock() - t0;
real[int] x(n);
x = 0;
t0 = clock();
int applied = 0;
if (SOLVER == 0) {{
  set(K, solver = sparsesolver);
  x = K^-1 * b;
}} else {{
  matrix L = lap(Vh, Vh, tgv = -1);
  set(L, solver = sparsesolver);
  real[int] mp(np);
  {{
    matrix M = mass(Qh, Qh);
    real[int] one(np);
    one = 1;
    mp = M * one;
  }}
  func real[int] P(real[int]& r) {{
    real[int] z(r.n);
    for (int c = 0; c < 3; ++c) {{
      real[int] a = r(c * nv:(c + 1) * nv - 1);
      real[int] s = L^-1 * a;
      z(c * nv:(c + 1) * nv - 1) = s;
    }}
    real[int] rp = r(3 * nv:n - 1);
    rp ./= mp;
    rp *= mu;
    z(3 * nv:n - 1) = rp;
    applied++;
    return z;
  }}
  func real[int] Kx(real[int]& u) {{
    real[int] y = K * u;
    return y;
  }}
  LinearGMRES(Kx, x, b, precon = P, nbiter = 1000, eps = 1e-10, dimKrylov = 100, verbosity = 0);
}}
real tSolve = clock() - t0;
real[int] r = K * x;
r -= b;
Qh ph;
ph[] = x(3 * nv:n - 1);
cout << "RESULT " << Th.nt << " " << n << " " << tAssembly << " " << tSolve << " " << r.l2 / b.l2 << " " << applied
     << " " << (ph(0.45, 0.2, 0.205) - ph(0.55, 0.2, 0.205)) << endl;
"""
BLOCK = "varf a{i}{k}(u, w) = int3d(Th)(mu * ({diag}{di}(u) * {dk}(w)))" \
        "{on};\nmatrix A{i}{k}0 = a{i}{k}(Vh, Vh{tgv});\nmatrix A{i}{k} = {keep}A{i}{k}0;\n"


DERIVATIVES = ("dx", "dy", "dz")


def script(solver: int) -> str:
    blocks = ""
    for i in range(3):
        for k in range(3):
            diag = "dx(u) * dx(w) + dy(u) * dy(w) + dz(u) * dz(w) + " if i == k else ""
            # the diagonal blocks carry the Dirichlet rows as identity rows; the others lose those rows
            blocks += BLOCK.format(i=i, k=k, diag=diag, di=DERIVATIVES[i], dk=DERIVATIVES[k], on=" + on(1, 3, 4, 5, 6, 7, u = 0)" if i == k else "",
                                   tgv=", tgv = -1" if i == k else "", keep="" if i == k else "keep * ")
    return SCRIPT.format(solver=solver, blocks=blocks)


def mesh(h: float, hc: float, folder: Path) -> int:
    data = json.loads(json.dumps(ST))
    data["geometry"]["fluid"]["mesh_size"] = h
    data["geometry"]["holes"][0]["mesh_size"] = hc
    case = case_mod.validate(data)
    (folder / "spec.json").write_text(json.dumps(templates3d.mesh_spec(case)))
    subprocess.run([sys.executable, "-m", "fsi_cli.mesh3d", "spec.json", "m.msh", "r.json"], cwd=folder, check=True,
                   capture_output=True, env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"})
    return json.loads((folder / "r.json").read_text())["tetrahedra"]


def solve(ff, folder: Path, solver: str) -> dict:
    path = folder / f"{solver}.edp"
    path.write_text(script(0 if solver == "mumps" else 1))
    out = subprocess.run(["/usr/bin/time", "-f", "PEAK %M", ff.executable, "-nw", "-v", "0", str(path)], cwd=folder,
                         capture_output=True, text=True, env={**ff.environment(1), "FF_LOADPATH": "/usr/lib/freefem++"})
    text = out.stdout + out.stderr
    found = re.search(r"RESULT (\S+) (\S+) (\S+) (\S+) (\S+) (\S+) (\S+)", text)
    peak = re.search(r"PEAK (\d+)", text)
    if out.returncode != 0 or not found or not peak:
        return {"solver": solver, "error": text.strip().splitlines()[-3:]}
    t, n, ta, ts, res, it, dp = found.groups()
    return {"solver": solver, "tetrahedra": int(t), "unknowns": int(n), "assembly_s": float(ta), "solve_s": float(ts),
            "residual": float(res), "iterations": int(it), "dp": float(dp), "peak_mb": int(peak.group(1)) / 1024}


def fit(xs: list[float], ys: list[float]) -> tuple[float, float]:
    """y = c x^e by least squares on the logarithms: (c, e)."""
    lx, ly = [math.log(x) for x in xs], [math.log(y) for y in ys]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    e = sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sum((a - mx) ** 2 for a in lx)
    return math.exp(my - e * mx), e


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(f"{h}:{hc}" for h, hc in SIZES),
                    help="box:hole mesh sizes, comma-separated")
    ap.add_argument("--solvers", default="mumps,gmres")
    ap.add_argument("--max-mb", type=float, default=8 * 1024,
                    help="skip a solver at the sizes after one whose peak passed this")
    args = ap.parse_args()
    ff = freefem.locate()
    solvers = args.solvers.split(",")
    rows: list[dict] = []
    over: set[str] = set()
    print(f"load before: {os.getloadavg()[0]:.2f}", flush=True)
    print(f"{'solver':6s} {'h':>5s} {'h_c':>6s} {'tetra':>7s} {'unknowns':>8s} {'assembly':>8s} {'solve':>8s} "
          f"{'peak MB':>8s} {'iters':>5s} {'residual':>9s} {'dp':>10s} {'load':>5s}", flush=True)
    for pair in args.sizes.split(","):
        h, hc = map(float, pair.split(":"))
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            mesh(h, hc, folder)
            for solver in solvers:
                if solver in over:
                    continue
                row = solve(ff, folder, solver)
                if "error" in row:
                    print(f"{solver:6s} {h:5g} {hc:6g} failed: {row['error']}", flush=True)
                    over.add(solver)
                    continue
                row.update(h=h, hc=hc, load=os.getloadavg()[0])
                rows.append(row)
                print(f"{solver:6s} {h:5g} {hc:6g} {row['tetrahedra']:7d} {row['unknowns']:8d} {row['assembly_s']:8.1f} "
                      f"{row['solve_s']:8.1f} {row['peak_mb']:8.0f} {row['iterations']:5d} {row['residual']:9.1e} "
                      f"{row['dp']:10.6f} {row['load']:5.2f}", flush=True)
                if row["peak_mb"] > args.max_mb:
                    over.add(solver)
    print()
    for solver in solvers:
        mine = [r for r in rows if r["solver"] == solver]
        if len(mine) < 2:
            continue
        tets = [r["tetrahedra"] for r in mine]
        ct, et = fit(tets, [r["solve_s"] for r in mine])
        cm, em = fit(tets, [r["peak_mb"] for r in mine])
        fits = (MACHINE_MB / cm) ** (1 / em)
        print(f"{solver}: solve seconds = {ct:.3g} T^{et:.2f}, peak MB = {cm:.3g} T^{em:.2f} (T tetrahedra); "
              f"24 GB holds about {fits:,.0f} tetrahedra, whose solve would take about {ct * fits**et:,.0f} s")
    print(f"load after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
