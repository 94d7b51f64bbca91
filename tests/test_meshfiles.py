"""gmsh meshes: meshio round trips of tiny in-code meshes, and scenes built on them (real FreeFem++)."""

import os
import re
import tomllib
import struct
from pathlib import Path

import meshio
import numpy as np
import pytest
import tomli_w

from fsi_cli import case as case_mod
from fsi_cli import fields, meshfiles, pipeline
from fsi_cli.errors import CaseError
from conftest import relative_folder


def rectangle_gmsh(path: Path, x0, y0, lx, ly, nx, ny, names: dict[str, str]) -> Path:
    """A structured triangulation of a rectangle as a gmsh 2.2 file; `names` maps the sides
    (bottom, right, top, left) to physical names (sides may share a name)."""
    xs, ys = np.linspace(x0, x0 + lx, nx + 1), np.linspace(y0, y0 + ly, ny + 1)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = lambda i, j: j * (nx + 1) + i  # noqa: E731
    tris = []
    for j in range(ny):
        for i in range(nx):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            tris += [(a, b, c), (a, c, d)]
    sides = {
        "bottom": [(idx(i, 0), idx(i + 1, 0)) for i in range(nx)],
        "right": [(idx(nx, j), idx(nx, j + 1)) for j in range(ny)],
        "top": [(idx(i + 1, ny), idx(i, ny)) for i in range(nx)],
        "left": [(idx(0, j + 1), idx(0, j)) for j in range(ny)],
    }
    tags = {name: k + 1 for k, name in enumerate(dict.fromkeys(names.values()))}
    lines = np.array([e for side in sides for e in sides[side]])
    line_tags = np.array([tags[names[side]] for side in sides for _ in sides[side]])
    surface = len(tags) + 1
    m = meshio.Mesh(pts, [("line", lines), ("triangle", np.array(tris))],
                    cell_data={"gmsh:physical": [line_tags, np.full(len(tris), surface)],
                               "gmsh:geometrical": [line_tags, np.full(len(tris), surface)]},
                    field_data={**{n: np.array([t, 1]) for n, t in tags.items()}, "domain": np.array([surface, 2])})
    meshio.write(path, m, file_format="gmsh22", binary=False)
    return path


def test_gmsh_round_trip_to_freefem_format(tmp_path):
    path = rectangle_gmsh(tmp_path / "c.msh", 0, 0, 6, 1, 12, 2,
                          {"left": "inlet", "right": "outlet", "bottom": "walls", "top": "walls"})
    named = meshfiles.read_gmsh(path)
    assert named.boundaries == {"inlet": 1, "outlet": 2, "walls": 3}
    assert named.mesh.n_triangles == 48 and named.mesh.n_vertices == 39
    assert np.all(named.mesh.areas() > 0)
    meshfiles.write_freefem_mesh(tmp_path / "c_ff.msh", named.mesh)
    back = fields.read_mesh(tmp_path / "c_ff.msh")
    assert back.n_triangles == 48 and np.allclose(back.points, named.mesh.points)
    assert sorted(set(back.edge_labels.tolist())) == [1, 2, 3] and np.sum(back.edge_labels == 1) == 2


@pytest.mark.parametrize(
    "content, message",
    [(None, "no such file"), (b"", "empty file"), (b"$MeshFormat\ngarbage\n", "not a gmsh mesh")],
)
def test_bad_mesh_files_are_refused_with_the_key(tmp_path, content, message):
    if content is not None:
        (tmp_path / "m.msh").write_bytes(content)
    data = poiseuille_case(tmp_path, "m.msh")
    with pytest.raises(CaseError) as info:
        case_mod.load(data)
    assert info.value.key == "geometry.fluid.mesh_file" and message in info.value.reason


def test_a_mesh_without_named_boundaries_is_refused(tmp_path):
    m = meshio.Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), [("triangle", np.array([[0, 1, 2]]))])
    meshio.write(tmp_path / "m.msh", m, file_format="gmsh22", binary=False)
    with pytest.raises(CaseError, match="no named boundary lines"):
        case_mod.load(poiseuille_case(tmp_path, "m.msh"))


