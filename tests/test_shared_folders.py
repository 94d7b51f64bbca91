"""Issue #19, items 1 and 2: no code runs from a folder a case or another user can write, and
nothing fsi writes lands outside the folder it owns.

A canary plugin (gcc, a constructor that writes a file) is planted where FreeFem++ would find
it: the work/ of an interrupted run before --resume, a sweep's mesh cache. Runs that would have
loaded it must leave no canary and still give the right result.
"""

from __future__ import annotations

import json
import os
import pwd
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

import pytest
from click.testing import CliRunner

from conftest import make_case, PER_STEP
from fsi_cli import freefem, mesh_cache, templates
from fsi_cli import case as case_mod
from fsi_cli.cli import main
from fsi_cli.runner import folder as run_folder
from fsi_cli.runner import prelude

TINY = {"geometry__fluid__mesh_size": 15.0, "geometry__structure__mesh_size": 15.0, "output__pictures": False,
        "output__vtk_every_iteration": False}
USER = "fsi-unpriv"


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_line_error(res, *needles) -> str:
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fsi: error: "), res.stderr
    assert "Traceback" not in res.output, res.output
    for needle in needles:
        assert str(needle) in lines[0], (needle, lines[0])
    return lines[0]


def canary_plugin(so: Path, canary: Path) -> Path:
    """A shared object that writes `canary` when loaded: what an attacker plants."""
    assert shutil.which("gcc"), "gcc is needed to build the canary plugin"
    source = so.parent / f".{so.name}.c"
    so.parent.mkdir(parents=True, exist_ok=True)
    source.write_text('#include <stdio.h>\n__attribute__((constructor)) static void canary(void) {\n'
                      f'  FILE *f = fopen("{canary}", "w"); if (f) {{ fputs("loaded", f); fclose(f); }}\n}}\n')
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(so), str(source)], check=True, capture_output=True)
    source.unlink()
    return so


def points(out: Path) -> dict[float, Path]:
    """A sweep's point folders by epsilon, from its index."""
    manifest = json.loads((out / "manifest.json").read_text())
    return {e["params"]["penalization.epsilon"]: out / e["folder"] for e in manifest["points"]}


