"""The 3D fluid mesh: the box minus its holes, tetrahedra from gmsh (OpenCASCADE booleans), a
label per face of the box and per hole, a mesh size per hole; and, for a scene with a structure,
the fluid finer in a box around it (a gmsh Box field) and the structure's own tetrahedra, its
faces labelled as the box's.

gmsh's API is one global state per process and starts threads of its own, so fsi never imports
it: it runs this module as `python -m fsi_cli.mesh3d SPEC OUT REPORT [STRUCTURE_OUT]` in a child
process, inside the run folder. SPEC is a JSON file of numbers alone (written by fsi from the validated case: no text
of the case file reaches gmsh), OUT the .msh (format 2.2, which FreeFEM's gmshload3 and meshio
read), LOG gmsh's own messages. Exit 0: written; exit 3: the geometry is not what was asked (a
surface that belongs to no face and no hole, no volume left); anything else: gmsh failed.
"""

from __future__ import annotations

import json
import math
import sys

from . import protocol

# a surface lies on a face of the box when its bounding box is this flat there (relative to the
# box), and at least OCC_PAD: OpenCASCADE widens every bounding box by its tolerance, 1e-7
FLAT = 1e-6
OCC_PAD = 2e-7


def child_environment() -> dict[str, str]:
    """The environment of a child process running this module (called in fsi's process): it
    imports this very fsi_cli, from where the parent has it (a checkout or site-packages), and
    gmsh's OpenMP keeps to one thread."""
    import os
    from pathlib import Path

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parent.parent)]
                                        + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env["OMP_NUM_THREADS"] = "1"
    return env


class GeometryError(Exception):
    """The booleans gave something other than the box minus its holes."""


def _solid(occ, hole: dict) -> int:
    if hole["shape"] == "step":
        # fsi copied the case's file into work/ under this name: the spec holds no path
        return _one_solid(occ.importShapes(protocol.cad_hole(hole["index"])), protocol.cad_hole(hole["index"]))
    if hole["shape"] == "box":
        return occ.addBox(*hole["origin"], *hole["size"])
    if hole["shape"] == "sphere":
        return occ.addSphere(*hole["center"], hole["radius"])
    d, length = hole["direction"], hole["length"]
    base = [c - 0.5 * length * a for c, a in zip(hole["center"], d)]
    return occ.addCylinder(*base, *(length * a for a in d), hole["radius"])


def _one_solid(dimtags, name: str) -> int:
    solids = [tag for dim, tag in dimtags if dim == 3]
    if len(solids) != 1:
        raise GeometryError(f"{name} holds {len(solids)} solids, not one")
    return solids[0]


def describe(path: str) -> dict:
    """The one solid of a STEP or BREP file: its bounding box, volume and surface area."""
    import gmsh

    _start({}, "describe")
    try:
        occ = gmsh.model.occ
        tag = _one_solid(occ.importShapes(path), "the file")
        occ.synchronize()
        surfaces = gmsh.model.getBoundary([(3, tag)], combined=False, oriented=False)
        return {"bbox": list(occ.getBoundingBox(3, tag)), "volume": occ.getMass(3, tag),
                "area": sum(occ.getMass(2, s) for _, s in surfaces)}
    finally:
        gmsh.finalize()


def _classify(bbox, spec) -> int:
    """The label of a surface by where its bounding box lies: on a face of the box, else inside one
    hole's extent (holes are apart, so at most one holds it)."""
    box = spec["box"]
    flat = max(FLAT * max(box["size"]), OCC_PAD)
    for axis in range(3):
        for end in range(2):
            wall = box["origin"][axis] + end * box["size"][axis]
            if abs(bbox[axis] - wall) < flat and abs(bbox[axis + 3] - wall) < flat:
                return spec["face_labels"][axis][end]
    for hole in spec["holes"]:
        lo, hi = zip(*hole["extent"])
        pad = flat + 1e-3 * hole["mesh_size"]
        if all(lo[i] - pad <= bbox[i] and bbox[i + 3] <= hi[i] + pad for i in range(3)):
            return hole["label"]
    raise GeometryError(f"a surface with bounding box {tuple(round(b, 9) for b in bbox)} is on no face and no hole")