def poiseuille_case(folder: Path, mesh_name: str, **boundary) -> Path:
    data = {
        "case": {"name": "gmsh_channel"},
        "effects": {"inflow": True},
        "geometry": {"fluid": {"mesh_file": mesh_name}},
        "fluid": {"viscosity": 1.0, "density": 1.0, "boundary": boundary or {
            "inlet": {"type": "velocity", "x": "4*y*(1 - y)", "y": "0"},
            "outlet": {"type": "outflow"}, "walls": {"type": "no_slip"}}},
        "probes": {"centre": {"point": [3.0, 0.5], "field": "velocity"},
                   "quarter": {"point": [3.0, 0.25], "field": "velocity"}},
        "output": {"folder": relative_folder(folder / "run"), "pictures": False},
    }
    path = folder / "case.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def test_poiseuille_on_a_gmsh_mesh_with_named_boundaries(tmp_path):
    rectangle_gmsh(tmp_path / "channel.msh", 0, 0, 6, 1, 120, 20,
                   {"left": "inlet", "right": "outlet", "bottom": "walls", "top": "walls"})
    c = case_mod.load(poiseuille_case(tmp_path, "channel.msh"))
    assert Path(c.geometry.fluid.mesh_file).is_absolute()  # resolved relative to the case file
    s = pipeline.run(c, tmp_path / "run").summary
    assert s["mesh"]["fluid_triangles"] == 4800
    assert s["probes"]["centre"]["value"][0] == pytest.approx(1.0, abs=0.01)
    assert s["probes"]["quarter"]["value"][0] == pytest.approx(0.75, abs=0.01)
    assert (tmp_path / "run" / "work" / "fluid_input.msh").is_file()
    assert 'readmesh("fluid_input.msh")' in (tmp_path / "run" / "scripts" / "mesh.edp").read_text()


def test_boundary_conditions_must_name_the_mesh_boundaries(tmp_path):
    rectangle_gmsh(tmp_path / "channel.msh", 0, 0, 6, 1, 6, 1,
                   {"left": "inlet", "right": "outlet", "bottom": "walls", "top": "walls"})
    path = poiseuille_case(tmp_path, "channel.msh", inlet={"type": "velocity", "x": "1", "y": "0"},
                           outlt={"type": "outflow"}, walls={"type": "no_slip"})
    with pytest.raises(CaseError) as info:
        case_mod.load(path)
    assert info.value.key == "fluid.boundary.outlt" and "did you mean 'outlet'" in info.value.reason


def test_a_structure_from_gmsh_clamped_by_name(tmp_path):
    # a column under its own weight, free sides, plane strain: u_y(Y) ~ -(1 - nu^2) rho g Y^2 / (2E)
    rectangle_gmsh(tmp_path / "column.msh", 0, 0, 2, 10, 4, 20,
                   {"bottom": "base", "right": "side", "top": "head", "left": "side"})
    data = {
        "case": {"name": "gmsh_column"}, "effects": {"gravity": True},
        "geometry": {"fluid": {"origin": [-1.0, 0.0], "size": [4.0, 12.0], "mesh_size": 1.0},
                     "structure": {"mesh_file": "column.msh", "clamped": ["base"]}},
        "fluid": {"viscosity": 1.0, "density": 1.0,
                  "boundary": {s: {"type": "no_slip"} for s in ("left", "right", "top", "bottom")}},
        "structure": {"young_modulus": 1e7, "poisson_ratio": 0.3, "density": 1000.0},
        "penalization": {"epsilon": 1e-3},
        "probes": {"top": {"point": [1.0, 10.0], "field": "displacement"}},
        "output": {"folder": relative_folder(tmp_path / "run"), "pictures": False},
    }
    (tmp_path / "case.toml").write_text(tomli_w.dumps(data))
    s = pipeline.run(case_mod.load(tmp_path / "case.toml"), tmp_path / "run").summary
    expected = -(1 - 0.3**2) * 1000 * 9.81 * 10**2 / (2 * 1e7)
    assert s["probes"]["top"]["value"][1] == pytest.approx(expected, rel=0.03)
    assert s["mesh"]["structure_triangles"] == 160
    bad = dict(data, geometry={**data["geometry"], "structure": {"mesh_file": "column.msh", "clamped": ["foot"]}})
    (tmp_path / "bad.toml").write_text(tomli_w.dumps(bad))
    with pytest.raises(CaseError, match="foot is not a boundary of the mesh"):
        case_mod.load(tmp_path / "bad.toml")



# ---------------------------------------------------------------- hostile and careless files
# A unit square of two triangles as gmsh 2.2 text, each defect one edit away from it.
SQUARE_NODES = [("0", "0"), ("1", "0"), ("1", "1"), ("0", "1")]
SQUARE_ELEMENTS = [(1, 1, 1, 2), (1, 2, 2, 3), (1, 1, 3, 4), (1, 3, 4, 1),  # lines: type, physical tag, nodes
                   (2, 4, 1, 2, 3), (2, 4, 1, 3, 4)]                        # triangles
SQUARE_NAMES = ['1 1 "walls"', '1 2 "outlet"', '1 3 "inlet"', '2 4 "domain"']


