"""Meshes from gmsh files (read with meshio), converted for FreeFEM. A gmsh file is untrusted
input: its header, names and cells are checked here before and after meshio.

A gmsh mesh brings triangles and named boundary lines (physical groups of
dimension 1); FreeFEM gets the same mesh in its own format, with each
boundary edge labelled by its physical tag, so conditions refer to names.

Mesh files are untrusted input: physical names end up in FreeFEM scripts
and file names, and meshio trusts the counts a file announces. So a file is
checked before meshio sees it (size, the $MeshFormat header, the physical
names, the announced node and element counts) and the mesh after (cell
types, tags, indices, geometry). Limits:

- MAX_FILE_BYTES: 200 MiB on disk (meshio holds about twice the file in memory);
- MAX_VERTICES, MAX_ELEMENTS: 4 and 8 million, as announced in the headers and
  as read (the run's own triangle limit, case.MAX_TRIANGLES, is lower and can be
  lifted with --force; these cannot);
- MAX_PHYSICAL_NAMES: 10 000 physical groups.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import os
import re
import shlex
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import one_line
from .fields import TriMesh
from .files import atomic_write_text

MAX_FILE_BYTES = 200 * 1024 * 1024
MAX_VERTICES = 4_000_000
MAX_ELEMENTS = 8_000_000
MAX_PHYSICAL_NAMES = 10_000

# Physical names become FreeFEM comments, condition keys and file names: plain names only.
# fullmatch, because re.match with "$" accepts a trailing newline.
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")
NAME_RULE = "a letter, then up to 63 letters, digits or underscores"

# FreeFEM labels are C ints
MAX_TAG = 2**31 - 1

# relative to the longest edge squared: a triangle thinner than this is a line to FreeFEM
DEGENERATE = 1e-12


class MeshFileError(ValueError):
    """The mesh file cannot be used; the message says why."""


@dataclass(frozen=True)
class NamedMesh:
    mesh: TriMesh
    boundaries: dict[str, int]  # physical name -> label

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        p = self.mesh.points
        return float(p[:, 0].min()), float(p[:, 0].max()), float(p[:, 1].min()), float(p[:, 1].max())

    def mean_edge(self) -> float:
        t, p = self.mesh.triangles, self.mesh.points
        lengths = [np.linalg.norm(p[t[:, i]] - p[t[:, (i + 1) % 3]], axis=1) for i in range(3)]
        return float(np.mean(np.concatenate(lengths)))


def resolve(path_text: str, base_dir: Path | None) -> Path:
    """A mesh path from a case file: relative to the case file, and a regular file."""
    path = Path(path_text)
    if not path.is_absolute():
        path = (base_dir or Path.cwd()) / path
    if not path.exists():
        raise MeshFileError(f"no such file: {path}")
    if not path.is_file():
        raise MeshFileError(f"not a regular file: {path}")
    if not os.access(path, os.R_OK):
        raise MeshFileError(f"not readable: {path}")
    if path.stat().st_size == 0:
        raise MeshFileError(f"empty file: {path}")
    return path.resolve()


def _one_line(text: str, limit: int = 160) -> str:
    """Foreign text (meshio's messages, file contents) for a one-line message."""
    return one_line(" ".join(str(text).split()), limit)


def _label(path: Path) -> str:
    # the file name comes from the case file: a control character in it must not break the line
    return path.name if path.name.isprintable() else repr(path.name)


@dataclass(frozen=True)
class _Header:
    version: str
    binary: bool
    groups: list[tuple[int, int, str]]  # (dimension, tag, name) as written in $PhysicalNames
    data_size: int = 8
    nodes_at: int = -1  # offset just past the $Nodes line
    elements_at: int = -1  # and the $Elements line


def _section(buf, name: bytes, start: int = 0) -> int:
    """Offset just past the line `$name`, or -1."""
    needle = b"\n$" + name
    pos = start
    while True:
        pos = buf.find(needle, pos)
        if pos < 0:
            return -1
        end = pos + len(needle)
        if buf[end:end + 1] == b"\n":
            return end + 1
        if buf[end:end + 2] == b"\r\n":
            return end + 2
        pos = end


def _line(buf, pos: int, limit: int = 256) -> bytes:
    chunk = buf[pos:pos + limit]
    return chunk.split(b"\n", 1)[0]


def _scan(buf, label: str) -> _Header:
    """What meshio would trust without looking: the header, the names, the announced counts."""
    if _line(buf, 0, 64).strip() != b"$MeshFormat":
        raise MeshFileError(f"{label}: not a gmsh mesh (it does not start with $MeshFormat)")
    first = buf.find(b"\n") + 1
    words = _line(buf, first, 64).split()
    try:
        version, kind, size = words[0].decode("ascii"), words[1], int(words[2])
        float(version)
    except (IndexError, ValueError, UnicodeDecodeError):
        raise MeshFileError(f"{label}: not a gmsh mesh (unreadable $MeshFormat line)") from None
    if kind not in (b"0", b"1") or size not in (4, 8):
        raise MeshFileError(f"{label}: not a gmsh mesh (unreadable $MeshFormat line)")
    major = version.split(".")[0]
    if major not in ("2", "4") or (major == "4" and version != "4.1"):
        raise MeshFileError(f"{label}: gmsh format version {version} is not supported (save as version 2.2 or 4.1)")
    binary = kind == b"1"
    groups = _physical_names(buf, label)
    nodes_at = _section(buf, b"Nodes", first)
    elements_at = _section(buf, b"Elements", first)
    for section, limit, what in ((b"Nodes", MAX_VERTICES, "nodes"), (b"Elements", MAX_ELEMENTS, "elements")):
        pos = _section(buf, section, first)
        if pos < 0:
            continue
        try:
            if binary and major == "4":
                # the 4.x binary count line is numEntityBlocks numItems ... as size_t
                count = struct.unpack("=" + ("Q" if size == 8 else "I") * 2, buf[pos:pos + 2 * size])[1]
            else:
                numbers = [int(w) for w in _line(buf, pos).split()]
                count = numbers[0] if major == "2" else numbers[1]
        except (IndexError, ValueError, struct.error):
            raise MeshFileError(f"{label}: not a readable gmsh mesh (unreadable ${section.decode()} header)") from None
        if count > limit:
            raise MeshFileError(f"{label}: the file announces {count:,} {what} (limit {limit:,})")
        if section == b"Elements" and major == "2" and not binary:
            _check_node_numbers_22(buf, pos, count, label)
    return _Header(version, binary, groups, size, nodes_at, elements_at)


# gaps in the node numbers are allowed (gmsh leaves them when it saves a part of a model), but
# meshio allocates an index by the largest number: a 2 KB file with node 1e9 took 4 GB
NODE_TAG_RATIO = 4
NODE_TAG_SLACK = 1000


def _check_node_tags(f, header: _Header, label: str) -> None:
    """The node numbers, read as meshio reads them, before meshio builds its index from them."""
    if header.nodes_at < 0:
        return
    from meshio.gmsh import _gmsh22, _gmsh41

    f.seek(header.nodes_at)
    try:
        if header.version.startswith("2"):
            _, tags = _gmsh22._read_nodes(f, not header.binary)
            tags = np.asarray(tags)
        else:
            _, tags, _ = _gmsh41._read_nodes(f, not header.binary, header.data_size)
            tags = np.asarray(tags) + 1  # meshio 4.1 returns them from 0
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - as in _read_meshio: any failure means unreadable
        reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        raise MeshFileError(f"{label}: not a readable gmsh mesh (the $Nodes section: {_one_line(reason)})") from None
    if len(tags) == 0:
        return
    largest = NODE_TAG_RATIO * len(tags) + NODE_TAG_SLACK
    finite = np.isfinite(tags)
    broken = ~finite | (tags != np.round(np.where(finite, tags, 0)))
    if np.any(broken):
        raise MeshFileError(f"{label}: node number {_one_line(repr(tags[broken][0].item()), 40)} is not a whole number")
    low, high = tags < 1, tags > largest
    if np.any(low | high):
        shown = int(tags[low | high][0])
        why = ("node numbers start at 1" if shown < 1 else
               f"at most {NODE_TAG_RATIO} times the {len(tags):,} nodes plus {NODE_TAG_SLACK:,}: "
               "the reader allocates by the largest number")
        raise MeshFileError(f"{label}: node number {shown:,} is out of range ({why})")
    ordered = np.sort(tags)
    repeated = int(np.count_nonzero(ordered[1:] == ordered[:-1]))
    if repeated:
        raise MeshFileError(f"{label}: {repeated} node number(s) given to two nodes")


MAX_ELEMENT_BLOCKS = 100_000


def _check_element_blocks_41(f, header: _Header, file_size: int, label: str) -> None:
    """meshio 4.1 allocates each element block's announced count once per physical group of its
    entity, before it reads the block (docs/security.md has what a small file cost). So each
    block's count must fit the announced total and the bytes left in the file (a number takes
    at least 2 bytes as text, data_size in binary)."""
    if header.elements_at < 0 or not header.version.startswith("4"):
        return
    from functools import partial

    from meshio._common import num_nodes_per_cell
    from meshio.gmsh.common import _gmsh_to_meshio_type

    size_t = np.uint64 if header.data_size == 8 else np.uint32
    read = partial(np.fromfile, sep="" if header.binary else " ")
    number_bytes = header.data_size if header.binary else 2
    f.seek(header.elements_at)
    try:
        blocks, total, _, _ = (int(v) for v in read(f, size_t, 4))
        if blocks > MAX_ELEMENT_BLOCKS:
            raise MeshFileError(f"{label}: {blocks:,} element blocks (limit {MAX_ELEMENT_BLOCKS:,})")
        seen = 0
        for _ in range(blocks):
            _, _, kind = (int(v) for v in read(f, np.int32, 3))
            (count,) = (int(v) for v in read(f, size_t, 1))
            width = 1 + num_nodes_per_cell[_gmsh_to_meshio_type[kind]]
            if seen + count > total or count * width * number_bytes > file_size - f.tell():
                raise MeshFileError(f"{label}: an element block announces {count:,} elements, more than the "
                                    f"file announces ({total:,}) or holds")
            if header.binary:
                f.seek(count * width * header.data_size, os.SEEK_CUR)
            elif len(read(f, size_t, count * width)) < count * width:
                raise ValueError("fewer numbers than announced")
            seen += count
    except MeshFileError:
        raise
    except (ValueError, KeyError, TypeError, OSError) as exc:
        raise MeshFileError(f"{label}: not a readable gmsh mesh (the $Elements section: "
                            f"{_one_line(type(exc).__name__ + ': ' + str(exc))})") from None


# a token 0 or a minus sign somewhere in $Elements: only then is the slow line-by-line check needed
_SUSPECT = re.compile(rb"(?:^|[ \t])0(?:[ \t\r\n]|$)|-", re.M)


def _check_node_numbers_22(buf, pos: int, count: int, label: str) -> None:
    """meshio 2.2 reads node number 0 (or below) as the file's last node, without a word: refuse it.
    (Numbers above the largest node make meshio fail; numbers in a gap show as -1 after reading.)"""
    from meshio._common import num_nodes_per_cell
    from meshio.gmsh.common import _gmsh_to_meshio_type

    end = buf.find(b"\n$EndElements", pos)
    if end < 0 or not _SUSPECT.search(buf, buf.find(b"\n", pos) + 1, end):
        return
    buf.seek(pos)
    buf.readline()  # the count
    bad = 0
    for _ in range(count):  # line by line from the map: no copy of a large section
        line = buf.readline()
        try:
            words = line.split()
            n = num_nodes_per_cell[_gmsh_to_meshio_type[int(words[1])]]
            bad += min(int(w) for w in words[-n:]) < 1
        except (IndexError, KeyError, ValueError):
            return  # malformed: meshio says so
    if bad:
        raise MeshFileError(f"{label}: {bad} element(s) use node number 0 or below (node numbers start at 1)")


def _physical_names(buf, label: str) -> list[tuple[int, int, str]]:
    """$PhysicalNames as meshio reads it (shlex, one group a line), but every entry kept:
    meshio keeps the last of two entries with one name, hiding the other tag."""
    groups: list[tuple[int, int, str]] = []
    start = _section(buf, b"PhysicalNames")
    while start >= 0:  # meshio reads every such section, so all are checked
        end = buf.find(b"\n$EndPhysicalNames", start - 1)
        if end < 0:
            raise MeshFileError(f"{label}: not a readable gmsh mesh ($PhysicalNames is not closed)")
        lines = bytes(buf[start:end]).decode("utf-8", "replace").split("\n")
        try:
            count = int(lines[0])
        except ValueError:
            raise MeshFileError(f"{label}: not a readable gmsh mesh (unreadable $PhysicalNames count)") from None
        if count + len(groups) > MAX_PHYSICAL_NAMES:
            raise MeshFileError(f"{label}: more than {MAX_PHYSICAL_NAMES:,} physical groups")
        if count > len(lines) - 1:
            raise MeshFileError(f"{label}: not a readable gmsh mesh ($PhysicalNames holds fewer than {count} names)")
        # split on "\n" only, like meshio's readline: a "\r" inside a quoted name stays in the name
        for line in lines[1:1 + count]:
            try:
                words = shlex.split(line)
                if len(words) != 3:
                    raise ValueError
                groups.append((int(words[0]), int(words[1]), words[2]))
            except ValueError:
                raise MeshFileError(f"{label}: malformed physical name line {_one_line(repr(line), 80)} "
                                    "(expected: dimension tag \"name\")") from None
        start = _section(buf, b"PhysicalNames", end)
    return groups


def _check_groups(groups: list[tuple[int, int, str]], label: str, dim: int = 1) -> dict[str, int]:
    """Names of the lines and surfaces are plain and unique, one tag each; returns the names of
    dimension `dim` (the boundary lines of a 2D mesh, the boundary surfaces of a 3D one)."""
    seen: dict[str, tuple[int, int]] = {}
    owner: dict[tuple[int, int], str] = {}
    for group_dim, tag, name in groups:
        if group_dim not in (1, 2):
            continue  # points and volumes are never read
        if not NAME.fullmatch(name):
            raise MeshFileError(f"{label}: physical name {_one_line(repr(name), 80)} is not a plain name ({NAME_RULE})")
        if not 1 <= tag <= MAX_TAG:
            raise MeshFileError(f"{label}: physical name {name!r} has tag {tag} (tags are 1 to {MAX_TAG})")
        if name in seen:
            raise MeshFileError(f"{label}: physical name {name!r} is given to two groups "
                                f"(dimension {seen[name][0]} tag {seen[name][1]} and dimension {group_dim} tag {tag})")
        if (group_dim, tag) in owner:
            raise MeshFileError(f"{label}: physical tag {tag} (dimension {group_dim}) has two names, "
                                f"{owner[group_dim, tag]!r} and {name!r}")
        seen[name] = (group_dim, tag)
        owner[group_dim, tag] = name
    return {name: tag for (d, tag), name in owner.items() if d == dim}


def _read_meshio(f, label: str):
    from meshio.gmsh.main import read_buffer

    f.seek(0)
    # meshio prints warnings to stderr (the CLI promises one line) and, on some garbage, exits
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr):
            m = read_buffer(f)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - SystemExit and all the kinds meshio raises mean "not a gmsh mesh"
        reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        raise MeshFileError(f"{label}: not a readable gmsh mesh ({_one_line(reason)})") from None
    if "not closed" in stderr.getvalue():
        raise MeshFileError(f"{label}: not a readable gmsh mesh (truncated: {_one_line(stderr.getvalue(), 80)})")
    return m


