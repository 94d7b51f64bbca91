"""What the accurate defaults cost and buy: the plain validation cases (physics and mesh sizes
only) with fsi's choices, against the same cases with the paper's numerics forced (P0
indicator, P1 triangles, linear law). Prints, per run, the status, the exit code, the error of
each referenced quantity in % and the wall time.

    python benchmarks/defaults.py [--quick]      # --quick: CSM1 and the cantilever only

Under the paper's numerics a flap cannot start inside the cylinder (it would be elastic inside a
rigid body), so those runs start it at x = 0.2501, just off the cylinder, and clamp it there.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases" / "validation"
PAPER = ["--set", "effects.indicator=p0", "--set", "structure.element=P1", "--set", "structure.law=linear"]
OFF_THE_CYLINDER = ["--set", "geometry.structure.origin=[0.2501, 0.19]", "--set", "geometry.structure.size=[0.3499, 0.02]"]


def errors(summary: dict) -> dict:
    refs = summary["case"]["case"]["references"]
    out = {}
    for key, ref in refs.items():
        if key.startswith("probe_"):
            name, comp = key[len("probe_"):].rsplit("_", 1)
            value = summary["probes"][name]["value"]["xy".index(comp)]
        else:
            value = sum(f[key] for f in summary["forces"].values())
        out[key] = 100 * (value - ref) / abs(ref)
    return out


def run(case: str, extra: list[str], folder: Path) -> str:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "fsi_cli", "run", str(CASES / f"{case}.toml"), "--out", str(folder),
                           "--force", "--quiet", *extra], capture_output=True, text=True)
    wall = time.perf_counter() - start
    try:
        s = json.loads((folder / "summary.json").read_text())
    except FileNotFoundError:
        return f"{case:12s} exit {proc.returncode}: {proc.stderr.strip().splitlines()[-1]}"
    errs = "  ".join(f"{k} {v:+.2f}%" for k, v in errors(s).items())
    failed = ",".join(c["name"] for c in s["validity"] if c["verdict"] == "fail") or "-"
    return (f"{case:12s} exit {proc.returncode}  {s['status']:18s} failed: {failed:28s} {errs}  "
            f"iterations {s['iterations']}  wall {wall:.1f} s")


def main() -> None:
    cases = ["csm1", "cantilever"] + ([] if "--quick" in sys.argv else ["fsi1_plain"])
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            print("defaults:", run(case, [], Path(tmp) / f"{case}_defaults"), flush=True)
            off = OFF_THE_CYLINDER if case != "cantilever" else []
            print("paper's: ", run(case, PAPER + off, Path(tmp) / f"{case}_paper"), flush=True)


if __name__ == "__main__":
    main()