def gmsh22(nodes=SQUARE_NODES, elements=SQUARE_ELEMENTS, names=SQUARE_NAMES, numbers=None) -> str:
    """`numbers`: the nodes' numbers as written (default 1, 2, ...); elements name nodes by them."""
    numbers = numbers or range(1, len(nodes) + 1)
    node_lines = [f"{i} {x} {y} 0" for i, (x, y) in zip(numbers, nodes)]
    element_lines = [f"{i} {kind} 2 {tag} {tag} {' '.join(map(str, vs))}"
                     for i, (kind, tag, *vs) in enumerate(elements, 1)]
    return "\n".join(["$MeshFormat", "2.2 0 8", "$EndMeshFormat",
                      "$PhysicalNames", str(len(names)), *names, "$EndPhysicalNames",
                      "$Nodes", str(len(nodes)), *node_lines, "$EndNodes",
                      "$Elements", str(len(elements)), *element_lines, "$EndElements", ""])


SQUARE_41 = """$MeshFormat
4.1 0 8
$EndMeshFormat
$PhysicalNames
4
1 1 "walls"
1 2 "outlet"
1 3 "inlet"
2 4 "domain"
$EndPhysicalNames
$Entities
0 4 1 0
1 0 0 0 1 0 0 1 1 0
2 1 0 0 1 1 0 1 2 0
3 0 1 0 1 1 0 1 1 0
4 0 0 0 0 1 0 1 3 0
1 0 0 0 1 1 0 1 4 4 1 2 3 4
$EndEntities
$Nodes
1 4 1 4
2 1 0 4
1
2
3
4
0 0 0
1 0 0
1 1 0
0 1 0
$EndNodes
$Elements
5 6 1 6
1 1 1 1
1 1 2
1 2 1 1
2 2 3
1 3 1 1
3 3 4
1 4 1 1
4 4 1
2 1 2 2
5 1 2 3
6 1 3 4
$EndElements
"""


def write(tmp_path, text: str, name: str = "m.msh") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def refused(path: Path) -> str:
    with pytest.raises(meshfiles.MeshFileError) as info:
        meshfiles.read_gmsh(path)
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in message and "\r" not in message and message.startswith(f"{path.name}: "), message
    return message


@pytest.mark.parametrize("text", [gmsh22(), SQUARE_41], ids=["gmsh22", "gmsh41"])
def test_the_square_every_defect_starts_from_is_read(tmp_path, text):
    named = meshfiles.read_gmsh(write(tmp_path, text))
    assert named.boundaries == {"walls": 1, "outlet": 2, "inlet": 3}
    assert named.mesh.n_triangles == 2 and sorted(named.mesh.edge_labels.tolist()) == [1, 1, 2, 3]


def test_binary_gmsh22_round_trip(tmp_path):
    m = meshio.read(rectangle_gmsh(tmp_path / "a.msh", 0, 0, 2, 1, 4, 2, {"left": "inlet", "right": "outlet",
                                                                         "bottom": "walls", "top": "walls"}))
    meshio.write(tmp_path / "b.msh", m, file_format="gmsh22", binary=True)
    named = meshfiles.read_gmsh(tmp_path / "b.msh")
    assert named.boundaries == {"inlet": 1, "outlet": 2, "walls": 3} and named.mesh.n_triangles == 16


HOSTILE_NAME = 'out\rexec("touch /tmp/x");//'  # a real carriage return: FreeFEM ends the comment there
HOSTILE = '"' + HOSTILE_NAME.replace('"', '\\"') + '"'


@pytest.mark.parametrize("line, shown", [
    (f"1 2 {HOSTILE}", repr(HOSTILE_NAME)),
    ('1 2 "out let"', "'out let'"),
    ('1 2 "2outlet"', "'2outlet'"),
    ('1 2 "out-let"', "'out-let'"),
    ('1 2 "outlét"', "'outl\\xe9t'"),  # escaped: a look-alike letter must not pass for a plain one
    ('1 2 ""', "''"),
    (f'1 2 "{"o" * 65}"', "'ooo"),
    (f'2 4 {HOSTILE}', repr(HOSTILE_NAME)),  # the surface name too
], ids=["exec", "space", "digit_first", "dash", "accent", "empty", "too_long", "surface"])
def test_physical_names_must_be_plain(tmp_path, line, shown):
    names = [n for n in SQUARE_NAMES if not n.startswith(line[:4])] + [line]
    message = refused(write(tmp_path, gmsh22(names=names)))
    assert f"physical name {shown}" in message and "is not a plain name" in message


def test_a_name_ending_in_a_line_break_is_not_a_plain_name(tmp_path):
    # a name is the whole quoted text: a "\r" before the line's end stays in it and is refused,
    # and a name of the longest plain length is read whole
    cr = [n.replace('"outlet"', '"outlet\r"') for n in SQUARE_NAMES]
    assert r"'outlet\r' is not a plain name" in refused(write(tmp_path, gmsh22(names=cr)))
    longest = [n.replace('"outlet"', f'"{"o" * 64}"') for n in SQUARE_NAMES]
    assert meshfiles.read_gmsh(write(tmp_path, gmsh22(names=longest), "long.msh")).boundaries["o" * 64] == 2


