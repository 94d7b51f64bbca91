"""Formulas from case files: a small grammar, parsed here, never passed through. The tokenizer,
parser, emitter and the two evaluators must agree on one tree, so they stay together.

A case file is untrusted and FreeFEM's language can run shell commands, so a
formula is tokenized and parsed into a tree, and only that tree is written
back out as FreeFEM code. Grammar::

    expr   := term (("+" | "-") term)*
    term   := unary (("*" | "/") unary)*
    unary  := ("+" | "-") unary | power
    power  := atom ("^" unary)?            (right-associative, -x^2 = -(x^2))
    atom   := number | "x" | "y" | constant | func "(" expr ("," expr)* ")"
              | "(" expr ")"

A 3D case parses with VARIABLES_3D, where "z" is a variable too; in 2D "z" stays an unknown name.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

# name -> number of arguments
FUNCTIONS: dict[str, int] = {
    "sin": 1, "cos": 1, "tan": 1, "exp": 1, "log": 1, "sqrt": 1, "abs": 1,
    "tanh": 1, "pow": 2, "min": 2, "max": 2, "atan2": 2,
}
VARIABLES = ("x", "y")
VARIABLES_3D = ("x", "y", "z")
MAX_LENGTH = 2000
# Bigger or deeper trees are refused, not parsed: parsing, emitting and evaluating are recursive,
# and no boundary condition needs more (700 nested parentheses or a 999-term sum is an attack).
MAX_DEPTH = 40
MAX_OPERATIONS = 400
# Magnitudes beyond this cannot be meant as physical data and overflow FreeFEM's doubles in products.
MAX_MAGNITUDE = 1e12

_TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)|(?P<op>[-+*/^(),]))"
)
_CALL = re.compile(r"(?<![A-Za-z0-9_.])([A-Za-z_][A-Za-z0-9_]*)\s*\(")


class FormulaError(ValueError):
    """The text is not a formula of the grammar; the message says where."""


@dataclass(frozen=True)
class Num:
    value: float


@dataclass(frozen=True)
class Var:
    name: str


@dataclass(frozen=True)
class Unary:
    op: str
    arg: object


@dataclass(frozen=True)
class Binary:
    op: str
    left: object
    right: object


@dataclass(frozen=True)
class Call:
    func: str
    args: tuple


def _tokenize(text: str) -> list[tuple[str, str, int]]:
    tokens, pos = [], 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            bad = text[pos:].lstrip()[:1]
            col = len(text) - len(text[pos:].lstrip()) + 1
            raise FormulaError(f"unexpected character {bad!r} at column {col}")
        kind = m.lastgroup
        tokens.append((kind, m.group(kind), m.start(kind) + 1))
        pos = m.end()
    return tokens


class _Parser:
    def __init__(self, text: str, constants: dict[str, float], variables: tuple[str, ...] = VARIABLES):
        self.tokens = _tokenize(text)
        self.variables = variables
        self.i = 0
        self.depth = 0
        self.operations = 0
        self.constants = constants

    def peek(self):
        return self.tokens[self.i] if self.i < len(self.tokens) else (None, None, None)

    def take(self, value: str | None = None):
        kind, tok, col = self.peek()
        if kind is None:
            raise FormulaError("unexpected end of formula" + (f", expected {value!r}" if value else ""))
        if value is not None and tok != value:
            raise FormulaError(f"expected {value!r} at column {col}, found {tok!r}")
        self.i += 1
        return kind, tok, col

    def parse(self):
        if not self.tokens:
            raise FormulaError("empty formula")
        node = self.expr()
        kind, tok, col = self.peek()
        if kind is not None:
            raise FormulaError(f"unexpected {tok!r} at column {col}")
        return node

    def operation(self):
        # a left-associative chain is as deep a tree as nested parentheses once emitted
        self.operations += 1
        if self.operations > MAX_OPERATIONS:
            raise FormulaError(f"formula has more than {MAX_OPERATIONS} operations")

    def nested(self, parse):
        # every recursive descent passes here, so the Python stack never sees a hostile depth
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise FormulaError(f"formula nested more than {MAX_DEPTH} levels deep")
        try:
            return parse()
        finally:
            self.depth -= 1

    def expr(self):
        node = self.term()
        while self.peek()[1] in ("+", "-"):
            op = self.take()[1]
            self.operation()
            node = Binary(op, node, self.term())
        return node

    def term(self):
        node = self.unary()
        while self.peek()[1] in ("*", "/"):
            op = self.take()[1]
            self.operation()
            node = Binary(op, node, self.unary())
        return node

    def unary(self):
        if self.peek()[1] in ("+", "-"):
            op = self.take()[1]
            self.operation()
            return Unary(op, self.nested(self.unary))
        return self.power()

    def power(self):
        base = self.atom()
        if self.peek()[1] == "^":
            self.take()
            self.operation()
            return Binary("^", base, self.nested(self.unary))
        return base

    def atom(self):
        kind, tok, col = self.take()
        if kind == "num":
            return Num(_checked(float(tok), f"number {tok!r} at column {col}"))
        if tok == "(":
            node = self.nested(self.expr)
            self.take(")")
            return node
        if kind == "name":
            if self.peek()[1] == "(":
                if tok not in FUNCTIONS:
                    raise FormulaError(
                        f"unknown function {tok!r} at column {col} (allowed: {', '.join(sorted(FUNCTIONS))})"
                    )
                self.take("(")
                args = [self.nested(self.expr)]
                while self.peek()[1] == ",":
                    self.take()
                    args.append(self.nested(self.expr))
                self.take(")")
                if len(args) != FUNCTIONS[tok]:
                    raise FormulaError(f"{tok}() takes {FUNCTIONS[tok]} argument(s), got {len(args)}")
                return Call(tok, tuple(args))
            if tok in self.variables:
                return Var(tok)
            if tok in self.constants:
                return Num(_checked(float(self.constants[tok]), f"constant {tok!r}"))
            if tok in FUNCTIONS:
                raise FormulaError(f"function {tok!r} at column {col} needs parentheses")
            known = ", ".join(list(self.variables) + sorted(self.constants))
            raise FormulaError(f"unknown name {tok!r} at column {col} (known: {known})")
        raise FormulaError(f"unexpected {tok!r} at column {col}")


@dataclass(frozen=True)
class Formula:
    """A parsed formula in x and y; `source` is what the user wrote."""

    source: str
    tree: object

    def to_freefem(self) -> str:
        return _emit(self.tree)

    def evaluate(self, x, y):
        """Evaluate with numpy semantics (x, y scalars or arrays)."""
        return _evaluate(self.tree, x, y)

    def first_bad_point(self, points) -> tuple[float, float] | None:
        """The first of `points` (x, y pairs) where the formula is not finite or beyond
        MAX_MAGNITUDE: FreeFEM would take 0/0 or log(0) without complaint and solve with NaN.
        Plain Python, point by point: checking a case needs no numpy."""
        for x, y in points:
            value = self.value_at(float(x), float(y))
            if value is None or abs(value) > MAX_MAGNITUDE:
                return float(x), float(y)
        return None

    def value_at(self, x: float, y: float, z: float = 0.0) -> float | None:
        """The formula's value at (x, y) (and z in 3D), or None where it is not a finite real number."""
        try:
            value = _scalar(self.tree, x, y, z)
        except (ArithmeticError, ValueError):
            return None
        if isinstance(value, complex) or not math.isfinite(value):
            return None
        return float(value)

    @property
    def is_zero(self) -> bool:
        return isinstance(self.tree, Num) and self.tree.value == 0.0

    def __str__(self) -> str:
        return self.source


