"""gmsh meshes: meshio round trips of tiny in-code meshes, and scenes built on them (real FreeFem++)."""

from pathlib import Path

import meshio
import numpy as np
import pytest
import tomli_w

from fsi_cli import case as case_mod
from fsi_cli import fields, meshfiles, pipeline
from fsi_cli.errors import CaseError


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
    [(None, "no such file"), (b"", "empty file"), (b"$MeshFormat\ngarbage\n", "not a readable gmsh mesh")],
)
def test_bad_mesh_files_are_refused_with_the_key(tmp_path, content, message):
    if content is not None:
        (tmp_path / "m.msh").write_bytes(content)
    data = poiseuille_case(tmp_path, "m.msh")
    with pytest.raises(CaseError) as info:
        case_mod.load(data)
    assert info.value.key == "geometry.fluid" and message in info.value.reason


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
        "output": {"folder": str(folder / "run"), "pictures": False},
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
        "output": {"folder": str(tmp_path / "run"), "pictures": False},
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
