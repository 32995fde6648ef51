"""The README stays true: its Python examples run as written, its commands exist."""

import re
from pathlib import Path

import pytest

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, re.S)


@pytest.mark.parametrize("i", range(len(BLOCKS)), ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_python_examples_run(i, tmp_path, monkeypatch):
    """Each block runs as a script would, in a folder of its own and a namespace of its
    own (every name it uses it imports or defines), in this process: a second
    interpreter per block cost 1.5 s of imports and checked nothing more."""
    monkeypatch.chdir(tmp_path)
    exec(compile(BLOCKS[i], f"README.md python block {i}", "exec"), {"__name__": "__main__"})


def test_ci_runs_the_readme_test_command():
    ci = (Path(__file__).resolve().parent.parent / ".ci" / "run").read_text()
    test_lines = [line for line in README.splitlines() if "pytest" in line
                  and not line.lstrip().startswith("#")]
    assert test_lines and test_lines[0].strip() in ci