# physical points carry nothing fsi reads; any other cell that is not a linear triangle or line
# would be dropped or misread, so it is refused by name
_IGNORED_CELLS = {"vertex"}


def cell_blocks(m, cell: str, boundary: str, ignored: set[str], label: str, only: str):
    """meshio's blocks of `cell` (the mesh's elements) and of `boundary` with their physical tags
    (0 where the file gives none); any other kind but `ignored` is refused, saying `only`."""
    physical = m.cell_data.get("gmsh:physical")
    cells, sides, tags = [], [], []
    for i, block in enumerate(m.cells):
        if block.type == cell:
            cells.append(block.data)
        elif block.type == boundary:
            sides.append(block.data)
            tags.append(physical[i] if physical is not None else np.zeros(len(block.data), dtype=int))
        elif block.type not in ignored:
            raise MeshFileError(f"{label}: {len(block.data)} {block.type} cell(s): {only}")
    n_cells = sum(len(b.data) for b in m.cells)
    if n_cells > MAX_ELEMENTS:
        raise MeshFileError(f"{label}: {n_cells:,} elements (limit {MAX_ELEMENTS:,})")
    return cells, sides, tags


def node_indices(blocks: list, width: int, n_points: int, what: str, label: str) -> np.ndarray:
    """The blocks of one kind of cell as one (n, width) array of node indices, each a node the file
    defines: meshio turns a node number the file does not define into an index out of range, or
    -1 (which numpy would quietly read as the last node)."""
    cells = np.concatenate(blocks).astype(np.int64).reshape(-1, width)
    outside = np.any((cells < 0) | (cells >= n_points), axis=1)
    if np.any(outside):
        raise MeshFileError(f"{label}: {int(outside.sum())} {what}(s) use nodes the file does not define")
    return cells


