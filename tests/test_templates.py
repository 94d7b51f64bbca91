"""Rendering: only parsed numbers and formulas reach the scripts; undefined variables are errors."""

from pathlib import Path

import jinja2
import pytest

from conftest import case_with
from fsi_cli import templates


def test_undefined_variables_are_errors_not_empty_text(monkeypatch):
    full = templates.context

    def without_epsilon(case, plugin_dir=None):
        return {k: v for k, v in full(case, plugin_dir).items() if k != "epsilon"}

    monkeypatch.setattr(templates, "context", without_epsilon)
    with pytest.raises(jinja2.UndefinedError, match="epsilon"):
        templates.render(case_with())


def test_numbers_keep_full_precision_and_negatives_are_parenthesized():
    assert templates.number(0.1) == "0.1"
    assert templates.number(-9.81) == "(-9.81)"
    assert templates.number(1e-8) == "1e-08"
    with pytest.raises(ValueError):
        templates.number(float("inf"))


def test_fluid_weight_choice_is_visible_in_the_scripts():
    # what each choice computes is run through FreeFem++ in test_run.py (the hydrostatic pressure's
    # slope, the body force's gravity current); here, that each reaches the fluid's equations
    hydro = templates.render(case_with())
    assert "fluidForcing" not in hydro["fluid"] and "totalPressure(p)" in hydro["fluid"]
    body = templates.render(case_with(effects__fluid_weight="body"))
    assert "real fFx = 0.0, fFy = (-12.262500000000001);" in body["fluid"]  # 1.25 * -9.81, every digit
    assert "+ int2d(Th)(fluidForcing(wx, wy))" in body["fluid"]


def test_case_text_reaches_scripts_only_through_the_parser():
    c = case_with(constants={"U": 100.0}, fluid__boundary__left__x="U * (y/180)^0.19 + sin(x)*0")
    fluid = templates.render(c)["fluid"]
    assert "vx = (((100.0 * pow((y / 180.0), 0.19)) + (sin(x) * 0.0)))" not in fluid  # spacing is the emitter's
    assert "pow((y / 180.0), 0.19)" in fluid and "U *" not in fluid and "U*" not in fluid


def test_structure_element_and_clamped_sides():
    s = templates.render(case_with(structure__element="P2", geometry__structure__clamped=["bottom", "left"]))
    assert "fespace Ws(Ts, [P2, P2]);" in s["structure"]
    assert "on(1, sx = 0, sy = 0)" in s["structure"] and "on(4, sx = 0, sy = 0)" in s["structure"]


@pytest.mark.parametrize("resident", [False, True])
def test_umfpack_choice_drops_mumps(resident):
    s = templates.render(case_with(run__solver="umfpack", run__resident=resident))
    assert ("resident" in s) == resident
    assert all("MUMPS_seq" not in text and "sparsesolver" not in text for text in s.values())


def test_render_is_deterministic():
    assert templates.render(case_with()) == templates.render(case_with())


def test_a_vanished_template_cache_costs_only_a_compile(tmp_path):
    """Jinja's bytecode cache is a folder under TMPDIR; removed under a running process (a cleaner
    of /tmp), the next templates that process compiles still render."""
    import subprocess
    import sys

    script = """
import shutil, sys, tempfile
sys.path.insert(0, "tests")
from conftest import case_with
from fsi_cli import templates
case = case_with()
assert "fluidStep" in templates.render(case)["fluid"]
caches = [p for p in __import__("pathlib").Path(tempfile.gettempdir()).iterdir() if p.name.startswith("_jinja2-cache")]
assert caches, "no bytecode cache was made"
for p in caches:
    shutil.rmtree(p)
scripts = templates.render_by_hand(case, "FreeFem++", None)  # templates not compiled yet in this process
assert "FreeFem++" in scripts["run.sh"] and "stop.edp" in scripts
"""
    env = {**__import__("os").environ, "TMPDIR": str(tmp_path)}
    res = subprocess.run([sys.executable, "-c", script], cwd=Path(__file__).resolve().parent.parent, env=env,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
