"""The run folder: its layout, the mark fsi leaves in it (run.json), and the lock.

Layout of a run folder::

    run.json      written first: {"fsi_run": 1, "fsi_version": ..., "case": ...}, the mark
                  of a folder fsi owns (it clears or resumes no other) and the case
    run.lock      held (flock) by the one fsi process working in the folder
    summary.json  history.csv
    scripts/  mesh.edp fluid.edp structure.edp   (as rendered)
    logs/     mesh.log fluid_0001.log structure_0001.log ...
    work/     meshes and field files exchanged with FreeFem++
    vtk/      fluid_final.vtu structure_final.vtu, per-iteration files, *.pvd
    figures/  deformed_structure.png velocity.png
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

from .. import files, protocol, runlock
from ..version import __version__
from ..files import write_json
from ..case import Case
from ..errors import CaseError, IOFailure

RUN_ENTRIES = (protocol.SUMMARY, protocol.HISTORY, protocol.RUN_MARK, "scripts", "logs", "work", "vtk", "figures")
RESULT_FOLDERS = ("scripts", "logs", "work", "vtk", "figures")
LOCK_FILE = "run.lock"
RUN_MARKER = 1  # run.json's "fsi_run": the version of this folder layout
RESUMABLE = ("interrupted", "freefem_failed", "io_failed")
CHECKPOINT = "checkpoint.npz"  # in work/: the whole checkpoint, one file (runner/checkpoint.py)
_OLD_CHECKPOINT = "checkpoint.json"  # beside it, from fsi before the checkpoint was one file
# what fields.replacing leaves of summary.json, history.csv or run.json when killed mid-write
_TEMP_LEFTOVER = re.compile("|".join(rf"\.{re.escape(Path(n).stem)}\.tmp\d+(-[0-9a-f]{{8}})?{re.escape(Path(n).suffix)}"
                                     for n in (protocol.SUMMARY, protocol.HISTORY, protocol.RUN_MARK)))


def holds_run(folder: Path) -> bool:
    return folder.is_dir() and any((folder / name).exists() for name in (protocol.SUMMARY, "work", "scripts"))


def read_json(path: Path, key: str):
    """An untrusted JSON file (one fsi wrote, perhaps since damaged): CaseError under `key` naming it."""
    try:
        text = files.read_text(path)
    except FileNotFoundError:
        raise CaseError(key, f"{path} is missing") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(key, f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise CaseError(key, f"{path} is not JSON ({exc})") from None


def is_marker(data) -> bool:
    """Whether `data` (run.json, parsed) is what fsi writes first in a run folder."""
    return (isinstance(data, dict) and type(data.get("fsi_run")) is int and data["fsi_run"] == RUN_MARKER
            and isinstance(data.get("fsi_version"), str))


def read_marker(folder: Path) -> dict | None:
    """The run.json of an fsi run folder, or None when the folder has none fsi wrote."""
    path = Path(folder) / protocol.RUN_MARK
    try:
        data = read_json(path, protocol.RUN_MARK)
    except CaseError:
        return None
    return data if is_marker(data) else None


def write_marker(folder: Path, case: Case) -> None:
    write_json(Path(folder) / protocol.RUN_MARK,
                      {"fsi_run": RUN_MARKER, "fsi_version": __version__, "case": case.model_dump(mode="json")})


def make_folder(folder: Path) -> None:
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise IOFailure.from_os(exc, folder) from None


def inspect_folder(folder: Path, key: str = "output.folder") -> bool:
    """True when `folder` holds an fsi run, False when it is missing or empty (but for the lock
    file); anything else is not fsi's to touch: CaseError, so nothing is written."""
    folder = Path(folder)
    try:
        if folder.exists() and not folder.is_dir():
            raise CaseError(key, f"{folder} exists and is not a folder")
        if not folder.is_dir():
            return False
        names = [name for name in os.listdir(folder) if name != LOCK_FILE]
    except ValueError:  # a NUL in the name: the OS cannot even be asked
        raise CaseError(key, f"{folder!r}: a folder name cannot hold a NUL character") from None
    except OSError as exc:
        raise IOFailure.from_os(exc, folder) from None
    if not names:
        return False
    if read_marker(folder) is None:
        raise CaseError(key, f"{folder} is not an fsi run folder (it holds files but no run.json written by fsi); "
                             "fsi clears and writes only its own run folders: choose an empty or new folder")
    return True


def symlinks(folder: Path) -> list[Path]:
    """Links among the entries fsi writes in a run folder (its result folders searched throughout):
    writing through one would change a file outside the run."""
    found = []
    for name in RUN_ENTRIES + (LOCK_FILE,):
        path = Path(folder) / name
        if path.is_symlink():
            found.append(path)
        elif name in RESULT_FOLDERS and path.is_dir():
            for root, dirs, files in os.walk(path):  # does not descend into linked folders: they are listed
                found += [Path(root) / n for n in sorted(dirs + files) if os.path.islink(os.path.join(root, n))]
    return found


