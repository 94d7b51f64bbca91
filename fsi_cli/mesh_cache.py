"""Meshes shared by the points of a sweep or a study.

Points that differ only in what the mesh step does not read (epsilon, the
tolerance, the coupling...) render the same mesh script: its outputs are the
same files, so only the first point runs it. The key is the script's text and
the bytes of the input meshes it reads, so a different mesh can never be taken
for the cached one.

A cache entry is input like any other: its manifest.json lists the files the
mesh step wrote, with their sizes and SHA-256. A point restores only those
names (protocol.MESH_STEP_FILES), only real files matching the manifest; a file
planted in an entry (a plugin FreeFem++ would load from the point's work/) is
never copied, and an entry that does not match is not used.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

from .files import atomic_write_text, read_bytes, replacing
from . import protocol

INPUT_MESHES = (protocol.FLUID_INPUT_MESH, protocol.STRUCTURE_INPUT_MESH)
MANIFEST = "manifest.json"
MAX_FILE_BYTES = 1 << 31


def key(script: Path, work: Path) -> str:
    digest = hashlib.sha256(Path(script).read_bytes())
    for name in INPUT_MESHES:
        path = Path(work) / name
        if path.is_file():
            digest.update(name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:24]


def _read_regular(path: Path) -> bytes:
    """The bytes of a regular file, never through a link, never blocking on a FIFO (OSError otherwise)."""
    return read_bytes(path, MAX_FILE_BYTES)


def _manifest(entry: Path) -> dict[str, dict] | None:
    """The entry's files as stored (name -> size, sha256), or None when it is not one fsi wrote."""
    try:
        data = json.loads(_read_regular(entry / MANIFEST))
    except (OSError, ValueError, RecursionError):
        return None
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, dict) or not files or not set(files) <= set(protocol.mesh_step_files()):
        return None
    for meta in files.values():
        if not (isinstance(meta, dict) and type(meta.get("size")) is int and isinstance(meta.get("sha256"), str)):
            return None
    return files


def restore(cache: Path, mesh_key: str, work: Path, log: Path) -> bool:
    """Copy a cached mesh step's outputs into `work` (and its log); False when there is none,
    when it cannot be read or does not match its manifest: the point then runs its own mesh step,
    which rewrites them all."""
    entry = Path(cache) / mesh_key
    try:
        if entry.is_symlink() or (entry / "work").is_symlink():
            return False
        files = _manifest(entry)
        if files is None:
            return False
        contents = {}
        for name, meta in files.items():
            data = _read_regular(entry / "work" / name)
            if len(data) != meta["size"] or hashlib.sha256(data).hexdigest() != meta["sha256"]:
                return False
            contents[name] = data
        for name, data in contents.items():
            with replacing(Path(work) / name) as tmp:  # a new file: never written through a link at the name
                tmp.write_bytes(data)
        stored_log = _read_regular(entry / "mesh.log").decode(errors="replace")
        atomic_write_text(Path(log), stored_log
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
        if (entry / MANIFEST).is_file():
            return
        shutil.rmtree(staging, ignore_errors=True)
        (staging / "work").mkdir(parents=True)
        files = {}
        for name in protocol.mesh_step_files():
            path = Path(work) / name
            if not path.is_file():
                continue
            data = _read_regular(path)
            (staging / "work" / name).write_bytes(data)
            files[name] = {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
        shutil.copyfile(log, staging / "mesh.log")
        # the manifest last: an entry without one is never restored
        (staging / MANIFEST).write_text(json.dumps({"files": files}, indent=1))
        staging.rename(entry)
    except OSError:  # unwritable, or another point stored the same mesh meanwhile
        shutil.rmtree(staging, ignore_errors=True)