def read_gmsh(path: Path) -> NamedMesh:
    m, names, label = read_checked(path, 1)
    return _convert(m, names, label)


def read_checked(path: Path, dim: int) -> tuple[object, dict[str, int], str]:
    """A gmsh file read by meshio after every check of what meshio would trust unread: (the
    meshio mesh, the physical names of dimension `dim` and their tags, the file's printable name)."""
    label = _label(path)
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise MeshFileError(f"{label}: cannot open ({exc.strerror})") from None
    with f:
        # the size of what is open, not of what the name pointed to a moment ago
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            raise MeshFileError(f"{label}: empty file")
        if size > MAX_FILE_BYTES:
            raise MeshFileError(f"{label}: {size / 2**20:,.0f} MiB (limit {MAX_FILE_BYTES // 2**20} MiB)")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            header = _scan(buf, label)
        names = _check_groups(header.groups, label, dim)
        _check_node_tags(f, header, label)
        _check_element_blocks_41(f, header, size, label)
        m = _read_meshio(f, label)
    return m, names, label


def _convert(m, names: dict[str, int], label: str) -> NamedMesh:
    raw = np.asarray(m.points, dtype=float)
    if raw.ndim != 2 or raw.shape[1] not in (2, 3) or len(raw) == 0:
        raise MeshFileError(f"{label}: no nodes")
    if len(raw) > MAX_VERTICES:
        raise MeshFileError(f"{label}: {len(raw):,} nodes (limit {MAX_VERTICES:,})")
    bad = ~np.all(np.isfinite(raw), axis=1)
    if np.any(bad):
        raise MeshFileError(f"{label}: {int(bad.sum())} node(s) with non-finite coordinates (nan or inf)")
    if raw.shape[1] > 2 and np.abs(raw[:, 2]).max() > 1e-12:
        raise MeshFileError(f"{label}: the mesh is not planar (z is not 0)")
    points = raw[:, :2]
    n_points = len(points)

    tris, edges, edge_tags = cell_blocks(m, "triangle", "line", _IGNORED_CELLS, label,
                                         "only linear triangles and lines are read (mesh with Mesh.ElementOrder = 1 "
                                         "and no recombination)")
    if not tris:
        raise MeshFileError(f"{label}: no triangles")
    if not edges or not names:
        raise MeshFileError(f"{label}: no named boundary lines (gmsh physical groups of dimension 1)")
    triangles = node_indices(tris, 3, n_points, "triangle", label)
    edges_all = node_indices(edges, 2, n_points, "boundary line", label)
    tags_all = np.concatenate(edge_tags).astype(np.int64)

    _check_tags(tags_all, names, label)

    ordered = np.sort(triangles, axis=1)
    n_unique = len(np.unique(ordered, axis=0))
    if n_unique < len(triangles):
        raise MeshFileError(f"{label}: {len(triangles) - n_unique} triangle(s) listed twice (same three nodes)")

    # a named line off the triangles would label nothing in FreeFEM (the condition silently lost)
    def keys(pairs):
        lo, hi = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
        return lo * n_points + hi

    sides = np.concatenate([keys(triangles[:, [i, (i + 1) % 3]]) for i in range(3)])
    off = ~np.isin(keys(edges_all), sides)
    if np.any(off):
        by_name = {n: t for n, t in names.items() if np.any(tags_all[off] == t)}
        raise MeshFileError(f"{label}: {int(off.sum())} boundary line(s) of {', '.join(map(repr, by_name))} "
                            "are not edges of any triangle")

    used = np.unique(triangles)
    # keep only the nodes the triangles use (gmsh files also hold geometry points)
    remap = -np.ones(n_points, dtype=np.int64)
    remap[used] = np.arange(len(used))
    kept = points[used]
    _check_geometry(kept, label)
    mesh = TriMesh(kept, remap[triangles], np.ones(len(triangles), dtype=np.int64),
                   remap[edges_all], tags_all)
    # FreeFEM wants counter-clockwise triangles
    flip = mesh.areas() < 0
    if np.any(flip):
        t = mesh.triangles.copy()
        t[flip] = t[flip][:, [0, 2, 1]]
        mesh = TriMesh(mesh.points, t, mesh.triangle_labels, mesh.edges, mesh.edge_labels)
    p, t = mesh.points, mesh.triangles
    longest = np.max([np.sum((p[t[:, i]] - p[t[:, (i + 1) % 3]]) ** 2, axis=1) for i in range(3)], axis=0)
    thin = mesh.areas() <= DEGENERATE * longest
    if np.any(thin):
        raise MeshFileError(f"{label}: {int(thin.sum())} degenerate triangle(s) (zero area)")
    _check_cover(mesh, names, label)
    return NamedMesh(mesh, names)


