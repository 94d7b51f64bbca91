"""A 3D hole from a CAD solid (shape = "step"): STEP files written by gmsh in a child process,
read back by fsi's own child (fsi_cli/cad.py), meshed and solved through FreeFem++."""

from __future__ import annotations

import subprocess
import sys

import pytest

from fsi_cli import case as case_mod

from test_3d import _error, box_with_hole

SPHERE = {"center": [0.4, 0.2, 0.2], "radius": 0.08}


def write_step(path, *solids):
    """A STEP file of OpenCASCADE spheres (x, y, z, r), or of one disc (a surface, no solid) if none."""
    make = "".join(f"gmsh.model.occ.addSphere({x}, {y}, {z}, {r}); " for x, y, z, r in solids) or \
        "gmsh.model.occ.addDisk(0.4, 0.2, 0.2, 0.05, 0.05); "
    code = ("import gmsh; gmsh.initialize(['-noenv'], readConfigFiles=False); "
            "gmsh.option.setNumber('General.Terminal', 0); gmsh.model.add('m'); " + make +
            f"gmsh.model.occ.synchronize(); gmsh.write({str(path)!r}); gmsh.finalize()")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    return path


def step_hole(path, **more) -> dict:
    return {"name": "ball", "shape": "step", "file": str(path), "mesh_size": 0.04, **more}


def with_hole(hole) -> dict:
    data = box_with_hole("sphere")
    data["geometry"]["holes"] = [hole]
    data["output"]["pictures"] = False
    return data


def test_a_cad_hole_knows_its_box_volume_and_area(tmp_path):
    import math

    path = write_step(tmp_path / "ball.step", (*SPHERE["center"], SPHERE["radius"]))
    hole = case_mod.validate(with_hole(step_hole(path))).geometry.holes[0]
    assert [v for e in hole.extent() for v in e] == pytest.approx([0.32, 0.48, 0.12, 0.28, 0.12, 0.28], abs=1e-6)
    assert hole.volume() == pytest.approx(4 / 3 * math.pi * 0.08**3, rel=1e-6)
    assert hole.area() == pytest.approx(4 * math.pi * 0.08**2, rel=1e-6)
    assert hole.contains((0.4, 0.2, 0.2)) and not hole.contains((0.6, 0.2, 0.2))


@pytest.mark.parametrize("what, reason", [
    ("missing", "no such file"),
    ("garbage", "cannot read one solid"),
    ("two", "2 solids, not one"),
    ("surface", "0 solids, not one"),
    ("suffix", "a STEP or BREP file"),
    ("huge", "limit 200 MiB"),
])
def test_a_cad_file_that_is_not_one_solid_is_one_line_naming_the_key(tmp_path, what, reason):
    path = tmp_path / "ball.step"
    if what == "garbage":
        path.write_text("ISO-10303-21;\nHEADER;\nnot a step file at all\n")
    elif what == "two":
        write_step(path, (0.3, 0.2, 0.2, 0.05), (0.6, 0.2, 0.2, 0.05))
    elif what == "surface":
        write_step(path)
    elif what == "huge":  # sparse: 300 MiB announced, nothing written
        with open(path, "wb") as f:
            f.truncate(300 * 2**20)
    elif what == "suffix":
        path = tmp_path / "ball.geo"  # gmsh's scripts can run commands: never read
        path.write_text('SystemCall "touch pwned";\n')
    err = _error(with_hole(step_hole(path)))
    assert "geometry.holes.0.file" in str(err) and reason in str(err) and "\n" not in str(err)
    assert not (tmp_path / "pwned").exists()


def test_a_cad_hole_is_placed_by_its_box(tmp_path):
    path = write_step(tmp_path / "ball.step", (0.95, 0.2, 0.2, 0.08))   # through the outflow face
    err = _error(with_hole(step_hole(path)))
    assert "geometry.holes.0" in str(err)


@pytest.mark.freefem
def test_a_sphere_from_a_step_file_is_the_sphere_hole(tmp_path):
    """The same OpenCASCADE sphere, built by fsi or read from a STEP file: one mesh, one force."""
    from fsi_cli import pipeline

    path = write_step(tmp_path / "ball.step", (*SPHERE["center"], SPHERE["radius"]))
    built = pipeline.run(case_mod.validate(with_hole(box_with_hole("sphere")["geometry"]["holes"][0])),
                         tmp_path / "built").summary
    read = pipeline.run(case_mod.validate(with_hole(step_hole(path))), tmp_path / "read").summary
    assert built["status"] == read["status"] == "converged"
    assert read["mesh"]["tetrahedra"] == pytest.approx(built["mesh"]["tetrahedra"], rel=0.05)
    # the file's sphere is OpenCASCADE's as written to STEP and read back, so gmsh meshes its
    # surface anew: the same force but for the coarse mesh's error (3.8 % apart as measured)
    assert read["forces"]["ball"]["drag"] == pytest.approx(built["forces"]["ball"]["drag"], rel=0.06)
    # the Reynolds number's length: the sphere's diameter, the side of the file's box
    assert read["reynolds"]["length"] == pytest.approx(built["reynolds"]["length"], rel=1e-6)
    assert (tmp_path / "read" / "work" / "hole_0.step").is_file()