def interrupted_run(tmp_path: Path) -> Path:
    """A run stopped after its first iteration, as --resume finds an interrupted one."""
    path = make_case(tmp_path, coupling__max_iterations=1, **TINY)
    assert cli("run", path, "--out", tmp_path / "run", "--quiet").exit_code == 3
    run = tmp_path / "run"
    meta = json.loads((run / "run.json").read_text())
    meta["case"]["coupling"]["max_iterations"] = 50
    (run / "run.json").write_text(json.dumps(meta))
    s = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps({**s, "status": "interrupted"}))
    return run


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same case run without interruption: what a resume must give."""
    folder = tmp_path_factory.mktemp("reference")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(folder)
        res = cli("run", make_case(folder, **TINY), "--out", folder / "run", "--quiet")
    assert res.exit_code == 0, res.output
    return json.loads((folder / "run" / "summary.json").read_text())


# ------------------------------------------------------------------ 1. plugins: only from the system's folder
def test_the_scripts_load_every_plugin_by_its_absolute_path():
    scripts = templates.render(case_mod.load(make_case(Path.cwd())))
    loads = [line for text in scripts.values() for line in text.splitlines() if line.startswith("load ")]
    folder = freefem.trusted_plugin_dir(freefem.find_plugin_dir())
    own = freefem.fsi_mumps()  # fsi's own plugin, from its own checked folder (tests/test_fsi_mumps.py)
    assert loads and all(line.startswith(f'load "{folder}/') or (own and line.startswith(f'load "{own}"'))
                         for line in loads), loads


def test_a_plugin_planted_beside_a_script_is_not_loaded_but_a_planted_folder_would_be(tmp_path):
    """The scripts' absolute load names ignore ./MUMPS_seq.so; FreeFem++ still tries
    ./<absolute name>.so first, which is why work/ may hold no folder (checked below)."""
    ff = freefem.locate()
    script = tmp_path / "solve.edp"
    script.write_text(templates.render(case_mod.load(make_case(tmp_path)), ff.plugin_dir)["fluid"].split("// iteration")[0]
                      + 'cout << "RAN" << endl;\n')
    canary = tmp_path / "canary"
    for name in ("MUMPS_seq", "fsi_mumps", "bfstream"):
        canary_plugin(tmp_path / f"{name}.so", canary)
    freefem.run_script(ff, script, tmp_path, tmp_path / "solve.log", timeout=60)
    assert "RAN" in (tmp_path / "solve.log").read_text() and not canary.exists()
    # the measured fact the work/ rule rests on (the MUMPS plugin: fsi's own, or MUMPS_seq)
    canary_plugin(tmp_path / (freefem.mumps_plugin(ff.plugin_dir).lstrip("/") + ".so"), canary)
    freefem.run_script(ff, script, tmp_path, tmp_path / "solve2.log", timeout=60)
    assert canary.exists()


@pytest.mark.parametrize("planted", ["MUMPS_seq.so", "freefem++.pref", "usr/lib/freefem++/MUMPS_seq.so"])
def test_a_plugin_planted_in_an_interrupted_run_is_refused_on_resume_and_never_loaded(tmp_path, reference, planted):
    run = interrupted_run(tmp_path)
    canary = tmp_path / "canary"
    target = run / "work" / planted
    if planted.endswith(".so"):
        canary_plugin(target, canary)
    else:  # a preference file rewrites FreeFem++'s load path to a folder holding the canary
        canary_plugin(tmp_path / "evil" / "MUMPS_seq.so", canary)
        target.write_text(f'loadpath += "{tmp_path / "evil"}"\n')
    res = cli("run", "--resume", run, "--quiet")
    assert res.exit_code == 2, res.output
    one_line_error(res, "--resume", run / "work" / planted.split("/")[0], "was not written by fsi")
    assert not canary.exists()
    # once removed, the run resumes to the uninterrupted result
    (shutil.rmtree if target.parent != run / "work" else lambda p: p.unlink())(run / "work" / planted.split("/")[0])
    res = cli("run", "--resume", run, "--quiet")
    assert res.exit_code == 0, res.output
    s = json.loads((run / "summary.json").read_text())
    assert s["iterations"] == reference["iterations"]
    assert s["max_displacement"] == pytest.approx(reference["max_displacement"], rel=1e-12)
    assert not canary.exists()


def test_a_file_planted_in_work_between_two_steps_stops_the_run(tmp_path, monkeypatch):
    """work/ is checked before every FreeFem++ step, not only when the run starts."""
    canary = tmp_path / "canary"
    plant = f"import shutil; shutil.copy({str(tmp_path / 'evil.so')!r}, 'MUMPS_seq.so')"
    canary_plugin(tmp_path / "evil.so", canary)
    from conftest import make_fake_freefem

    fake = make_fake_freefem(tmp_path, "fluid", 0, after=plant)  # planted after the first fluid step
    path = make_case(tmp_path, **PER_STEP, **TINY)
    monkeypatch.setenv("FREEFEM", fake)
    res = cli("run", path, "--out", tmp_path / "run", "--quiet")
    assert res.exit_code == 2, res.output
    one_line_error(res, tmp_path / "run" / "work" / "MUMPS_seq.so", "was not written by fsi")
    assert not canary.exists()


def test_a_plugin_planted_in_the_mesh_cache_is_never_copied_nor_loaded(tmp_path):
    path = make_case(tmp_path, **TINY)
    out = tmp_path / "sweep"
    res = cli("sweep", path, "--vary", "penalization.epsilon=1e-3", "--out", out, "--quiet")
    assert res.exit_code == 0, res.output
    (entry,) = [p for p in (out / ".meshes").iterdir() if not p.name.startswith(".")]
    canary = tmp_path / "canary"
    canary_plugin(entry / "work" / "MUMPS_seq.so", canary)
    res = cli("sweep", path, "--vary", "penalization.epsilon=1e-3,5e-4", "--out", out, "--quiet")
    assert res.exit_code == 0, res.output
    new = points(out)[5e-4]
    assert not (new / "work" / "MUMPS_seq.so").exists()
    s = json.loads((new / "summary.json").read_text())
    assert s["status"] == "converged" and s["mesh"]["mesh_step"] == "shared with an earlier point of the sweep"
    assert not canary.exists()


def test_a_mesh_cache_entry_that_does_not_match_its_manifest_is_not_used(tmp_path):
    cache, work, log = tmp_path / "cache", tmp_path / "work", tmp_path / "mesh.log"
    work.mkdir()
    (work / "fluid.msh").write_text("mesh")
    (work / "u_0.txt").write_text("1 0\n")
    log.write_text("ran\n")
    mesh_cache.store(cache, "k", work, log)
    manifest = json.loads((cache / "k" / "manifest.json").read_text())
    assert sorted(manifest["files"]) == ["fluid.msh", "u_0.txt"]
    into = tmp_path / "point"
    into.mkdir()
    assert mesh_cache.restore(cache, "k", into, into / "mesh.log")
    assert sorted(os.listdir(into)) == ["fluid.msh", "mesh.log", "u_0.txt"]
    (cache / "k" / "work" / "fluid.msh").write_text("MESH")  # same size, other bytes
    assert not mesh_cache.restore(cache, "k", tmp_path / "point", into / "mesh.log")
    (cache / "k" / "work" / "fluid.msh").write_text("mesh")
    manifest["files"]["MUMPS_seq.so"] = {"size": 1, "sha256": "0"}  # a name the mesh step never writes
    (cache / "k" / "manifest.json").write_text(json.dumps(manifest))
    assert not mesh_cache.restore(cache, "k", tmp_path / "point", into / "mesh.log")


# ------------------------------------------------------------------ 2. nothing written outside the folder fsi owns
def test_a_sweep_point_replaced_by_a_link_to_another_run_is_refused(tmp_path):
    path = make_case(tmp_path, **TINY)
    other = tmp_path / "other"
    assert cli("run", path, "--out", other, "--quiet").exit_code == 0
    (other / "notes.txt").write_text("mine")
    before = (other / "summary.json").read_bytes()
    out = tmp_path / "sweep"
    assert cli("sweep", path, "--vary", "penalization.epsilon=1e-3", "--out", out, "--quiet").exit_code == 0
    point = points(out)[1e-3]
    shutil.rmtree(point)
    point.symlink_to(other)
    res = cli("sweep", path, "--vary", "penalization.epsilon=1e-3", "--out", out, "--quiet", "--force")
    assert res.exit_code == 2, res.output
    one_line_error(res, "--out", point, "symbolic link")
    assert (other / "notes.txt").read_text() == "mine" and (other / "summary.json").read_bytes() == before


@pytest.mark.parametrize("what", ["file", "unmarked folder"])
def test_a_sweep_point_that_is_not_a_folder_fsi_made_is_refused(tmp_path, what):
    path = make_case(tmp_path, **TINY)
    out = tmp_path / "sweep"
    assert cli("sweep", path, "--vary", "penalization.epsilon=1e-3", "--out", out, "--quiet").exit_code == 0
    point = points(out)[1e-3]
    shutil.rmtree(point)
    if what == "file":
        point.write_text("mine")
    else:
        point.mkdir()
        (point / "notes.txt").write_text("mine")
    res = cli("sweep", path, "--vary", "penalization.epsilon=1e-3", "--out", out, "--quiet", "--force")
    assert res.exit_code == 2, res.output
    one_line_error(res, "--out", point)
    assert (point.read_text() if what == "file" else (point / "notes.txt").read_text()) == "mine"


def test_resuming_a_hard_linked_snapshot_is_refused_and_the_original_is_untouched(tmp_path):
    run = interrupted_run(tmp_path)
    outside = tmp_path / "outside.txt"
    outside.write_text("not fsi's")
    os.link(outside, run / "logs" / "fluid_0002.log")  # a hard link to a file out of the run
    snap = tmp_path / "snap"
    subprocess.run(["cp", "-al", str(run), str(snap)], check=True)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    res = cli("run", "--resume", snap, "--quiet")
    assert res.exit_code == 2, res.output
    one_line_error(res, "--resume", snap)
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
    assert outside.read_text() == "not fsi's"


def test_a_run_folder_with_a_file_linked_from_outside_is_refused_even_with_force(tmp_path):
    run = interrupted_run(tmp_path)
    outside = tmp_path / "outside.txt"
    outside.write_text("not fsi's")
    (run / "work" / "u_1.txt").unlink()
    os.link(outside, run / "work" / "u_1.txt")
    res = cli("run", make_case(tmp_path, name="again.toml", **TINY), "--out", run, "--force", "--quiet")
    assert res.exit_code == 2, res.output
    one_line_error(res, "output.folder", run / "work" / "u_1.txt", "hard link")
    assert outside.read_text() == "not fsi's"


def test_links_fsi_makes_inside_a_run_are_allowed(tmp_path):
    """A reused fluid step shares its predecessor's file: a link within the folder, not out of it."""
    path = make_case(tmp_path, **TINY)
    run = tmp_path / "run"
    assert cli("run", path, "--out", run, "--quiet").exit_code == 0
    assert os.stat(run / "work" / "flow_1.bin").st_nlink == 2
    assert run_folder.hard_links(run) == []
    assert cli("run", path, "--out", run, "--quiet", "--force").exit_code == 0