def with_line(*extra):
    return gmsh22(elements=SQUARE_ELEMENTS + list(extra))


@pytest.mark.parametrize("text, fragment", [
    (gmsh22(names=SQUARE_NAMES + ['1 5 "spare"']), "physical name 'spare' (tag 5) has no boundary lines"),
    (with_line((1, 7, 2, 4)), "1 boundary line(s) in physical tag(s) 7 without a name"),
    (with_line((1, 0, 2, 4)), "1 boundary line(s) in no physical group"),
    (gmsh22(names=SQUARE_NAMES + ['1 5 "walls"']),
     "physical name 'walls' is given to two groups (dimension 1 tag 1 and dimension 1 tag 5)"),
    (gmsh22(names=SQUARE_NAMES + ['1 1 "sides"']), "physical tag 1 (dimension 1) has two names, 'walls' and 'sides'"),
    (gmsh22(names=SQUARE_NAMES + ['2 1 "walls"']), "physical name 'walls' is given to two groups"),
    (gmsh22(names=['1 0 "walls"', *SQUARE_NAMES[1:]]), "physical name 'walls' has tag 0"),
    (gmsh22(nodes=SQUARE_NODES + [("2", "0"), ("2", "1")], elements=SQUARE_ELEMENTS + [(3, 4, 2, 5, 6, 3)]),
     "1 quad cell(s): only linear triangles and lines are read"),
    (with_line((2, 4, 2, 3, 1)), "1 triangle(s) listed twice"),
    (with_line((2, 4, 2, 3, 9)), "not a readable gmsh mesh (IndexError"),  # meshio's own refusal
    (with_line((2, 4, 0, 2, 3)), "1 element(s) use node number 0 or below"),
    (with_line((1, 1, -3, 2)), "1 element(s) use node number 0 or below"),
    # node 4 renumbered 5: what still says 4 points into the gap
    (gmsh22().replace("\n4 0 1 0\n", "\n5 0 1 0\n"), "1 triangle(s) use nodes the file does not define"),
    (gmsh22().replace("\n4 0 1 0\n", "\n5 0 1 0\n").replace("4 4 1 3 4\n", "4 4 1 3 5\n"),
     "2 boundary line(s) use nodes the file does not define"),
    (with_line((1, 2, 2, 4)), "1 boundary line(s) of 'outlet' are not edges of any triangle"),
    (gmsh22(nodes=SQUARE_NODES + [("3", "3")], elements=SQUARE_ELEMENTS + [(1, 3, 3, 5)]),
     "1 boundary line(s) of 'inlet' are not edges of any triangle"),
    (gmsh22(names=['1 1 walls "x"', *SQUARE_NAMES[1:]]), "malformed physical name line"),
], ids=["name_without_lines", "tag_without_name", "line_without_group", "name_on_two_tags", "two_names_one_tag",
        "name_on_line_and_surface", "tag_zero", "quad_mixed", "triangle_twice", "node_out_of_range",
        "node_zero", "node_negative", "triangle_node_in_gap", "line_node_in_gap", "line_across", "line_off_the_mesh", "unquoted_name"])
def test_careless_tags_and_cells_are_refused(tmp_path, text, fragment):
    assert fragment in refused(write(tmp_path, text))


@pytest.mark.parametrize("content, fragment", [
    (b"hello, this is a text file\n", "not a gmsh mesh (it does not start with $MeshFormat)"),
    (b"   \n\t\n  \n", "not a gmsh mesh (it does not start with $MeshFormat)"),
    (b"$NOD\n3\n1 0 0 0\n2 1 0 0\n3 0 1 0\n$ENDNOD\n$ELM\n1\n1 2 1 1 3 1 2 3\n$ENDELM\n", "does not start with $MeshFormat"),
    (b"$MeshFormat\n1.0 0 8\n$EndMeshFormat\n", "gmsh format version 1.0 is not supported"),
    (b"$MeshFormat\n2.2 7 8\n$EndMeshFormat\n", "unreadable $MeshFormat line"),
    (b"\x89PNG\r\n\x1a\n\x00\x00", "does not start with $MeshFormat"),
    (b"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\nthree\n$EndNodes\n", "unreadable $Nodes header"),
    (b"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n2\n1 0 0 0\n2 1 zero 0\n$EndNodes\n", "not a readable gmsh mesh"),
    (gmsh22().split("$EndElements")[0].encode(), "truncated"),
    (b'$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$PhysicalNames\n3\n1 1 "a"\n$EndPhysicalNames\n', "fewer than 3 names"),
], ids=["text", "whitespace", "gmsh_v1", "version_1_header", "bad_file_type", "png", "nodes_header",
        "nodes_garbage", "truncated", "names_short"])
