import math
import re

import numpy as np
import pytest

from fsi_cli import formula


@pytest.mark.parametrize(
    "text, x, y, expected",
    [
        ("100*(y/180)^0.19", 0.0, 90.0, 100 * 0.5**0.19),
        ("-x^2", 3.0, 0.0, -9.0),
        ("2^3^2", 0.0, 0.0, 2.0**9),
        ("1 - 2 - 3", 0.0, 0.0, -4.0),
        ("8 / 4 / 2", 0.0, 0.0, 1.0),
        ("atan2(y, x) + max(x, y) * min(1, 2)", 1.0, 1.0, math.atan2(1, 1) + 1.0),
        ("sqrt(abs(-4)) + exp(0) + log(1) + tanh(0) + pow(2, 3)", 0.0, 0.0, 11.0),
        ("0.0003*y^2", 0.0, 100.0, 3.0),
        ("1.5e-3", 0.0, 0.0, 1.5e-3),
        (".5", 0.0, 0.0, 0.5),
        (7, 0.0, 0.0, 7.0),
    ],
)
def test_evaluates_like_the_maths(text, x, y, expected):
    f = formula.parse(text)
    assert f.evaluate(x, y) == pytest.approx(expected, rel=1e-14)


def test_constants_are_inlined_as_numbers():
    f = formula.parse("U*(y/H)^0.19", {"U": 100.0, "H": 180.0})
    assert "U" not in f.to_freefem() and "H" not in f.to_freefem()
    assert f.evaluate(0.0, 180.0) == pytest.approx(100.0)


def test_freefem_code_is_regenerated_from_the_tree():
    f = formula.parse("100*(y/180)^0.19")
    assert f.to_freefem() == "(100.0 * pow((y / 180.0), 0.19))"
    # the emitted code parses back to the same values (round trip)
    again = formula.parse(f.to_freefem().replace("pow(", "pow("))
    xs, ys = np.linspace(0, 1, 5), np.linspace(1, 540, 5)
    assert np.allclose(again.evaluate(xs, ys), f.evaluate(xs, ys))


def test_negative_numbers_are_parenthesized():
    assert formula.parse("x - -2").to_freefem() == "(x - (-2.0))"


@pytest.mark.parametrize(
    "text, message",
    [
        ('exec("rm -rf /")', "unknown function 'exec'"),
        ("system(1)", "unknown function 'system'"),
        ("x; exec(1)", "unknown function 'exec'"),
        ("x; 1", "unexpected character ';'"),
        ('"x"', "unexpected character '\"'"),
        ("z + 1", "unknown name 'z'"),
        ("sin x", "needs parentheses"),
        ("sin", "needs parentheses"),
        ("pow(x)", "takes 2 argument"),
        ("(x + 1", "expected ')'"),
        ("x +", "unexpected end"),
        ("", "empty formula"),
        ("x // comment", "unexpected '/'"),
        ("x $ y", "unexpected character '$'"),
        ("cout", "unknown name 'cout'"),
    ],
)
def test_rejects_everything_outside_the_grammar(text, message):
    with pytest.raises(formula.FormulaError, match=re.escape(message)):
        formula.parse(text)


def test_rejects_non_finite_and_booleans_and_long_text():
    with pytest.raises(formula.FormulaError):
        formula.parse(float("nan"))
    with pytest.raises(formula.FormulaError):
        formula.parse(True)
    with pytest.raises(formula.FormulaError, match="longer"):
        formula.parse("x+" * 1500 + "1")
