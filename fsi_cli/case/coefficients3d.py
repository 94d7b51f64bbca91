"""Force coefficients of a 3D scene's holes, c = 2 F / (rho U^2 A), as Schaefer & Turek's 3D
benchmarks define them: U the mean normal speed of the inflow the case prescribes, A the hole's
area seen along x (the drag's direction). Both come from the case, not from a mesh, so that every
level of a study divides by the same numbers (the mesh's own inflow integral moves with the mesh:
its P2 interpolant of a quartic profile is not exact)."""

from __future__ import annotations

import math

from .geometry3d import FACES, BoxHole, CylinderHole, SphereHole

# composite Gauss-Legendre on each side of a face: 8 panels of 5 points, exact for a polynomial of
# degree 9 per panel, and close for the smooth profiles an inflow has
PANELS = 8
GAUSS = ((0.0, 0.5688888888888889), (0.5384693101056831, 0.4786286704993665),
         (-0.5384693101056831, 0.4786286704993665), (0.9061798459386640, 0.2369268850561891),
         (-0.9061798459386640, 0.2369268850561891))


def _nodes(lo: float, hi: float) -> list[tuple[float, float]]:
    width = (hi - lo) / PANELS
    return [(lo + width * (i + 0.5 + 0.5 * t), 0.5 * width * w) for i in range(PANELS) for t, w in GAUSS]


def inflow_speed(case) -> float | None:
    """The mean normal speed of the flow into the box over the faces that give a velocity, by
    quadrature of their formulas; None when nothing flows in."""
    box = case.geometry.fluid
    flux = area = 0.0
    for face in case.velocity_faces():
        axis, end = FACES[face]
        bc = case.fluid.boundary[face]
        normal_in = (bc.x, bc.y, bc.z)[axis]
        sign = 1.0 if end == 0 else -1.0  # into the box: +axis at the low face, -axis at the high one
        others = [i for i in range(3) if i != axis]
        face_flux = 0.0
        for a, wa in _nodes(*box.bounds[others[0]]):
            for b, wb in _nodes(*box.bounds[others[1]]):
                point = [0.0, 0.0, 0.0]
                point[axis], point[others[0]], point[others[1]] = box.bounds[axis][end], a, b
                value = normal_in.value_at(*point)
                if value is None:
                    return None
                face_flux += sign * value * wa * wb
        if face_flux > 0:
            flux += face_flux
            area += box.size[others[0]] * box.size[others[1]]
    return flux / area if area > 0 and flux > 0 else None


def frontal_area(hole) -> float:
    """The area of the hole's shadow on a plane normal to x."""
    if isinstance(hole, BoxHole):
        return hole.size[1] * hole.size[2]
    if isinstance(hole, SphereHole):
        return math.pi * hole.radius**2
    if not isinstance(hole, CylinderHole):  # a CAD solid: the shadow of its bounding box
        (_, _), (y0, y1), (z0, z1) = hole.extent()
        return (y1 - y0) * (z1 - z0)
    # the shadow of a cylinder of axis d: a rectangle 2 r L sin(theta) and the two end discs'
    # half-ellipses, pi r^2 |cos(theta)| together, theta the angle between d and x
    dx = hole.direction[0]
    return 2 * hole.radius * hole.length * math.sqrt(max(0.0, 1 - dx * dx)) + math.pi * hole.radius**2 * abs(dx)


def coefficients(case, forces: dict) -> dict[str, dict[str, float]]:
    """Per hole of `forces` (summary.json's: drag, lift, side in N): c_D, c_L and the side force's
    coefficient; {} when the case has no inflow to scale by."""
    speed = inflow_speed(case)
    if not speed:
        return {}
    out = {}
    for hole in case.geometry.holes:
        f = forces.get(hole.name)
        if not isinstance(f, dict):
            continue
        scale = 2 / (case.fluid.density * speed**2 * frontal_area(hole))
        out[hole.name] = {k: scale * f[k] for k in ("drag", "lift", "side") if isinstance(f.get(k), (int, float))}
    return out
