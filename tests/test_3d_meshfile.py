"""A 3D structure from a gmsh volume mesh (geometry.structure.mesh_file): tiny meshes built in
code (a box in cubes of six tetrahedra), read, checked, run through FreeFem++."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fsi_cli import case as case_mod

from test_3d import _error
from test_3d_structure import channel_with_building
from test_3d_svk import RHO, beam, tip_3d


def box_tetrahedra(origin, size, cubes):
    """The vertices and tetrahedra of a box in cubes[0] x cubes[1] x cubes[2] cubes, each split in
    six tetrahedra along its diagonal (Kuhn's split, so neighbouring cubes share their faces)."""
    axes = [np.linspace(o, o + s, n + 1) for o, s, n in zip(origin, size, cubes)]
    points = np.array(list(itertools.product(*axes)))

    def index(i, j, k):
        return (i * (cubes[1] + 1) + j) * (cubes[2] + 1) + k

    tets = []
    for cube in itertools.product(*(range(n) for n in cubes)):
        for order in itertools.permutations(range(3)):
            corner = list(cube)
            walk = [index(*corner)]
            for axis in order:
                corner[axis] += 1
                walk.append(index(*corner))
            tets.append(walk)
    return points, np.array(tets)


def boundary(tets):
    faces = np.sort(np.concatenate([tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]], tets[:, [1, 2, 3]]]), axis=1)
    unique, counts = np.unique(faces, axis=0, return_counts=True)
    return unique[counts == 1]


def write_volume(path, points, tets, triangles, tags, names):
    import meshio

    data = {"gmsh:physical": [np.ones(len(tets), int), np.asarray(tags)],
            "gmsh:geometrical": [np.ones(len(tets), int), np.asarray(tags)]}
    field = {name: np.array([tag, 2]) for name, tag in names.items()}
    meshio.write(str(path), meshio.Mesh(points, [("tetra", tets), ("triangle", triangles)], cell_data=data,
                                        field_data=field), file_format="gmsh22", binary=False)
    return path


def box_file(path, origin, size, cubes, held_axis=1, held_name="base"):
    """A box whose low face along held_axis is `held_name` (tag 1) and the rest `skin` (tag 2)."""
    points, tets = box_tetrahedra(origin, size, cubes)
    tri = boundary(tets)
    held = np.all(np.isclose(points[tri][:, :, held_axis], origin[held_axis]), axis=1)
    return write_volume(path, points, tets, tri, np.where(held, 1, 2), {held_name: 1, "skin": 2})


def building_file(tmp_path):
    return box_file(tmp_path / "building.msh", [0.3, 0.0, 0.15], [0.1, 0.2, 0.1], [2, 4, 2])


def with_mesh(data, path, **more):
    data["geometry"]["structure"] = {"mesh_file": str(path), "clamped": ["base"], **more}
    return data


# ---------------------------------------------------------------------- reading the file
def test_a_volume_mesh_gives_the_structure_its_box_surfaces_and_size(tmp_path):
    case = case_mod.validate(with_mesh(channel_with_building(), building_file(tmp_path)))
    sb = case.geometry.structure
    assert sb.shape == "mesh" and sb.faces() == ("base", "skin") and sb.labels() == [1, 2]
    assert np.ravel(sb.extent()) == pytest.approx([0.3, 0.4, 0.0, 0.2, 0.15, 0.25])
    assert sb.volume() == pytest.approx(0.1 * 0.2 * 0.1)
    assert 0.05 < sb.mesh_size < 0.08   # the mean edge of cubes of 0.05


def _broken(tmp_path, how):
    points, tets = box_tetrahedra([0.3, 0.0, 0.15], [0.1, 0.2, 0.1], [2, 4, 2])
    tri = boundary(tets)
    tags = np.where(np.all(np.isclose(points[tri][:, :, 1], 0.0), axis=1), 1, 2)
    names = {"base": 1, "skin": 2}
    if how == "unnamed":
        tags[0] = 3
    elif how == "missing":
        tri, tags = tri[1:], tags[1:]
    elif how == "inside":  # a face two tetrahedra share, named as if on the surface
        faces = np.sort(np.concatenate([tets[:, [0, 1, 2]], tets[:, [1, 2, 3]]]), axis=1)
        unique, counts = np.unique(faces, axis=0, return_counts=True)
        tri, tags = np.vstack([tri, unique[counts == 2][0]]), np.append(tags, 2)
    elif how == "flat":
        tets = tets.copy()
        tets[0, 3] = tets[0, 2]  # a tetrahedron with a vertex twice: no volume
    elif how == "no_tetrahedra":
        tets = tets[:0]
    return write_volume(tmp_path / f"{how}.msh", points, tets, tri, tags, names)


