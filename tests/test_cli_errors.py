"""Errors of the command line itself: one `fsi: error:` line and exit 2, whatever went wrong."""

import os

import pytest
from click.testing import CliRunner

from fsi_cli.cli import main


@pytest.mark.parametrize("argv, fragment", [
    (["run", "--bogus"], "No such option '--bogus'"),
    (["sweep-eps", "--jobs", "1000", "--out", "x"], "1000 is not in the range 1<=x<=64"),
    (["sweep", "--jobs", "1000", "--out", "x", "--vary", "a=1"], "1000 is not in the range 1<=x<=64"),
    (["study", "--jobs", "0", "--out", "x"], "0 is not in the range"),
    (["frobnicate"], "No such command 'frobnicate'"),
    (["sweep", "--out", "x", "--vary", "penal\nization.epsilon=1,2"], "--vary: "),
    (["study", "--out", "x", "--vary", "penalization.epsilon=1e-3,0.001"], "--vary: penalization.epsilon: '0.001' equals"),
    (["study", "--out", "x", "--vary", "penalization.epsilon=1e-3,nan"], "not a finite number"),
    (["run", "--out", ""], "Invalid value for '--out': is empty"),
    (["sweep", "--out", " ", "--vary", "penalization.epsilon=1e-3"], "is empty"),
    (["study", "--out", "x", "--vary", "no_such_key=1,2"], "--vary: no_such_key: unknown key"),
])
def test_usage_errors_are_one_line(tmp_path, monkeypatch, argv, fragment):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(main, argv)
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fsi: error: "), res.stderr
    assert fragment in lines[0]
    assert not any(tmp_path.iterdir())  # nothing written


def test_a_case_file_that_is_not_a_regular_file(tmp_path):
    fifo = tmp_path / "case.toml"
    os.mkfifo(fifo)
    for path in (str(fifo), "/dev/zero"):
        res = CliRunner().invoke(main, ["check", path])
        assert res.exit_code == 2
        assert res.stderr.strip().endswith("is not a regular file"), res.stderr


def test_an_oversized_case_file_is_refused_before_it_is_read(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.truncate(100_000_000)  # sparse: 100 MB of NUL, never read
    res = CliRunner().invoke(main, ["check", str(big)])
    assert res.exit_code == 2 and "limit 1,000,000" in res.stderr


def test_debug_is_accepted_after_the_command_too(tmp_path):
    from conftest import make_case

    path = make_case(tmp_path, penalization__epsilon=-1.0)
    res = CliRunner().invoke(main, ["check", str(path), "--debug"])
    assert res.exit_code == 2 and "Traceback" in res.output


def test_set_keys_complete_in_the_shell():
    from conftest import complete

    assert complete("run", "--set", "penalization.ep") == ["penalization.epsilon="]
    assert complete("sweep", "--vary", "penalization.ep") == ["penalization.epsilon="]
    keys = complete("run", "--set", "")
    assert "effects.convection=" in keys and "geometry.fluid.mesh_size=" in keys and "coupling.tolerance=" in keys


def test_help_shows_every_command_summary_whole():
    res = CliRunner().invoke(main, ["--help"])
    assert "..." not in res.output.split("Commands:")[1].split("Exit codes:")[0]


# ---------------------------------------------------------------- error lines: bounded, escaped (issue 19)
def test_an_error_line_is_bounded_whatever_the_key():
    from fsi_cli.errors import KEY_LIMIT, REASON_LIMIT, SOURCE_LIMIT, CaseError

    err = CaseError("fluid.boundary." + "k" * 100_000, "not a side " + "r" * 100_000, "/x/" + "s" * 100_000)
    text = str(err)
    assert len(text) <= KEY_LIMIT + REASON_LIMIT + SOURCE_LIMIT + 4 and "\n" not in text
    assert err.key.startswith("fluid.boundary.kkk") and "..." in err.key and err.reason.endswith("...")


@pytest.mark.parametrize("key, shown", [
    ("fluid.boundary.l\u0435ft", "fluid.boundary.l\\u0435ft"),   # a Cyrillic e
    ("fluid.boundary.left\u200b", "fluid.boundary.left\\u200b"),  # a zero-width space
    ("fluid.boundary.\x1b[2Jleft", "fluid.boundary.\\x1b[2Jleft"),  # a terminal escape
    ("fluid.boundary.le\rft", "fluid.boundary.le\\rft"),
])
def test_look_alike_and_invisible_characters_are_shown_escaped(key, shown):
    from fsi_cli.errors import CaseError

    assert CaseError(key, "not a side").key == shown


def test_fsi_own_symbols_stay(tmp_path):
    from fsi_cli.errors import CaseError

    assert "±1e+12" in CaseError("k", "beyond ±1e+12").reason


def test_a_freefem_error_has_one_bounded_first_line_and_a_clean_tail():
    from fsi_cli.errors import FreeFemError

    err = FreeFemError("fluid step 1: failed\n\x1b[31m" + "x" * 5000, "/tmp/l\nog", "line one\x1b[2J\n" + "y" * 5000)
    first, *rest = str(err).splitlines()
    assert len(first) <= 800 and "\x1b" not in first and "(log: /tmp/l\\nog)" in first
    assert rest[0] == "--- last lines of the log ---" and rest[1] == "line one\\x1b[2J" and len(rest[2]) <= 200
    assert all(line.isprintable() for line in rest)


def test_an_io_failure_names_its_path_on_one_line():
    from fsi_cli.errors import IOFailure

    assert str(IOFailure("/tmp/a\nb", "No space left on device")) == "cannot write /tmp/a\\nb: No space left on device"


def test_a_homoglyph_key_is_not_shown_as_the_name_it_imitates(tmp_path):
    text = open(os.path.join(os.path.dirname(__file__), "..", "cases", "tall_building.toml")).read()
    (tmp_path / "case.toml").write_text(text.replace("\nleft = ", '\n"l\u0435ft" = '))
    res = CliRunner().invoke(main, ["check", str(tmp_path / "case.toml")])
    assert res.exit_code == 2
    line = res.stderr.strip()
    assert "fluid.boundary.l\\u0435ft: not a side of the fluid box (did you mean 'left'?)" in line and line.isascii()


def test_a_100_kb_option_is_named_on_a_bounded_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(main, ["check", "--" + "o" * 100_000])
    assert res.exit_code == 2
    line = res.stderr.strip()
    assert "\n" not in line and len(line) <= 1000 and "No such option" in line