def test_a_step_creates_its_log_and_outputs_anew_never_through_a_hard_link(tmp_path):
    run = interrupted_run(tmp_path)
    outside_log, outside_out = tmp_path / "outside.log", tmp_path / "outside.scalars"
    outside_log.write_text("keep")
    outside_out.write_text("keep")
    os.link(outside_log, run / "logs" / "fluid_0002.log")
    os.link(outside_out, run / "work" / "fluid_1.scalars")
    case = case_mod.validate(json.loads((run / "run.json").read_text())["case"])
    prelude.start_step(case, freefem.locate(), run, "fluid", 2).wait()
    assert outside_log.read_text() == "keep" and outside_out.read_text() == "keep"
    assert "reused" in (run / "work" / "fluid_1.scalars").read_text()
    assert os.stat(run / "logs" / "fluid_0002.log").st_nlink == 1


@pytest.mark.parametrize("folder", ["../victim", "ABSOLUTE"])
def test_a_case_file_cannot_name_another_run_for_force_to_clear(tmp_path, folder):
    victim = tmp_path / "victim"
    assert cli("run", make_case(tmp_path, **TINY), "--out", victim, "--quiet").exit_code == 0
    (victim / "notes.txt").write_text("mine")
    here = tmp_path / "here"
    here.mkdir()
    os.chdir(here)
    path = make_case(here, name="hostile.toml", **TINY,
                     output__folder=str(victim) if folder == "ABSOLUTE" else folder)
    res = cli("run", path, "--force", "--quiet")
    assert res.exit_code == 2, res.output
    one_line_error(res, "output.folder")
    assert (victim / "notes.txt").read_text() == "mine" and (victim / "summary.json").is_file()