def build(spec: dict, out: str) -> dict:
    import gmsh

    _start(spec, "fluid")
    try:
        occ = gmsh.model.occ
        box = spec["box"]
        body = occ.addBox(*box["origin"], *box["size"])
        holes = [_solid(occ, h) for h in spec["holes"]]
        if holes:
            occ.cut([(3, body)], [(3, t) for t in holes])
        occ.synchronize()
        volumes = gmsh.model.getEntities(3)
        if not volumes:
            raise GeometryError("the holes leave no fluid volume")
        labelled: dict[int, list[int]] = {}
        for _, tag in gmsh.model.getBoundary(volumes, combined=False, oriented=False):
            labelled.setdefault(_classify(occ.getBoundingBox(2, tag), spec), []).append(tag)
        for label, tags in sorted(labelled.items()):
            gmsh.model.addPhysicalGroup(2, tags, label)
        gmsh.model.addPhysicalGroup(3, [t for _, t in volumes], 1)
        # the box's size everywhere, each hole's on the points of its surfaces; gmsh grades between
        gmsh.model.mesh.setSize(gmsh.model.getEntities(0), box["mesh_size"])
        for hole in spec["holes"]:
            surfaces = [(2, t) for t in labelled.get(hole["label"], [])]
            if surfaces:
                points = gmsh.model.getBoundary(surfaces, combined=False, oriented=False, recursive=True)
                gmsh.model.mesh.setSize(points, hole["mesh_size"])
        structure = spec.get("structure")
        if structure:
            _refine_around(structure, box["mesh_size"])
        gmsh.option.setNumber("Mesh.MeshSizeMin", min([box["mesh_size"]] + [h["mesh_size"] for h in spec["holes"]]
                                                      + ([structure["fluid_mesh_size"]] if structure else [])))
        return {"tetrahedra": _generate(out, box["mesh_size"], "the fluid"), "labels": sorted(labelled)}
    finally:
        gmsh.finalize()


def _start(spec: dict, model: str) -> None:
    """gmsh's global state for one model, its messages on the terminal (the run's log)."""
    import gmsh

    gmsh.initialize(["-noenv"], readConfigFiles=False)
    gmsh.option.setNumber("General.Terminal", 1)
    gmsh.option.setNumber("General.NumThreads", int(spec.get("threads", 1)))
    gmsh.model.add(model)


def _generate(out: str, largest: float, what: str) -> int:
    """Tetrahedra no larger than `largest`, written to `out`: their number."""
    import gmsh

    gmsh.option.setNumber("Mesh.MeshSizeMax", largest)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.Algorithm3D", 1)  # Delaunay: robust, and what the estimates were fitted to
    gmsh.option.setNumber("Mesh.Optimize", 1)
    gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
    gmsh.option.setNumber("Mesh.Binary", 0)
    gmsh.model.mesh.generate(3)
    _, tags, _ = gmsh.model.mesh.getElements(3)
    tetrahedra = sum(len(t) for t in tags)
    if tetrahedra == 0:
        raise GeometryError(f"gmsh made no tetrahedra of {what}")
    gmsh.write(out)
    return tetrahedra


def _refine_around(structure: dict, coarse: float) -> None:
    """The fluid at the structure's size in its box widened by a margin (where the deformed
    structure may go), graded to the box's size over `thickness`: the P0 indicator is only as
    fine as the fluid's tetrahedra where the structure is."""
    import gmsh

    field = gmsh.model.mesh.field
    tag = field.add("Box")
    lo = [o - structure["margin"] for o in structure["origin"]]
    hi = [o + s + structure["margin"] for o, s in zip(structure["origin"], structure["size"])]
    field.setNumber(tag, "VIn", structure["fluid_mesh_size"])
    field.setNumber(tag, "VOut", coarse)
    for name, value in zip(("XMin", "YMin", "ZMin", "XMax", "YMax", "ZMax"), lo + hi):
        field.setNumber(tag, name, value)
    field.setNumber(tag, "Thickness", structure["thickness"])
    field.setAsBackgroundMesh(tag)


