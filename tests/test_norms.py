import numpy as np
import pytest

from conftest import l2_norm, p1_mass_matrix


def unit_square(n: int):
    xs = np.linspace(0, 1, n + 1)
    X, Y = np.meshgrid(xs, xs)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    tris = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            b, c, d = a + 1, a + n + 1, a + n + 2
            tris += [(a, b, d), (a, d, c)]
    return pts, np.array(tris)


def test_mass_matrix_integrates_one_to_the_area():
    pts, tris = unit_square(4)
    pts = pts * [30.0, 180.0]
    m = p1_mass_matrix(pts, tris)
    dense = m.toarray()
    assert dense.sum() == pytest.approx(30.0 * 180.0)
    assert np.abs(dense - dense.T).max() == 0


def test_norm_is_exact_for_p1_fields():
    pts, tris = unit_square(3)
    m = p1_mass_matrix(pts, tris)
    # integral of x^2 + (2y)^2 over the unit square = 1/3 + 4/3 (P1 fields are exact in the mass matrix)
    field = np.column_stack([pts[:, 0], 2 * pts[:, 1]])
    assert l2_norm(field, m) == pytest.approx(np.sqrt(5.0 / 3.0), rel=1e-12)


def test_norm_of_a_constant_and_of_zero():
    pts, tris = unit_square(2)
    m = p1_mass_matrix(pts * 2, tris)
    assert l2_norm(np.full(len(pts), 3.0), m) == pytest.approx(3.0 * 2.0)
    assert l2_norm(np.zeros((len(pts), 2)), m) == 0.0


def test_orientation_of_triangles_does_not_matter():
    pts, tris = unit_square(2)
    flipped = tris[:, [0, 2, 1]]
    assert np.abs(p1_mass_matrix(pts, tris).toarray() - p1_mass_matrix(pts, flipped).toarray()).max() == pytest.approx(0)
