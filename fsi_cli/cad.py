"""A 3D hole from a CAD solid (a STEP or BREP file): what fsi needs to know of it before meshing,
read by gmsh's OpenCASCADE in a child process (`python -m fsi_cli.mesh3d --describe FILE`, as
the mesh itself is made: gmsh is one global state with threads of its own).

The file is untrusted: OpenCASCADE only parses it (a STEP file is data, not a script; gmsh's
.geo scripts, which can run commands, are not accepted), in a child process bounded in time,
whose answer is numbers checked here.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

SUFFIXES = (".step", ".stp", ".brep")
MAX_FILE_BYTES = 200 * 1024 * 1024  # as a mesh file's (fsi_cli/meshfiles.py)
DESCRIBE_SECONDS = 60.0

_CACHE: dict[tuple[str, int, int], dict] = {}


class CadError(ValueError):
    """The file is not one solid gmsh can read; the message says why."""


def describe(path: Path) -> dict:
    """{"extent": ((x0, x1), (y0, y1), (z0, z1)), "volume": V, "area": A} of the file's one solid."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise CadError(f"{path.name}: a CAD solid is a STEP or BREP file ({', '.join(SUFFIXES)})")
    stat = path.stat()
    if stat.st_size > MAX_FILE_BYTES:
        raise CadError(f"{path.name}: {stat.st_size / 2**20:,.0f} MiB (limit {MAX_FILE_BYTES // 2**20} MiB)")
    key = (str(path), stat.st_mtime_ns, stat.st_size)
    if key not in _CACHE:
        _CACHE[key] = _ask_gmsh(path)
    return _CACHE[key]


def _ask_gmsh(path: Path) -> dict:
    from .mesh3d import child_environment

    try:
        proc = subprocess.run([sys.executable, "-P", "-m", "fsi_cli.mesh3d", "--describe", str(path)],
                              capture_output=True, text=True, timeout=DESCRIBE_SECONDS, env=child_environment(),
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise CadError(f"{path.name}: gmsh did not read it within {DESCRIBE_SECONDS:g} s") from None
    if proc.returncode != 0:
        why = (proc.stderr.strip().splitlines() or [f"exit {proc.returncode}"])[-1]
        raise CadError(f"{path.name}: gmsh cannot read one solid from it ({why[:160]})")
    try:
        info = json.loads(proc.stdout.strip().splitlines()[-1])
        box = [float(v) for v in info["bbox"]]
        volume, area = float(info["volume"]), float(info["area"])
    except (ValueError, KeyError, IndexError, TypeError):
        raise CadError(f"{path.name}: gmsh's description of it is unreadable") from None
    if len(box) != 6 or not all(math.isfinite(v) for v in box + [volume, area]) or volume <= 0 or area <= 0:
        raise CadError(f"{path.name}: its solid has no volume")
    # OpenCASCADE widens every bounding box by its tolerance
    pad = 1e-7
    extent = tuple((box[i] + pad, box[i + 3] - pad) for i in range(3))
    if any(lo >= hi for lo, hi in extent):
        raise CadError(f"{path.name}: its solid is flat")
    return {"extent": extent, "volume": volume, "area": area}