def test_files_that_are_not_gmsh_are_refused(tmp_path, content, fragment):
    assert fragment in refused(write(tmp_path, content))


def test_etc_passwd_through_dot_dot_is_refused_without_echoing_it(tmp_path):
    path = meshfiles.resolve("../" * 30 + "etc/passwd", tmp_path)
    message = refused(path)
    assert "not a gmsh mesh" in message and "root" not in message


def test_meshio_exiting_is_a_mesh_error(tmp_path, monkeypatch):
    # meshio calls sys.exit(1) on some garbage: that must not end fsi with meshio's message
    import meshio.gmsh.main

    def exits(f):
        raise SystemExit(1)

    monkeypatch.setattr(meshio.gmsh.main, "read_buffer", exits)
    assert "not a readable gmsh mesh (SystemExit: 1)" in refused(write(tmp_path, gmsh22()))


def test_a_file_over_the_size_limit_is_refused_before_reading(tmp_path, monkeypatch):
    import meshio.gmsh.main

    path = tmp_path / "big.msh"
    with open(path, "wb") as f:  # sparse: no disk, no memory
        f.write(b"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n")
        f.truncate(meshfiles.MAX_FILE_BYTES + 1)
    monkeypatch.setattr(meshio.gmsh.main, "read_buffer", lambda f: pytest.fail("read a file over the limit"))
    assert re.search(r"200 MiB \(limit 200 MiB\)", refused(path))


@pytest.mark.parametrize("text, fragment", [
    (f"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n{meshfiles.MAX_VERTICES + 1}\n1 0 0 0\n$EndNodes\n",
     f"announces {meshfiles.MAX_VERTICES + 1:,} nodes"),
    (f"$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 {10**12} 1 {10**12}\n2 1 0 1\n1\n0 0 0\n$EndNodes\n",
     f"announces {10**12:,} nodes"),
    (gmsh22().replace("$Elements\n6\n", f"$Elements\n{meshfiles.MAX_ELEMENTS + 1}\n"),
     f"announces {meshfiles.MAX_ELEMENTS + 1:,} elements"),
    (b"$MeshFormat\n4.1 1 8\n" + struct.pack("=i", 1) + b"\n$EndMeshFormat\n$Nodes\n"
     + struct.pack("=4Q", 1, 10**12, 1, 10**12) + b"\n$EndNodes\n", f"announces {10**12:,} nodes"),
], ids=["gmsh22", "gmsh41", "elements", "gmsh41_binary"])
def test_announced_counts_over_the_limits_are_refused_before_reading(tmp_path, monkeypatch, text, fragment):
    import meshio.gmsh.main

    # meshio 4.1 allocates what the header announces: it must never see these
    monkeypatch.setattr(meshio.gmsh.main, "read_buffer", lambda f: pytest.fail("read past a refused header"))
    assert fragment in refused(write(tmp_path, text))


def test_counts_over_the_limits_are_refused_after_reading(tmp_path, monkeypatch):
    monkeypatch.setattr(meshfiles, "MAX_VERTICES", 3)
    assert "4 nodes (limit 3)" in refused(write(tmp_path, gmsh22()))


def moved(i, x, y):
    nodes = list(SQUARE_NODES)
    nodes[i] = (x, y)
    return gmsh22(nodes=nodes)


@pytest.mark.parametrize("text, fragment", [
    (moved(2, "nan", "1"), "1 node(s) with non-finite coordinates"),
    (moved(3, "0", "inf"), "1 node(s) with non-finite coordinates"),
    (moved(1, "-1e400", "0"), "1 node(s) with non-finite coordinates"),
    (gmsh22(nodes=[("0", "0"), ("1", "1"), ("2", "2"), ("3", "3")]), "all nodes lie on one line"),
    (gmsh22(nodes=SQUARE_NODES + [("0.5", "0")], elements=SQUARE_ELEMENTS + [(2, 4, 1, 5, 2)]),
     "1 degenerate triangle(s) (zero area)"),
    (gmsh22(nodes=SQUARE_NODES + [("0", "0")],
            elements=[(1, 1, 1, 2), (1, 2, 2, 3), (1, 1, 3, 4), (1, 3, 4, 5), (2, 4, 1, 2, 3), (2, 4, 5, 3, 4)]),
     "1 node(s) at the same coordinates as another node"),
], ids=["nan", "inf", "overflow", "collinear", "zero_area", "duplicate_node"])
def test_degenerate_geometry_is_refused(tmp_path, text, fragment):
    assert fragment in refused(write(tmp_path, text))