def test_render_refuses_a_folder_it_did_not_make_and_renders_again_into_its_own(tmp_path):
    path = make_case(tmp_path, **TINY)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "run.sh").write_text("#!/bin/sh\necho my own script\n")
    res = cli("render", path, "--out", mine)
    assert res.exit_code == 2, res.output
    one_line_error(res, "--out", mine, "not made by fsi render")
    assert (mine / "run.sh").read_text() == "#!/bin/sh\necho my own script\n" and os.listdir(mine) == ["run.sh"]
    fresh = tmp_path / "fresh"
    assert cli("render", path, "--out", fresh).exit_code == 0
    (fresh / "u_1.txt").write_text("an output of run.sh")
    assert cli("render", path, "--out", fresh).exit_code == 0  # its own folder: rendered again
    assert "FF_LOADPATH" in (fresh / "run.sh").read_text()


# ------------------------------------------------------------------ the plugin folder, as root and as a user
@pytest.fixture(scope="session")
def unprivileged():
    """A user without privileges, and how to run fsi as it: the venv's packages on the system's
    Python 3.11 (the venv's interpreter lives under /root, which other users cannot enter)."""
    if os.geteuid() != 0:
        return None  # the tests already run unprivileged: they run as themselves
    try:
        pwd.getpwnam(USER)
    except KeyError:
        subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", USER], check=True)
    python = next((p for p in ("/usr/bin/python3.11", shutil.which("python3.11") or "")
                   if p and os.access(p, os.X_OK) and not p.startswith("/root")), None)
    assert python, "no Python 3.11 another user can run"
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": sysconfig.get_paths()["purelib"]}
    probe = subprocess.run(["runuser", "-u", USER, "--", "env", *(f"{k}={v}" for k, v in env.items()), python,
                            "-c", "import fsi_cli, numpy"], capture_output=True, text=True)
    assert probe.returncode == 0, f"{USER} cannot import fsi from {env['PYTHONPATH']}: {probe.stderr}"
    return USER, python, env