@pytest.mark.parametrize("how, reason", [
    ("unnamed", "in no named physical surface"),
    ("missing", "boundary face(s) of the tetrahedra in no named physical surface"),
    ("inside", "not on the boundary"),
    ("flat", "zero volume"),
    ("no_tetrahedra", "no tetrahedra"),
])
def test_a_broken_volume_mesh_is_one_line_naming_the_key(tmp_path, how, reason):
    err = _error(with_mesh(channel_with_building(), _broken(tmp_path, how)))
    assert "geometry.structure.mesh_file" in str(err) and reason in str(err) and "\n" not in str(err)


@pytest.mark.parametrize("more, key, reason", [
    ({"clamped": ["roof"]}, "geometry.structure.clamped", "'roof' is not a face"),
    ({"clamped": None}, "geometry.structure.clamped", "physical surfaces: base, skin"),
    ({"origin": [0.0, 0.0, 0.0]}, "geometry.structure.origin", "comes from mesh_file"),
    ({"mesh_size": 0.01}, "geometry.structure.mesh_size", "comes from mesh_file"),
])
def test_hostile_keys_beside_a_volume_mesh_are_one_line_naming_the_key(tmp_path, more, key, reason):
    data = with_mesh(channel_with_building(), building_file(tmp_path), **more)
    if more.get("clamped", 0) is None:
        del data["geometry"]["structure"]["clamped"]
    err = _error(data)
    assert key in str(err) and reason in str(err) and "\n" not in str(err)


def test_a_missing_or_two_dimensional_mesh_file_is_refused(tmp_path):
    err = _error(with_mesh(channel_with_building(), tmp_path / "nowhere.msh"))
    assert "geometry.structure.mesh_file" in str(err) and "no such file" in str(err)
    import meshio

    flat = tmp_path / "flat.msh"
    meshio.write(str(flat), meshio.Mesh(np.array([[0.3, 0, 0.2], [0.4, 0, 0.2], [0.3, 0.2, 0.2]]),
                                        [("triangle", np.array([[0, 1, 2]]))]), file_format="gmsh22", binary=False)
    assert "geometry.structure.mesh_file" in str(_error(with_mesh(channel_with_building(), flat)))


# ---------------------------------------------------------------------- through FreeFem++
@pytest.mark.freefem
def test_a_beam_from_a_volume_mesh_bends_as_the_same_beam_meshed_by_gmsh(tmp_path):
    """The soft beam of tests/test_3d_svk.py under its own weight, in a fluid at rest, P2 and St.
    Venant-Kirchhoff: the file's tetrahedra of 0.05 and gmsh's of 0.05 give one tip (0.01 %
    apart as measured)."""
    from fsi_cli import pipeline

    path = box_file(tmp_path / "beam.msh", [0.0, -0.05, 0.0], [1.0, 0.1, 0.1], [20, 2, 2], held_axis=0,
                    held_name="root")
    data = beam(3, 0.05)
    data["geometry"]["structure"] = {"mesh_file": str(path), "clamped": ["root"]}
    from_file = pipeline.run(case_mod.validate(data), tmp_path / "file").summary
    from_gmsh = pipeline.run(case_mod.validate(beam(3, 0.05)), tmp_path / "gmsh").summary
    assert from_file["status"] == from_gmsh["status"] == "converged"
    assert from_file["mesh"]["structure"]["tetrahedra"] == 20 * 2 * 2 * 6
    uy_file, uy_gmsh = tip_3d(tmp_path / "file")[1], tip_3d(tmp_path / "gmsh")[1]
    assert uy_file == pytest.approx(uy_gmsh, rel=1e-3)
    assert abs(uy_file) > 0.2 * RHO * 9.81 * 1.5 / (4.9e6 * 0.1**2)   # bent far: the weight is felt


@pytest.mark.freefem
def test_a_coupled_run_with_a_volume_mesh_structure_holds_its_named_surface_and_feels_the_whole_force(tmp_path):
    import meshio

    from fsi_cli import pipeline

    data = with_mesh(channel_with_building(), building_file(tmp_path))
    data["coupling"].update(measure="relative", tolerance=1e-6)
    s = pipeline.run(case_mod.validate(data), tmp_path / "run").summary
    assert s["status"] == "converged" and s["valid"]
    assert s["mesh"]["structure"]["tetrahedra"] == 2 * 4 * 2 * 6
    assert s["force_balance"]["relative_mismatch"] < 1e-9 and s["max_displacement"] > 0
    vtu = meshio.read(tmp_path / "run" / "vtk" / "structure_final.vtu")
    base = np.isclose(vtu.points[:, 1], 0.0)
    assert np.abs(vtu.point_data["displacement"][base]).max() == 0.0
    assert np.abs(vtu.point_data["displacement"][~base]).max() > 0.5 * s["max_displacement"]
