"""README.md stays true: its Python examples run, and its install/test commands are CI's."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.S)


def test_readme_has_examples():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_example_runs(index):
    exec(compile(BLOCKS[index], f"README.md python block {index}", "exec"), {"__name__": "readme"})


def test_ci_runs_the_readme_commands():
    ci = (ROOT / ".ci" / "run").read_text()
    install = re.search(r"## Install\n\n```bash\n(.*?)\n```", README, flags=re.S).group(1).strip()
    test = re.search(r"## Test\n\n```bash\n(.*?)\n```", README, flags=re.S).group(1).strip()
    assert install in ci and test in ci