def test_a_control_character_in_the_file_name_stays_on_one_line(tmp_path):
    path = write(tmp_path, "nothing", name="m\rn.msh")
    with pytest.raises(meshfiles.MeshFileError) as info:
        meshfiles.read_gmsh(path)
    assert str(info.value).startswith("'m\\rn.msh': not a gmsh mesh")


# ---------------------------------------------------------------- meshes that must cover their region once
def lines_on(*pairs, tag=1):
    return [(1, tag, a, b) for a, b in pairs]


SQUARE_TRIANGLES = [(2, 4, 1, 2, 3), (2, 4, 1, 3, 4)]
FAN_NODES = SQUARE_NODES + [("0.5", "-0.3")]  # the centre of a four-triangle fan, dragged below the bottom
FAN = [(2, 4, 1, 2, 5), (2, 4, 2, 3, 5), (2, 4, 3, 4, 5), (2, 4, 4, 1, 5)]
SQUARE_LINES = [(1, 1, 1, 2), (1, 2, 2, 3), (1, 1, 3, 4), (1, 3, 4, 1)]


@pytest.mark.parametrize("text, fragment", [
    # the top side has no line: FreeFEM gives it label 0, stress-free, and no condition names it
    (gmsh22(elements=[e for e in SQUARE_ELEMENTS if e != (1, 1, 3, 4)]),
     "1 boundary edge(s) carry no boundary line (FreeFEM would leave them stress-free, under no condition of "
     "the case: add them to a named physical line), one at (0.5, 1)"),
    # the inlet on the diagonal only, the left side a wall
    (gmsh22(elements=[(1, 1, 1, 2), (1, 2, 2, 3), (1, 1, 3, 4), (1, 1, 4, 1), (1, 3, 1, 3)] + SQUARE_TRIANGLES),
     "1 boundary line(s) of 'inlet' lie inside the mesh"),
    (gmsh22(nodes=FAN_NODES, elements=SQUARE_LINES + FAN),
     "edge(s) have both their triangles on one side (folded or overlapping triangles)"),
    (gmsh22(nodes=SQUARE_NODES + [("0.5", "0.3")], elements=SQUARE_ELEMENTS + [(2, 4, 1, 3, 5)]),
     "1 edge(s) are sides of three or more triangles (overlapping triangles), one at (0.5, 0.5)"),
    # a triangle of its own lying on the square's first triangle
    (gmsh22(nodes=SQUARE_NODES + [("0.6", "0.2"), ("0.8", "0.2"), ("0.8", "0.4")],
            elements=SQUARE_ELEMENTS + lines_on((5, 6), (6, 7), (7, 5)) + [(2, 4, 5, 6, 7)]),
     "triangles overlap: the region at the boundary loop through"),
    # a second square over half the first: their boundaries cross
    (gmsh22(nodes=SQUARE_NODES + [("0.5", "0.5"), ("1.5", "0.5"), ("1.5", "1.5"), ("0.5", "1.5")],
            elements=SQUARE_ELEMENTS + lines_on((5, 6), (6, 7), (7, 8), (8, 5)) + [(2, 4, 5, 6, 7), (2, 4, 5, 7, 8)]),
     "boundary edges cross or touch (overlapping triangles)"),
    # two triangles that share a corner only
    (gmsh22(nodes=[("0", "0"), ("1", "0"), ("1", "1"), ("2", "1"), ("2", "2")],
            elements=lines_on((1, 2), (3, 1), (4, 5), (5, 3)) + [(1, 2, 2, 3), (1, 3, 3, 4)]
            + [(2, 4, 1, 2, 3), (2, 4, 3, 4, 5)]),
     "the boundary touches itself at node (1, 1)"),
    (gmsh22(elements=SQUARE_ELEMENTS + [(1, 1, 2, 3)]), "1 boundary edge(s) carry two lines"),
], ids=["edge_without_line", "name_on_interior_edges", "folded", "three_on_one_edge", "island_on_top",
        "crossing_squares", "pinched", "two_lines_one_edge"])
def test_meshes_that_do_not_cover_their_region_once_are_refused(tmp_path, text, fragment):
    assert fragment in refused(write(tmp_path, text))


def test_a_hole_and_a_separate_part_are_read(tmp_path):
    # a square with a square hole (its loop clockwise, inside the outer one), and a square apart
    nodes = [("0", "0"), ("3", "0"), ("3", "3"), ("0", "3"), ("1", "1"), ("2", "1"), ("2", "2"), ("1", "2"),
             ("5", "0"), ("6", "0"), ("6", "1"), ("5", "1")]
    triangles = [(1, 2, 6), (1, 6, 5), (2, 3, 7), (2, 7, 6), (3, 4, 8), (3, 8, 7), (4, 1, 5), (4, 5, 8),
                 (9, 10, 11), (9, 11, 12)]
    elements = (lines_on((1, 2), (3, 4), (5, 6), (6, 7), (7, 8), (8, 5), (9, 10), (11, 12))
                + [(1, 2, 2, 3), (1, 2, 10, 11), (1, 3, 4, 1), (1, 3, 12, 9)] + [(2, 4, *t) for t in triangles])
    named = meshfiles.read_gmsh(write(tmp_path, gmsh22(nodes=nodes, elements=elements)))
    assert named.mesh.n_triangles == 10 and len(named.mesh.edges) == 12