def _check_tags(tags: np.ndarray, names: dict[str, int], label: str) -> None:
    named = np.isin(tags, list(names.values()))
    if not np.all(named):
        stray = sorted(set(tags[~named].tolist()))
        which = "no physical group" if stray == [0] else f"physical tag(s) {', '.join(map(str, stray[:5]))} without a name"
        raise MeshFileError(f"{label}: {int((~named).sum())} boundary line(s) in {which} "
                            "(every boundary line needs a named physical group)")
    for name, tag in names.items():
        if not np.any(tags == tag):
            raise MeshFileError(f"{label}: physical name {name!r} (tag {tag}) has no boundary lines")


def _check_geometry(points: np.ndarray, label: str) -> None:
    """The triangulated nodes span a plane region, each at its own place."""
    extent = float(np.max(points.max(axis=0) - points.min(axis=0)))
    d = points - points[0]
    far = d[np.argmax(np.hypot(d[:, 0], d[:, 1]))]
    if extent == 0 or np.max(np.abs(far[0] * d[:, 1] - far[1] * d[:, 0])) <= DEGENERATE * extent**2:
        raise MeshFileError(f"{label}: all nodes lie on one line (no area to mesh)")
    # two nodes at one place: the triangles on either side are not connected, a crack FreeFEM would solve across
    n_places = len(np.unique(points, axis=0))
    if n_places < len(points):
        raise MeshFileError(f"{label}: {len(points) - n_places} node(s) at the same coordinates as another node "
                            "(merge duplicate nodes in gmsh: Coherence Mesh)")