def parse(text, constants: dict[str, float] | None = None, variables: tuple[str, ...] = VARIABLES) -> Formula:
    """Parse a formula (str, or a bare number) into a Formula, or raise FormulaError; `variables`
    are the coordinates it may name (VARIABLES_3D in a 3D case)."""
    if isinstance(text, bool):
        raise FormulaError("expected a formula or a number, got a boolean")
    if isinstance(text, (int, float)):
        try:
            value = _checked(float(text), "the number")
        except OverflowError:
            raise FormulaError(f"the number is beyond ±{MAX_MAGNITUDE:g}") from None
        return Formula(repr(value), Num(value))
    if not isinstance(text, str):
        raise FormulaError(f"expected a formula string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise FormulaError(f"formula longer than {MAX_LENGTH} characters")
    # name the offending call first: exec("...") is a forbidden function before it is a bad character
    for m in _CALL.finditer(text):
        if m.group(1) not in FUNCTIONS:
            raise FormulaError(
                f"unknown function {m.group(1)!r} at column {m.start(1) + 1} (allowed: {', '.join(sorted(FUNCTIONS))})"
            )
    return Formula(text, _Parser(text, constants or {}, variables).parse())


def _checked(value: float, what: str) -> float:
    if not math.isfinite(value) or abs(value) > MAX_MAGNITUDE:
        raise FormulaError(f"{what} is not a finite number within ±{MAX_MAGNITUDE:g}")
    return value


def number(value: float) -> str:
    """A float as FreeFEM source: every digit, negative values parenthesized."""
    value = float(value)
    if not math.isfinite(value):
        raise FormulaError(f"non-finite number {value!r} cannot go into a script")
    text = repr(value)
    return f"({text})" if value < 0 else text


def _emit(node) -> str:
    if isinstance(node, Num):
        return number(node.value)
    if isinstance(node, Var):
        return node.name
    if isinstance(node, Unary):
        return f"({node.op}{_emit(node.arg)})"
    if isinstance(node, Binary):
        if node.op == "^":
            return f"pow({_emit(node.left)}, {_emit(node.right)})"
        return f"({_emit(node.left)} {node.op} {_emit(node.right)})"
    if isinstance(node, Call):
        return f"{node.func}({', '.join(_emit(a) for a in node.args)})"
    raise TypeError(node)


_SCALAR_FUNCTIONS = {
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "exp": math.exp, "log": math.log,
    "sqrt": math.sqrt, "abs": abs, "tanh": math.tanh, "pow": pow, "min": min, "max": max, "atan2": math.atan2,
}


def _scalar(node, x: float, y: float, z: float = 0.0):
    # pow of a negative base gives a complex number, as FreeFEM gives NaN: both are refused
    if isinstance(node, Num):
        return node.value
    if isinstance(node, Var):
        return x if node.name == "x" else y if node.name == "y" else z
    if isinstance(node, Unary):
        value = _scalar(node.arg, x, y, z)
        return -value if node.op == "-" else value
    if isinstance(node, Binary):
        a, b = _scalar(node.left, x, y, z), _scalar(node.right, x, y, z)
        if node.op == "+":
            return a + b
        if node.op == "-":
            return a - b
        if node.op == "*":
            return a * b
        if node.op == "/":
            return a / b
        return a ** b
    if isinstance(node, Call):
        return _SCALAR_FUNCTIONS[node.func](*(_scalar(a, x, y, z) for a in node.args))
    raise TypeError(node)


def _evaluate(node, x, y):
    import numpy as np

    if isinstance(node, Num):
        return node.value + 0.0 * np.asarray(x, dtype=float)
    if isinstance(node, Var):
        return np.asarray(x if node.name == "x" else y, dtype=float)
    if isinstance(node, Unary):
        value = _evaluate(node.arg, x, y)
        return -value if node.op == "-" else value
    if isinstance(node, Binary):
        a, b = _evaluate(node.left, x, y), _evaluate(node.right, x, y)
        return {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide, "^": np.power}[node.op](a, b)
    if isinstance(node, Call):
        args = [_evaluate(a, x, y) for a in node.args]
        funcs = {
            "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
            "sqrt": np.sqrt, "abs": np.abs, "tanh": np.tanh, "pow": np.power,
            "min": np.minimum, "max": np.maximum, "atan2": np.arctan2,
        }
        return funcs[node.func](*args)
    raise TypeError(node)
