"""The docs say what the code does: each claim below is read from the doc itself, so a doc that
drifts from the code fails here rather than misleading a reader."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "fsi_cli"
ARCHITECTURE = ROOT / "docs" / "architecture.md"


# ------------------------------------------------------------------ reading the code and the doc
def modules() -> dict[str, Path]:
    """Every module of the package by its path under fsi_cli/ ("runner/driver.py", "__init__.py")."""
    return {p.relative_to(PACKAGE).as_posix(): p for p in sorted(PACKAGE.rglob("*.py"))}


def _dotted_to_path(dotted: str, known: dict[str, Path]) -> str | None:
    parts = dotted.split(".")[1:]
    for candidate in ("/".join(parts) + ".py", "/".join(parts + ["__init__"]) + ".py"):
        if candidate.lstrip("/") in known:
            return candidate.lstrip("/")
    return None


def imports(rel: str, known: dict[str, Path]) -> set[str]:
    """The package's modules that `rel` imports, anywhere in it (inside functions too)."""
    package = ["fsi_cli"] + rel.removesuffix(".py").split("/")
    package = package[:-1]  # a module's own package; for __init__.py the package it starts
    found = set()
    for node in ast.walk(ast.parse(known[rel].read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            # `from pkg import name` imports the module pkg.name where there is one, else pkg itself
            targets = [f"{module}.{a.name}" if _dotted_to_path(f"{module}.{a.name}", known) else module
                       for a in node.names]
        else:
            continue
        found |= {t for t in (_dotted_to_path(d, known) for d in targets if d.split(".")[0] == "fsi_cli") if t}
    return found - {rel}


def section(doc: Path, title: str) -> str:
    text = doc.read_text()
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start: end if end > 0 else None]


def table_rows(text: str) -> list[list[str]]:
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in text.splitlines()
            if line.startswith("|")]
    return [r for r in rows[2:]]  # past the header and its rule


def layers() -> dict[str, int]:
    """architecture.md's layer table: each module's layer (a folder there stands for its modules)."""
    known, layer_of = modules(), {}
    for first, names in table_rows(section(ARCHITECTURE, "The layers")):
        number = int(first.split()[0])
        for name in re.findall(r"`([^`]+)`", names):
            if name.endswith("/"):
                covered = [m for m in known if m.startswith(name)]
            elif name in known:
                covered = [name]
            else:
                continue  # a template or a call named in passing
            for m in covered:
                assert m not in layer_of, f"{m} is in two layers of architecture.md"
                layer_of[m] = number
    return layer_of


# ------------------------------------------------------------------ the layers
def test_every_module_has_its_layer_in_architecture_md():
    missing = sorted(set(modules()) - set(layers()))
    assert not missing, f"modules with no layer in architecture.md's table: {missing}"


def test_no_module_imports_a_module_of_a_layer_above_its_own():
    known, layer_of = modules(), layers()
    upward = [f"{m} (layer {layer_of[m]}) imports {t} (layer {layer_of[t]})"
              for m in known for t in sorted(imports(m, known)) if layer_of[t] > layer_of[m]]
    assert not upward, upward


def own_package(module: str) -> str:
    return module.rpartition("/")[0] + "/__init__.py" if "/" in module else "__init__.py"


def test_no_chain_of_imports_comes_back_to_where_it_started():
    """Apart from the one deliberate loop architecture.md states: a module taking what its own
    package's __init__.py defines (physics' Effect) while that __init__.py imports it to register it."""
    known = modules()
    graph = {m: {t for t in imports(m, known) if t != own_package(m)} for m in known}
    done, path, cycles = set(), [], []

    def visit(m):
        if m in path:
            cycles.append(path[path.index(m):] + [m])
            return
        if m in done:
            return
        path.append(m)
        for t in sorted(graph[m]):
            visit(t)
        path.pop()
        done.add(m)

    for m in sorted(graph):
        visit(m)
    assert not cycles, cycles[0]


def test_the_import_reader_sees_relative_lazy_and_package_imports():
    """The reader the layer tests rely on, on modules whose imports are known."""
    known = modules()
    assert "verdicts.py" in imports("physics/indicator.py", known)       # `from ..verdicts import judge`, in a function
    assert "physics/conforming.py" in imports("physics/indicator.py", known)  # `from . import conforming`
    assert "physics/__init__.py" in imports("validity.py", known)        # `from . import physics`, in a function
    assert "api.py" in imports("__init__.py", known)
    assert "case/__init__.py" in imports("pipeline.py", known)           # `from .case import Case`


# ------------------------------------------------------------------ what each module owns
def test_every_module_is_named_in_what_each_module_owns():
    rows = table_rows(section(ARCHITECTURE, "What each module owns"))
    unnamed = []
    for m in modules():
        if m.endswith("__init__.py") or m == "__main__.py":
            continue  # a package's own row names it
        folder, _, name = m.rpartition("/")
        named = any(f"`{m}`" in r[0] or (folder and f"`{folder}/`" in r[0] and f"`{name}`" in r[1])
                    for r in rows)
        if not named:
            unnamed.append(m)
    assert not unnamed, f"modules missing from architecture.md's module table: {unnamed}"


# ------------------------------------------------------------------ the executor recipe
def test_the_executor_recipe_names_every_method_a_backend_must_have():
    from fsi_cli import executors

    abstract = sorted(executors.Backend.__abstractmethods__)
    assert {"submit", "close", "start"} <= set(abstract)
    recipe = next(line for line in section(ARCHITECTURE, "Where does X go?").split("\n- ")
                  if line.startswith("**A new executor"))
    missing = [name for name in abstract if f"`{name}`" not in recipe]
    assert not missing, f"architecture.md's executor recipe leaves out {missing}"
    for backend in (executors.ThreadBackend, executors.DaskBackend, executors.SlurmBackend):
        assert issubclass(backend, executors.Backend) and not backend.__abstractmethods__


def test_a_backend_that_leaves_out_a_method_cannot_be_made():
    from fsi_cli import executors

    class Half(executors.Backend):
        kind = "half"

        def submit(self, fn, *args, **kwargs):
            return fn(*args, **kwargs)

    with pytest.raises(TypeError, match="abstract"):
        Half()


# ------------------------------------------------------------------ docstrings
LINE_COUNT = re.compile(r"\b\d[\d ,]*\s+lines\b")


def test_no_docstring_states_a_line_count():
    stale = []
    for rel, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node) or ""
                if LINE_COUNT.search(doc):
                    stale.append(f"{rel}: {LINE_COUNT.search(doc).group(0)}")
    assert not stale, stale


def test_the_line_count_pattern_finds_what_it_is_for():
    assert LINE_COUNT.search("(About 380 lines: three backends")
    assert LINE_COUNT.search("a module of 1 156 lines")
    assert not LINE_COUNT.search("one line per point; lines of the scalars file")
