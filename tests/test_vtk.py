"""VTK files open coloured in ParaView (active scalars and vectors), carry epsilon and the
iteration as field data, their text (units, the case name) in vtk/fields.json beside them, and
stay readable by meshio and pyvista."""

import json

import meshio
import numpy as np

from fsi_cli import output
from fsi_cli.fields import TriMesh


def triangle() -> TriMesh:
    return TriMesh(np.array([[0, 0], [1, 0], [0, 1.0]]), np.array([[0, 1, 2]]), np.ones(1, int),
                   np.zeros((0, 2), int), np.zeros(0, int))


def test_a_structure_file_has_active_fields_and_its_run(tmp_path):
    path = tmp_path / "s.vtu"
    output.structure_vtu(path, triangle(), np.array([[0, 0], [0.1, 0], [0, 0.2]]),
                         meta={"epsilon": 1e-3, "iteration": 2, "case": "tall_building"})
    text = path.read_text()
    assert '<PointData Scalars="displacement_magnitude" Vectors="displacement">' in text
    m = meshio.read(path)
    assert m.field_data["epsilon"][0] == 1e-3 and m.field_data["iteration"][0] == 2
    np.testing.assert_allclose(m.point_data["displacement"][:, :2], [[0, 0], [0.1, 0], [0, 0.2]])

    import pyvista

    grid = pyvista.read(path)
    assert grid.active_scalars_name == "displacement_magnitude" and grid.active_vectors_name == "displacement"


def test_pyvista_reads_no_text_as_numbers_and_the_sidecar_holds_it_as_text(tmp_path):
    # field_data["units"] was a UInt8 array of 42 character codes: text a ParaView user cannot read
    import pyvista

    path = tmp_path / "f.vtu"
    fluid = {"velocity_x": np.ones(3), "velocity_y": np.zeros(3), "pressure": np.zeros(3),
             "pressure_dynamic": np.zeros(3), "chi": np.zeros(1)}
    meta = {"epsilon": 1e-3, "iteration": 2, "case": "tall_building"}
    output.fluid_vtu(path, triangle(), fluid, meta=meta)
    output.write_fields_sidecar(tmp_path, "tall_building", {"epsilon": 1e-3})
    field_data = pyvista.read(path).field_data
    assert set(field_data.keys()) == {"epsilon", "iteration"}
    for name in field_data.keys():
        assert field_data[name].dtype.kind in "fi" and field_data[name].size == 1, name
    assert set(meshio.read(path).field_data) == {"epsilon", "iteration"}
    sidecar = json.loads((tmp_path / output.FIELDS_SIDECAR).read_text())
    assert sidecar["case"] == "tall_building" and sidecar["epsilon"] == 1e-3
    assert sidecar["units"]["velocity"] == "m/s" and sidecar["units"]["pressure"] == "Pa"


def test_a_fluid_file_is_coloured_by_speed(tmp_path):
    path = tmp_path / "f.vtu"
    fluid = {"velocity_x": np.ones(3), "velocity_y": np.zeros(3), "pressure": np.zeros(3),
             "pressure_dynamic": np.zeros(3), "chi": np.zeros(1)}
    output.fluid_vtu(path, triangle(), fluid)
    assert '<PointData Scalars="velocity_magnitude" Vectors="velocity">' in path.read_text()
    assert meshio.read(path).point_data["pressure"].shape == (3,)
