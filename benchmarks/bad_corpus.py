"""How long `fsi check` takes on every file of the bad corpus (tests/bad_cases/), as a user runs
it: one process each, the installed fsi of the checkout's .venv. Issue 19 asks for at most 2 s
each; this prints the times, slowest first (tests never assert times: the machine is shared).

    .venv/bin/python benchmarks/bad_corpus.py [--top 15]
"""

import argparse
import subprocess
import sys
import time
from pathlib import Path

root = Path(__file__).resolve().parents[1]
fsi = root / ".venv" / "bin" / "fsi"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--top", type=int, default=15)
    args = parser.parse_args()
    rows = []
    for path in sorted((root / "tests" / "bad_cases").glob("*.toml")):
        start = time.perf_counter()
        res = subprocess.run([str(fsi), "check", str(path)], capture_output=True, text=True)
        rows.append((time.perf_counter() - start, res.returncode, path.name))
    rows.sort(reverse=True)
    for seconds, code, name in rows[: args.top]:
        print(f"{seconds:6.2f} s  exit {code}  {name}")
    print(f"{len(rows)} files, slowest {rows[0][0]:.2f} s, total {sum(r[0] for r in rows):.1f} s,"
          f" {sum(r[1] != 2 for r in rows)} not exit 2", file=sys.stderr)


if __name__ == "__main__":
    main()