# the boundary's checks walk its edges in Python: bounded like the built-in box's borders
MAX_BOUNDARY_LOOPS = 1000
MAX_BOUNDARY_EDGES = 200_000


def _at(points: np.ndarray, *nodes) -> str:
    x, y = np.mean(points[list(nodes)], axis=0)
    return f"({x:.6g}, {y:.6g})"


def _check_cover(mesh: TriMesh, names: dict[str, int], label: str) -> None:
    """The triangles cover a plane region once, and every edge of its boundary carries a line.

    FreeFEM takes the triangles as given: a folded or overlapping triangle makes its solve fail
    with pages of errors, or solve on a region covered twice, and a boundary edge without a line
    gets label 0, a stress-free boundary no condition names. Once the triangles are turned
    counter-clockwise, the region is covered once where (a) each edge is a side of one triangle
    (the boundary) or of two on opposite sides, (b) the boundary edges do not meet except at
    their shared nodes, and (c) each boundary loop turns the way its depth among the other loops
    says (counter-clockwise outside, clockwise around a hole): the number of triangles over a
    point is the winding number of the boundary around it, which (a) to (c) keep at 0 or 1."""
    p, t = mesh.points, mesh.triangles
    n = len(p)
    src = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
    dst = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
    key = np.minimum(src, dst) * n + np.maximum(src, dst)
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    first = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]])
    count = np.diff(np.r_[first, len(ordered)])
    if np.any(count > 2):
        i = order[first[count > 2][0]]
        raise MeshFileError(f"{label}: {int(np.sum(count > 2))} edge(s) are sides of three or more triangles "
                            f"(overlapping triangles), one at {_at(p, src[i], dst[i])}")
    pair = first[count == 2]
    same = (src[order[pair]] < dst[order[pair]]) == (src[order[pair + 1]] < dst[order[pair + 1]])
    if np.any(same):
        i = order[pair[same][0]]
        raise MeshFileError(f"{label}: {int(same.sum())} edge(s) have both their triangles on one side "
                            f"(folded or overlapping triangles), one at {_at(p, src[i], dst[i])}")
    once = order[first[count == 1]]
    bsrc, bdst = src[once], dst[once]
    if len(once) > MAX_BOUNDARY_EDGES:
        raise MeshFileError(f"{label}: {len(once):,} boundary edges (limit {MAX_BOUNDARY_EDGES:,}, as for a border "
                            "of the built-in box)")

    lines = mesh.edges
    line_keys = np.minimum(lines[:, 0], lines[:, 1]) * n + np.maximum(lines[:, 0], lines[:, 1])
    # how many triangles each line is a side of, from the sorted sides (isin would sort them again)
    inside = (np.searchsorted(ordered, line_keys, side="right") - np.searchsorted(ordered, line_keys)) == 2
    if np.any(inside):
        which = [name for name, tag in names.items() if np.any(mesh.edge_labels[inside] == tag)]
        a, b = lines[inside][0]
        raise MeshFileError(f"{label}: {int(inside.sum())} boundary line(s) of {', '.join(map(repr, which))} lie inside "
                            f"the mesh (between two triangles, where a condition would act inside the domain), "
                            f"one at {_at(p, a, b)}")
    unique_lines, line_count = np.unique(line_keys, return_counts=True)
    if np.any(line_count > 1):
        k = unique_lines[line_count > 1][0]
        raise MeshFileError(f"{label}: {int(np.sum(line_count > 1))} boundary edge(s) carry two lines, so two "
                            f"conditions (a curve in two physical groups?), one at {_at(p, k // n, k % n)}")
    bare = ~np.isin(key[once], line_keys)
    if np.any(bare):
        i = np.flatnonzero(bare)[0]
        raise MeshFileError(f"{label}: {int(bare.sum())} boundary edge(s) carry no boundary line (FreeFEM would leave "
                            f"them stress-free, under no condition of the case: add them to a named physical "
                            f"line), one at {_at(p, bsrc[i], bdst[i])}")
    out = np.bincount(bsrc, minlength=n)
    if np.any(out > 1):
        v = int(np.flatnonzero(out > 1)[0])
        raise MeshFileError(f"{label}: the boundary touches itself at node {_at(p, v)} (two parts of the mesh "
                            "meet at one node)")

    from .segments import first_meeting

    extent = float(np.max(p.max(axis=0) - p.min(axis=0)))
    segments = [((float(p[a, 0]), float(p[a, 1])), (float(p[b, 0]), float(p[b, 1]))) for a, b in zip(bsrc, bdst)]
    met = first_meeting(segments, list(zip(bsrc.tolist(), bdst.tolist())), 1e-12 * extent)
    if met is not None:
        i = met[0]
        raise MeshFileError(f"{label}: boundary edges cross or touch (overlapping triangles), one at "
                            f"{_at(p, bsrc[i], bdst[i])}")
    _check_loops(p, bsrc, bdst, label)


