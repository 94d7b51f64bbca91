"""The update rules on analytic fixed-point maps (no FreeFEM)."""

import numpy as np
import pytest

from fsi_cli import coupling


def iterate(rule, F, u0, tol=1e-10, max_it=200):
    u = np.asarray(u0, dtype=float)
    for k in range(1, max_it + 1):
        proposed = F(u)
        if not np.all(np.isfinite(proposed)) or np.linalg.norm(proposed) > 1e12:
            return None, k
        if np.linalg.norm(proposed - u) <= tol:
            return proposed, k
        u = rule.update(u, proposed)
    return None, max_it


def linear_map(eigenvalues, seed=0):
    rng = np.random.default_rng(seed)
    n = len(eigenvalues)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    A = Q @ np.diag(eigenvalues) @ Q.T
    b = rng.normal(size=n)
    fixed = np.linalg.solve(np.eye(n) - A, b)
    return (lambda u: A @ u + b), fixed


RULES = {
    "none": lambda: coupling.make("none"),
    "constant": lambda: coupling.make(coupling.Settings("constant", relaxation=0.5)),
    "aitken": lambda: coupling.make(coupling.Settings("aitken", relaxation=0.5)),
    "iqn-ils": lambda: coupling.make(coupling.Settings("iqn-ils", relaxation=0.5, iqn_columns=10)),
}


@pytest.mark.parametrize("name", list(RULES))
def test_linear_contraction_reaches_the_fixed_point(name):
    F, fixed = linear_map([0.9, 0.5, -0.3, 0.1])
    u, its = iterate(RULES[name](), F, np.zeros(4), max_it=2000)
    assert u is not None and np.allclose(u, fixed, atol=1e-8)


def test_plain_iteration_diverges_where_accelerated_ones_converge():
    F, fixed = linear_map([-1.5, 0.5, 0.2])  # spectral radius 1.5
    u, _ = iterate(RULES["none"](), F, np.zeros(3))
    assert u is None
    for name in ("aitken", "iqn-ils"):
        u, its = iterate(RULES[name](), F, np.zeros(3))
        assert u is not None and np.allclose(u, fixed, atol=1e-8), name


def test_iqn_ils_solves_a_linear_map_in_about_n_steps():
    F, fixed = linear_map([-1.5, 3.0, 0.5, 0.9, 1.2])  # two eigenvalues beyond 1: no scalar relaxation helps
    u, its = iterate(RULES["iqn-ils"](), F, np.zeros(5))
    assert u is not None and np.allclose(u, fixed, atol=1e-8)
    assert its <= 5 + 3
    assert iterate(RULES["aitken"](), F, np.zeros(5))[0] is None


def test_mildly_nonlinear_map():
    c = np.array([0.3, -0.2, 0.1])

    def F(u):
        return -1.2 * np.tanh(u) + c + 0.1 * u**2

    sols = {}
    for name in ("aitken", "iqn-ils"):
        u, its = iterate(RULES[name](), F, np.zeros(3))
        assert u is not None and np.allclose(F(u), u, atol=1e-9), name
        sols[name] = (u, its)
    assert iterate(RULES["none"](), F, np.zeros(3))[0] is None  # |F'(u*)| > 1 at the fixed point
    assert np.allclose(sols["aitken"][0], sols["iqn-ils"][0], atol=1e-8)


def test_aitken_formula_and_bounds():
    rule = coupling.Aitken(omega0=0.5)
    r0, r1 = np.array([1.0, 0.0]), np.array([-0.5, 0.2])
    rule.update(np.zeros(2), r0)
    u1 = np.array([0.5, 0.0])
    rule.update(u1, u1 + r1)
    delta = r1 - r0
    assert rule.omega == pytest.approx(-0.5 * (r0 @ delta) / (delta @ delta))
    bounded = coupling.Aitken(omega0=0.5, bounds=(0.1, 0.6))
    bounded.update(np.zeros(2), r0)
    bounded.update(u1, u1 + r1)
    assert bounded.omega == pytest.approx(min(0.6, max(0.1, -0.5 * (r0 @ delta) / (delta @ delta))))


def test_aitken_keeps_its_factor_when_residuals_repeat():
    rule = coupling.Aitken(omega0=0.7)
    r = np.array([1.0, 2.0])
    rule.update(np.zeros(2), r)
    rule.update(np.ones(2), np.ones(2) + r)
    assert rule.omega == 0.7


def test_qr_filter_drops_near_dependent_columns():
    v = np.array([1.0, 2.0, 3.0])
    V = np.column_stack([v, 2 * v + 1e-12, np.array([0.0, 1.0, 0.0]), np.zeros(3)])
    assert coupling.qr_filter(V, 1e-8) == [0, 2]
    rule = coupling.IQNILS(max_columns=3, filter_tol=1e-8)
    u = np.zeros(3)
    for k in range(6):  # a map that is constant: all residual differences are dependent
        u = rule.update(u, np.ones(3))
    assert rule.columns_used <= 1


def test_iqn_column_limit():
    F, _ = linear_map([0.9] * 8)
    rule = coupling.IQNILS(max_columns=2)
    u = np.zeros(8)
    for _ in range(6):
        u = rule.update(u, F(u))
        assert rule.columns_used <= 2


@pytest.mark.parametrize(
    "kind, change, n0, n1, first, expected",
    [
        ("absolute", 0.5, 1.0, 2.0, None, 0.5),
        ("relative", 0.5, 1.0, 2.0, None, 0.25),
        ("relative", 0.0, 0.0, 0.0, None, 0.0),  # u = 0: no division by zero
        ("relative", 0.3, 0.0, 0.3, None, 1.0),
        ("residual", 0.01, 1.0, 1.0, 0.1, 0.1),
        ("residual", 0.0, 1.0, 1.0, 0.0, 0.0),
    ],
)
def test_convergence_measures(kind, change, n0, n1, first, expected):
    assert coupling.convergence_measure(kind, change, n0, n1, first) == pytest.approx(expected)


def test_growth_detection():
    assert coupling.is_growing([1, 2, 3, 4], 3)
    assert not coupling.is_growing([1, 2, 1.5, 4], 3)
    assert not coupling.is_growing([1, 2], 3)


@pytest.mark.parametrize("name", ["aitken", "iqn-ils"])
def test_a_restored_rule_continues_exactly(name):
    F, _ = linear_map([-1.5, 0.5, 0.2, 0.8])
    a = RULES[name]()
    u = np.zeros(4)
    for _ in range(3):
        u = a.update(u, F(u))
    b = RULES[name]()
    b.restore({k: np.array(v) for k, v in a.state().items()})
    ua, ub = u.copy(), u.copy()
    for _ in range(4):
        ua, ub = a.update(ua, F(ua)), b.update(ub, F(ub))
    assert np.array_equal(ua, ub)
