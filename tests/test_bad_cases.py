"""The bad-case corpus: each file in tests/bad_cases/ names the key and the message it must give.
For each: exit code 2, one line naming the key, and no run folder created."""

from pathlib import Path

import pytest
from click.testing import CliRunner

from fsi_cli.cli import main

CORPUS = sorted((Path(__file__).parent / "bad_cases").glob("*.toml"))


def expectations(path: Path) -> tuple[str, str]:
    head = path.read_bytes().split(b"\n")[:3]
    fields = dict(line.decode().lstrip("# ").split(": ", 1) if b": " in line else (line.decode().lstrip("# ").rstrip(":"), "")
                  for line in head)
    return fields["expect-key"].strip(), fields["expect-message"].strip()


def test_the_corpus_is_large_enough():
    assert len(CORPUS) >= 40


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_bad_case_is_refused_with_its_key(path, tmp_path):
    key, message = expectations(path)
    out = tmp_path / "run"
    res = CliRunner().invoke(main, ["run", str(path), "--out", str(out)])
    assert res.exit_code == 2, res.output
    # one line per problem, the first naming the expected key (every problem is listed: issue 23)
    lines = res.stderr.strip().splitlines()
    assert 1 <= len(lines) <= 20, res.stderr
    line = lines[0]
    assert all(x.startswith("fsi: error: ") for x in lines) and "Traceback" not in res.output
    # bounded and plain whatever the input: a 100 KB key, a control character, a look-alike letter
    for x in lines:
        assert len(x) <= 1000 and x.isprintable() and all(ch.isascii() or ch == "\u00b1" for ch in x), x[:2000]
    if key:
        assert f": {key}: " in line, line
    assert message in line, line
    assert not out.exists()