def _check_loops(p: np.ndarray, bsrc: np.ndarray, bdst: np.ndarray, label: str) -> None:
    nxt = np.full(len(p), -1, dtype=np.int64)
    nxt[bsrc] = bdst
    loop_of = np.full(len(p), -1, dtype=np.int64)
    loops: list[np.ndarray] = []
    for start in bsrc.tolist():
        if loop_of[start] >= 0:
            continue
        if len(loops) >= MAX_BOUNDARY_LOOPS:
            raise MeshFileError(f"{label}: more than {MAX_BOUNDARY_LOOPS} boundary loops (holes and separate parts)")
        walk, v = [], start
        while loop_of[v] < 0:
            loop_of[v] = len(loops)
            walk.append(v)
            v = nxt[v]
        loops.append(np.array(walk))
    # every boundary edge, with its loop, for the crossing counts
    ex0, ey0, ex1, ey1 = p[bsrc, 0], p[bsrc, 1], p[bdst, 0], p[bdst, 1]
    eloop = loop_of[bsrc]
    boxes = np.array([[p[w, 0].min(), p[w, 0].max(), p[w, 1].min(), p[w, 1].max()] for w in loops])
    for i, walk in enumerate(loops):
        x, y = p[walk, 0], p[walk, 1]
        area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        qx, qy = (x[0] + x[1 % len(x)]) / 2, (y[0] + y[1 % len(y)]) / 2
        around = (boxes[:, 0] <= qx) & (qx <= boxes[:, 1]) & (boxes[:, 2] <= qy) & (qy <= boxes[:, 3])
        around[i] = False
        depth = 0
        if np.any(around):
            e = np.isin(eloop, np.flatnonzero(around))
            y0, y1 = ey0[e], ey1[e]
            straddle = (y0 > qy) != (y1 > qy)
            with np.errstate(divide="ignore", invalid="ignore"):
                cross_x = ex0[e] + (qy - y0) * (ex1[e] - ex0[e]) / (y1 - y0)
            depth = int(np.sum(straddle & (cross_x > qx)))
        if (area > 0) != (depth % 2 == 0):
            raise MeshFileError(f"{label}: triangles overlap: the region at the boundary loop through "
                                f"{_at(p, walk[0])} is covered twice (a part of the mesh lies on another)")