def test_the_covering_check_agrees_with_the_old_one_on_gmsh_files(tmp_path):
    # a structured rectangle of many triangles (both diagonals' orientations) passes
    path = rectangle_gmsh(tmp_path / "c.msh", 0, 0, 3, 1, 30, 10,
                          {"left": "inlet", "right": "outlet", "bottom": "walls", "top": "walls"})
    assert meshfiles.read_gmsh(path).mesh.n_triangles == 600


SQUARE_NUMBERS_41 = SQUARE_41.replace("\n4\n0 0 0\n", "\n1000000000\n0 0 0\n").replace(
    "3 3 4\n", "3 3 1000000000\n").replace("4 4 1\n", "4 1000000000 1\n").replace("6 1 3 4\n", "6 1 3 1000000000\n")


@pytest.mark.parametrize("text, fragment", [
    (gmsh22(numbers=[1, 2, 3, 1_000_000_000], elements=[
        (1, 1, 1, 2), (1, 2, 2, 3), (1, 1, 3, 1_000_000_000), (1, 3, 1_000_000_000, 1),
        (2, 4, 1, 2, 3), (2, 4, 1, 3, 1_000_000_000)]), "node number 1,000,000,000 is out of range (at most 4 times"),
    (gmsh22().replace("\n4 0 1 0\n", "\n1e9 0 1 0\n"), "node number 1,000,000,000 is out of range"),
    (SQUARE_NUMBERS_41, "node number 1,000,000,000 is out of range"),
    (gmsh22().replace("\n4 0 1 0\n", "\n4.5 0 1 0\n"), "node number 4.5 is not a whole number"),
    (gmsh22().replace("\n4 0 1 0\n", "\n3 0 1 0\n"), "1 node number(s) given to two nodes"),
], ids=["gmsh22", "gmsh22_float", "gmsh41", "fraction", "twice"])
def test_node_numbers_are_bounded_by_the_node_count_before_meshio_reads(tmp_path, monkeypatch, text, fragment):
    import meshio.gmsh.main

    monkeypatch.setattr(meshio.gmsh.main, "read_buffer", lambda f: pytest.fail("meshio read a refused file"))
    assert fragment in refused(write(tmp_path, text))


def test_gaps_in_the_node_numbers_are_read(tmp_path):
    text = gmsh22(numbers=[1, 2, 3, 40], elements=[(1, 1, 1, 2), (1, 2, 2, 3), (1, 1, 3, 40), (1, 3, 40, 1),
                                                   (2, 4, 1, 2, 3), (2, 4, 1, 3, 40)])
    assert meshfiles.read_gmsh(write(tmp_path, text)).mesh.n_vertices == 4


def test_gmsh_4_0_is_refused_by_name(tmp_path):
    assert "version 4.0 is not supported" in refused(write(tmp_path, SQUARE_41.replace("4.1 0 8", "4.0 0 8")))


def test_a_structure_over_a_velocity_boundary_of_a_gmsh_fluid_is_refused(tmp_path):
    rectangle_gmsh(tmp_path / "channel.msh", 0, 0, 6, 1, 12, 2,
                   {"left": "inlet", "right": "outlet", "bottom": "walls", "top": "walls"})
    data = tomllib.loads(poiseuille_case(tmp_path, "channel.msh").read_text())
    data["geometry"]["structure"] = {"origin": [0.0, 0.25], "size": [0.5, 0.5], "mesh_size": 0.1, "clamped": ["left"]}
    data["structure"] = {"young_modulus": 1e5, "poisson_ratio": 0.3, "density": 1.0}
    data["penalization"] = {"epsilon": 1e-3}
    data["coupling"] = {"tolerance": 1e-3}
    (tmp_path / "s.toml").write_text(tomli_w.dumps(data))
    with pytest.raises(CaseError) as info:
        case_mod.load(tmp_path / "s.toml")
    assert info.value.key == "geometry.structure" and "of the inlet boundary, where fluid.boundary.inlet sets a velocity" in info.value.reason
    data["geometry"]["structure"]["origin"] = [1.0, 0.25]  # inside: fine
    (tmp_path / "s.toml").write_text(tomli_w.dumps(data))
    assert case_mod.load(tmp_path / "s.toml").has_structure