def hard_links(folder: Path) -> list[Path]:
    """Files of a run folder that are also linked from outside it (a `cp -al` snapshot, a link
    someone made): more names than the folder itself holds. Links fsi makes inside the folder (a
    reused fluid solution shares its predecessor's file) are counted and allowed."""
    seen: dict[tuple[int, int], list] = {}
    for name in RUN_ENTRIES + (LOCK_FILE,):
        path = Path(folder) / name
        paths = [path]
        if name in RESULT_FOLDERS and path.is_dir() and not path.is_symlink():
            paths = [Path(root) / n for root, _, files in os.walk(path) for n in sorted(files)]
        for entry in paths:
            try:
                st = entry.lstat()
            except OSError:
                continue
            if os.path.isfile(entry) and not entry.is_symlink() and st.st_nlink > 1:
                seen.setdefault((st.st_dev, st.st_ino), [st.st_nlink]).append(entry)
    return [found[1] for found in seen.values() if found[0] > len(found) - 1]


def refuse_links(folder: Path, key: str) -> None:
    links = symlinks(folder)
    if links:
        more = f" (and {len(links) - 1} more)" if len(links) > 1 else ""
        raise CaseError(key, f"{links[0]} is a symbolic link (to {os.readlink(links[0])}){more}; fsi writes only "
                             "real files in a run folder, never through a link: remove it")
    linked = hard_links(folder)
    if linked:
        more = f" (and {len(linked) - 1} more)" if len(linked) > 1 else ""
        raise CaseError(key, f"{linked[0]} is a hard link to a file outside the run folder{more} (a `cp -al` copy?); "
                             "fsi writes only files of its own there: copy the run with `cp -a` instead")
    refuse_strangers(Path(folder) / "work", key)


def strangers(work: Path) -> list[Path]:
    """Entries of a run's work/ that are not files fsi or its scripts write (protocol.work_file):
    a folder, a link, a plugin, a freefem++.pref."""
    try:
        with os.scandir(work) as entries:
            return sorted(Path(e.path) for e in entries
                          if not (e.is_file(follow_symlinks=False) and protocol.work_file(e.name)))
    except FileNotFoundError:
        return []
    except NotADirectoryError:
        return [Path(work)]
    except OSError as exc:
        raise IOFailure.from_os(exc, work, "read") from None


def refuse_strangers(work: Path, key: str) -> None:
    """CaseError naming the first entry of work/ fsi did not write: FreeFem++ runs there, and would
    load a plugin or read a preference file (its load path) planted there."""
    found = strangers(work)
    if found:
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        raise CaseError(key, f"{found[0]} was not written by fsi{more}: FreeFem++ runs in {Path(work).name}/ and "
                             "could load it as a plugin or a preference file; remove it")


def clear(folder: Path) -> None:
    # the checkpoint first: a run killed while clearing must not leave one for --resume to pair with the next case
    targets = [folder / "work" / name for name in (CHECKPOINT, _OLD_CHECKPOINT)]
    targets += [folder / name for name in RUN_ENTRIES if name != protocol.RUN_MARK]  # run.json: replaced by the next mark
    targets += [folder / name for name in sorted(os.listdir(folder)) if _TEMP_LEFTOVER.fullmatch(name)]
    for target in targets:
        try:
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            else:
                target.unlink(missing_ok=True)
        except OSError as exc:
            raise IOFailure.from_os(exc, target, "remove") from None


def cleanable(folder: Path, key: str = "DIR") -> list[Path]:
    """The entries `fsi clean` removes from a run folder, checked by the rules --force follows: a
    folder fsi did not mark is refused, so is one with a link among fsi's entries, a file of work/
    fsi did not write, or the lock held by a running fsi. Nothing else of the folder is listed."""
    folder = Path(folder)
    if not folder.is_dir() or folder.is_symlink():
        raise CaseError(key, f"{folder} is not a folder" + (" (a symbolic link)" if folder.is_symlink() else ""))
    if runlock.is_held(folder / LOCK_FILE):
        raise CaseError(key, f"{folder} is in use by {runlock.holder(folder / LOCK_FILE)}: stop that run first")
    if inspect_folder(folder, key):
        refuse_links(folder, key)
    names = [n for n in RUN_ENTRIES + (LOCK_FILE,) if os.path.lexists(folder / n)]
    names += [n for n in sorted(os.listdir(folder)) if _TEMP_LEFTOVER.fullmatch(n)]
    return [folder / n for n in names]


def clean(folder: Path, key: str = "DIR") -> list[Path]:
    """Remove what fsi wrote in a run folder (`cleanable`), the folder too when nothing else is
    left in it; the entries removed. The lock is held throughout, so no run starts meanwhile, and
    run.json goes last: a clean cut short leaves a folder fsi still knows as its own."""
    folder = Path(folder)
    entries = cleanable(folder, key)
    if not entries:
        return []
    with locked(folder, key):
        clear(folder)
        for name in (protocol.RUN_MARK, LOCK_FILE):
            try:
                (folder / name).unlink(missing_ok=True)
            except OSError as exc:
                raise IOFailure.from_os(exc, folder / name, "remove") from None
    try:
        folder.rmdir()
    except OSError:  # the user's own files stay, and so does the folder holding them
        pass
    return entries


def prepare_folder(folder: Path, force: bool, key: str = "output.folder") -> None:
    """Make `folder` ready for a new run, holding its lock: refuse to mix two runs in one folder,
    and to touch a folder fsi did not make; with force, clear the entries fsi writes, only them."""
    folder = Path(folder)
    if inspect_folder(folder, key):
        refuse_links(folder, key)
        if not force:
            raise CaseError(key, f"{folder} holds another run; choose another folder or use --force")
        clear(folder)
    make_folder(folder)


def locked(folder: Path, key: str):
    """The folder's lock, for the whole of a run or a resume."""
    return runlock.hold(Path(folder) / LOCK_FILE, key)