def write_freefem_mesh(path: Path, mesh: TriMesh) -> None:
    """FreeFEM's .msh: nv nt nbe / x y label / i j k region / i j label (1-based)."""
    lines = [f"{mesh.n_vertices} {mesh.n_triangles} {len(mesh.edges)}"]
    lines += [f"{float(x)!r} {float(y)!r} 0" for x, y in mesh.points]
    lines += [f"{a + 1} {b + 1} {c + 1} {r}" for (a, b, c), r in zip(mesh.triangles, mesh.triangle_labels)]
    lines += [f"{a + 1} {b + 1} {lab}" for (a, b), lab in zip(mesh.edges, mesh.edge_labels)]
    atomic_write_text(path, "\n".join(lines) + "\n")


_CACHE: dict[tuple[str, int], NamedMesh] = {}


def load(path: Path) -> NamedMesh:
    """read_gmsh, once per file version (cases are validated again on every override)."""
    key = (str(path), path.stat().st_mtime_ns)
    if key not in _CACHE:
        _CACHE[key] = read_gmsh(path)
    return _CACHE[key]


@dataclass(frozen=True)
class TetraSummary:
    """What a 3D fluid mesh gmsh wrote holds: its tetrahedra and vertices, and the boundary
    triangles of each label."""

    tetrahedra: int
    vertices: int
    triangles_by_label: dict[int, int]


