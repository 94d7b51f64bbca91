"""Field files exchanged with FreeFem++, read and written with numpy. Every format's reader
shares the same count, length and finiteness checks, which is why they stay together.

Formats (text written by FreeFEM's ``<<`` or by :func:`write_array`, and binary):

* array file: ``n`` then ``n`` numbers (FreeFEM's ``f << u[]``);
* binary array (``.bin``, FreeFEM's bfstream ``f.write(u[])``): a little-endian int64 ``n``,
  then ``n`` float64 values; used for the large vectors (the fluid solution, chi); several of
  them one after the other for the fluid vertex dof map;
* scalars file: one ``name value`` pair per line;
* binary matrix (the mass matrix): the int64 arrays ``[n, m]``, rows and columns, then the
  float64 values, each as bfstream writes an array;
* FreeFEM mesh (``savemesh``): ``nv nt nbe``, then ``nv`` lines ``x y label``,
  ``nt`` lines ``i j k label`` (1-based), ``nbe`` lines ``i j label``;
* FreeFEM 3D mesh (``savemesh`` of a mesh3 to ``.mesh``, medit's format): the keywords
  ``Vertices``, ``Tetrahedra``, ``Triangles``, each followed by its count and its rows
  (``x y z label``, ``i j k l label``, ``i j k label``, 1-based), ``End``.

Every reader checks counts and finiteness and raises FieldFileError naming
the file, so a truncated or garbled file never passes as data.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import files
from .files import atomic_write_text
from .errors import FieldFileError, NonFiniteFieldError


@dataclass(frozen=True)
class TriMesh:
    points: np.ndarray          # (nv, 2)
    triangles: np.ndarray       # (nt, 3), 0-based
    triangle_labels: np.ndarray  # (nt,)
    edges: np.ndarray           # (nbe, 2), 0-based boundary edges
    edge_labels: np.ndarray     # (nbe,)

    @property
    def n_vertices(self) -> int:
        return len(self.points)

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    def areas(self) -> np.ndarray:
        a, b, c = (self.points[self.triangles[:, i]] for i in range(3))
        return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


@dataclass(frozen=True)
class TetMesh:
    points: np.ndarray               # (nv, 3)
    tetrahedra: np.ndarray           # (nt, 4), 0-based
    triangles: np.ndarray            # (nbe, 3), 0-based boundary triangles
    triangle_labels: np.ndarray      # (nbe,)

    @property
    def n_vertices(self) -> int:
        return len(self.points)

    @property
    def n_tetrahedra(self) -> int:
        return len(self.tetrahedra)

    def volumes(self) -> np.ndarray:
        a, b, c, d = (self.points[self.tetrahedra[:, i]] for i in range(4))
        return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0


def _read_bytes(path: Path) -> bytes:
    path = Path(path)
    try:
        return files.read_bytes(path, files.FIELD_LIMIT)
    except FileNotFoundError:
        raise FieldFileError(f"field file missing: {path}") from None
    except OSError as exc:
        raise FieldFileError(f"field file unreadable: {path}: {exc.strerror or exc}") from None


def _read_text(path: Path) -> str:
    data = _read_bytes(path)
    try:
        return data.decode("ascii")
    except UnicodeDecodeError as exc:
        raise FieldFileError(f"field file unreadable: {path}: {exc}") from None


def _finite(values: np.ndarray, path: Path) -> np.ndarray:
    if not np.all(np.isfinite(values)):
        bad = int(np.count_nonzero(~np.isfinite(values)))
        raise NonFiniteFieldError(f"field file {path}: holds NaN or infinite values ({bad} of {values.size})")
    return values


def _numbers(tokens: list[str], path: Path) -> np.ndarray:
    try:
        values = np.array(tokens, dtype=float)
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t))
        raise FieldFileError(f"field file {path}: not a number: {bad!r}") from None
    return _finite(values, path)


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def _count(token: str, path: Path) -> int:
    try:
        n = int(token)
    except ValueError:
        raise FieldFileError(f"field file {path}: expected an array length, found {token!r}") from None
    if n < 0:
        raise FieldFileError(f"field file {path}: negative array length {n}")
    return n


def _check_length(path: Path, n: int, found: float, expected: int | None) -> None:
    if n < 0:
        raise FieldFileError(f"field file {path}: negative array length {n}")
    if found != n:
        raise FieldFileError(f"field file {path}: header says {n} values, found {found:g} (truncated?)")
    if expected is not None and n != expected:
        raise FieldFileError(f"field file {path}: {n} values, expected {expected}")


def read_array(path: Path, expected: int | None = None) -> np.ndarray:
    path = Path(path)
    tokens = _read_text(path).split()
    if not tokens:
        raise FieldFileError(f"field file {path}: empty")
    n = _count(tokens[0], path)
    _check_length(path, n, len(tokens) - 1, expected)
    return _numbers(tokens[1:], path)


def read_binary_array(path: Path, expected: int | None = None) -> np.ndarray:
    path = Path(path)
    data = _read_bytes(path)
    if len(data) < 8:
        raise FieldFileError(f"field file {path}: empty")
    n = int(np.frombuffer(data, dtype="<i8", count=1)[0])
    _check_length(path, n, (len(data) - 8) / 8, expected)
    return _finite(np.frombuffer(data, dtype="<f8", offset=8).copy(), path)


def read_named_arrays(path: Path) -> dict[str, np.ndarray]:
    """Text arrays, each as its name, its length, then its values (a 3D fluid step's flow3d.txt)."""
    path = Path(path)
    tokens = _read_text(path).split()
    out: dict[str, np.ndarray] = {}
    i = 0
    while i < len(tokens):
        name = tokens[i]
        if _is_number(name) or i + 1 >= len(tokens):
            raise FieldFileError(f"field file {path}: expected a field name at token {i + 1}, found {name!r}")
        n = _count(tokens[i + 1], path)
        block = tokens[i + 2 : i + 2 + n]
        if len(block) != n:
            raise FieldFileError(f"field file {path}: field {name!r} has {len(block)} of {n} values (truncated?)")
        out[name] = _numbers(block, path)
        i += 2 + n
    if not out:
        raise FieldFileError(f"field file {path}: empty")
    return out


def read_scalars(path: Path) -> dict[str, float]:
    path = Path(path)
    out = {}
    for lineno, line in enumerate(_read_text(path).splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 2 or not _is_number(parts[1]):
            raise FieldFileError(f"scalars file {path}: line {lineno} is not 'name value': {line!r}")
        out[parts[0]] = float(parts[1])
    if not out:
        raise FieldFileError(f"scalars file {path}: empty")
    for name, value in out.items():
        if not np.isfinite(value):
            raise NonFiniteFieldError(f"scalars file {path}: {name} is {value}")
    return out


def format_array(values: np.ndarray) -> str:
    values = np.asarray(values, dtype=float).ravel()
    if not np.all(np.isfinite(values)):
        raise ValueError("refusing to write NaN or infinite values to a field file")
    body = "\n".join(repr(float(v)) for v in values)
    return f"{len(values)}\n{body}\n"


def write_array(path: Path, values: np.ndarray) -> None:
    """Write an array in the format FreeFEM's ``f >> u[]`` reads."""
    atomic_write_text(path, format_array(values))


def read_binary_arrays(path: Path, sizes: dict[str, int], indices: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Binary arrays written one after the other (bfstream's f.write, in the order of `sizes`),
    each of its expected size and nothing after the last; those named in `indices` hold indices
    (FreeFEM writes them as reals) and come back as integers."""
    path = Path(path)
    data = _read_bytes(path)
    if not data:
        raise FieldFileError(f"field file {path}: empty")
    arrays, offset = {}, 0
    for name, size in sizes.items():
        if len(data) - offset < 8:
            raise FieldFileError(f"field file {path}: {name!r} missing (truncated?)")
        n = int(np.frombuffer(data, dtype="<i8", count=1, offset=offset)[0])
        if n != size:
            raise FieldFileError(f"field file {path}: {name!r} has {n} values, expected {size}")
        found = (len(data) - offset - 8) // 8
        if found < n:
            raise FieldFileError(f"field file {path}: {name!r} has {found} of {n} values (truncated?)")
        arrays[name] = _finite(np.frombuffer(data, dtype="<f8", count=n, offset=offset + 8).copy(), path)
        offset += 8 + 8 * n
    if offset != len(data):
        raise FieldFileError(f"field file {path}: {len(data) - offset} bytes after its last array")
    for name in indices:
        values = arrays[name]
        index = np.rint(values)
        if np.abs(values - index).max(initial=0.0) > 1e-6 or index.min(initial=0) < 0:
            raise FieldFileError(f"field file {path}: {name!r} holds values that are not indices")
        arrays[name] = index.astype(np.int64)
    return arrays


def write_scalars(path: Path, values: dict[str, float]) -> None:
    """A scalars file as the FreeFEM steps write it, all digits kept."""
    atomic_write_text(path, "".join(f"{name} {float(value)!r}\n" for name, value in values.items()))


def read_mesh(path: Path) -> TriMesh:
    path = Path(path)
    tokens = _read_text(path).split()
    if len(tokens) < 3:
        raise FieldFileError(f"mesh file {path}: no header")
    nv, nt, nbe = (_count(t, path) for t in tokens[:3])
    need = 3 + 3 * nv + 4 * nt + 3 * nbe
    if len(tokens) != need:
        raise FieldFileError(f"mesh file {path}: expected {need} numbers for {nv} vertices, {nt} triangles, {nbe} edges; found {len(tokens)}")
    values = _numbers(tokens[3:], path)
    pos = 0
    vert = values[pos : pos + 3 * nv].reshape(nv, 3)
    pos += 3 * nv
    tri = values[pos : pos + 4 * nt].reshape(nt, 4)
    pos += 4 * nt
    edg = values[pos : pos + 3 * nbe].reshape(nbe, 3)
    triangles = tri[:, :3].astype(np.int64) - 1
    edges = edg[:, :2].astype(np.int64) - 1
    if nt and (triangles.min() < 0 or triangles.max() >= nv):
        raise FieldFileError(f"mesh file {path}: a triangle refers to a vertex that does not exist")
    return TriMesh(
        points=vert[:, :2].copy(),
        triangles=triangles,
        triangle_labels=tri[:, 3].astype(np.int64),
        edges=edges,
        edge_labels=edg[:, 2].astype(np.int64),
    )


def read_binary_matrix(path: Path):
    """A sparse matrix as the mesh step writes it (bfstream): the int64 arrays [n, m], rows and
    columns, then the float64 values, each array its int64 length first."""
    from .norms import SparseMatrix

    path = Path(path)
    data = _read_bytes(path)
    if not data:
        raise FieldFileError(f"matrix file {path}: empty")
    parts, offset = [], 0
    for name, dtype in (("shape", "<i8"), ("rows", "<i8"), ("columns", "<i8"), ("values", "<f8")):
        if len(data) - offset < 8:
            raise FieldFileError(f"matrix file {path}: its {name} missing (truncated?)")
        n = int(np.frombuffer(data, dtype="<i8", count=1, offset=offset)[0])
        expected = 2 if name == "shape" else len(parts[1]) if name != "rows" else None
        if n < 0 or (expected is not None and n != expected):
            raise FieldFileError(f"matrix file {path}: {n} {name}, expected {expected}")
        if (len(data) - offset - 8) // 8 < n:
            raise FieldFileError(f"matrix file {path}: its {name} truncated")
        parts.append(np.frombuffer(data, dtype=dtype, count=n, offset=offset + 8).copy())
        offset += 8 + 8 * n
    if offset != len(data):
        raise FieldFileError(f"matrix file {path}: {len(data) - offset} bytes after its values")
    (n, m), rows, cols, vals = parts
    _finite(vals, path)
    if n < 0 or m < 0 or (len(rows) and (rows.min() < 0 or rows.max() >= n or cols.min() < 0 or cols.max() >= m)):
        raise FieldFileError(f"matrix file {path}: an index is out of range")
    return SparseMatrix(rows, cols, vals, (int(n), int(m)))


def split_vector(interleaved: np.ndarray) -> np.ndarray:
    """FreeFEM's [P1, P1] array (ux0, uy0, ux1, uy1, ...) as an (n, 2) array."""
    interleaved = np.asarray(interleaved, dtype=float)
    if interleaved.size % 2:
        raise FieldFileError(f"a 2-component P1 field has an odd length {interleaved.size}")
    return interleaved.reshape(-1, 2)


MESH3_SECTIONS = {"Vertices": 4, "Tetrahedra": 5, "Triangles": 4}  # numbers per row


def read_mesh3(path: Path) -> TetMesh:
    """A 3D mesh FreeFEM saved in medit's format; every section counted, every index checked."""
    path = Path(path)
    tokens = _read_text(path).split()
    sections: dict[str, np.ndarray] = {}
    i = 0
    while i < len(tokens):
        word = tokens[i]
        if word in ("MeshVersionFormatted", "Dimension"):
            i += 2
            continue
        if word == "End":
            break
        if word not in MESH3_SECTIONS or word in sections or i + 1 >= len(tokens):
            raise FieldFileError(f"mesh file {path}: unexpected {word[:40]!r}")
        n, width = _count(tokens[i + 1], path), MESH3_SECTIONS[word]
        rows = tokens[i + 2 : i + 2 + n * width]
        if len(rows) != n * width:
            raise FieldFileError(f"mesh file {path}: {word} says {n} rows, the file ends first (truncated?)")
        sections[word] = _numbers(rows, path).reshape(n, width)
        i += 2 + n * width
    else:
        raise FieldFileError(f"mesh file {path}: no End (truncated?)")
    missing = [w for w in MESH3_SECTIONS if w not in sections]
    if missing:
        raise FieldFileError(f"mesh file {path}: no {', '.join(missing)}")
    nv = len(sections["Vertices"])
    tets = sections["Tetrahedra"][:, :4].astype(np.int64) - 1
    tris = sections["Triangles"][:, :3].astype(np.int64) - 1
    for name, idx in (("a tetrahedron", tets), ("a boundary triangle", tris)):
        if idx.size and (idx.min() < 0 or idx.max() >= nv):
            raise FieldFileError(f"mesh file {path}: {name} refers to a vertex that does not exist")
    return TetMesh(points=sections["Vertices"][:, :3].copy(), tetrahedra=tets, triangles=tris,
                   triangle_labels=sections["Triangles"][:, 3].astype(np.int64))


def read_flow3(path: Path, n_vertices: int) -> dict[str, np.ndarray]:
    """The 3D flow at the mesh's vertices (named arrays vx, vy, vz, p, each of n_vertices): the
    velocity as an (n, 3) array and the pressure."""
    arrays = read_named_arrays(path)
    missing = [k for k in ("vx", "vy", "vz", "p") if k not in arrays]
    if missing:
        raise FieldFileError(f"flow file {path}: no {', '.join(missing)}")
    for k in ("vx", "vy", "vz", "p"):
        if len(arrays[k]) != n_vertices:
            raise FieldFileError(f"flow file {path}: {k} has {len(arrays[k])} values, the mesh {n_vertices} vertices")
    return {"velocity": np.column_stack([arrays["vx"], arrays["vy"], arrays["vz"]]), "pressure": arrays["p"]}
