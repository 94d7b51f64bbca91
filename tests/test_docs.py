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


# ------------------------------------------------------------------ every case key has its row
CASE_FILE = ROOT / "docs" / "case-file.md"


def key_paths(model, prefix: tuple = ()) -> list[tuple]:
    """Every key a case file may set, as a path through the models (a dict's names as "*")."""
    import typing

    from pydantic import BaseModel

    def inner(tp):
        """The models and dict layers inside a field's type: [(model, through_dict)]."""
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            return [(tp, False)]
        if origin is dict:
            return [(m, True) for m, _ in inner(args[1])]
        return [found for a in args for found in inner(a)]

    out = []
    for name, info in model.model_fields.items():
        path = prefix + (name,)
        out.append(path)
        for sub, through_dict in inner(info.annotation):
            out += key_paths(sub, path + (("*",) if through_dict else ()))
    return out


def documented_tables(doc: Path) -> dict[str, str]:
    """case-file.md's sections by the table their heading names ("" for the top level)."""
    text, found = doc.read_text(), {}
    headings = list(re.finditer(r"^#{2,3} (.*)$", text, re.M))
    for i, h in enumerate(headings):
        body = text[h.end(): headings[i + 1].start() if i + 1 < len(headings) else len(text)]
        named = re.match(r"`\[\[?([a-z_.]+)\]\]?`", h.group(1))
        if named:
            found[named.group(1)] = body
        elif h.group(1).strip() == "Top level":
            found[""] = body
    return found


def documented(path: tuple, tables: dict[str, str]) -> bool:
    segs = [s for s in path if s != "*"]
    if any(t.startswith(".".join(segs) + ".") for t in tables):
        return True  # a table of tables ([geometry]): each of its tables has its section
    for k in range(len(segs), -1, -1):
        body = tables.get(".".join(segs[:k]))
        if body is None:
            continue
        rest = segs[k:]
        if not rest:
            return True
        cells = {n for row in body.splitlines() if row.startswith("|")
                 for n in re.findall(r"`([a-z_]+)`", row.split("|")[1])}
        header = {n for row in body.splitlines() if row.startswith("|") for n in re.findall(r"`([a-z_]+)`", row)}
        if rest[0] not in cells and rest[0] not in header and not re.search(rf"\b{rest[0]} =", body):
            return False
        row = next((r for r in body.splitlines() if r.startswith("|") and f"`{rest[0]}`" in r.split("|")[1]), body)
        return all(f"`{s}`" in row or re.search(rf"\b{s} =", row) for s in rest[1:])
    return False


def test_every_case_key_has_its_row_in_case_file_md():
    from fsi_cli.case.schema import Case

    tables = documented_tables(CASE_FILE)
    missing = [".".join(p) for p in key_paths(Case) if not documented(p, tables)]
    assert not missing, f"case keys with no row in docs/case-file.md: {missing}"


def test_the_key_walk_reaches_nested_tables_and_the_effects():
    from fsi_cli import physics
    from fsi_cli.case.schema import Case

    paths = {".".join(p) for p in key_paths(Case)}
    assert {"run.slurm.queue", "geometry.holes.radius", "fluid.boundary.*.type", "case.references",
            "geometry.fluid.refinement.margin", "probes.*.point"} <= paths
    assert {f"effects.{e.name}" for e in physics.effects()} <= paths
    tables = documented_tables(CASE_FILE)
    assert not documented(("run", "no_such_key"), tables)
    assert not documented(("geometry", "fluid", "refinement", "no_such_key"), tables)


# ------------------------------------------------------------------ declared dependencies
def test_every_package_the_code_imports_is_declared_in_pyproject():
    import importlib.metadata
    import sys
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = {re.match(r"[A-Za-z0-9_.-]+", d).group(0).lower().replace("_", "-")
                for d in project["dependencies"] + [d for ds in project["optional-dependencies"].values() for d in ds]}
    providers = importlib.metadata.packages_distributions()
    undeclared = set()
    for rel, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module] if isinstance(node, ast.ImportFrom) and not node.level else [])
            for top in {n.split(".")[0] for n in names}:
                if top in sys.stdlib_module_names or top == "fsi_cli":
                    continue
                dists = {d.lower().replace("_", "-") for d in providers.get(top, [top])}
                if not dists & declared:
                    undeclared.add(f"{top} ({rel})")
    assert not undeclared, f"imported but not declared in pyproject.toml: {sorted(undeclared)}"


# ------------------------------------------------------------------ no code kept for the tests alone
def test_every_public_function_is_used_by_the_product_or_documented():
    """A public function or class of fsi_cli/ is named elsewhere in fsi_cli/ or templates/, or in
    the docs (the API, the registration calls, hooks a library calls by name)."""
    from collections import Counter

    sources = {p: p.read_text() for p in [*PACKAGE.rglob("*.py"), *(ROOT / "templates").rglob("*.j2")]}
    words = Counter(w for text in sources.values() for w in re.findall(r"\w+", text))
    documented = {w for p in (ROOT / "docs").glob("*.md") for span in re.findall(r"`([^`\n]+)`", p.read_text())
                  for w in re.findall(r"\w+", span)}
    unused = []
    for rel, path in modules().items():
        for node in ast.parse(sources[path]).body:
            if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) or node.name.startswith("_"):
                continue
            if words[node.name] <= 1 and node.name not in documented:  # its def is its one mention
                unused.append(f"{rel}: {node.name}")
    assert not unused, f"public but used by nothing of the product nor documented: {unused}"