def test_boundaries_over_their_limits_are_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(meshfiles, "MAX_BOUNDARY_EDGES", 3)
    assert "4 boundary edges (limit 3" in refused(write(tmp_path, gmsh22()))
    monkeypatch.setattr(meshfiles, "MAX_BOUNDARY_EDGES", 100)
    monkeypatch.setattr(meshfiles, "MAX_BOUNDARY_LOOPS", 1)
    two = gmsh22(nodes=SQUARE_NODES + [("2", "0"), ("3", "0"), ("3", "1")],
                 elements=SQUARE_ELEMENTS + lines_on((5, 6), (6, 7), (7, 5)) + [(2, 4, 5, 6, 7)])
    assert "more than 1 boundary loops" in refused(write(tmp_path, two))


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_gmsh41_written_by_meshio_is_read(tmp_path, binary):
    # the element blocks are walked before meshio reads them, as text or as binary
    # (meshio cannot read its own 4.1 output of this square back, so the walk is called alone)
    import mmap

    m = meshio.read(write(tmp_path, SQUARE_41, "a.msh"))
    meshio.write(tmp_path / "b.msh", m, file_format="gmsh", binary=binary)
    with open(tmp_path / "b.msh", "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        header = meshfiles._scan(buf, "b.msh")
        assert header.binary == binary and header.elements_at > 0
        meshfiles._check_element_blocks_41(f, header, os.fstat(f.fileno()).st_size, "b.msh")
        # the walk ends where the section does
        assert buf[f.tell():f.tell() + 40].strip().startswith(b"$EndElements")


def test_an_element_block_over_its_announced_count_is_refused_before_meshio(tmp_path, monkeypatch):
    import meshio.gmsh.main

    # meshio 4.1 allocates a block's count once per physical group before reading it (800 MB for 1e8)
    monkeypatch.setattr(meshio.gmsh.main, "read_buffer", lambda f: pytest.fail("meshio read a refused file"))
    text = SQUARE_41.replace("2 1 2 2\n5 1 2 3", "2 1 2 100000000\n5 1 2 3")
    assert "an element block announces 100,000,000 elements" in refused(write(tmp_path, text))


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Two triangles share interior points: no side of either separates them (convex sets)."""
    for p, q in ((a, b), (b, a)):
        for i in range(3):
            side = p[(i + 1) % 3] - p[i]
            normal = np.array([-side[1], side[0]])
            pa, pb = p @ normal, q @ normal
            if pa.max() <= pb.min() + 1e-12 or pb.max() <= pa.min() + 1e-12:
                return False
    return True


def test_the_covering_check_refuses_exactly_the_meshes_whose_triangles_overlap():
    # jittered grids (some folded) and stray triangles, against a comparison of every pair
    from collections import Counter

    rng = np.random.default_rng(19)
    seen = Counter()
    for _ in range(400):
        n = 3
        grid = np.column_stack([a.ravel() for a in np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))])
        node = lambda i, j: j * (n + 1) + i  # noqa: E731
        tris = []
        for j in range(n):
            for i in range(n):
                a, b, c, d = node(i, j), node(i + 1, j), node(i + 1, j + 1), node(i, j + 1)
                tris += [(a, b, c), (a, c, d)] if rng.random() < 0.5 else [(a, b, d), (b, c, d)]
        inner = [node(i, j) for i in range(1, n) for j in range(1, n)]
        grid[inner] += rng.uniform(-1, 1, (len(inner), 2)) * rng.choice([0.1, 0.3, 0.6]) / n
        if rng.random() < 0.2:
            tris.append(tuple(rng.choice(len(grid), 3, replace=False)))
        t = np.array(tris)
        e1, e2 = grid[t[:, 1]] - grid[t[:, 0]], grid[t[:, 2]] - grid[t[:, 0]]
        area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        if np.any(np.abs(area) < 1e-6) or len({tuple(sorted(r)) for r in tris}) < len(tris):
            continue
        t[area < 0] = t[area < 0][:, [0, 2, 1]]
        sides = Counter(tuple(sorted(map(int, s))) for r in t for s in ((r[0], r[1]), (r[1], r[2]), (r[2], r[0])))
        lines = np.array([s for s, k in sides.items() if k == 1])
        mesh = fields.TriMesh(grid, t, np.ones(len(t), dtype=np.int64), lines, np.ones(len(lines), dtype=np.int64))
        overlaps = any(_overlap(grid[t[i]], grid[t[j]]) for i in range(len(t)) for j in range(i + 1, len(t)))
        try:
            meshfiles._check_cover(mesh, {"walls": 1}, "m.msh")
            refused = False
        except meshfiles.MeshFileError:
            refused = True
        assert refused == overlaps
        seen[overlaps] += 1
    assert seen[True] > 50 and seen[False] > 50  # both kinds were drawn