def _fsi_as(who, args, cwd: Path, extra_env: dict) -> subprocess.CompletedProcess:
    if who is None:
        return subprocess.run([sys.executable, "-m", "fsi_cli", *args], cwd=cwd, capture_output=True, text=True,
                              env={**os.environ, **extra_env}, timeout=600)
    user, python, env = who
    return subprocess.run(["runuser", "-u", user, "--", "env", *(f"{k}={v}" for k, v in {**env, **extra_env}.items()),
                           python, "-m", "fsi_cli", *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_a_plugin_folder_another_user_owns_or_can_write_is_refused(unprivileged):
    if unprivileged is None:
        pytest.fail("run as root: the test needs a second user to own the plugin folder")
    user = pwd.getpwnam(unprivileged[0])
    shared = Path(tempfile.mkdtemp(prefix="fsi-shared-"))
    try:
        os.chmod(shared, 0o755)
        plugins = shared / "plugins"
        plugins.mkdir()
        for name in freefem.PLUGINS:
            shutil.copy2(Path(freefem.find_plugin_dir()) / f"{name}.so", plugins)
        for p in [shared, plugins, *plugins.iterdir()]:
            os.chown(p, user.pw_uid, user.pw_gid)
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(shared)
            case = make_case(shared, **TINY)
        os.chown(case, user.pw_uid, user.pw_gid)
        env = {"FF_LOADPATH": str(plugins), "HOME": str(shared)}
        args = ["run", str(case), "--out", "run", "--quiet"]
        # root would load code the other user can change: refused
        res = _fsi_as(None, args, shared, env)
        assert res.returncode == 4, res.stderr
        assert f"FreeFEM's plugin folder {plugins} is owned by another user" in res.stderr.strip().splitlines()[-1]
        assert not (shared / "run").exists()
        # to its owner, the same folder is its own
        res = _fsi_as(unprivileged, args, shared, env)
        assert res.returncode == 0, res.stderr
        # writable by others: refused to everyone
        os.chmod(plugins, 0o777)
        res = _fsi_as(unprivileged, [*args, "--force"], shared, env)
        assert res.returncode == 4 and "is writable by other users" in res.stderr, res.stderr
    finally:
        shutil.rmtree(shared)


def test_a_plugin_folder_that_is_not_a_plain_path_is_refused(tmp_path):
    odd = tmp_path / 'plug"ins'
    odd.mkdir()
    with pytest.raises(freefem.FreeFemError, match="not a plain absolute path"):
        freefem.trusted_plugin_dir(str(odd))
    with pytest.raises(freefem.FreeFemError, match="not found"):
        freefem.trusted_plugin_dir(None)