def read_tetra_msh(path: Path, labels: list[int]) -> TetraSummary:
    """The 3D fluid mesh fsi's gmsh child wrote, read with meshio and checked: tetrahedra of
    positive volume, every boundary triangle labelled with one of `labels`, and every label there
    (a face or a hole the booleans lost would take no condition)."""
    import meshio

    path = Path(path)
    label = _label(path)
    try:
        m = meshio.read(str(path), file_format="gmsh")
    except Exception as exc:  # meshio raises many kinds for a bad file
        raise MeshFileError(f"{label}: meshio cannot read it: {_one_line(str(exc))}") from None
    tets, tris, tri_tags = [], [], []
    for block, tags in zip(m.cells, m.cell_data.get("gmsh:physical", [None] * len(m.cells))):
        if block.type == "tetra":
            tets.append(block.data)
        elif block.type == "triangle":
            tris.append(block.data)
            tri_tags.append(np.zeros(len(block.data), dtype=np.int64) if tags is None else np.asarray(tags))
    if not tets:
        raise MeshFileError(f"{label}: no tetrahedra")
    tet = np.concatenate(tets)
    p = np.asarray(m.points, dtype=float)
    if not np.all(np.isfinite(p)) or tet.min() < 0 or tet.max() >= len(p):
        raise MeshFileError(f"{label}: a tetrahedron refers to a vertex that does not exist, or a vertex is not finite")
    a, b, c, d = (p[tet[:, i]] for i in range(4))
    volumes = np.abs(np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)) / 6.0
    if volumes.min() <= 0:
        raise MeshFileError(f"{label}: {int(np.count_nonzero(volumes <= 0))} tetrahedra of zero volume")
    tags = np.concatenate(tri_tags) if tri_tags else np.zeros(0, dtype=np.int64)
    stray = sorted(set(tags.tolist()) - set(labels))
    if stray:
        raise MeshFileError(f"{label}: boundary triangles labelled {stray[:5]}, none of the faces' and holes' labels")
    counts = {int(t): int(np.count_nonzero(tags == t)) for t in labels}
    lost = [t for t, n in counts.items() if n == 0]
    if lost:
        raise MeshFileError(f"{label}: no boundary triangle labelled {lost} (a face or a hole the geometry lost)")
    return TetraSummary(tetrahedra=len(tet), vertices=len(p), triangles_by_label=counts)
