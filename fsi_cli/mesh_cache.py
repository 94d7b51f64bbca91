"""Meshes shared by the points of a sweep or a study.

Points that differ only in what the mesh step does not read (epsilon, the
tolerance, the coupling...) render the same mesh script: its outputs are the
same files, so only the first point runs it. The key is the script's text and
the bytes of the input meshes it reads, so a different mesh can never be taken
for the cached one.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

from . import files
from .fields import replacing

INPUT_MESHES = ("fluid_input.msh", "structure_input.msh")


def key(script: Path, work: Path) -> str:
    digest = hashlib.sha256(Path(script).read_bytes())
    for name in INPUT_MESHES:
        path = Path(work) / name
        if path.is_file():
            digest.update(name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:24]


def restore(cache: Path, mesh_key: str, work: Path, log: Path) -> bool:
    """Copy a cached mesh step's outputs into `work` (and its log); False when there is none,
    or when it cannot be read: the point then runs its own mesh step, which rewrites them all."""
    entry = Path(cache) / mesh_key
    try:
        if not (entry / "complete").is_file():
            return False
        for path in (entry / "work").iterdir():
            # bounded, regular files only: a FIFO or a link to /dev/zero planted in a shared cache
            # must not hang the point or fill its disk
            data = files.read_bytes(path, files.FIELD_LIMIT)
            with replacing(Path(work) / path.name) as tmp:
                tmp.write_bytes(data)
        with replacing(Path(log)) as tmp:
            tmp.write_text(files.read_bytes(entry / "mesh.log", files.JSON_LIMIT).decode(errors="replace")
                           + f"\n[fsi] this mesh step was not run again: its outputs come from {entry}\n"
                           "[fsi] (the same mesh script and input meshes as the point that ran it)\n")
    except OSError:
        return False
    return True


def store(cache: Path, mesh_key: str, work: Path, log: Path) -> None:
    """Keep the outputs of a mesh step that just ran; a concurrent point may have done it first.
    A cache that cannot be written only costs the next points their own mesh steps."""
    entry = Path(cache) / mesh_key
    staging = Path(cache) / f".{mesh_key}.{os.getpid()}.{id(work)}"
    try:
        if (entry / "complete").is_file():
            return
        shutil.rmtree(staging, ignore_errors=True)
        (staging / "work").mkdir(parents=True)
        for path in Path(work).iterdir():
            if path.is_file() and path.name not in INPUT_MESHES:
                shutil.copyfile(path, staging / "work" / path.name)
        shutil.copyfile(log, staging / "mesh.log")
        (staging / "complete").write_text("")
        staging.rename(entry)
    except OSError:  # unwritable, or another point stored the same mesh meanwhile
        shutil.rmtree(staging, ignore_errors=True)