def build_structure(spec: dict, out: str) -> dict:
    """The structure in tetrahedra of its mesh size, each surface a physical group: a box's faces
    labelled as the fluid box's faces on the same side, a cylinder's ends as the faces they face
    and its curved surface with the side's label."""
    import gmsh

    structure = spec["structure"]
    _start(spec, "structure")
    try:
        occ = gmsh.model.occ
        if structure["shape"] == "cylinder":
            axis, half = structure["axis"], structure["length"] / 2
            base = list(structure["center"])
            base[axis] -= half
            along = [0.0, 0.0, 0.0]
            along[axis] = structure["length"]
            body = occ.addCylinder(*base, *along, structure["radius"])
        else:
            body = occ.addBox(*structure["origin"], *structure["size"])
        occ.synchronize()
        own = {"box": {"origin": structure["origin"], "size": structure["size"]}, "holes": [],
               "face_labels": spec["face_labels"]}
        labelled: dict[int, list[int]] = {}
        for _, tag in gmsh.model.getBoundary([(3, body)], combined=False, oriented=False):
            labelled.setdefault(_structure_label(occ.getBoundingBox(2, tag), own, structure), []).append(tag)
        if sorted(labelled) != sorted(structure["labels"]):
            raise GeometryError(f"the structure's {structure['shape']} has the labelled surfaces {sorted(labelled)}, "
                                f"not {sorted(structure['labels'])}")
        for label, tags in sorted(labelled.items()):
            gmsh.model.addPhysicalGroup(2, tags, label)
        gmsh.model.addPhysicalGroup(3, [body], 1)
        gmsh.model.mesh.setSize(gmsh.model.getEntities(0), structure["mesh_size"])
        return {"tetrahedra": _generate(out, structure["mesh_size"], "the structure"), "labels": sorted(labelled)}
    finally:
        gmsh.finalize()


def _structure_label(bbox, own: dict, structure: dict) -> int:
    """A box's faces and a cylinder's flat ends lie on a face of the structure's bounding box;
    the rest of a cylinder is its side."""
    try:
        return _classify(bbox, own)
    except GeometryError:
        if structure["shape"] != "cylinder":
            raise
        return structure["side_label"]


def main(argv: list[str]) -> int:
    if len(argv) == 2 and argv[0] == "--describe":
        try:
            print(json.dumps(describe(argv[1])))
        except GeometryError as exc:
            print(f"geometry: {exc}", file=sys.stderr)
            return 3
        return 0
    if len(argv) not in (3, 4):
        print("usage: python -m fsi_cli.mesh3d SPEC.json OUT.msh REPORT.json [STRUCTURE.msh]", file=sys.stderr)
        return 2
    with open(argv[0], encoding="utf-8") as f:
        spec = json.load(f)
    for value in _numbers(spec):
        if not math.isfinite(value):
            print("the spec holds a number that is not finite", file=sys.stderr)
            return 3
    try:
        report = build(spec, argv[1])
        # a structure from a mesh file is written by fsi itself (fsi_cli/meshfiles3d.py)
        if len(argv) == 4 and spec.get("structure") and spec["structure"]["shape"] != "mesh":
            report["structure"] = build_structure(spec, argv[3])
    except GeometryError as exc:
        print(f"geometry: {exc}", file=sys.stderr)
        return 3
    with open(argv[2], "w", encoding="utf-8") as f:
        json.dump(report, f)
    return 0


def _numbers(node):
    if isinstance(node, dict):
        for v in node.values():
            yield from _numbers(v)
    elif isinstance(node, list):
        for v in node:
            yield from _numbers(v)
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield float(node)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
